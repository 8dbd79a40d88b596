"""Accuracy figures against a reference: the folded-limb check (core.evaluate.folded_limbs)."""
import numpy as np

from markerless_mocap.core import evaluate as ev
from markerless_mocap.core import joints as jn
from markerless_mocap.core import skeleton as sk


def _standing(frames=5):
    skel = sk.Skeleton.generic(1.75)
    kin = sk.forward_kinematics(skel, sk.Pose.rest())
    J = sk.joint_positions(skel, kin, jn.TRC_JOINTS)
    return np.repeat(J[None], frames, axis=0)


def _trunk_point(J, f, up=0.5):
    n = jn.TRC_JOINTS
    return J[f, n.index("sacroiliac")] * (1 - up) + J[f, n.index("vc7")] * up


def test_a_wrist_pulled_into_the_trunk_is_folded_where_the_truth_is_not():
    gt = _standing()
    est = gt.copy()
    n = jn.TRC_JOINTS
    est[2, n.index("l_wrist")] = _trunk_point(est, 2, 0.4) + [0.03, 0.0, 0.0]
    est[3, n.index("r_knee")] = _trunk_point(est, 3, 0.0) + [0.0, 0.05, 0.0]    # knee folded up to the hips
    out = ev.folded_limbs(est, gt)
    assert out == {"l_arm": [2], "r_arm": [], "l_leg": [], "r_leg": [3]}
    s = ev.summary(est, gt)
    assert s["folded_frames"] == [2, 3]


def test_a_hand_truly_on_the_belly_or_a_missing_reference_is_not_folded():
    gt = _standing()
    n = jn.TRC_JOINTS
    gt[1, n.index("r_wrist")] = _trunk_point(gt, 1, 0.3) + [0.08, 0.0, 0.0]
    est = gt.copy()
    est[1, n.index("r_wrist")] += [0.03, 0.02, 0.0]          # a small error near the truth
    ref = gt.copy()
    est[4, n.index("l_ankle")] = _trunk_point(est, 4, 0.1)
    ref[4, n.index("l_ankle")] = np.nan                        # a detector that did not see it
    assert all(v == [] for v in ev.folded_limbs(est, ref).values())
    assert ev.folded_limbs(est, gt)["l_leg"] == [4]
