"""mocap.track in background Blender (bpy module) on the tiny take: keys on every frame in a new
action per run, the residual curve, save / reload / re-track, cancel keeps the tracked frames
(worker path driven directly: thread + queue + drain), poll messages."""
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")


from test_operators_body import tiny_take  # noqa: E402  (shared tiny take, rendered once)


@pytest.fixture(scope="module")
def take(addon):
    return tiny_take()


@pytest.fixture
def ready(scene, take):
    """Rig + footage + body + initialised (from the take's init joints)."""
    init = os.path.join(take, "gt", "init_joints.json")
    assert bpy.ops.mocap.import_rig(filepath=os.path.join(take, "calib.toml")) == {'FINISHED'}
    assert bpy.ops.mocap.import_footage(directory=os.path.join(take, "videos")) == {'FINISHED'}
    assert bpy.ops.mocap.build_body(proportions='FILE', filepath=init) == {'FINISHED'}
    assert bpy.ops.mocap.initialise(source='FILE', filepath=init) == {'FINISHED'}
    return scene


def _keyed_frames(obj, action, path, index):
    from markerless_mocap.blender import anim_export
    fc = anim_export.fcurve_table(action, obj)[(path, index)]
    return [k.co[0] for k in fc.keyframe_points], [k.co[1] for k in fc.keyframe_points]


def _check_track_action(scene, obj, act, frames):
    from markerless_mocap.blender import anim_export, armature
    assert obj.animation_data.action == act
    table = anim_export.fcurve_table(act, obj)
    from markerless_mocap.core import skeleton as sk
    for i, bone in enumerate(armature.BONE_NAMES):
        axes = sk.SEGMENTS[i][2] or "xyz"
        for ax in axes:
            f, _ = _keyed_frames(obj, act, f'pose.bones["{bone}"].rotation_euler',
                                 {"x": 0, "y": 2, "z": 1}[ax])
            assert f == [float(x) for x in frames], bone
    f, v = _keyed_frames(obj, act, '["mocap_residual"]', 0)
    assert f == [float(x) for x in frames]
    assert all(0.0 <= r <= 1000.0 for r in v)
    assert v[-1] == pytest.approx(scene.mocap.last_residual, rel=1e-5)
    assert ('pose.bones["HumanoidRoot"].location', 2) in table
    # each joint's confidence on the bone it drives: one key per tracked frame, in [0, 1]
    from markerless_mocap.core.joints import TRC_JOINTS
    for j in TRC_JOINTS:
        f, v = _keyed_frames(obj, act, anim_export.confidence_path(j), 0)
        assert f == [float(x) for x in frames], j
        assert all(0.0 <= c <= 1.0 for c in v), (j, v)
    assert anim_export.confidence_path("l_elbow") == 'pose.bones["l_elbow"]["mocap_confidence"]'
    assert "mocap_confidence" in obj.pose.bones["HumanoidRoot"]
    # keyed poses read back as the tracked joints are somewhere near the actor (pelvis height)
    _, poses, _ = anim_export.read_poses(obj, frames=frames, action=act)
    assert all(0.5 < p.root_t[2] < 1.3 for p in poses)


@pytest.mark.slow
def test_track_keys_every_frame_new_action_per_run_and_reload(ready, tmp_path):
    scene = ready
    obj = scene.mocap.body_object
    init_action = obj.animation_data.action
    frames = list(range(scene.frame_start, scene.frame_start + 4))
    assert bpy.ops.mocap.track() == {'FINISHED'}
    first = obj.animation_data.action
    assert first != init_action and init_action.name in bpy.data.actions
    assert scene.mocap.tracked_frames == 4
    _check_track_action(scene, obj, first, frames)
    assert list(first["mocap_frames"]) == frames
    lost = list(first["mocap_lost"])
    from markerless_mocap.blender.track_job import frame_ranges_text
    assert scene.mocap.lost_frames == frame_ranges_text(lost)
    # re-track: a second action, the first kept intact
    from markerless_mocap.blender.anim_export import action_fcurves   # legacy or layered
    n_first = len(action_fcurves(first, obj))
    assert bpy.ops.mocap.track() == {'FINISHED'}
    second = obj.animation_data.action
    assert second != first and first.name in bpy.data.actions and first.use_fake_user
    _check_track_action(scene, obj, second, frames)
    f, _ = _keyed_frames(obj, first, '["mocap_residual"]', 0)
    assert len(f) == 4 and len(action_fcurves(first)) == n_first
    # custom range
    assert bpy.ops.mocap.track(use_custom_range=True, frame_start=frames[1], frame_end=frames[2]) == {'FINISHED'}
    _check_track_action(scene, obj, obj.animation_data.action, frames[1:3])
    # save, reload, re-track
    path = str(tmp_path / "tracked.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    names = sorted(a.name for a in bpy.data.actions)
    bpy.ops.wm.open_mainfile(filepath=path)
    scene = bpy.context.scene
    obj = scene.mocap.body_object
    assert obj is not None and scene.mocap.initialised
    assert sorted(a.name for a in bpy.data.actions) == names
    assert bpy.ops.mocap.track() == {'FINISHED'}
    assert len(bpy.data.actions) == len(names) + 1
    _check_track_action(scene, obj, obj.animation_data.action, frames)


def test_cancel_keeps_the_frames_tracked_so_far(ready):
    from markerless_mocap.blender import track_job as T
    scene = ready
    obj = scene.mocap.body_object
    before = obj.animation_data.action
    job = T.make_job(scene)
    assert job.total == 4
    main_thread = __import__("threading").current_thread()
    seen = []

    def hook(j, n):
        seen.append(__import__("threading").current_thread() is not main_thread)
        if n == 2:
            j.cancel()
    job.step_hook = hook
    job.start()
    job.wait(timeout=120)
    assert not job.thread.is_alive() and job.done and job.error is None
    assert all(seen) and len(seen) == 2          # the worker ran on its own thread
    assert job.cancelled and job.frames == [scene.frame_start, scene.frame_start + 1]
    act = T.finish_job(scene, job)
    assert act is not None and act != before and before.name in bpy.data.actions
    assert scene.mocap.tracked_frames == 2
    _check_track_action(scene, obj, act, job.frames)
    # the keyed confidence is the tracker's, frame for frame (float32 keys)
    from markerless_mocap.blender import anim_export
    from markerless_mocap.core.joints import TRC_JOINTS
    keyed = np.array([_keyed_frames(obj, act, anim_export.confidence_path(j), 0)[1] for j in TRC_JOINTS]).T
    assert np.asarray(job.confidence).shape == (2, len(TRC_JOINTS))
    np.testing.assert_allclose(keyed, np.asarray(job.confidence), atol=1e-6)


def test_worker_error_is_reported_and_keeps_frames(ready):
    from markerless_mocap.blender import track_job as T
    scene = ready
    job = T.make_job(scene)
    job.inputs.offsets[1] = 2            # camera 2 runs out of footage on the third frame
    job.refine_rig = "off"               # (the rig check would read that frame before the first)
    job.start()
    job.wait(timeout=120)
    assert job.done and job.error is not None
    assert "cam02" in str(job.error[0]) and "frame" in str(job.error[0])
    assert len(job.frames) == 2
    act = T.finish_job(scene, job)
    assert len(_keyed_frames(scene.mocap.body_object, act, '["mocap_residual"]', 0)[0]) == 2


def test_poll_messages(scene, take):
    from markerless_mocap.blender.take_inputs import read_inputs, track_ready
    from markerless_mocap.blender.track_job import scene_frames_to_track
    assert track_ready(scene) == (False, "Import a camera rig first")
    assert not bpy.ops.mocap.track.poll()
    assert bpy.ops.mocap.import_rig(filepath=os.path.join(take, "calib.toml")) == {'FINISHED'}
    ok, why = track_ready(scene)
    assert not ok and why.startswith("No footage for cam01")
    assert bpy.ops.mocap.import_footage(directory=os.path.join(take, "videos")) == {'FINISHED'}
    assert track_ready(scene) == (False, "Build the body first")
    assert bpy.ops.mocap.build_body(proportions='HEIGHT') == {'FINISHED'}
    assert track_ready(scene) == (False, "Initialise the body pose first")
    assert not bpy.ops.mocap.track.poll()
    # frame offsets shrink the trackable range
    bpy.data.objects["cam02"].mocap.frame_offset = 1
    inputs = read_inputs(scene)
    assert list(scene_frames_to_track(scene, inputs)) == [scene.frame_start, scene.frame_start + 1,
                                                          scene.frame_start + 2]
    # the working resolution follows the scene setting: the frames read are the working size
    assert inputs.work_cameras[0].size == inputs.cameras[0].size
    scene.mocap.work_actor_px = 60
    try:
        small = read_inputs(scene)
        sources, plates = small.open()
        try:
            w, h = small.work_cameras[0].size
            assert w < inputs.cameras[0].size[0] and sources[0].read(0).shape[:2] == (h, w)
        finally:
            for x in sources + [p for p in plates if p is not None]:
                x.close()
    finally:
        scene.mocap.work_actor_px = 400
    with pytest.raises(Exception, match="no footage"):
        scene_frames_to_track(scene, inputs, scene.frame_start, scene.frame_start + 3)


def test_frame_ranges_text():
    from markerless_mocap.blender.track_job import frame_ranges_text
    assert frame_ranges_text([]) == ""
    assert frame_ranges_text([40, 12, 13, 14, 15]) == "12-15, 40"
    assert frame_ranges_text([3, 5]) == "3, 5"


def test_track_writes_the_sized_cones_back_to_the_armature(ready):
    """The fit sizes the cones to the silhouettes on the first frame; afterwards the bones
    and the cone meshes carry those sizes (what the artist sees is what was fitted)."""
    from markerless_mocap.blender import body_io
    obj = ready.mocap.body_object
    _, before, _ = body_io.read_model(obj)
    verts_before = {ch.name: len(ch.data.vertices) and ch.data.vertices[0].co.length
                    for ch in obj.children if "mocap_cone" in ch}
    assert bpy.ops.mocap.track() == {'FINISHED'}
    _, after, _ = body_io.read_model(obj)
    assert after.names == before.names
    assert not np.allclose(after.a, before.a)            # girths were sized
    np.testing.assert_allclose(after.h, before.h)        # lengths were not
    verts_after = {ch.name: ch.data.vertices[0].co.length for ch in obj.children if "mocap_cone" in ch}
    assert any(abs(verts_after[k] - verts_before[k]) > 1e-6 for k in verts_after)



def test_track_panel_switches_reach_the_tracker(ready):
    """The Track panel's robustness switches (scene.mocap) become the job's TrackerConfig,
    with the footage's frame rate; the panel draws them."""
    from markerless_mocap.blender import track_job as T
    scene = ready
    m = scene.mocap
    assert T.make_job(scene).config.collisions and not T.make_job(scene).config.particle_filters
    assert T.make_job(scene).config.limb_flips and T.make_job(scene).config.reinit_after > 0
    assert T.make_job(scene).config.relax_dofs
    job = T.make_job(scene)
    assert job.model_prior and job.segmenter == "auto" and job.floor_shadows   # the command line's defaults
    m.use_model_prior, m.segmenter, m.use_floor_test = False, 'off', False
    job = T.make_job(scene)
    assert not job.model_prior and job.segmenter == "off" and not job.floor_shadows
    m.use_model_prior, m.segmenter, m.use_floor_test = True, 'auto', True
    m.use_collisions, m.use_oriented_edges, m.use_particle_filters, m.use_sizing = False, True, True, False
    m.use_limb_flips = m.use_straighten = m.use_reinit = False
    try:
        cfg = T.make_job(scene).config
        assert (cfg.collisions, cfg.oriented_edges, cfg.particle_filters, cfg.size_from_silhouettes) == \
            (False, True, True, False)
        assert cfg.limb_flips == () and cfg.relax_dofs == () and cfg.reinit_after == 0
        assert cfg.fps == pytest.approx(m.footage_fps) and m.footage_fps > 0
        from markerless_mocap.panels import main as panels
        from test_operators_footage import StubLayout
        log = []
        panels.MOCAP_PT_track.draw(type("P", (), {"layout": StubLayout(log)})(),
                                   type("Ctx", (), {"scene": scene})())
        drawn = {n for k, n in log if k == "prop"}
        assert {"use_collisions", "use_oriented_edges", "use_particle_filters", "use_sizing",
                "use_limb_flips", "use_straighten", "use_reinit", "work_actor_px"} <= drawn
    finally:
        m.use_collisions, m.use_oriented_edges, m.use_particle_filters, m.use_sizing = True, False, False, True
        m.use_limb_flips = m.use_straighten = m.use_reinit = True


def test_a_lost_first_frame_without_plates_is_reported(ready):
    """The worker passes core.pipeline.start_warning's text to the main thread: without
    plates, the person segmenter and the model prior the tiny take's standing actor is learnt as
    background and the first frame is lost; with the prior (the default, as on the
    command line) the first fit's residual is much lower (100 -> 11 px; on this
    200x150 take the frame is still flagged lost)."""
    from markerless_mocap.blender import track_job as T
    job = T.make_job(ready, ready.frame_start, ready.frame_start)
    assert any(p is not None for p in job.inputs.plates)     # the studio layout's plates were found
    job.start()
    job.wait(timeout=300)
    assert job.done and job.error is None and job.warnings == []
    job = T.make_job(ready, ready.frame_start, ready.frame_start)
    job.inputs.plates = [None] * len(job.inputs.plates)
    job.model_prior = False
    job.segmenter = "off"
    job.start()
    job.wait(timeout=300)
    assert job.done and job.error is None and job.lost == [ready.frame_start]
    assert len(job.warnings) == 1 and "no background plate" in job.warnings[0]
    assert job.warnings[0].startswith(f"frame {ready.frame_start}: the first pose is flagged lost")
    off = job.residuals[0]
    job = T.make_job(ready, ready.frame_start, ready.frame_start)
    job.inputs.plates = [None] * len(job.inputs.plates)
    job.segmenter = "off"
    job.start()
    job.wait(timeout=300)
    assert job.done and job.error is None and job.residuals[0] < 0.7 * off


@pytest.mark.slow
def test_blender_tracks_like_the_command_line(ready):
    """The Blender track job and core.pipeline.track_frames (the command line's loop), given
    the same cameras, footage, skeleton, cones and first pose, build the same tracker
    (pixel tolerances, frame rate, tolerated rest-pose overlaps) and give the same poses."""
    from markerless_mocap.core import pipeline as pl
    from markerless_mocap.core.video import FrameSource
    from markerless_mocap.blender import track_job as T
    scene = ready
    frames = [scene.frame_start, scene.frame_start + 1, scene.frame_start + 2]
    job = T.make_job(scene, frames[0], frames[-1])
    job.start()
    job.wait(timeout=600)
    assert job.done and job.error is None and job.frames == frames
    inp = job.inputs
    sources = [FrameSource(p) for p in inp.paths]
    plates = [None if p is None else FrameSource(p) for p in inp.plates]
    try:
        idx = [inp.video_index(0, f) for f in frames]
        assert all(inp.video_index(ci, f) == i for ci in range(len(sources)) for f, i in zip(frames, idx))
        assert job.init_joints is not None        # initialised from the joints file: they start the take
        out = list(pl.track_frames(inp.cameras, sources, idx, job.init_joints, plates=plates, config=job.config,
                                   skel=job.skel, body=job.body.copy(), work_actor_px=inp.work_actor_px,
                                   refine_rig=job.refine_rig))
    finally:
        for s in sources + [p for p in plates if p is not None]:
            s.close()
    state = out[-1][0]
    assert state.config == pl.take_config(job.config, inp.work_cameras, sources)
    for pose_b, conf_b, (_, _, res, _) in zip(job.poses, job.confidence, out):
        np.testing.assert_allclose(pose_b.as_vector(), res.pose.as_vector(), atol=1e-9)
        np.testing.assert_allclose(conf_b, res.joint_confidence, atol=1e-12)


def test_progress_text_says_frames_per_second_and_time_left(addon):
    from markerless_mocap.blender.track_job import progress_text
    t = progress_text(12, 100, 30.0, 3.14159)
    assert t.startswith("Mocap: tracked 12/100 frames, 0.40 frames/s, 3 min 40 s left, residual 3.14 px")
    assert "ESC to stop" in t
    assert "left" not in progress_text(0, 100, 0.0, -1.0)
    assert progress_text(100, 100, 50.0, 2.0).startswith("Mocap: tracked 100/100 frames, 2.00 frames/s, 0 s left")


def test_track_modal_shows_progress_and_the_stop_button_keeps_the_frames_tracked(ready, monkeypatch):
    """The modal path (timer ticked by hand): the panel draws the running job with its Stop
    button; Stop (mocap.stop_job) after the first frame ends the tracker before the second
    and keys that one frame; the status bar said frames per second."""
    import threading

    from test_jobs import TIMER, Event, FakeContext, assert_ended, modal_operator, tick_until_done
    from test_operators_footage import StubLayout
    from markerless_mocap.blender import track_job
    from markerless_mocap.operators import track as op_module
    from markerless_mocap.panels import main as panels
    scene = ready
    obj = scene.mocap.body_object
    reached, go = threading.Event(), threading.Event()

    def hook(job, n):
        if n == 1:
            reached.set()
            assert go.wait(120)

    def make_job(*a, **k):
        job = track_job.make_job(*a, **k)
        job.step_hook = hook
        return job
    monkeypatch.setattr(op_module, "make_job", make_job)
    op = modal_operator(op_module.MOCAP_OT_track, use_custom_range=False, frame_start=1, frame_end=1)
    ctx = FakeContext(scene)
    assert op.execute(ctx) == {'RUNNING_MODAL'}
    assert reached.wait(300)
    assert op.modal(ctx, Event('MOUSEMOVE')) == {'PASS_THROUGH'}
    assert op.modal(ctx, TIMER) == {'RUNNING_MODAL'}
    assert scene.mocap.tracked_frames == 1 and scene.mocap.last_residual >= 0
    assert ctx.workspace.status[-1].startswith("Mocap: tracked 1/4 frames, ")
    log = []
    panels.MOCAP_PT_main.draw(type("P", (), {"layout": StubLayout(log)})(), type("Ctx", (), {"scene": scene})())
    assert ("operator", "mocap.stop_job") in log and ("progress", "Tracking: 1/4 frames") in log
    assert bpy.ops.mocap.stop_job() == {'FINISHED'}
    go.set()
    assert tick_until_done(op, ctx) == {'FINISHED'}
    assert_ended(ctx)
    job = op._job
    assert job.cancelled and job.frames == [scene.frame_start]
    assert list(obj.animation_data.action["mocap_frames"]) == [scene.frame_start]
    assert any(m.startswith("Stopped after 1 of 4 frames") for _, m in op.reports)


# ------------------------------------------------------------------ one code path with the command line
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DEMO = os.path.join(ROOT, "data", "demo_take")
DEMO_CAMS = ("cam01", "cam02", "cam03", "cam05")


@pytest.mark.slow
def test_the_command_line_and_the_track_operator_track_the_same_take_alike(scene, tmp_path, monkeypatch):
    """Issue 17: `cli.py track --init-joints` and Blender's Import Rig / Import Footage / Build
    Body and Initialise Pose from the joints file / Track, on the same calibration, footage,
    plates and joints file, at the same working resolution, with Refine Rig auto on both
    (the default): the same rig check, the same refined rig, the same joints (the command
    line's TRC has 1e-6 m digits; Blender keys float32 F-curves), the same poses.  The
    calibration has cam03 turned by 23 px (about 1 degree) so the check finds the rig off
    and refines it; Blender tracks with the refined cameras and leaves the camera objects as
    they are until Apply Refined Rig, which turns them as the command line's
    calib_refined.toml."""
    import json
    import subprocess
    import sys

    from markerless_mocap.blender import anim_export, rig_check
    from markerless_mocap.blender import track_job
    from markerless_mocap.blender.cameras import read_rig
    from markerless_mocap.blender.rig_io import rig_objects
    from markerless_mocap.core import skeleton as sk
    from markerless_mocap.core.calib_io import load_calibration, save_toml
    from markerless_mocap.core.joints import TRC_JOINTS
    from markerless_mocap.core.rig_refine import rotate_camera
    from markerless_mocap.core.trc import read_trc
    from markerless_mocap.operators import track as op_module
    calib = str(tmp_path / "calib.toml")
    cams = load_calibration(os.path.join(DEMO, "calib.toml"))
    cams[2] = rotate_camera(cams[2], (20.0, -12.0))
    save_toml(cams, calib)
    init = os.path.join(DEMO, "gt", "init_joints.json")
    work_px, n = 150, 3
    # the command line
    out = tmp_path / "cli"
    args = ["track", "--calib", calib, "--init-joints", init, "--frames", f"0:{n}", "--work-actor-px", str(work_px),
            "--refine-rig", "auto", "--no-blend", "--no-report", "--quiet", "--out", str(out)]
    for c in DEMO_CAMS:
        args += ["--video", os.path.join(DEMO, "videos", f"{c}.mp4"), "--plate", os.path.join(DEMO, "plates", f"{c}.mp4")]
    r = subprocess.run([sys.executable, os.path.join(ROOT, "cli.py"), *args], capture_output=True, text=True,
                       timeout=900, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((out / "report.json").read_text())
    # Blender, the artist's way (plates found beside the videos, as the studio lays them out)
    assert bpy.ops.mocap.import_rig(filepath=calib) == {'FINISHED'}
    assert bpy.ops.mocap.import_footage(directory=os.path.join(DEMO, "videos")) == {'FINISHED'}
    assert bpy.ops.mocap.build_body(proportions='FILE', filepath=init) == {'FINISHED'}
    scene.mocap.work_actor_px = work_px
    assert scene.mocap.refine_rig == 'auto'
    assert bpy.ops.mocap.initialise(source='FILE', filepath=init) == {'FINISHED'}
    before = {o.name: np.array(o.matrix_world) for o in rig_objects(scene)}
    jobs = []

    def make_job(*a, **k):
        jobs.append(track_job.make_job(*a, **k))
        return jobs[-1]
    monkeypatch.setattr(op_module, "make_job", make_job)
    f0 = scene.frame_start
    assert bpy.ops.mocap.track(use_custom_range=True, frame_start=f0, frame_end=f0 + n - 1) == {'FINISHED'}
    job = jobs[0]
    assert job.frames == list(range(f0, f0 + n)) and job.init_joints is not None
    # the same rig check, the same rig refined
    rec = rig_check.load(scene)
    assert rep["rig_check"]["refined"] and rec["refined"]
    assert rec["frames"] == [f0 + f for f in rep["rig_check"]["frames"]]        # scene frames: take frames
    same = {k: v for k, v in rec.items() if k not in ("rotations", "before", "applied", "frames")}
    assert same == {k: v for k, v in rep["rig_check"].items() if k != "frames"}
    # the same poses and joints
    np.testing.assert_allclose([p.as_vector() for p in job.poses], rep["pose_vectors"], atol=1e-9)
    obj = scene.mocap.body_object
    _, poses, skel = anim_export.read_poses(obj, frames=job.frames, action=obj.animation_data.action)
    J = np.array([sk.joint_positions(skel, sk.forward_kinematics(skel, p), TRC_JOINTS) for p in poses])
    trc = read_trc(str(out / "take.trc"))
    assert trc["names"] == list(TRC_JOINTS)
    np.testing.assert_allclose(J, trc["positions"], atol=2e-6)
    # the camera objects did not move; Apply Refined Rig turns them as calib_refined.toml
    assert all(np.array_equal(np.array(o.matrix_world), before[o.name]) for o in rig_objects(scene))
    assert bpy.ops.mocap.apply_refined_rig() == {'FINISHED'}
    refined = {c.name: c for c in load_calibration(str(out / "calib_refined.toml"))}
    for c in read_rig(rig_objects(scene), scene=scene):
        np.testing.assert_allclose(c.R, refined[c.name].R, atol=1e-9)
        np.testing.assert_allclose(c.center, refined[c.name].center, atol=1e-9)
    assert not bpy.ops.mocap.apply_refined_rig.poll()           # once
