"""The kinematic chain fitted to 3-D joint centres: segment lengths from the joints, and
the 44 DOF of a pose.

* :func:`fit_skeleton_to_joints` sizes the chain from 3-D joint centres (init file or
  triangulated markers): segment lengths from the joints, left/right averaged.
* :func:`fit_pose_to_joints` fits the 44 DOF to 3-D joints by LM on the joint
  positions (same chain Jacobian).

Used by the tracker's start from joints (core.pipeline), the joint-based sizing
(core.sizing.fit_skeleton_multi) and the Blender operators; no images involved.  They
were defined in ``core.tracker`` first, which still imports them (``from .tracker import
fit_pose_to_joints`` keeps working).
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from . import skeleton as sk
from .joints import REQUIRED_INIT_JOINTS
from .lm import least_squares_lm

if TYPE_CHECKING:
    from numpy.typing import ArrayLike


def _mean_len(J, a, b):
    ds = [np.linalg.norm(np.asarray(J[x]) - np.asarray(J[y])) for x, y in zip(a, b)
          if x in J and y in J]
    return float(np.mean(ds)) if ds else None


def fit_skeleton_to_joints(joints: Mapping[str, ArrayLike], height: float | None = None) -> sk.Skeleton:
    """Segment lengths from 3-D joint centres (dict name -> (3,), metres).

    Lengths that the joints do not determine (head, hands, feet) scale with the
    measured ones relative to the generic adult.  Returns a :class:`skeleton.Skeleton`.
    """
    missing = [n for n in REQUIRED_INIT_JOINTS if n not in joints]
    if missing:
        raise ValueError("init joints lack " + ", ".join(missing))
    g = sk.generic_lengths()
    L = {}
    L["thigh"] = _mean_len(joints, ["l_hip", "r_hip"], ["l_knee", "r_knee"])
    L["shin"] = _mean_len(joints, ["l_knee", "r_knee"], ["l_ankle", "r_ankle"])
    L["upper_arm"] = _mean_len(joints, ["l_shoulder", "r_shoulder"], ["l_elbow", "r_elbow"])
    L["forearm"] = _mean_len(joints, ["l_elbow", "r_elbow"], ["l_wrist", "r_wrist"])
    L["hip_width"] = _mean_len(joints, ["l_hip"], ["r_hip"])
    L["shoulder_width"] = _mean_len(joints, ["l_shoulder"], ["r_shoulder"])
    L = {k: v for k, v in L.items() if v is not None}
    hips = (np.asarray(joints["l_hip"]) + np.asarray(joints["r_hip"])) / 2
    shoulders = (np.asarray(joints["l_shoulder"]) + np.asarray(joints["r_shoulder"])) / 2
    up = shoulders - hips
    trunk_len = np.linalg.norm(up)
    up /= trunk_len
    if "vc7" in joints:
        vc7 = np.asarray(joints["vc7"])
        spine = float((vc7 - hips) @ up)
        L["clavicle_drop"] = max(0.0, spine - trunk_len)
    else:
        spine = trunk_len + g["clavicle_drop"] * trunk_len / (g["abdomen_offset"] + g["abdomen"] + g["thorax"] - g["clavicle_drop"])
        L["clavicle_drop"] = spine - trunk_len
    gs = g["abdomen_offset"] + g["abdomen"] + g["thorax"]
    for k in ("abdomen_offset", "abdomen", "thorax"):
        L[k] = g[k] * spine / gs
    if "vc7" in joints and "skullbase" in joints:
        L["neck"] = float(np.linalg.norm(np.asarray(joints["skullbase"]) - np.asarray(joints["vc7"])))
    # overall scale for what the joints do not measure
    ref = (g["thigh"] + g["shin"] + gs)
    s = (L.get("thigh", g["thigh"]) + L.get("shin", g["shin"]) + spine) / ref
    for k in ("head", "hand", "foot", "foot_drop", "ankle_height", "clavicle_inset", "neck"):
        L.setdefault(k, g[k] * s)
    return sk.Skeleton.from_lengths(L)


#: segments whose length a set of joint centres measures directly
MEASURED_LENGTHS = ("thigh", "shin", "upper_arm", "forearm", "hip_width", "shoulder_width")


def length_mismatch(skel: sk.Skeleton, joints: Mapping[str, ArrayLike]) -> float:
    """Median relative difference between ``skel``'s lengths and those the joint centres
    measure (:data:`MEASURED_LENGTHS`, of :func:`fit_skeleton_to_joints`): about 0.03 for
    joints marked on the actor the skeleton was sized on, 0.15 for another build."""
    fitted = fit_skeleton_to_joints(joints).lengths
    d = [abs(fitted[k] / skel.lengths[k] - 1.0) for k in MEASURED_LENGTHS if skel.lengths.get(k, 0) > 0]
    return float(np.median(d)) if d else 0.0


def root_from_joints(joints: Mapping[str, ArrayLike]) -> tuple[np.ndarray, np.ndarray]:
    """Root (R, t) from hips and shoulders: x to the actor's right, z up the trunk."""
    lh, rh = np.asarray(joints["l_hip"], float), np.asarray(joints["r_hip"], float)
    ls, rs = np.asarray(joints["l_shoulder"], float), np.asarray(joints["r_shoulder"], float)
    t = (lh + rh) / 2
    x = (rh - lh) + (rs - ls)
    z = (ls + rs) / 2 - t
    return sk.frame_from_zx(z, x), t


def fit_pose_to_joints(skel: sk.Skeleton, joints: Mapping[str, ArrayLike], pose0: sk.Pose | None = None,
                       iters: int = 30, prior: float = 1e-3) -> tuple[sk.Pose, float]:
    """LM fit of the 44 DOF to 3-D joints (dict name -> (3,)).  Returns (Pose, rms metres).

    Three passes of :func:`core.lm.least_squares_lm` (each from the last pass's pose):
    one trial per iteration, damping 1e-3, /3 after an accepted step, x5 after a rejected
    one, ``diag(A) + 1e-9``; a pass stops when a step (accepted or not) moves no DOF by
    1e-7.  Residuals: joint positions (metres) and ``prior`` times the joint angles."""
    names = [n for n in joints if n in sk.JOINT_SEGMENT]
    target = np.array([joints[n] for n in names], float)
    segs = np.array([sk.JOINT_SEGMENT[n] for n in names])
    if pose0 is None:
        R, t = root_from_joints(joints)
        pose0 = sk.Pose(R, t, np.zeros(sk.N_ANGLES))
        # start the arms hanging half way out (A-pose) so the fit picks the right branch
    pose = pose0.copy()
    J_prior = np.hstack([np.zeros((sk.N_ANGLES, 6)), prior * np.eye(sk.N_ANGLES)])

    def residuals(x, jac, pose):
        kin = sk.forward_kinematics(skel, pose, x)
        P = kin.o[segs]
        r = np.concatenate([(P - target).ravel(), prior * x[6:]])
        if not jac:
            return r, None
        Jp = kin.point_jacobian(P, segs).reshape(-1, sk.N_DOF)
        return r, np.vstack([Jp, J_prior])

    for _ in range(3):
        x, _ = least_squares_lm(lambda x, jac, pose=pose: residuals(x, jac, pose), np.zeros(sk.N_DOF),
                                max_iter=iters, max_trials=1, lam0=1e-3, lam_up=5, lam_down=3,
                                diag_shift=1e-9, xtol=1e-7, xtol_rejected=True, stop_on_failure=False)
        pose = pose.apply(x)
    kin = sk.forward_kinematics(skel, pose)
    rms = float(np.sqrt(np.mean(np.sum((kin.o[segs] - target) ** 2, axis=1))))
    return pose, rms
