"""Automatic initialisation on a tiny studio take (4 cameras, 320x240, 3 frames, 1 sample):
visual hull, orientation search + hierarchical fit + sizing, refusals, re-initialisation."""
import os

import numpy as np
import pytest

pytest.importorskip("bpy")

from markerless_mocap.core import autoinit as ai  # noqa: E402
from markerless_mocap.core import orientation  # noqa: E402
from markerless_mocap.core import skeleton as sk  # noqa: E402
from markerless_mocap.core import visual_hull as vh  # noqa: E402
from markerless_mocap.core.calib_io import load_calibration  # noqa: E402
from markerless_mocap.core.errors import MocapInputError  # noqa: E402
from markerless_mocap.core.joints import LIMB_JOINTS, TRC_JOINTS  # noqa: E402
from markerless_mocap.core.pipeline import background_models, observe  # noqa: E402
from markerless_mocap.core.tracker import Tracker  # noqa: E402
from markerless_mocap.core.trc import read_trc  # noqa: E402
from markerless_mocap.core.video import FrameSource, open_footage  # noqa: E402

HEIGHT = 1.60


#: a small take of an actor off the generic build (shared with test_operators_auto_init)
AUTO_TAKE = dict(motion="arms", n_cameras=4, resolution=(320, 240), frames=3, seed=1, samples=1,
                 actor={"height": HEIGHT, "girth": 1.15})


@pytest.fixture(scope="module")
def frame0():
    from test_operators_body import cached_take
    d = cached_take(**AUTO_TAKE)
    cams = load_calibration(os.path.join(d, "calib.toml"))
    src = open_footage([os.path.join(d, "videos", f"{c.name}.mp4") for c in cams], cams)
    plates = [FrameSource(os.path.join(d, "plates", f"{c.name}.mp4")) for c in cams]
    bgs = background_models(plates, src, range(1))
    images = [s.read(0) for s in src]
    obs = observe(images, cams, bgs)
    gt = read_trc(os.path.join(d, "gt", "joints.trc"))["positions"][0]
    for s in src + plates:
        s.close()
    return cams, images, obs, gt


def _mpjpe(skel, pose, gt):
    E = sk.joint_positions(skel, sk.forward_kinematics(skel, pose), TRC_JOINTS)
    ii = [TRC_JOINTS.index(n) for n in LIMB_JOINTS]
    return float(np.linalg.norm(E[ii] - gt[ii], axis=1).mean())


def test_visual_hull(frame0):
    cams, _, obs, gt = frame0
    hull = vh.visual_hull(cams, [ob.sil for ob in obs])
    assert abs(hull["height"] - HEIGHT) < 0.12
    assert np.linalg.norm(hull["root_xy"] - gt[0, :2]) < 0.06
    with pytest.raises(MocapInputError, match="1 camera"):
        vh.visual_hull(cams, [obs[0].sil] + [np.zeros_like(ob.sil) for ob in obs[1:]])
    # tiny specks in the corners of two views do not intersect in 3-D
    specks = []
    for i, ob in enumerate(obs):
        s = np.zeros_like(ob.sil)
        if i < 2:
            s[:3, :3] = True if i == 0 else False
            s[-3:, -3:] = i == 1
        specks.append(s)
    with pytest.raises(MocapInputError, match="do not intersect|empty"):
        vh.visual_hull(cams, specks)


def test_auto_initialise_and_reinitialise(frame0):
    cams, images, obs, gt = frame0
    skel, body, pose, rep = ai.auto_initialise(cams, obs, images=images, n_yaws=4, keep=1)
    err = _mpjpe(skel, pose, gt)
    assert err < 0.06, err
    # facing: the left -> right direction of hips + shoulders matches the truth
    E = sk.joint_positions(skel, sk.forward_kinematics(skel, pose), TRC_JOINTS)
    ix = [TRC_JOINTS.index(n) for n in ("l_hip", "r_hip", "l_shoulder", "r_shoulder")]
    side = lambda J: (J[ix[1]] - J[ix[0]] + J[ix[3]] - J[ix[2]])[:2]  # noqa: E731
    a, b = side(E), side(gt)
    assert np.degrees(np.arccos(a @ b / np.linalg.norm(a) / np.linalg.norm(b))) < 20
    for k in ("score_margin", "residual_px", "coverage", "confident", "hull_height_m"):
        assert k in rep
    assert rep["coverage"] > 0.7
    # the actor's girth is 1.15: the sized thigh is wider than an average build's at the
    # actor's true height (the generic body is scaled by the fitted skeleton's height)
    gen = ai.bd.make_body(skel)
    i = body.index("l_thigh")
    assert body.a[i] > gen.a[i] * HEIGHT / rep["hull_height_m"]
    # lost track: a pose 60 deg off and 25 cm away is recovered
    tr = Tracker(skel, body)
    bad = pose.copy()
    bad.root_R = sk.rot_axis(2, np.radians(60)) @ bad.root_R
    bad.root_t = bad.root_t + np.array([0.25, -0.1, 0.0])
    assert _mpjpe(skel, bad, gt) > 0.15
    p2 = orientation.reinitialise(tr, obs, bad, yaw_offsets_deg=(0, -60), keep=1, try_generic=False)
    assert _mpjpe(skel, p2, gt) < 0.07
    assert tr.history and tr.history[-1] is p2


@pytest.mark.slow
def test_tracker_reinitialises_after_a_run_of_lost_frames(frame0):
    """The tracker's own path: frames still lost after recovery, ``reinit_after`` of them
    in a row, trigger core.orientation.reinitialise; the report lists the frame."""
    from markerless_mocap.core.pipeline import TakeResult
    from markerless_mocap.core.tracker import TrackerConfig
    cams, images, obs, gt = frame0
    skel, body, pose, _ = ai.auto_initialise(cams, obs, n_yaws=4, keep=1, size=False)
    bad = pose.copy()
    bad.root_R = sk.rot_axis(2, np.radians(150)) @ bad.root_R
    bad.root_t = bad.root_t + np.array([0.9, 0.6, 0.0])       # off the silhouettes
    cfg = TrackerConfig(reinit_after=2, recover=False, limb_flips=())
    tr = Tracker(skel, body, cfg)
    tr.history = [bad]
    tr.last_good = bad
    state = TakeResult(config=cfg)
    first = tr.track(obs)
    assert first.lost and not first.reinitialised
    state.record(0, first, np.zeros((15, 3)))
    second = tr.track(obs)
    state.record(1, second, np.zeros((15, 3)))
    assert second.reinitialised and not second.lost
    assert _mpjpe(skel, second.pose, gt) < 0.07
    assert state.extensions_report()["reinitialisation"]["reinitialised_frames"] == [1]


def test_refuses_poor_fit(frame0):
    cams, _, obs, _ = frame0
    # silhouettes that are a filled block: the hull is a box, the model cannot explain it
    blocks = []
    for ob in obs:
        s = np.zeros_like(ob.sil)
        ys, xs = np.nonzero(ob.sil)
        s[ys.min():ys.max(), xs.min():xs.max()] = True
        blocks.append(s)
    from markerless_mocap.core.features import chamfer_map
    from markerless_mocap.core.pipeline import outside_distance, silhouette_contour
    fake = []
    for ob, s in zip(obs, blocks):
        edges = s & ~np.roll(s, 1, 0) | s & ~np.roll(s, 1, 1) | s & ~np.roll(s, -1, 0) | s & ~np.roll(s, -1, 1)
        fake.append(type(ob)(ob.cam, chamfer_map(edges, s), np.argwhere(edges)[:, ::-1].astype(float), s,
                             silhouette_contour(s), outside_distance(s)))
    with pytest.raises(MocapInputError, match="automatic initialisation failed"):
        ai.auto_initialise(cams, fake, n_yaws=1, keep=1, size=False, lengths=False)


def test_joint_limit_excess():
    """0 for the rest pose; the radians beyond the soft bounds for a knee bent backwards."""
    p = sk.Pose.rest()
    assert ai.joint_limit_excess(p) == 0.0
    k = sk.DOF["l_shin.x"] - sk.N_ROOT
    p.angles[k] = np.radians(45.0)            # the knee bound is (-150, 5) degrees
    assert ai.joint_limit_excess(p) == pytest.approx(np.radians(40.0))


def test_hull_floor_ignores_stray_voxels_under_the_feet():
    rng = np.random.default_rng(2)
    v = 0.03
    feet = np.repeat(np.arange(0.015, 0.3, v), 100)               # 100 voxels per layer
    body = rng.uniform(0.3, 1.7, 3000)
    stray = np.full(3, -0.045)                                    # 3 voxels, 6 cm below
    assert vh.hull_floor(np.r_[feet, body], v) == pytest.approx(0.0)
    assert vh.hull_floor(np.r_[stray, feet, body], v) == pytest.approx(0.0)
    thin = np.full(30, -0.045)                                    # a real layer (30%) counts
    assert vh.hull_floor(np.r_[thin, feet, body], v) == pytest.approx(-0.06)


@pytest.mark.slow
def test_auto_track_at_a_working_resolution():
    """``--init auto`` with a working resolution: the cameras, footage and backgrounds are
    resized once (resizing the already-resized cameras again rounded one a pixel narrower
    than its background model, and the take failed on its first frame)."""
    from test_operators_body import cached_take
    from markerless_mocap.core.pipeline import working_cameras
    d = cached_take(**AUTO_TAKE)
    cams = load_calibration(os.path.join(d, "calib.toml"))
    src = open_footage([os.path.join(d, "videos", f"{c.name}.mp4") for c in cams], cams)
    plates = [FrameSource(os.path.join(d, "plates", f"{c.name}.mp4")) for c in cams]
    try:
        work, _ = working_cameras(cams, 100)
        # a second pass keeps them (it used to round one a pixel narrower)
        again, scales = working_cameras(work, 100)
        assert [c.size for c in again] == [c.size for c in work] and scales == [1.0] * len(work)
        out = list(ai.auto_track_frames(cams, src, range(2), plates=plates, work_actor_px=100))
        assert len(out) == 2 and out[-1][0].lost == []
    finally:
        for s in src + plates:
            s.close()


def test_auto_start_with_the_actors_body_model(frame0):
    """A body model sized on an earlier take of this actor is found, oriented and posed as it
    is (its lengths and cones untouched, the whole take), and another actor's is refused."""
    from markerless_mocap.core import body as bd
    from markerless_mocap.core.tracker import fit_skeleton_to_joints
    cams, images, obs, gt = frame0
    skel = fit_skeleton_to_joints(dict(zip(TRC_JOINTS, gt)))
    body = bd.make_body(skel, girth=1.15)
    s2, b2, pose, rep = ai.auto_initialise(cams, obs, images=images, n_yaws=4, keep=1, actor_model=(skel, body))
    assert s2.lengths == skel.lengths
    for k in ("a", "b", "k", "h", "offset"):
        assert np.array_equal(getattr(b2, k), getattr(body, k)), k
    assert rep["body_model"] == "given" and rep["model_height_m"] == pytest.approx(bd.stature(skel))
    assert _mpjpe(s2, pose, gt) < 0.05
    # a model 20% taller is another actor's
    tall = sk.Skeleton.from_lengths({k: 1.2 * v for k, v in skel.lengths.items()})
    with pytest.raises(MocapInputError, match="is it this actor's model"):
        ai.auto_initialise(cams, obs, n_yaws=4, keep=1, actor_model=(tall, bd.make_body(tall)))


@pytest.mark.slow
def test_auto_track_with_the_actors_body_model_never_resizes_it():
    from test_operators_body import cached_take
    from markerless_mocap.core import body as bd
    from markerless_mocap.core.tracker import fit_skeleton_to_joints
    d = cached_take(**AUTO_TAKE)
    cams = load_calibration(os.path.join(d, "calib.toml"))
    src = open_footage([os.path.join(d, "videos", f"{c.name}.mp4") for c in cams], cams)
    plates = [FrameSource(os.path.join(d, "plates", f"{c.name}.mp4")) for c in cams]
    gt = read_trc(os.path.join(d, "gt", "joints.trc"))["positions"]
    skel = fit_skeleton_to_joints(dict(zip(TRC_JOINTS, gt[0])))
    body = bd.make_body(skel, girth=1.15)
    try:
        rep = {}
        out = list(ai.auto_track_frames(cams, src, range(3), plates=plates, actor_model=(skel, body),
                                        report=rep))
    finally:
        for s in src + plates:
            s.close()
    state = out[-1][0]
    assert state.skel.lengths == skel.lengths and np.array_equal(state.body.a, body.a)
    assert rep["auto_init"]["body_model"] == "given" and "refined_over_frames" not in rep["auto_init"]
    assert not state.config.size_from_silhouettes
    ii = [TRC_JOINTS.index(n) for n in LIMB_JOINTS]
    err = np.linalg.norm(np.array(state.joints)[:, ii] - gt[:3, ii], axis=2).mean()
    assert err < 0.05, err


@pytest.mark.slow
def test_cli_track_init_auto_says_how_far_to_trust_the_start(tmp_path):
    """``cli.py track --init auto`` (the batch path): the take is written, report.json holds
    the start's report, and the command line says how the start went -- its confidence and
    that the lengths are the table's, not measured."""
    import json
    import subprocess
    import sys
    from test_operators_body import cached_take
    d = cached_take(**AUTO_TAKE)
    cams = load_calibration(os.path.join(d, "calib.toml"))
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    args = [sys.executable, os.path.join(root, "cli.py"), "track", "--calib", os.path.join(d, "calib.toml")]
    for c in cams:
        args += ["--video", os.path.join(d, "videos", f"{c.name}.mp4"),
                 "--plate", os.path.join(d, "plates", f"{c.name}.mp4")]
    out = tmp_path / "auto"
    r = subprocess.run(args + ["--init", "auto", "--frames", "0:2", "--out", str(out), "--quiet", "--no-blend"],
                       capture_output=True, text=True, timeout=600, cwd=root)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((out / "report.json").read_text())["auto_init"]
    text, confident = ai.describe_start(rep)
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("automatic start on frame 0:")]
    assert line == [f"automatic start on frame 0: {text}"]
    assert f"{rep['hull_height_m']:.2f} m tall" in text and "not measured" in text
    assert ("not confident" in text) == (not confident) == (not rep["confident"])
    # the same report with a body model given and a close runner-up
    rep2 = dict(rep, body_model="given", confident=False, score_margin=0.01, runner_up_yaw_deg=180.0)
    text2, c2 = ai.describe_start(rep2)
    assert not c2 and "body model given" in text2 and "facing 180 deg scored within 0.01" in text2


def test_auto_start_without_plates_names_the_missing_plate():
    """The tiny take's actor stands still: learnt from its own 3 frames, the background
    holds him, no silhouette is found, and the refusal says a plate is what is missing
    (the person segmenter, which would find him, turned off)."""
    from test_operators_body import cached_take
    d = cached_take(**AUTO_TAKE)
    cams = load_calibration(os.path.join(d, "calib.toml"))
    src = open_footage([os.path.join(d, "videos", f"{c.name}.mp4") for c in cams], cams)
    try:
        with pytest.raises(MocapInputError, match=r"^frame 0: .*no background plate was given.*plate per camera"):
            list(ai.auto_track_frames(cams, src, range(2), segmenter="off", detector_start=False))
    finally:
        for s in src:
            s.close()


def test_auto_start_falls_back_on_the_detector(monkeypatch):
    """When the silhouettes give no start (here: no plate, the segmenter off, so the actor
    is in the learnt background), ``--init auto`` starts from the person detector's joints
    (faked here: the take's true joints, so the test is of the flow, not of the detector)
    and says so; where the detector cannot run, the refusal gives both reasons."""
    from test_operators_body import cached_take
    from markerless_mocap.core import detector
    d = cached_take(**AUTO_TAKE)
    cams = load_calibration(os.path.join(d, "calib.toml"))
    gt = read_trc(os.path.join(d, "gt", "joints.trc"))["positions"][0]
    seen = {}

    def fake_detect_start(cameras, images, frame, min_visibility=0.5):
        seen["frame"], seen["n"] = frame, len(images)
        return ({n: gt[k] for k, n in enumerate(TRC_JOINTS)},
                {"frame": frame, "cameras_with_person": [c.name for c in cameras],
                 "per_camera": {c.name: len(TRC_JOINTS) for c in cameras}, "joints": {"swapped": {}}})

    monkeypatch.setattr(detector, "available", lambda: True)
    monkeypatch.setattr(detector, "detect_start", fake_detect_start)
    src = open_footage([os.path.join(d, "videos", f"{c.name}.mp4") for c in cams], cams)
    try:
        rep = {}
        out = list(ai.auto_track_frames(cams, src, range(2), segmenter="off", report=rep))
        assert seen == {"frame": 0, "n": 4} and len(out) == 2
        assert rep["auto_init"]["start"] == "detector"
        assert "no background plate was given" in rep["auto_init"]["silhouette_start_refused"]
        text, confident = ai.describe_start(rep["auto_init"])
        assert not confident and text.startswith("started from the person detector's joints") and "cam01" in text
        monkeypatch.setattr(detector, "available", lambda: False)
        monkeypatch.setattr(detector, "unavailable_reason", lambda: "no mediapipe")
        with pytest.raises(MocapInputError, match=r"^frame 0: .*no background plate.*cannot run here: no mediapipe"):
            list(ai.auto_track_frames(cams, src, range(2), segmenter="off"))
    finally:
        for s in src:
            s.close()
