"""core.confidence: the per-joint confidence of a tracked frame.

Synthetic scene: four cameras around the generic cone body in an A-pose with the elbows
a little bent; silhouettes rasterised from the true cones.  Erasing the left forearm from
every camera's silhouette must take the left elbow's and wrist's confidence well below
the other joints' (at the true pose, and after the tracker's fit of that frame), while
the untouched images support both arms alike."""
import numpy as np
import pytest
from test_sizing import _apose, _cams, _disc_silhouettes

from markerless_mocap.core import body as bd
from markerless_mocap.core import confidence as cf
from markerless_mocap.core import skeleton as sk
from markerless_mocap.core.body import Body
from markerless_mocap.core.cost import CameraObs, Evaluation
from markerless_mocap.core.features import chamfer_map
from markerless_mocap.core.joints import TRC_JOINTS
from markerless_mocap.core.pipeline import outside_distance, silhouette_contour
from markerless_mocap.core.tracker import Tracker, TrackerConfig

J = {n: i for i, n in enumerate(TRC_JOINTS)}


def _without(body, names):
    keep = [i for i, n in enumerate(body.names) if n not in names]
    return Body(tuple(body.names[i] for i in keep), body.seg[keep], body.offset[keep], body.a[keep],
                body.b[keep], body.k[keep], body.h[keep])


@pytest.fixture(scope="module")
def scene():
    skel = sk.Skeleton.generic()
    body = bd.make_body(skel, 17)
    pose = _apose(skel)
    for side in ("l", "r"):
        pose.angles[sk.DOF[f"{side}_forearm.x"] - sk.N_ROOT] = 0.4
    cams = _cams(4, size=(640, 480), f=600.0)

    def obs(seen):
        return [CameraObs(o.cam, chamfer_map(None, o.sil), np.zeros((0, 2)), o.sil, silhouette_contour(o.sil),
                          outside_distance(o.sil)) for o in _disc_silhouettes(skel, seen, pose, cams)]
    return skel, body, pose, obs(body), obs(_without(body, ("l_forearm",)))


def _tracker(skel, body):
    return Tracker(skel, body, TrackerConfig(collisions=False))


def test_every_frame_result_carries_a_confidence_per_joint_and_cone(scene):
    skel, body, pose, full, _ = scene
    r = _tracker(skel, body)._result(full, pose, 0)
    assert r.joint_confidence.shape == (len(TRC_JOINTS),) and r.cone_confidence.shape == (len(body),)
    assert np.all((r.joint_confidence >= 0) & (r.joint_confidence <= 1))
    # both arms are seen alike: neither elbow nor wrist stands out
    for j in ("l_elbow", "r_elbow", "l_wrist", "r_wrist"):
        assert r.joint_confidence[J[j]] > 0.7, (j, r.joint_confidence.round(2))


def test_an_erased_forearm_takes_its_elbow_and_wrist_down(scene):
    skel, body, pose, full, erased = scene
    t = _tracker(skel, body)
    at_truth = t._result(erased, pose, 0)
    t.history, t.last_good = [pose], pose
    tracked = t.track(erased)              # the fit cannot find the forearm either
    for r in (at_truth, tracked):
        c = r.joint_confidence
        others = min(c[J[n]] for n in TRC_JOINTS if n not in ("l_elbow", "l_wrist"))
        assert c[J["l_elbow"]] < 0.5 and c[J["l_wrist"]] < 0.5, c.round(2)
        assert max(c[J["l_elbow"]], c[J["l_wrist"]]) < others - 0.3, c.round(2)
        assert r.cone_confidence[body.index("l_forearm")] < 0.3
        assert r.cone_confidence[body.index("r_forearm")] > 0.7
    # the same pose on the untouched images: the left arm is supported
    ok = t._result(full, pose, 0).joint_confidence
    assert ok[J["l_elbow"]] - at_truth.joint_confidence[J["l_elbow"]] > 0.4


def test_one_camera_gives_at_most_half_support(scene):
    skel, body, pose, full, _ = scene
    t = _tracker(skel, body)
    one = t._result(full[:1], pose, 0)
    assert one.joint_confidence.max() <= 0.5 + 1e-9 and one.cone_confidence.max() <= 0.5 + 1e-9
    assert t._result(full[:2], pose, 0).joint_confidence.max() > 0.9


def test_support_arithmetic_on_a_made_up_evaluation():
    """Two cameras, three cones: cone 0 near in 8 + 4 of its 16 visible samples, seen by both
    (0.75); cone 1 near in 6 of its 8 + 2, the second camera sees fewer than MIN_SAMPLES of
    them (0.6 x 1/2); cone 2 seen in neither (0)."""
    ev = Evaluation(r=None)
    ev.model_cone = [np.r_[np.zeros(8, int), np.ones(8, int)], np.r_[np.zeros(8, int), np.ones(2, int)]]
    ev.model_dist = [np.r_[np.full(8, 1.0), np.full(6, 2.0), np.full(2, 9.0)],
                     np.r_[np.full(4, 0.5), np.full(4, 5.0), np.full(2, 7.0)]]
    vis, near = cf.sample_counts(ev, 3, 3.0)
    assert vis.tolist() == [[8, 8, 0], [8, 2, 0]] and near.tolist() == [[8, 6, 0], [4, 0, 0]]
    s = cf.group_support(vis, near, np.eye(3))
    assert s == pytest.approx([0.75, 6 / 10 * 0.5, 0.0])
    both = cf.group_support(vis, near, np.array([[1.0], [1.0], [0.0]]))   # cones 0 + 1 pooled
    assert both == pytest.approx([18 / 26])


@pytest.mark.parametrize("model", (17, 24))
def test_every_joint_side_has_cones(model):
    body = bd.make_body(sk.Skeleton.generic(), model)
    G = cf.side_groups(body)
    assert G.shape == (len(body), 2 * len(TRC_JOINTS)) and (G.sum(0) > 0).all()
    names = lambda col: {body.names[c] for c in np.nonzero(G[:, col])[0]}  # noqa: E731
    assert names(2 * J["l_elbow"] + 1) == {"l_forearm"}
    assert names(2 * J["l_knee"]) == {"l_thigh"}            # on l_thigh_twist
    if model == 24:
        assert names(2 * J["r_wrist"] + 1) == {"r_hand", "r_fingers"}
        assert names(2 * J["l_shoulder"]) == {"thorax", "l_shoulder"}


def test_take_outputs_carry_the_confidence_beside_the_trc(scene, tmp_path):
    """write_take_outputs: report.json per frame and joint name (rounded; null where a frame
    has none), take_confidence.csv row for row with the TRC (which stays as it was)."""
    import json

    from markerless_mocap.core.pipeline import TakeResult, write_take_outputs
    from markerless_mocap.core.trc import read_trc
    from markerless_mocap.core.tracker import FrameResult
    skel, body, pose, full, erased = scene
    t = _tracker(skel, body)
    state = TakeResult(skel=skel, body=body, config=t.cfg)
    results = [t._result(full, pose, 0), t._result(erased, pose, 0),
               FrameResult(pose, 1.0, 1.0, False, 0)]          # made elsewhere: no confidence
    P = sk.joint_positions(skel, sk.forward_kinematics(skel, pose), TRC_JOINTS)
    for f, r in zip((10, 11, 12), results):
        state.record(f, r, P)
    rep = write_take_outputs(state, str(tmp_path), 25.0, [o.cam for o in full], (640, 480))
    on_disk = json.loads((tmp_path / "report.json").read_text())
    assert on_disk["joint_confidence"] == rep["joint_confidence"] and len(rep["joint_confidence"]) == 3
    assert list(rep["joint_confidence"][1]) == list(TRC_JOINTS)
    assert rep["joint_confidence"][1]["l_elbow"] == round(float(results[1].joint_confidence[J["l_elbow"]]), 3)
    assert rep["joint_confidence"][2] == dict.fromkeys(TRC_JOINTS)           # null: not evaluated
    assert rep["cone_confidence"][1]["l_forearm"] < 0.3 and rep["cone_confidence"][2] is None
    m = rep["joint_confidence_mean"]["l_elbow"]
    assert m == pytest.approx(np.mean([r.joint_confidence[J["l_elbow"]] for r in results[:2]]), abs=1e-3)
    csv = cf.read_confidence_csv(str(tmp_path / cf.CSV_FILE))
    trc = read_trc(str(tmp_path / "take.trc"))
    assert csv["names"] == list(TRC_JOINTS) == trc["names"]
    assert csv["frames"].tolist() == trc["frames"].tolist() == [1, 2, 3]
    assert np.allclose(csv["times"], trc["times"])
    assert np.allclose(csv["confidence"][:2], [r.joint_confidence for r in results[:2]], atol=5e-4)
    assert np.isnan(csv["confidence"][2]).all()
    assert trc["positions"].shape == (3, len(TRC_JOINTS), 3) and np.allclose(trc["positions"][0], P, atol=1e-6)


def test_overlays_draw_poorly_supported_cones_in_their_own_colour(scene):
    """core.report.draw_model(confidence=...): the erased forearm's visible rims are drawn
    magenta (under CONF_LOW), an orange cone orange, the rest green as without a confidence."""
    from markerless_mocap.core import report as rp
    skel, body, pose, _, erased = scene
    r = _tracker(skel, body)._result(erased, pose, 0)
    cam = erased[0].cam
    img = np.zeros((cam.size[1], cam.size[0], 3), np.uint8)

    def pixels(im, col):
        return np.all(im == col, axis=2)
    plain = rp.draw_model(img, skel, body, pose, cam)
    conf = r.cone_confidence.copy()
    conf[body.index("r_shin")] = 0.4                       # between CONF_LOW and CONF_FAIR
    shown = rp.draw_model(img, skel, body, pose, cam, confidence=conf)
    assert not pixels(plain, rp.MAGENTA).any() and not pixels(plain, rp.ORANGE).any()
    assert pixels(shown, rp.MAGENTA).sum() > 20 and pixels(shown, rp.ORANGE).sum() > 20
    # the magenta is on the left forearm: near its projected axis
    kin = sk.forward_kinematics(skel, pose)
    a, b = cam.project(sk.joint_positions(skel, kin, ("l_elbow", "l_wrist")))
    v, u = np.nonzero(pixels(shown, rp.MAGENTA))
    q = np.stack([u, v], 1) - a
    t = np.clip(q @ (b - a) / ((b - a) @ (b - a)), 0, 1)
    assert np.median(np.linalg.norm(q - t[:, None] * (b - a), axis=1)) < 15
    # a confidence that is high everywhere draws what no confidence draws
    assert np.array_equal(rp.draw_model(img, skel, body, pose, cam, confidence=np.ones(len(body))), plain)
