"""mocap.detect_start (Detect Start Pose, the button for --init detect) and
mocap.apply_refined_rig (the rig check's refined cameras onto the camera objects) in
background Blender (bpy module), on the shipped demo take."""
import json
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from markerless_mocap.core import detector  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DEMO = os.path.join(ROOT, "data", "demo_take")
CALIB = os.path.join(DEMO, "calib.toml")
INIT = os.path.join(DEMO, "gt", "init_joints.json")
needs_detector = pytest.mark.skipif(not detector.available(), reason="mediapipe is not importable")


@pytest.fixture
def demo(scene):
    """The demo take's rig and footage, a body sized to its init joints (not initialised)."""
    assert bpy.ops.mocap.import_rig(filepath=CALIB) == {'FINISHED'}
    assert bpy.ops.mocap.import_footage(directory=os.path.join(DEMO, "videos")) == {'FINISHED'}
    assert bpy.ops.mocap.build_body(proportions='FILE', filepath=INIT) == {'FINISHED'}
    return scene


def _draw_initialise(scene):
    from test_operators_footage import StubLayout
    from markerless_mocap.panels import main as panels
    log = []
    panels.MOCAP_PT_initialise.draw(type("P", (), {"layout": StubLayout(log)})(), type("Ctx", (), {"scene": scene})())
    return log


@needs_detector
def test_detect_start_pose_poses_the_body_from_the_command_line_s_detector_joints(demo, tmp_path):
    """On the current frame: the same joints as the command line's --init detect (same
    detector, same cameras, full resolution), the body posed from them as from a joints
    file and initialised there, the joints kept for Track (which starts from them), a file
    only when asked for, and per camera what the detector found."""
    from markerless_mocap.blender import body_io, track_job
    from markerless_mocap.core.calib_io import load_calibration
    from markerless_mocap.core.tracker import fit_pose_to_joints
    from markerless_mocap.core.video import FrameSource
    from markerless_mocap.headless.track import _detect_start
    scene = demo
    scene.frame_set(scene.frame_start)
    assert bpy.ops.mocap.detect_start.poll()
    assert ("operator", "mocap.detect_start") in _draw_initialise(scene)
    path = tmp_path / "start_joints.json"
    assert bpy.ops.mocap.detect_start(fit_images=False, filepath=str(path)) == {'FINISHED'}
    obj = scene.mocap.body_object
    joints = body_io.read_init_joints(obj)
    cams = load_calibration(CALIB)
    sources = [FrameSource(os.path.join(DEMO, "videos", f"{c.name}.mp4")) for c in cams]
    try:
        report = {}
        cli = _detect_start(cams, sources, [0], report)
    finally:
        for s in sources:
            s.close()
    assert set(joints) == set(cli)
    for n in cli:
        np.testing.assert_allclose(joints[n], cli[n], atol=1e-12, err_msg=n)
    # the file written as the command line writes start_joints.json (take frame 0)
    saved = json.loads(path.read_text())
    assert saved["frame"] == 0 and saved["units"] == "m"
    assert saved["joints"] == {n: [round(float(x), 4) for x in v] for n, v in cli.items()}
    # posed from the joints as Initialise Pose from a joints file, on this frame
    skel, _, _ = body_io.read_model(obj)
    pose, _ = fit_pose_to_joints(skel, cli)
    assert scene.mocap.initialised and obj["mocap_init_frame"] == scene.frame_start
    np.testing.assert_allclose(obj["mocap_init_pose"], pose.as_vector(), atol=1e-12)
    job = track_job.make_job(scene, scene.frame_start, scene.frame_start)
    assert set(job.init_joints) == set(cli)
    # what each camera saw, as reported
    lines = detector.describe_start(report["detector_start"])
    assert len(lines) == 4 and all(ln.startswith(c.name + ": ") and "joints" in ln for ln, c in zip(lines, cams))
    # a pose set on the armature afterwards is a start without joints
    assert bpy.ops.mocap.initialise(source='ARMATURE', fit_images=False) == {'FINISHED'}
    assert body_io.read_init_joints(obj) is None


def test_without_the_detector_the_poll_and_the_panel_say_why(demo, monkeypatch):
    """Where mediapipe is not importable (Python 3.13) the button is greyed with the reason,
    the panel says it, and the job refuses before anything runs."""
    from markerless_mocap.blender.initialise_job import initialise_job
    from markerless_mocap.core.errors import MocapInputError
    why = "the person detector needs the mediapipe package (0.10.14, Python 3.11), which is not importable here: test"
    monkeypatch.setattr(detector, "available", lambda: False)
    monkeypatch.setattr(detector, "unavailable_reason", lambda: why)
    assert not bpy.ops.mocap.detect_start.poll()
    with pytest.raises(RuntimeError, match="mediapipe"):
        bpy.ops.mocap.detect_start()
    log = _draw_initialise(demo)
    assert ("operator", "mocap.detect_start") in log
    assert any(k == "label" and "Detector unavailable" in t for k, t in log)
    with pytest.raises(MocapInputError, match="mediapipe"):
        initialise_job(demo, demo.mocap.body_object, 'DETECT')
    assert not demo.mocap.initialised


def _refined_record(cams, turn):
    """A check_rig report refining ``cams``: camera ``name`` turned by ``shift`` px."""
    from markerless_mocap.core.rig_refine import rotate_camera
    rotations, rows = [], []
    for c in cams:
        new = rotate_camera(c, turn.get(c.name, (0.0, 0.0)))
        dR = new.R @ c.R.T
        rotations.append(dR.tolist())
        rows.append({"camera": c.name, "shift_px": list(turn.get(c.name, (0.0, 0.0))),
                     "rotation_deg": float(np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))),
                     "iou_before": 0.5, "iou_after": 0.6})
    return {"mode": "auto", "frames": [1, 2], "threshold_px": 3.0, "off": True, "refined": True,
            "agreement": [{"camera": c.name, "shift_px": [0.0, 0.0], "iou": 0.5, "iou_shifted": 0.5} for c in cams],
            "cameras": rows, "search": "one at a time", "agreement_before": 2.0, "agreement_after": 2.4,
            "rotations": rotations}


def test_apply_refined_rig_turns_the_cameras_once_and_never_a_moved_one(demo):
    """The Track panel shows a refined rig check with its Apply button; Apply turns the
    camera objects by the rotations (about their centres); then it is done.  A check whose
    cameras were moved since is refused, nothing turned."""
    from test_operators_footage import StubLayout
    from markerless_mocap.blender import rig_check
    from markerless_mocap.blender.cameras import read_rig
    from markerless_mocap.blender.rig_io import rig_objects
    from markerless_mocap.core.errors import MocapInputError
    from markerless_mocap.core.rig_refine import rotate_camera
    from markerless_mocap.panels import main as panels
    scene = demo
    assert not bpy.ops.mocap.apply_refined_rig.poll()
    cams = read_rig(rig_objects(scene), scene=scene)
    rig_check.store(scene, _refined_record(cams, {"cam03": (12.0, -5.0)}), cams)
    log = []
    panels.MOCAP_PT_track.draw(type("P", (), {"layout": StubLayout(log)})(), type("Ctx", (), {"scene": scene})())
    assert ("label", "Rig refined for tracking") in log and ("operator", "mocap.apply_refined_rig") in log
    assert ("prop", "refine_rig") in log
    assert bpy.ops.mocap.apply_refined_rig() == {'FINISHED'}
    after = read_rig(rig_objects(scene), scene=scene)
    want = rotate_camera(cams[2], (12.0, -5.0))
    np.testing.assert_allclose(after[2].R, want.R, atol=1e-12)
    np.testing.assert_allclose(after[2].center, cams[2].center, atol=1e-9)
    for a, c in zip(after[:2] + after[3:], cams[:2] + cams[3:]):
        np.testing.assert_allclose(a.R, c.R, atol=1e-12)
    assert not bpy.ops.mocap.apply_refined_rig.poll() and rig_check.load(scene)["applied"]
    # a new check, then a camera moved by hand: refused, nothing turned
    rig_check.store(scene, _refined_record(after, {"cam01": (8.0, 0.0)}), after)
    bpy.data.objects["cam02"].location.x += 0.05
    bpy.context.view_layer.update()
    moved = [np.array(o.matrix_world) for o in rig_objects(scene)]
    with pytest.raises(MocapInputError, match="cam02 was moved"):
        rig_check.apply_refined_rig(scene)
    assert all(np.array_equal(np.array(o.matrix_world), m) for o, m in zip(rig_objects(scene), moved))
    # Refine Rig off: the next Track's record clears the last one
    rig_check.store(scene, None, after)
    assert rig_check.load(scene) is None and not bpy.ops.mocap.apply_refined_rig.poll()
