"""Accuracy against ground truth: MPJPE (mm) and bone-direction angle errors (degrees).

* MPJPE raw: mean over frames and the 12 limb joints of |estimate - truth|.
* MPJPE offset-removed: the same after subtracting each joint's mean offset over the
  take (what remains once the constant difference between the model's joint-centre
  definition and the actor rig's is taken out; it measures the *motion* error).
* Angle error: for the 8 limb bones (upper arms, forearms, thighs, shins) and the
  trunk (sacroiliac -> vc7), the angle between the estimated and true bone directions,
  mean over bones and frames.  Convention-free: it does not depend on how either
  skeleton parametrises its rotations.
"""
import numpy as np

from .joints import LIMB_JOINTS, TRC_JOINTS

BONES = (("l_shoulder", "l_elbow"), ("l_elbow", "l_wrist"), ("r_shoulder", "r_elbow"),
         ("r_elbow", "r_wrist"), ("l_hip", "l_knee"), ("l_knee", "l_ankle"),
         ("r_hip", "r_knee"), ("r_knee", "r_ankle"), ("sacroiliac", "vc7"))


def _idx(names, wanted):
    return [list(names).index(n) for n in wanted]


def joint_errors(est, gt, names=TRC_JOINTS, joints=LIMB_JOINTS):
    """Per-frame, per-joint errors (F, J) in metres, raw and with each joint's mean offset removed."""
    est, gt = np.asarray(est, float), np.asarray(gt, float)
    ii = _idx(names, joints)
    d = est[:, ii] - gt[:, ii]
    raw = np.linalg.norm(d, axis=-1)
    off = d - np.nanmean(d, axis=0, keepdims=True)
    return raw, np.linalg.norm(off, axis=-1)


def bone_angle_errors(est, gt, names=TRC_JOINTS, bones=BONES):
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


def summary(est, gt, lost_frames=(), names=TRC_JOINTS):
    """Dict of the figures reported by ``make bench`` and the demo report."""
    raw, off = joint_errors(est, gt, names)
    ang = bone_angle_errors(est, gt, names)
    F = len(raw)
    return {
        "frames": F,
        "mpjpe_mm": float(1000 * raw.mean()),
        "mpjpe_offset_removed_mm": float(1000 * off.mean()),
        "per_joint_mm": {n: float(1000 * raw[:, k].mean()) for k, n in enumerate(LIMB_JOINTS)},
        "per_frame_mm": [float(1000 * v) for v in raw.mean(1)],
        "wrist_ankle_mm": float(1000 * raw[:, _idx(LIMB_JOINTS, ["l_wrist", "r_wrist", "l_ankle", "r_ankle"])].mean()),
        "angle_error_deg": float(ang.mean()),
        "tracked_fraction": float(1 - len(lost_frames) / max(F, 1)),
    }
