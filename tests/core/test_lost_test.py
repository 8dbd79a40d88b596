"""core.tracker's lost test: a limb the model has lost leaves a long stretch of the
silhouettes' outline unexplained (``outline_check``, ``FrameResult.unexplained_m``).

Synthetic scene of tests/core/test_tracker_flips.py: four cameras around the generic cone
body, silhouettes rasterised from the true cones.  At the true pose no stretch of outline
is unexplained and the frame is not lost; with the model's right forearm folded back
against the upper arm (or the left leg folded up), the true limb's outline is unexplained
in every camera that sees it, by about its length, and the frame is lost.  So is the
arm the issue saw: hanging down the trunk's side, where the trunk's outline supports it,
while the images show it swung forward."""
import numpy as np
import pytest
from test_tracker_flips import _obs, _poses

from markerless_mocap.core import body as bd
from markerless_mocap.core import skeleton as sk
from markerless_mocap.core.pipeline import silhouette_contours
from markerless_mocap.core.tracker import Tracker, TrackerConfig, _longest_unexplained, outline_check


def test_longest_unexplained_counts_round_each_outline_and_skips_untouched_blobs():
    th = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    ring = np.c_[np.cos(th), np.sin(th)] * 100.0            # 6.28 px between points
    hit = np.ones(100, bool)
    hit[10:30] = False                                        # 20 points: 20 gaps
    hit[94:] = hit[:4] = False                                # 10 points across the start
    gap = 2 * np.pi
    assert _longest_unexplained(hit, ring, [0]) == pytest.approx(20 * gap, rel=1e-3)
    hit[40:70] = False                                        # longer, then round the start
    assert _longest_unexplained(hit, ring, [0]) == pytest.approx(30 * gap, rel=1e-3)
    blob = np.zeros(60, bool)                                 # a second outline nothing explains
    assert _longest_unexplained(np.r_[hit, blob], np.r_[ring, ring[:60] + 500], [0, 100]) == \
        pytest.approx(30 * gap, rel=1e-3)


def test_silhouette_contours_start_indices():
    sil = np.zeros((60, 80), bool)
    sil[5:20, 5:20] = True
    sil[30:50, 40:70] = True
    pts, starts = silhouette_contours(sil)
    assert len(starts) == 2 and starts[0] == 0 and 0 < starts[1] < len(pts)


def _frame(pose_of_model):
    skel = sk.Skeleton.generic()
    body = bd.make_body(skel, 17)
    truth, _ = _poses(skel)
    obs = _obs(skel, body, truth)
    for ob in obs:           # the observations as core.pipeline.observe makes them
        ob.contour_points, ob.contour_starts = silhouette_contours(ob.sil)
    t = Tracker(skel, body, TrackerConfig(collisions=False))
    return t, obs, pose_of_model(truth.copy())


def _fold(names_angles):
    def f(p):
        for n, a in names_angles.items():
            p.angles[sk.DOF[n] - sk.N_ROOT] = a
        return p
    return f


def test_true_pose_explains_the_outline():
    t, obs, pose = _frame(lambda p: p)
    res = t._result(obs, pose, 0)
    assert res.unexplained_m < 0.05 and not res.lost


@pytest.mark.parametrize("fold", [{"r_forearm.x": 2.6}, {"l_thigh.x": 1.6, "l_shin.x": -2.4},
                                  {"r_upper_arm.x": 0.0, "r_upper_arm.y": 0.0, "r_forearm.x": 0.0}])
def test_a_lost_limb_leaves_its_length_unexplained(fold):
    t, obs, pose = _frame(_fold(fold))
    res = t._result(obs, pose, 0)
    assert res.unexplained_m > t.cfg.lost_outline * t.stature
    assert res.lost and res.lost_limb == ("r_arm" if "r_forearm.x" in fold else "l_leg")
    cov, runs = outline_check(obs, t.evaluate(obs, pose)[3], 2 * t.cfg.near_px)
    assert cov == pytest.approx(res.coverage)
    assert cov > 0.8          # 90% of the outline explained: coverage alone (0.8 before) did not say



def test_a_shadow_joined_to_the_silhouette_is_not_a_lost_limb():
    """A cast shadow on the floor (a long strip from the feet) in every camera's silhouette:
    the outline test sees a long unexplained stretch, but every limb of the model is as
    well supported as before, so the frame is not lost."""
    from markerless_mocap.core.features import chamfer_map
    from markerless_mocap.core.pipeline import outside_distance
    t, obs, pose = _frame(lambda p: p)
    for ob in obs:
        ys, xs = np.nonzero(ob.sil)
        foot = ys.max()
        x0 = xs[ys >= foot - 2].max() - 5
        ob.sil[foot - 4:foot + 1, x0:x0 + 80] = True       # from a foot along the floor, 80 px long
        ob.dmap, ob.outside_map = chamfer_map(None, ob.sil), outside_distance(ob.sil)
        ob.contour_points, ob.contour_starts = silhouette_contours(ob.sil)
    res = t._result(obs, pose, 0)
    assert res.unexplained_m > t.cfg.lost_outline * t.stature
    assert not res.lost and res.lost_limb is None
