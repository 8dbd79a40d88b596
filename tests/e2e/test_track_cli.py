"""`cli.py track` end to end on the shipped demo take (3 frames), and its input checks."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from markerless_mocap.core import detector, evaluate
from markerless_mocap.core.joints import TRC_JOINTS
from markerless_mocap.core.trc import read_trc

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TAKE = os.path.join(ROOT, "data", "demo_take")
CAMS = ("cam01", "cam02", "cam03", "cam05")


def cli(*args, timeout=600):
    return subprocess.run([sys.executable, os.path.join(ROOT, "cli.py"), *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT)


def track_args(out, videos=None, init=None, frames="0:3", extra=()):
    videos = videos or [os.path.join(TAKE, "videos", f"{c}.mp4") for c in CAMS]
    a = ["track", "--calib", os.path.join(TAKE, "calib.toml")]
    for v in videos:
        a += ["--video", v]
    for c in CAMS:
        a += ["--plate", os.path.join(TAKE, "plates", f"{c}.mp4")]
    a += ["--init-joints", init or os.path.join(TAKE, "gt", "init_joints.json"), "--frames", frames,
          "--out", str(out), "--quiet", *extra]
    return a


@pytest.fixture(scope="module")
def tracked(tmp_path_factory):
    out = tmp_path_factory.mktemp("track") / "result"
    r = cli(*track_args(out))
    assert r.returncode == 0, r.stderr[-3000:]
    return out


@pytest.mark.slow
def test_track_writes_every_output(tracked):
    for n in ("take.blend", "take.bvh", "take.trc", "report.json", "body_model.json"):
        assert (tracked / n).is_file(), n
    rep = json.loads((tracked / "report.json").read_text())
    for k in ("frames", "cameras", "resolution", "seconds_total", "seconds_per_frame", "residual_px", "lost"):
        assert k in rep, k
    assert rep["frames"] == 3 and rep["cameras"] == list(CAMS) and rep["resolution"] == [800, 600]
    assert len(rep["residual_px"]) == 3 and all(np.isfinite(rep["residual_px"]))
    ext = rep["extensions"]                      # what each robustness switch did
    assert ext["collisions"]["on"] and ext["recovery"]["on"] and ext["silhouette_sizing"]["on"]
    assert not ext["oriented_edges"]["on"] and not ext["particle_filters"]["on"]
    assert ext["collisions"]["max_penetration_m"] == rep["max_penetration_m"]
    assert ext["particle_filters"]["coupled_fraction"] == {}
    assert ext["mirror_hypotheses"]["dofs"] and ext["reinitialisation"]["after_lost_frames"] == 3
    assert ext["folded_arm_hypotheses"]["dofs"] and ext["folded_arm_hypotheses"]["min_deg"] == 30.0
    assert ext["floor_shadow_test"] == {"on": True, "why_off": ""}       # plates, the studio's floor at z = 0
    # the studio framing (actor under 400 px) is tracked at full resolution
    assert rep["working_resolution"] == [[800, 600]] * 4
    assert all(200 < h < 400 for h in rep["actor_height_px"]), rep["actor_height_px"]
    trc = read_trc(str(tracked / "take.trc"))
    assert trc["names"] == list(TRC_JOINTS)
    assert list(trc["frames"]) == [1, 2, 3]
    # the per-joint confidence: in report.json per frame and joint, beside the TRC row for row
    from markerless_mocap.core.confidence import read_confidence_csv
    conf = read_confidence_csv(str(tracked / "take_confidence.csv"))
    assert conf["names"] == list(TRC_JOINTS) and conf["frames"].tolist() == [1, 2, 3]
    assert np.allclose(conf["times"], trc["times"])
    C = conf["confidence"]
    assert C.shape == (3, len(TRC_JOINTS)) and np.all((C >= 0) & (C <= 1)), C
    assert C.std() > 0.01                        # not one value for everything
    assert [[row[n] for n in TRC_JOINTS] for row in rep["joint_confidence"]] == pytest.approx(C, abs=1e-9)
    assert set(rep["cone_confidence"][0]) == set(rep["body"]["names"])
    # no temporary folder or part file left behind
    assert not [p for p in os.listdir(tracked.parent) if p.startswith(".")]


@pytest.mark.slow
def test_track_switches_are_reported(tmp_path):
    """--particle-filters --oriented-edges --no-collisions --no-mirror-hypotheses --no-straighten
    --no-reinit --floor-test off reach the tracker and the report says so, with how often each limb-end filter
    pulled the fit."""
    out = tmp_path / "on"
    r = cli(*track_args(out, extra=("--no-blend", "--particle-filters", "--oriented-edges", "--no-collisions",
                                    "--no-mirror-hypotheses", "--no-straighten", "--no-reinit",
                                    "--floor-test", "off")))
    assert r.returncode == 0, r.stderr[-3000:]
    ext = json.loads((out / "report.json").read_text())["extensions"]
    assert ext["particle_filters"]["on"] and ext["oriented_edges"]["on"] and not ext["collisions"]["on"]
    assert ext["mirror_hypotheses"] == {"dofs": [], "kept_frames": {}}
    assert ext["folded_arm_hypotheses"]["dofs"] == [] and ext["folded_arm_hypotheses"]["kept_frames"] == {}
    assert ext["reinitialisation"]["after_lost_frames"] == 0
    assert not ext["floor_shadow_test"]["on"]              # asked off: no reason to give
    frac = ext["particle_filters"]["coupled_fraction"]
    assert set(frac) <= {"l_hand", "r_hand", "l_foot", "r_foot", "head"}
    assert all(0.0 <= v <= 1.0 for v in frac.values())
    est = read_trc(str(out / "take.trc"))["positions"]
    gt = read_trc(os.path.join(TAKE, "gt", "joints.trc"))["positions"][:3]
    assert evaluate.summary(est, gt)["mpjpe_mm"] < 60.0


@pytest.mark.slow
def test_track_is_accurate_on_the_first_frames(tracked):
    est = read_trc(str(tracked / "take.trc"))["positions"]
    gt = read_trc(os.path.join(TAKE, "gt", "joints.trc"))["positions"][:3]
    s = evaluate.summary(est, gt)
    assert s["mpjpe_mm"] < 60.0, s


def test_negative_working_actor_height_is_refused(tmp_path):
    r = cli(*track_args(tmp_path / "out", extra=("--work-actor-px", "-5")))
    assert r.returncode != 0 and "--work-actor-px -5" in r.stderr and not (tmp_path / "out").exists()


def test_missing_video_names_the_file_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    vids = [os.path.join(TAKE, "videos", f"{c}.mp4") for c in CAMS]
    vids[2] = str(tmp_path / "nope.mp4")
    r = cli(*track_args(out, videos=vids))
    assert r.returncode == 2
    assert "nope.mp4" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


def test_mismatched_frame_counts_name_the_camera(tmp_path):
    vids = [os.path.join(TAKE, "videos", f"{c}.mp4") for c in CAMS]
    vids[1] = os.path.join(TAKE, "plates", "cam02.mp4")     # 5 frames instead of 40
    r = cli(*track_args(tmp_path / "out", videos=vids))
    assert r.returncode == 2
    assert "'cam02' has 5 frames but camera 'cam01' has 40" in r.stderr and "--offset NAME=K" in r.stderr


def test_joints_outside_every_view_are_refused(tmp_path):
    d = json.loads(open(os.path.join(TAKE, "gt", "init_joints.json")).read())
    d["joints"] = {k: [v[0], v[1], v[2] + 50.0] for k, v in d["joints"].items()}   # above every camera
    p = tmp_path / "far.json"
    p.write_text(json.dumps(d))
    r = cli(*track_args(tmp_path / "out", init=str(p)))
    assert r.returncode == 2
    assert "outside every camera" in r.stderr


def test_wrong_video_count_and_unknown_camera(tmp_path):
    vids = [os.path.join(TAKE, "videos", f"{c}.mp4") for c in CAMS[:3]]
    r = cli(*track_args(tmp_path / "out", videos=vids))
    assert r.returncode == 2 and "3 given for 4 cameras" in r.stderr
    named = [f"cam99={os.path.join(TAKE, 'videos', 'cam01.mp4')}"] + \
            [f"{c}={os.path.join(TAKE, 'videos', c + '.mp4')}" for c in CAMS[1:]]
    r = cli(*track_args(tmp_path / "out", videos=named))
    assert r.returncode == 2 and "cam99" in r.stderr


@pytest.mark.slow
def test_the_body_model_of_a_take_starts_the_next_one(tracked, tmp_path):
    """Every take writes the actor's sized model; ``--body-model`` starts another take with
    its lengths and cones as they are (no re-sizing), and a wrong file is refused by name."""
    from markerless_mocap.core.sizing import load_body_model
    rep = json.loads((tracked / "report.json").read_text())
    skel, body = load_body_model(str(tracked / "body_model.json"))
    assert skel.lengths == pytest.approx(rep["segment_lengths_m"])
    assert body.a.tolist() == pytest.approx(rep["body"]["a"]) and body.names == tuple(rep["body"]["names"])
    # a model of another build: its lengths and cones must come through untouched
    L = {k: v * 1.04 for k, v in skel.lengths.items()}
    b = body.copy()
    b.a, b.b = b.a * 1.1, b.b * 0.95
    from markerless_mocap.core import skeleton as sk
    from markerless_mocap.core.sizing import save_body_model
    model = tmp_path / "actor.json"
    save_body_model(str(model), sk.Skeleton.from_lengths(L), b)
    out = tmp_path / "next"
    r = cli(*track_args(out, frames="0:2", extra=("--body-model", str(model), "--no-blend")))
    assert r.returncode == 0, r.stderr[-3000:]
    rep2 = json.loads((out / "report.json").read_text())
    assert rep2["segment_lengths_m"] == pytest.approx(L)
    assert rep2["body"]["a"] == pytest.approx(b.a.tolist()) and rep2["body"]["b"] == pytest.approx(b.b.tolist())
    assert rep2["body_model_file"] == str(model)
    assert not rep2["extensions"]["silhouette_sizing"]["on"]
    assert (out / "body_model.json").is_file() and "body_model.json" in r.stdout
    # another actor's model (20% longer) with this take's joints: refused, nothing written
    save_body_model(str(tmp_path / "other.json"), sk.Skeleton.from_lengths({k: 1.2 * v for k, v in L.items()}), b)
    r = cli(*track_args(tmp_path / "other", frames="0:2", extra=("--body-model", str(tmp_path / "other.json"))))
    assert r.returncode == 2 and "is it this actor's model" in r.stderr and not (tmp_path / "other").exists()
    # not a body model: refused, naming the file, nothing written
    r = cli(*track_args(tmp_path / "bad", frames="0:2", extra=("--body-model", str(tracked / "report.json"))))
    assert r.returncode == 2 and "report.json" in r.stderr and "not a body model" in r.stderr
    assert not (tmp_path / "bad").exists()


def _without_plates(out, frames, extra=()):
    a = track_args(out, frames=frames, extra=("--no-blend", *extra))
    i = a.index("--plate")
    a = a[:i] + a[i + 2 * len(CAMS):]
    assert "--plate" not in a
    return a


@pytest.mark.slow
def test_without_plates_and_without_the_model_prior_a_still_actor_is_reported(tracked, tmp_path):
    """No --plate, --model-prior off and --segmenter off: the background is learnt from the
    footage, where the demo's actor (arms only, feet and trunk still) is background too; the
    first frame is lost and the warning says why, on stderr and in report.json.  With its
    plates the take has no warning."""
    assert json.loads((tracked / "report.json").read_text())["warnings"] == []
    r = cli(*_without_plates(tmp_path / "np", "0:2", ("--model-prior", "off", "--segmenter", "off")))
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((tmp_path / "np" / "report.json").read_text())
    assert rep["model_prior"] is False
    assert rep["extensions"]["floor_shadow_test"]["on"] is False
    assert 0 in rep["lost"] and len(rep["warnings"]) == 1
    w = rep["warnings"][0]
    assert w.startswith("frame 0: the first pose is flagged lost") and "no background plate" in w
    assert f"warning: {w}" in r.stderr


@pytest.mark.slow
def test_without_plates_the_silhouettes_are_found_around_the_model(tracked, tmp_path):
    """No --plate (default --model-prior on): the silhouettes are segmented around the
    model's predicted projection, so the still actor is seen: no frame lost, no warning, and
    the joints within 30 mm of the truth on the first frames."""
    r = cli(*_without_plates(tmp_path / "np", "0:4"))
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((tmp_path / "np" / "report.json").read_text())
    assert rep["model_prior"] is True and rep["lost"] == [] and rep["warnings"] == []
    assert rep["extensions"]["floor_shadow_test"] == {"on": False,
                                                      "why_off": "fewer than two cameras with an empty plate"}
    est = read_trc(str(tmp_path / "np" / "take.trc"))["positions"]
    gt = read_trc(os.path.join(TAKE, "gt", "joints.trc"))["positions"][:len(est)]
    assert evaluate.summary(est, gt)["mpjpe_mm"] < 30.0


@pytest.mark.slow
@pytest.mark.skipif(not detector.available(), reason="mediapipe is not importable")
def test_an_automatic_start_without_plates_finds_the_actor_on_the_segmenter(tmp_path):
    """--init auto and no --plate: the start and the take are found on the person segmenter's
    masks (the background learnt from these frames holds the still actor, and the start is
    refused on it: tests/e2e/test_autoinit.py); the first frames within 30 mm of the truth."""
    a = track_args(tmp_path / "auto", frames="0:4", extra=("--no-blend",))
    i = a.index("--plate")
    a = a[:i] + a[i + 2 * len(CAMS):]
    j = a.index("--init-joints")
    a = a[:j] + ["--init", "auto"] + a[j + 2:]
    r = cli(*a)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((tmp_path / "auto" / "report.json").read_text())
    assert rep["extensions"]["person_segmenter"]["on"] and rep["lost"] == []
    est = read_trc(str(tmp_path / "auto" / "take.trc"))["positions"]
    gt = read_trc(os.path.join(TAKE, "gt", "joints.trc"))["positions"][:len(est)]
    assert evaluate.summary(est, gt)["mpjpe_mm"] < 30.0


@pytest.mark.slow
def test_footage_at_another_size_than_calibrated_is_fitted_and_said(tracked, tmp_path):
    """A calibration made at twice the footage's resolution (cam01: the footage is a proxy)
    and one whose window is 8 px shorter than the encoded frames (cam03: codec padding)
    track like the matching calibration, and the report and stderr say what was done; a
    size that is neither is refused, naming the camera."""
    from markerless_mocap.core.calib_io import load_calibration, save_toml
    cams = load_calibration(os.path.join(TAKE, "calib.toml"))
    odd = [c.resized((1600, 1200)) if c.name == "cam01" else c.with_size((800, 592)) if c.name == "cam03" else c
           for c in cams]
    save_toml(odd, tmp_path / "odd.toml")
    args = track_args(tmp_path / "out", extra=("--no-blend",))
    args[args.index("--calib") + 1] = str(tmp_path / "odd.toml")
    r = cli(*args)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "warning: camera 'cam01': footage is 800x600, the calibration 1600x1200" in r.stderr
    assert "warning: camera 'cam03'" in r.stderr and "8 px taller" in r.stderr
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert len(rep["warnings"]) == 2 and "scaled by 0.5" in rep["warnings"][0]
    est = read_trc(str(tmp_path / "out" / "take.trc"))["positions"]
    ref = read_trc(str(tracked / "take.trc"))["positions"]
    assert np.abs(est - ref).max() < 1e-3
    save_toml([c.with_size((640, 600)) if c.name == "cam02" else c for c in cams], tmp_path / "bad.toml")
    args[args.index("--calib") + 1] = str(tmp_path / "bad.toml")
    args[args.index("--out") + 1] = str(tmp_path / "bad")
    r = cli(*args)
    assert r.returncode == 2 and "camera 'cam02': footage is 800x600, the calibration 640x600" in r.stderr
    assert not (tmp_path / "bad").exists()


@pytest.mark.slow
def test_cameras_that_started_early_are_aligned_by_offset(tracked, tmp_path):
    """cam02 started recording 3 frames before the others (its footage: 3 other frames,
    then the take, as a lossless image sequence): with --offset cam02=3 the take tracks as
    the synchronised one; without, the lengths (43 / 40) are close enough to be taken as
    starting together, which a warning says."""
    import cv2
    from markerless_mocap.core.video import FrameSource
    seq = tmp_path / "cam02_early"
    seq.mkdir()
    src = FrameSource(os.path.join(TAKE, "videos", "cam02.mp4"))
    frames = [src.read(i) for i in range(src.frame_count)]
    src.close()
    for i, img in enumerate([frames[-1], frames[-2], frames[-3]] + frames):
        cv2.imwrite(str(seq / f"f{i:04d}.png"), img)          # BGR both ways: the same pixels
    vids = [os.path.join(TAKE, "videos", f"{c}.mp4") if c != "cam02" else str(seq) for c in CAMS]
    r = cli(*track_args(tmp_path / "out", videos=vids, extra=("--no-blend", "--offset", "cam02=3")))
    assert r.returncode == 0, r.stderr[-3000:]
    assert "warning" not in r.stderr          # the offsets line the footage up: nothing to say
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["frame_offsets"] == {"cam01": 0, "cam02": 3, "cam03": 0, "cam05": 0}
    est = read_trc(str(tmp_path / "out" / "take.trc"))["positions"]
    ref = read_trc(str(tracked / "take.trc"))["positions"]
    assert np.abs(est - ref).max() < 1e-3
    r = cli(*track_args(tmp_path / "off", videos=vids, extra=("--no-blend", "--frames", "0:1")))
    assert r.returncode == 0, r.stderr[-3000:]
    assert "warning: the footage lengths differ (cam01 40, cam02 43, cam03 40, cam05 40)" in r.stderr
    r = cli(*track_args(tmp_path / "bad", videos=vids, extra=("--offset", "cam09=3")))
    assert r.returncode == 2 and "cam09" in r.stderr and not (tmp_path / "bad").exists()


@pytest.mark.slow
def test_the_take_frame_rate_is_the_footage_s_or_the_one_given(tmp_path):
    """Image sequences state no frame rate: 30 fps is assumed and said; ``--fps`` sets the
    take's (BVH frame time, TRC rate, report), overriding what a video says, with a note
    per video that said otherwise."""
    import cv2
    from markerless_mocap.core.bvh import read_bvh
    from markerless_mocap.core.video import FrameSource
    seqs = []
    for c in CAMS:
        d = tmp_path / f"{c}_seq"
        d.mkdir()
        src = FrameSource(os.path.join(TAKE, "videos", f"{c}.mp4"))
        assert abs(src.fps - 30.0) < 1e-6          # the demo's videos (the notes below rely on it)
        for i in range(2):
            cv2.imwrite(str(d / f"f{i:04d}.png"), src.read(i))
        src.close()
        seqs.append(str(d))
    r = cli(*track_args(tmp_path / "seq", videos=seqs, frames="0:1", extra=("--no-blend",)))
    assert r.returncode == 0, r.stderr[-3000:]
    assert "warning: no footage states a frame rate (image sequences): 30 fps assumed" in r.stderr
    rep = json.loads((tmp_path / "seq" / "report.json").read_text())
    assert rep["fps"] == 30.0 and any("give --fps" in w for w in rep["warnings"])

    r = cli(*track_args(tmp_path / "seq24", videos=seqs, frames="0:1", extra=("--no-blend", "--fps", "24")))
    assert r.returncode == 0, r.stderr[-3000:]
    assert "warning" not in r.stderr
    assert json.loads((tmp_path / "seq24" / "report.json").read_text())["fps"] == 24.0
    assert abs(read_bvh(str(tmp_path / "seq24" / "take.bvh"))[3] - 24.0) < 1e-4

    r = cli(*track_args(tmp_path / "v120", frames="0:1", extra=("--no-blend", "--fps", "120")))
    assert r.returncode == 0, r.stderr[-3000:]
    for c in CAMS:
        assert f"warning: camera {c}: " in r.stderr and "says 30 fps; tracked and written at 120 fps" in r.stderr
    assert read_trc(str(tmp_path / "v120" / "take.trc"))["fps"] == 120.0

    r = cli(*track_args(tmp_path / "zero", frames="0:1", extra=("--fps", "0")))
    assert r.returncode == 2 and "frame rate 0" in r.stderr and not (tmp_path / "zero").exists()


# ------------------------------------------------------------- Qualisys rigs: more cameras than videos
QCA = os.path.join(ROOT, "tests", "data", "calib", "qualisys.qca.txt")   # 21001, 30777 (marker-only), 21002


def _demo_as_qca(path):
    """The demo take's rig written as a Qualisys .qca.txt (model="none", as Pose2Sim writes them),
    plus a marker-only Miqus M3 (no video) and an inactive camera."""
    from markerless_mocap.core.calib_io import load_calibration
    rows = []
    cams = load_calibration(os.path.join(TAKE, "calib.toml"))
    extra = [(cams[0], "21777", "Miqus M3", "1"), (cams[1], "21888", "Miqus Video", "0")]
    for c, serial, model, active in [(c, c.name, "none", "1") for c in cams] + extra:
        # Python floats: NumPy 2's repr of its scalars is "np.float64(...)"
        Rq = (np.diag([1.0, -1.0, -1.0]) @ c.R).tolist()
        C = (c.center * 1000.0).tolist()
        w, h = c.size
        rot = " ".join(f'r{a + 1}{b + 1}="{Rq[a][b]!r}"' for a in range(3) for b in range(3))
        k1, k2, p1, p2, k3 = map(float, c.dist)
        fx, fy, cx, cy = (float(v) * 64 for v in (c.fx, c.fy, c.cx, c.cy))
        rows.append(
            f'<camera active="{active}" serial="{serial}" model="{model}" viewrotation="0">'
            f'<fov_video left="0" top="0" right="{w - 1}" bottom="{h - 1}"/>'
            f'<transform x="{C[0]!r}" y="{C[1]!r}" z="{C[2]!r}" {rot}/>'
            f'<intrinsic focalLengthU="{fx!r}" focalLengthV="{fy!r}" centerPointU="{cx!r}" '
            f'centerPointV="{cy!r}" skew="0" radialDistortion1="{k1!r}" radialDistortion2="{k2!r}" '
            f'radialDistortion3="{k3!r}" tangentalDistortion1="{p1!r}" tangentalDistortion2="{p2!r}"/></camera>')
    path.write_text('<?xml version="1.0"?>\n<calibration><cameras>' + "".join(rows) + "</cameras></calibration>")
    return cams


def test_qca_footage_by_order_for_fewer_videos_than_cameras_names_cameras_and_videos(tmp_path):
    """By order the counts must agree: the error names the cameras and the videos and says how
    to give them by name (the marker-only camera 30777 now loads as a camera)."""
    vids = [str(tmp_path / "21001.mp4"), str(tmp_path / "21002.mp4")]
    r = cli("track", "--calib", QCA, "--video", vids[0], "--video", vids[1], "--init", "auto",
            "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "--video: 2 given for 3 cameras (21001, 30777, 21002)" in r.stderr
    assert f"{vids[0]}, {vids[1]}" in r.stderr
    assert f"NAME=PATH (--video 21001={vids[0]})" in r.stderr and "given none are then left out" in r.stderr
    assert not (tmp_path / "out").exists()


def test_qca_named_footage_leaves_out_the_cameras_without_video():
    from markerless_mocap.core.calib_io import load_calibration
    from markerless_mocap.core.errors import FootageError, MocapInputError
    from markerless_mocap.headless.track import _footage_arg, _offsets_arg
    rig = load_calibration(QCA)
    paths, cams, note = _footage_arg(["21002=b.mp4", "21001=a.mp4"], rig, "video", leave_out=True)
    assert paths == ["a.mp4", "b.mp4"] and [c.name for c in cams] == ["21001", "21002"]   # calibration order
    assert note.startswith("camera(s) 30777 left out of the take: no --video NAME=PATH")
    assert _footage_arg(["21001=a.mp4", "30777=m.mp4", "21002=b.mp4"], rig, "video", leave_out=True) == \
        (["a.mp4", "m.mp4", "b.mp4"], rig, None)
    # plates and offsets follow the cameras kept: one given to a left-out camera is refused, naming it
    with pytest.raises(FootageError, match="--plate 30777=p.mp4: camera '30777' has no --video"):
        _footage_arg(["21001=p.mp4", "30777=p.mp4"], cams, "plate", left_out=["30777"])
    with pytest.raises(FootageError, match="--plate: no footage for camera.s. 21002"):
        _footage_arg(["21001=p.mp4"], cams, "plate", left_out=["30777"])
    with pytest.raises(MocapInputError, match="--offset 30777=3: camera '30777' has no --video"):
        _offsets_arg(["30777=3"], cams, ["30777"])
    assert _offsets_arg(["21002=3"], cams, ["30777"]) == [0, 3]
    with pytest.raises(FootageError, match="--video: 1 given for 3 cameras"):
        _footage_arg(["a.mp4"], rig, "video", leave_out=True)


@pytest.mark.slow
def test_qca_rig_with_a_marker_only_camera_tracks_with_the_named_videos(tmp_path):
    """A Qualisys file with the take's 4 cameras (model="none"), a marker-only camera and an
    inactive one; videos and plates given by name: the marker-only camera is left out and
    said, the inactive one is skipped and said, the take is tracked with the 4 cameras."""
    calib = tmp_path / "rig.qca.txt"
    cams = _demo_as_qca(calib)
    from markerless_mocap.core.calib_io import load_calibration
    with pytest.warns(UserWarning, match=r"skipped 1 inactive camera\(s\).*21888"):
        back = load_calibration(calib)
    assert [c.name for c in back] == list(CAMS) + ["21777"]
    for a, b in zip(cams, back):
        assert a.isclose(b, atol=1e-9), (a, b)
    args = ["track", "--calib", str(calib)]
    for c in CAMS:
        args += ["--video", f"{c}={os.path.join(TAKE, 'videos', c + '.mp4')}",
                 "--plate", f"{c}={os.path.join(TAKE, 'plates', c + '.mp4')}"]
    out = tmp_path / "out"
    r = cli(*args, "--init-joints", os.path.join(TAKE, "gt", "init_joints.json"), "--frames", "0:1",
            "--no-blend", "--quiet", "--out", str(out))
    assert r.returncode == 0, r.stderr[-3000:]
    note = "camera(s) 21777 left out of the take: no --video NAME=PATH for them"
    assert f"warning: {note}" in r.stderr
    assert "skipped 1 inactive camera(s)" in r.stderr and "21888" in r.stderr
    rep = json.loads((out / "report.json").read_text())
    assert rep["cameras"] == list(CAMS) and any(w.startswith(note) for w in rep["warnings"])
    assert rep["lost"] == [], rep["residual_px"]
    est = read_trc(str(out / "take.trc"))["positions"]
    s = evaluate.summary(est, read_trc(os.path.join(TAKE, "gt", "joints.trc"))["positions"][:1])
    assert s["mpjpe_mm"] < 60.0, s


def test_publish_replaces_a_previous_runs_files_and_report_folder(tmp_path):
    """A second run into the same --out: the files and the report/ folder of the first are
    replaced (it failed at the very end before, losing the take's work)."""
    from markerless_mocap.headless.track import publish
    out = tmp_path / "out"
    for run in ("first", "second"):
        tmp = tmp_path / f"tmp_{run}"
        (tmp / "report").mkdir(parents=True)
        (tmp / "report" / f"overlay_{run}.png").write_text(run)
        (tmp / "take.trc").write_text(run)
        publish(str(tmp), str(out))
        assert not tmp.exists() or not any(tmp.iterdir())
    assert (out / "take.trc").read_text() == "second"
    assert sorted(p.name for p in (out / "report").iterdir()) == ["overlay_second.png"]
    assert sorted(p.name for p in out.iterdir()) == ["report", "take.trc"]
