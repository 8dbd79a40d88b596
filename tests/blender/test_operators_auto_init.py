"""mocap.auto_initialise (the Automatic Start button): a new body armature sized, posed,
keyed and initialised from the current frame's silhouettes, the artist's body kept; a
clear refusal that changes nothing.  (The core refusals -- no actor in two cameras, a
poor fit -- are tested in test_autoinit.)"""
import json
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from test_autoinit import AUTO_TAKE, HEIGHT  # noqa: E402
from test_operators_body import cached_take  # noqa: E402


@pytest.fixture(scope="module")
def take(addon):
    return cached_take(**AUTO_TAKE)


@pytest.fixture
def loaded(scene, take):
    assert bpy.ops.mocap.import_rig(filepath=os.path.join(take, "calib.toml")) == {'FINISHED'}
    assert bpy.ops.mocap.import_footage(directory=os.path.join(take, "videos")) == {'FINISHED'}
    return scene


def test_poll_says_why(scene):
    assert not bpy.ops.mocap.auto_initialise.poll()


def test_automatic_start_builds_and_initialises_a_body(loaded, take):
    from markerless_mocap.blender import body_io
    from markerless_mocap.core import skeleton as sk
    from markerless_mocap.core.joints import LIMB_JOINTS, TRC_JOINTS
    from markerless_mocap.core.trc import read_trc
    from markerless_mocap.blender.take_inputs import track_ready
    scene = loaded
    scene.frame_set(scene.frame_start)
    assert bpy.ops.mocap.build_body(proportions='HEIGHT') == {'FINISHED'}
    mine = scene.mocap.body_object
    assert bpy.ops.mocap.auto_initialise() == {'FINISHED'}
    obj = scene.mocap.body_object
    assert obj is not mine and mine.name in bpy.data.objects          # the artist's body is kept
    assert scene.mocap.initialised and obj["mocap_init_frame"] == scene.frame_start
    rep = json.loads(obj["mocap_auto_init"])
    for k in ("confident", "coverage", "residual_px", "hull_height_m", "yaw_deg", "score_margin"):
        assert k in rep
    assert abs(rep["hull_height_m"] - HEIGHT) < 0.15      # 3 cm voxels, 320x240: ~1.71 m
    skel, body, _ = body_io.read_model(obj)
    pose = body_io.read_pose(obj, skel)
    E = sk.joint_positions(skel, sk.forward_kinematics(skel, pose), TRC_JOINTS)
    gt = read_trc(os.path.join(take, "gt", "joints.trc"))["positions"][0]
    ii = [TRC_JOINTS.index(n) for n in LIMB_JOINTS]
    assert np.linalg.norm(E[ii] - gt[ii], axis=1).mean() < 0.06
    ok, why = track_ready(scene)                   # Track can run from it
    assert ok, why


def test_refusal_changes_nothing(loaded):
    scene = loaded
    n_objects = len(bpy.data.objects)
    scene.frame_set(scene.frame_start + 500)         # past the end of the footage
    with pytest.raises(RuntimeError, match="frame 501 has no footage"):
        bpy.ops.mocap.auto_initialise()
    assert len(bpy.data.objects) == n_objects and not scene.mocap.initialised


def test_automatic_start_with_this_body_keeps_its_sizes(loaded, take, tmp_path):
    """Use Body Sizes: the scene's body (here loaded from this actor's model file) is found,
    oriented and posed as it is; the new armature carries its lengths and cones."""
    from markerless_mocap.blender import body_io
    from markerless_mocap.core import body as bd
    from markerless_mocap.core.joints import TRC_JOINTS
    from markerless_mocap.core.sizing import save_body_model
    from markerless_mocap.core.tracker import fit_skeleton_to_joints
    from markerless_mocap.core.trc import read_trc
    scene = loaded
    scene.frame_set(scene.frame_start)
    gt = read_trc(os.path.join(take, "gt", "joints.trc"))["positions"][0]
    skel = fit_skeleton_to_joints(dict(zip(TRC_JOINTS, gt)))
    body = bd.make_body(skel, girth=1.15)
    path = tmp_path / "actor.json"
    save_body_model(str(path), skel, body)
    assert bpy.ops.mocap.load_body_model(filepath=str(path)) == {'FINISHED'}
    mine = scene.mocap.body_object
    assert bpy.ops.mocap.auto_initialise(use_body=True) == {'FINISHED'}
    obj = scene.mocap.body_object
    assert obj is not mine and scene.mocap.initialised and obj.get(body_io.KEEP_SIZES)
    s2, b2, _ = body_io.read_model(obj)
    assert s2.lengths == pytest.approx(skel.lengths) and np.allclose(b2.a, body.a) and np.allclose(b2.b, body.b)
    assert json.loads(obj["mocap_auto_init"])["body_model"] == "given"
    # without a body there is nothing to use
    scene.mocap.body_object = None
    with pytest.raises(RuntimeError, match="Use Body Sizes needs a body armature"):
        bpy.ops.mocap.auto_initialise(use_body=True)


@pytest.mark.slow
def test_automatic_start_modal_finds_the_blocking_start_and_a_cancel_changes_nothing(loaded, monkeypatch):
    """The modal path (the search in the worker thread, the timer ticked by hand): stopped in
    the orientation search, no armature is built and nothing changes; run to the end, it
    builds the start the blocking operator builds."""
    from test_jobs import ESC, FakeContext, StepGate, assert_ended, modal_operator, scene_state, tick_until_done
    from markerless_mocap.operators.auto_init import MOCAP_OT_auto_initialise
    scene = loaded
    scene.frame_set(scene.frame_start)
    before = scene_state(scene)
    # 1-3 the frame's observations, 4 the visual hull, 5- the fits of the orientation search
    gate = StepGate(monkeypatch, 7)
    op, ctx = modal_operator(MOCAP_OT_auto_initialise, replace=False, use_body=False), FakeContext(scene)
    assert op.execute(ctx) == {'RUNNING_MODAL'}
    gate.wait()
    assert gate.texts[-1].startswith("facing ")
    assert op.modal(ctx, ESC) == {'RUNNING_MODAL'}
    gate.release()
    assert tick_until_done(op, ctx) == {'CANCELLED'}
    assert_ended(ctx)
    assert scene_state(scene) == before and scene.mocap.body_object is None
    monkeypatch.undo()
    assert bpy.ops.mocap.auto_initialise() == {'FINISHED'}
    blocking = scene.mocap.body_object
    op, ctx = modal_operator(MOCAP_OT_auto_initialise, replace=False, use_body=False), FakeContext(scene)
    assert op.execute(ctx) == {'RUNNING_MODAL'}
    assert tick_until_done(op, ctx) == {'FINISHED'}
    assert_ended(ctx)
    obj = scene.mocap.body_object
    assert obj is not blocking and obj["mocap_init_frame"] == blocking["mocap_init_frame"]
    assert list(obj["mocap_init_pose"]) == list(blocking["mocap_init_pose"])
    rep, rep0 = json.loads(obj["mocap_auto_init"]), json.loads(blocking["mocap_auto_init"])
    rep.pop("seconds"), rep0.pop("seconds")
    assert rep == rep0
