"""core.tracker mirror hypotheses (TrackerConfig.limb_flips).

Synthetic scene: four cameras (front, back, both sides) look at the generic cone body;
silhouettes are rasterised from the true cones.  The true right arm swings forward with
the elbow bent; the tracker's previous pose has it swung backward with the elbow bent
the wrong way -- the mirror image, which the front and back cameras cannot tell apart.
The plain fit stays there; the mirror hypotheses must bring the hand back."""
import numpy as np
from test_sizing import _disc_silhouettes

from markerless_mocap.core import body as bd
from markerless_mocap.core import skeleton as sk
from markerless_mocap.core.camera import Camera
from markerless_mocap.core.cost import CameraObs
from markerless_mocap.core.features import chamfer_map
from markerless_mocap.core.pipeline import outside_distance, silhouette_contour
from markerless_mocap.core.tracker import Tracker, TrackerConfig


def _obs(skel, body, pose):
    """Silhouette observations of the true cones from the front, both sides and the back."""
    cams = []
    for i, az in enumerate((0.0, 90.0, 180.0, 270.0)):
        a = np.radians(az + 5)
        cams.append(Camera.look_at(f"c{i}", (3.5 * np.sin(a), 3.5 * np.cos(a), 1.4), (0, 0, 1.0), (320, 240),
                                   fx=300.0))
    return [CameraObs(o.cam, chamfer_map(None, o.sil), np.zeros((0, 2)), o.sil, silhouette_contour(o.sil),
                      outside_distance(o.sil)) for o in _disc_silhouettes(skel, body, pose, cams)]


def _poses(skel):
    truth = sk.Pose.rest(root_t=(0, 0, skel.lengths["thigh"] + skel.lengths["shin"]
                                 + skel.lengths["ankle_height"]))
    a = truth.angles
    a[sk.DOF["l_upper_arm.y"] - sk.N_ROOT] = -0.25
    a[sk.DOF["r_upper_arm.y"] - sk.N_ROOT] = 0.25
    a[sk.DOF["r_upper_arm.x"] - sk.N_ROOT] = 0.6         # swung forward
    a[sk.DOF["r_forearm.x"] - sk.N_ROOT] = 0.5           # elbow bent forward
    start = truth.copy()
    start.angles[sk.DOF["r_upper_arm.x"] - sk.N_ROOT] = -0.6
    start.angles[sk.DOF["r_forearm.x"] - sk.N_ROOT] = -0.5
    return truth, start


def _wrist_error(skel, pose, truth):
    e = [sk.joint_positions(skel, sk.forward_kinematics(skel, p), ("r_wrist",))[0] for p in (pose, truth)]
    return float(np.linalg.norm(e[0] - e[1]))


def _track(flips, frames=1):
    """Track ``frames`` frames of the same (static) images from the mirrored start."""
    skel = sk.Skeleton.generic()
    body = bd.make_body(skel, 17)
    truth, start = _poses(skel)
    obs = _obs(skel, body, truth)
    t = Tracker(skel, body, TrackerConfig(limb_flips=flips, collisions=False, recover=False))
    t.history = [start]
    return skel, truth, [t.track(obs) for _ in range(frames)]


def test_plain_fit_stays_in_the_mirror_basin():
    skel, truth, res = _track((), frames=2)
    assert _wrist_error(skel, res[-1].pose, truth) > 0.15
    assert res[-1].flipped == ()


def test_mirror_hypotheses_bring_the_arm_back():
    skel, truth, res = _track(TrackerConfig().limb_flips, frames=2)
    # the refit of the kept mirror is still tied to the (wrong) prediction by the angle
    # prior; the next frame starts from it and converges
    assert "r_upper_arm.x" in res[0].flipped
    assert _wrist_error(skel, res[0].pose, truth) < 0.08
    assert _wrist_error(skel, res[1].pose, truth) < 0.05
    assert res[1].coverage > 0.95


def test_legs_to_floor_shortens_legs_that_reach_through_the_floor():
    """core.autoinit.legs_to_floor: the model's legs are 8 cm too long for the (standing)
    actor; after the fit the ankles sink below the floor; the legs are shortened until the
    soles touch it."""
    from markerless_mocap.core.autoinit import legs_to_floor
    true = sk.Skeleton.generic()
    body = bd.make_body(true, 17)
    truth, _ = _poses(true)
    truth.angles[sk.DOF["r_upper_arm.x"] - sk.N_ROOT] = 0.0
    truth.angles[sk.DOF["r_forearm.x"] - sk.N_ROOT] = 0.0
    obs = _obs(true, body, truth)
    L = dict(true.lengths)
    L["thigh"] += 0.04
    L["shin"] += 0.04
    long = sk.Skeleton.from_lengths(L)
    t = Tracker(long, bd.make_body(long, 17), TrackerConfig(collisions=False))
    start = truth.copy()
    start.root_t = start.root_t + [0, 0, 0.08]
    pose, _ = t.fit(obs, start, iters=20, prior_pose=start)
    ank = lambda s, p: sk.joint_positions(s, sk.forward_kinematics(s, p), ("l_ankle", "r_ankle"))[:, 2]  # noqa: E731
    assert ank(long, pose).mean() < true.lengths["ankle_height"] - 0.02      # through the floor
    pose, change = legs_to_floor(t, obs, pose, floor=0.0)
    # the refits let the pelvis sink ~3 cm into the trunk's silhouette, so the legs end
    # up ~3 cm short rather than exact: half the start's error or better
    assert -0.12 < change < -0.04
    assert abs(ank(t.skel, pose).mean() - true.lengths["ankle_height"]) < 0.01
    leg = t.skel.lengths["thigh"] + t.skel.lengths["shin"]
    assert abs(leg - (true.lengths["thigh"] + true.lengths["shin"])) < 0.04



def test_a_far_folded_elbow_is_tried_nearly_straight():
    """The elbow bends one way only, so a folded elbow has no mirror within its soft
    bounds; bent more than ``relax_min_deg`` it is tried at a quarter of its angle (on
    the short-sleeved studio actor a forearm lost from the silhouettes folded into the
    trunk).  The hypothesis is refitted and kept only when it scores better."""
    skel = sk.Skeleton.generic()
    body = bd.make_body(skel, 17)
    truth, _ = _poses(skel)
    k = sk.DOF["r_forearm.x"] - sk.N_ROOT
    obs = _obs(skel, body, truth)
    cases = (((), 30.0, 100.0, [25.0]), (("r_forearm.x",), 30.0, 100.0, [25.0]), (("r_forearm.x",), 0.0, 100.0, []),
             (("r_forearm.x",), 30.0, 20.0, []), (("r_forearm.x",), 30.0, 3.0, [-3.0]), ((), 30.0, 3.0, []))
    for flips, relax, folded, expect in cases:
        # the folded-arm hypothesis has its own list: it runs with the mirrors off, and
        # turned off alone (relax_dofs empty) it leaves the mirrors
        for relax_dofs in (("r_forearm.x",), ()):
            if not relax_dofs and folded < 30:
                continue
            t = Tracker(skel, body, TrackerConfig(collisions=False, limb_flips=flips, relax_dofs=relax_dofs,
                                                  relax_min_deg=relax))
            _check(t, obs, truth, k, folded, expect if relax_dofs else [], (flips, relax, folded))


def _check(t, obs, truth, k, folded, expect, case):
    """try_flips from ``truth`` with DOF ``k`` at ``folded`` degrees: the starts it tries
    are ``expect`` (degrees), it never scores worse, and reports a kept one by kind."""
    pose = truth.copy()
    pose.angles[k] = np.radians(folded)
    tried = []
    fit = t.fit

    def spy(obs_, start, **kw):
        tried.append(round(float(np.degrees(start.angles[k])), 6))
        return fit(obs_, start, **kw)
    t.fit = spy
    res = t._result(obs, pose, 0)
    out = t.try_flips(obs, res, pose)
    assert tried == expect, (case, tried)
    assert out.coverage + out.near_fraction >= res.coverage + res.near_fraction
    kept, other = (out.straightened, out.flipped) if folded >= 30 else (out.flipped, out.straightened)
    assert other == () and set(kept) <= ({"r_forearm.x"} if expect else set())
