"""Accuracy against ground truth: MPJPE (mm) and bone-direction angle errors (degrees).

* MPJPE raw: mean over frames and the 12 limb joints of |estimate - truth|.
* MPJPE offset-removed: the same after subtracting each joint's mean offset over the
  take (what remains once the constant difference between the model's joint-centre
  definition and the actor rig's is taken out; it measures the *motion* error).
* Folded limbs (:func:`folded_limbs`): frames where an arm or a leg of the estimate lies
  inside the trunk while the reference's does not (the failure of a fit that lost a limb
  and pulled it into the trunk's silhouette).
* Angle error: for the 8 limb bones (upper arms, forearms, thighs, shins) and the
  trunk (sacroiliac -> vc7), the angle between the estimated and true bone directions,
  mean over bones and frames.  Convention-free: it does not depend on how either
  skeleton parametrises its rotations.
"""
from __future__ import annotations

from collections.abc import Collection, Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from .confidence import LIMB_JOINTS as LIMB_GROUPS
from .joints import LIMB_JOINTS, TRC_JOINTS

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

BONES = (("l_shoulder", "l_elbow"), ("l_elbow", "l_wrist"), ("r_shoulder", "r_elbow"),
         ("r_elbow", "r_wrist"), ("l_hip", "l_knee"), ("l_knee", "l_ankle"),
         ("r_hip", "r_knee"), ("r_knee", "r_ankle"), ("sacroiliac", "vc7"))


def _idx(names, wanted):
    return [list(names).index(n) for n in wanted]


def joint_errors(est: ArrayLike, gt: ArrayLike, names: Sequence[str] = TRC_JOINTS,
                 joints: Iterable[str] = LIMB_JOINTS) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame, per-joint errors (F, J) in metres, raw and with each joint's mean offset removed."""
    est, gt = np.asarray(est, float), np.asarray(gt, float)
    ii = _idx(names, joints)
    d = est[:, ii] - gt[:, ii]
    raw = np.linalg.norm(d, axis=-1)
    off = d - np.nanmean(d, axis=0, keepdims=True)
    return raw, np.linalg.norm(off, axis=-1)


def bone_angle_errors(est: ArrayLike, gt: ArrayLike, names: Sequence[str] = TRC_JOINTS,
                      bones: Iterable[tuple[str, str]] = BONES) -> np.ndarray:
    """(F, B) angle in degrees between estimated and true bone directions."""
    est, gt = np.asarray(est, float), np.asarray(gt, float)
    out = []
    for a, b in bones:
        ia, ib = names.index(a), names.index(b)
        u = est[:, ib] - est[:, ia]
        v = gt[:, ib] - gt[:, ia]
        c = (u * v).sum(-1) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1) + 1e-12)
        out.append(np.degrees(np.arccos(np.clip(c, -1, 1))))
    return np.stack(out, 1)


#: limbs checked by :func:`folded_limbs`: name -> the joints below the trunk's attachment
#: (the lost test's limbs, ``core.confidence.LIMB_JOINTS``)
LIMBS = LIMB_GROUPS
#: a joint this close to the trunk's axis (sacroiliac -> vc7 segment), metres, is inside
#: the trunk (a torso is 0.2-0.35 m wide and 0.18-0.25 m deep)
TRUNK_RADIUS_M = 0.15
#: ... and counts as folded there when the reference has it at least this much further out
FOLD_MARGIN_M = 0.10


def _segment_distance(p, a, b):
    """(...,) distance of points p (..., 3) to the segments a -> b (..., 3)."""
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def folded_limbs(est: ArrayLike, ref: ArrayLike, names: Sequence[str] = TRC_JOINTS, radius: float = TRUNK_RADIUS_M,
                 margin: float = FOLD_MARGIN_M) -> dict[str, list[int]]:
    """Frames where a limb of ``est`` is folded into the trunk: its elbow / wrist (knee /
    ankle) lies within ``radius`` of the estimate's trunk axis (the sacroiliac -> vc7
    segment) while in ``ref`` (the ground truth, or joints triangulated from a keypoint
    detector on real footage) the same joint is at least ``margin`` further from the
    reference's trunk axis.  A limb the reference does not have (NaN) is not judged.

    est, ref : (F, J, 3) metres, joints in ``names`` order.
    Returns a dict limb name -> sorted list of frame indices (empty lists included)."""
    est, ref = np.asarray(est, float), np.asarray(ref, float)
    ia, ib = names.index("sacroiliac"), names.index("vc7")
    out = {}
    for limb, joints in LIMBS.items():
        bad = np.zeros(len(est), bool)
        for j in _idx(names, joints):
            de = _segment_distance(est[:, j], est[:, ia], est[:, ib])
            dr = _segment_distance(ref[:, j], ref[:, ia], ref[:, ib])
            with np.errstate(invalid="ignore"):
                bad |= (de < radius) & (dr > de + margin)
        out[limb] = [int(f) for f in np.flatnonzero(bad)]
    return out


def summary(est: ArrayLike, gt: ArrayLike, lost_frames: Collection[int] = (),
            names: Sequence[str] = TRC_JOINTS) -> dict[str, Any]:
    """Dict of the figures reported by ``make bench`` and the demo report."""
    raw, off = joint_errors(est, gt, names)
    ang = bone_angle_errors(est, gt, names)
    F = len(raw)
    folded = folded_limbs(est, gt, names)
    return {
        "frames": F,
        "mpjpe_mm": float(1000 * raw.mean()),
        "mpjpe_offset_removed_mm": float(1000 * off.mean()),
        "per_joint_mm": {n: float(1000 * raw[:, k].mean()) for k, n in enumerate(LIMB_JOINTS)},
        "per_frame_mm": [float(1000 * v) for v in raw.mean(1)],
        "wrist_ankle_mm": float(1000 * raw[:, _idx(LIMB_JOINTS, ["l_wrist", "r_wrist", "l_ankle", "r_ankle"])].mean()),
        "angle_error_deg": float(ang.mean()),
        "tracked_fraction": float(1 - len(lost_frames) / max(F, 1)),
        "folded_limbs": folded,
        "folded_frames": sorted({f for v in folded.values() for f in v}),
    }
