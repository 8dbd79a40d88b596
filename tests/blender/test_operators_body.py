"""mocap.build_body / mocap.update_cones / mocap.initialise, pose read-back and joint markers,
in background Blender (bpy module) on a tiny rendered take (3 cameras, 200x150, 4 frames).

Undo: ``bpy.ops.ed.undo`` has no window to run in under background bpy (its poll fails), so
the data-level behaviour behind Undo is tested instead: the operators declare
``{'REGISTER', 'UNDO'}`` and building a body never alters the existing one unless
``replace``.
"""
import hashlib
import json
import os
import shutil
import tempfile

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")


from markerless_mocap.core import skeleton as sk  # noqa: E402
from markerless_mocap.core.calib_io import load_calibration  # noqa: E402
from markerless_mocap.core.camera import Camera  # noqa: E402
from markerless_mocap.core.errors import MocapInputError  # noqa: E402
from markerless_mocap.core.tracker import fit_skeleton_to_joints  # noqa: E402

TAKE_ARGS = dict(motion="arms", n_cameras=3, resolution=(200, 150), frames=4, seed=0)


def tiny_take():
    """The shared tiny take: $MOCAP_TEST_TAKE, else rendered once into the temp folder
    (keyed by the arguments, written atomically) and reused by the other test files."""
    env = os.environ.get("MOCAP_TEST_TAKE")
    if env:
        return env
    return cached_take(**TAKE_ARGS)


def cached_take(actor=None, **args):
    """A studio take rendered once into the temp folder, keyed by its arguments (``actor``:
    a dict of studio.actor.ActorParams fields)."""
    key = hashlib.sha1(json.dumps([args, actor], sort_keys=True).encode()).hexdigest()[:10]
    path = os.path.join(tempfile.gettempdir(), f"mocap_take_{key}")
    if not os.path.exists(os.path.join(path, "take.json")):
        from markerless_mocap.studio.actor import ActorParams
        from markerless_mocap.studio.take import make_take
        tmp = tempfile.mkdtemp(prefix=".take-", dir=tempfile.gettempdir())
        try:
            make_take(tmp, **args, **({"actor": ActorParams(**actor)} if actor else {}))
            if not os.path.exists(os.path.join(path, "take.json")):
                shutil.rmtree(path, ignore_errors=True)
                os.replace(tmp, path)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return path


@pytest.fixture(scope="module")
def take(addon):
    return tiny_take()


@pytest.fixture
def take_scene(scene, take):
    assert bpy.ops.mocap.import_rig(filepath=os.path.join(take, "calib.toml")) == {'FINISHED'}
    assert bpy.ops.mocap.import_footage(directory=os.path.join(take, "videos")) == {'FINISHED'}
    return scene


def _init_file(take):
    return os.path.join(take, "gt", "init_joints.json")


def _gt_joints(take):
    with open(_init_file(take)) as f:
        return {k: np.array(v, float) for k, v in json.load(f)["joints"].items()}


def _random_pose(rng, scale=0.4):
    R = sk.expm_so3(rng.normal(0, 0.7, 3))
    return sk.Pose(R, np.array([0.2, -0.1, 0.95]) + rng.normal(0, 0.1, 3),
                   rng.uniform(-scale, scale, sk.N_ANGLES))


# ------------------------------------------------------------------ pose read-back
def test_pose_read_back_is_inverse_of_channels_and_matches_fk(scene):
    from markerless_mocap.blender import armature, body_io
    from markerless_mocap.operators.build_body import build_body
    obj, source = build_body(scene, model=17, height=1.8, proportions='HEIGHT')
    assert source == "height"
    skel = body_io.read_skeleton(obj)
    rng = np.random.default_rng(0)
    for _ in range(3):
        pose = _random_pose(rng)
        # pure inverse of armature.pose_channels
        eul, loc = armature.pose_channels(skel, [pose])
        back = body_io.channels_to_pose(skel, {n: eul[n][0] for n in eul}, loc[0])
        np.testing.assert_allclose(back.angles, pose.angles, atol=1e-12)
        np.testing.assert_allclose(back.root_R, pose.root_R, atol=1e-12)
        np.testing.assert_allclose(back.root_t, pose.root_t, atol=1e-12)
        # through Blender's pose bones
        body_io.apply_pose(obj, skel, pose)
        bpy.context.view_layer.update()
        got = body_io.read_pose(obj, skel)
        np.testing.assert_allclose(got.angles, pose.angles, atol=1e-6)
        np.testing.assert_allclose(got.root_R, pose.root_R, atol=1e-6)
        np.testing.assert_allclose(got.root_t, pose.root_t, atol=1e-6)
        # Blender's evaluated bone heads are the chain's forward kinematics
        kin = sk.forward_kinematics(skel, pose)
        heads = np.array([obj.pose.bones[n].head for n in armature.BONE_NAMES])
        np.testing.assert_allclose(heads, kin.o, atol=1e-5)
        # and the bone axes (Y along the bone) follow the chain frames' z
        ys = np.array([np.array(obj.pose.bones[n].matrix)[:3, 1] for n in armature.BONE_NAMES])
        np.testing.assert_allclose(ys, kin.R[:, :, 2], atol=1e-5)


def test_read_pose_refuses_moved_object(scene):
    from markerless_mocap.blender import body_io
    from markerless_mocap.operators.build_body import build_body
    obj, _ = build_body(scene, model=17, proportions='HEIGHT')
    obj.location = (1.0, 0.0, 0.0)
    bpy.context.view_layer.update()
    with pytest.raises(MocapInputError, match="moved"):
        body_io.read_pose(obj, body_io.read_skeleton(obj))


# ------------------------------------------------------------------ build body
@pytest.mark.parametrize("variant,n_cones", [('17', 17), ('24', 24)])
def test_build_body_generic(scene, variant, n_cones):
    from markerless_mocap.blender import armature, body_io
    scene.mocap.model_variant = variant
    assert bpy.ops.mocap.build_body(proportions='HEIGHT', height=1.9) == {'FINISHED'}
    obj = scene.mocap.body_object
    assert obj is not None and obj.type == 'ARMATURE'
    assert scene.mocap.initialised is False
    names = [b.name for b in obj.data.bones]
    assert sorted(names) == sorted(armature.BONE_NAMES)
    assert "l_shoulder_twist" in names and "r_hip_twist" in names and "HumanoidRoot" in names
    assert all(not b.hide for b in obj.data.bones)
    cones = [c for c in obj.children if "mocap_cone" in c]
    assert len(cones) == n_cones
    assert all(c.parent_type == 'BONE' and c.parent_bone in names for c in cones)
    skel, body, model = body_io.read_model(obj)
    assert model == n_cones and len(body) == n_cones
    g = sk.Skeleton.generic(1.9)
    for k, v in g.lengths.items():
        assert skel.lengths[k] == pytest.approx(v)
    # total height of the stored skeleton is the requested one
    head_top = g.rest_origins[sk.SEG["head"]][2] + g.lengths["head"]
    foot = g.rest_origins[sk.SEG["l_foot"]][2] - g.lengths["ankle_height"]
    assert head_top - foot == pytest.approx(1.9, abs=0.02)
    from markerless_mocap.operators.build_body import MOCAP_OT_build_body
    assert MOCAP_OT_build_body.bl_options == {'REGISTER', 'UNDO'}


def test_build_body_from_joints_file_never_overwrites(take_scene, take):
    from markerless_mocap.blender import body_io
    scene = take_scene
    assert bpy.ops.mocap.build_body(proportions='FILE', filepath=_init_file(take)) == {'FINISHED'}
    first = scene.mocap.body_object
    skel = body_io.read_skeleton(first)
    ref = fit_skeleton_to_joints(_gt_joints(take))
    for k, v in ref.lengths.items():
        assert skel.lengths[k] == pytest.approx(v, abs=1e-9)
    # posed on the joints: bone heads sit on the file's joints
    bpy.context.view_layer.update()
    gt = _gt_joints(take)
    for joint, bone in (("l_knee", "l_knee"), ("r_elbow", "r_elbow"), ("l_hip", "l_hip")):
        assert np.linalg.norm(np.array(first.pose.bones[bone].head) - gt[joint]) < 0.03
    before = np.array([b.head_local for b in first.data.bones])
    # again, without replace: a second armature, the first untouched
    assert bpy.ops.mocap.build_body(proportions='HEIGHT', height=1.6) == {'FINISHED'}
    second = scene.mocap.body_object
    assert second != first and first.name in bpy.data.objects
    np.testing.assert_allclose(np.array([b.head_local for b in first.data.bones]), before)
    assert len([o for o in bpy.data.objects if o.type == 'ARMATURE']) == 2
    # replace: rebuilt in place (same name, no extra armature)
    name = second.name
    assert bpy.ops.mocap.build_body(proportions='HEIGHT', height=1.7, replace=True) == {'FINISHED'}
    assert scene.mocap.body_object.name == name
    assert len([o for o in bpy.data.objects if o.type == 'ARMATURE']) == 2
    n_cone_objs = len([o for o in bpy.data.objects if "mocap_cone" in o])
    assert n_cone_objs == 2 * 17


def test_update_cones_rebuilds_meshes_from_edited_sizes(scene):
    from markerless_mocap.blender import body_io
    assert bpy.ops.mocap.build_body(proportions='HEIGHT') == {'FINISHED'}
    obj = scene.mocap.body_object

    def extent(name):
        c = next(o for o in obj.children if o.get("mocap_cone") == name)
        v = np.array([p.co for p in c.data.vertices])
        return np.ptp(v, axis=0)
    e0 = extent("l_thigh")
    bone = obj.data.bones["l_hip_twist"]
    a0 = bone["mocap_cones"]["l_thigh"]["a"]
    bone["mocap_cones"]["l_thigh"]["a"] = 1.5 * a0
    n_children = len(obj.children)
    assert bpy.ops.mocap.update_cones() == {'FINISHED'}
    assert len(obj.children) == n_children
    e1 = extent("l_thigh")
    assert e1[0] == pytest.approx(1.5 * e0[0], rel=1e-5)
    assert e1[1] == pytest.approx(e0[1], rel=1e-5)
    _, body, _ = body_io.read_model(obj)
    assert body.a[body.index("l_thigh")] == pytest.approx(1.5 * a0)
    bone["mocap_cones"]["l_thigh"]["h"] = -1.0
    with pytest.raises(MocapInputError, match="l_thigh"):
        body_io.read_body(obj)


# ------------------------------------------------------------------ joint markers
def test_triangulate_markers_with_distortion():
    from markerless_mocap.blender.joint_markers import triangulate_joints
    rng = np.random.default_rng(1)
    cams = []
    for i, a in enumerate(np.linspace(0, 2 * np.pi, 4, endpoint=False)):
        c = Camera.look_at(f"c{i}", eye=(4 * np.cos(a), 4 * np.sin(a), 1.8), target=(0, 0, 1),
                           size=(320, 240), fx=300.0)
        c.dist = np.array([-0.2, 0.05, 0.001, -0.001, 0.0])
        cams.append(c)
    X = rng.uniform([-0.5, -0.5, 0.2], [0.5, 0.5, 1.8], (6, 3))
    obs = {f"j{k}": {c.name: c.project(X[k:k + 1])[0] for c in cams[: 2 + k % 3]} for k in range(6)}
    obs["lonely"] = {"c0": (10.0, 10.0)}
    joints, rms = triangulate_joints(cams, obs)
    assert "lonely" not in joints
    for k in range(6):
        np.testing.assert_allclose(joints[f"j{k}"], X[k], atol=1e-4)
        assert rms[f"j{k}"] < 1e-2
    bad = {"j0": {"c0": cams[0].project(X[:1])[0], "c1": cams[1].project(X[1:2])[0]}}
    with pytest.raises(MocapInputError, match="j0"):
        triangulate_joints(cams, bad, max_rms_px=1.0)


def _add_markers(scene, take, frame, skip=()):
    from markerless_mocap.blender import joint_markers
    from markerless_mocap.blender.rig_io import rig_objects
    cams = {c.name: c for c in load_calibration(os.path.join(take, "calib.toml"))}
    gt = _gt_joints(take)
    for obj in rig_objects(scene):
        cam = cams[obj.data["mocap_name"]]
        clip = joint_markers.camera_clip(obj)
        for j, X in gt.items():
            if (j, cam.name) in skip:
                continue
            joint_markers.add_joint_marker(clip, j, frame, cam.project(X[None])[0], cam.size)
    return gt


def test_markers_triangulate_to_the_joints(take_scene, take):
    from markerless_mocap.blender import joint_markers
    from markerless_mocap.blender.cameras import read_rig
    from markerless_mocap.blender.rig_io import rig_objects
    scene = take_scene
    gt = _add_markers(scene, take, scene.frame_start, skip={("l_knee", "cam01"), ("l_knee", "cam02")})
    objs = rig_objects(scene)
    obs = joint_markers.marker_observations(objs, scene.frame_start)
    assert len(obs["l_knee"]) == 1 and len(obs["r_knee"]) == 3
    joints, rms = joint_markers.markers_joints(scene, objs, read_rig(objs, scene=scene), scene.frame_start)
    assert "l_knee" not in joints
    for j, X in joints.items():
        assert np.linalg.norm(X - gt[j]) < 2e-3, j    # float32 marker storage
    # no marker on another frame
    assert joint_markers.marker_observations(objs, scene.frame_start + 1) == {}
    # initialise from markers needs the required joints: l_knee is missing
    assert bpy.ops.mocap.build_body(proportions='HEIGHT') == {'FINISHED'}
    with pytest.raises(RuntimeError, match="l_knee"):
        bpy.ops.mocap.initialise(source='MARKERS', fit_images=False)
    assert scene.mocap.initialised is False


def test_build_and_initialise_from_markers(take_scene, take):
    from markerless_mocap.blender import body_io
    from markerless_mocap.core.joints import TRC_JOINTS
    scene = take_scene
    gt = _add_markers(scene, take, scene.frame_start)
    assert bpy.ops.mocap.build_body(proportions='MARKERS') == {'FINISHED'}
    obj = scene.mocap.body_object
    ref = fit_skeleton_to_joints(gt)
    skel = body_io.read_skeleton(obj)
    assert skel.lengths["thigh"] == pytest.approx(ref.lengths["thigh"], abs=3e-3)
    assert bpy.ops.mocap.initialise(source='MARKERS', fit_images=False) == {'FINISHED'}
    assert scene.mocap.initialised
    pose = sk.Pose.from_vector(np.array(obj["mocap_init_pose"]))
    J = sk.joint_positions(skel, sk.forward_kinematics(skel, pose), TRC_JOINTS)
    err = np.linalg.norm(J - np.array([gt[n] for n in TRC_JOINTS]), axis=1)
    assert np.median(err) < 0.03


# ------------------------------------------------------------------ initialise
def test_initialise_from_armature_pose_keys_that_frame(take_scene):
    from markerless_mocap.blender import anim_export, body_io
    scene = take_scene
    assert not bpy.ops.mocap.initialise.poll()          # no body yet
    assert bpy.ops.mocap.build_body(proportions='HEIGHT') == {'FINISHED'}
    obj = scene.mocap.body_object
    skel = body_io.read_skeleton(obj)
    scene.frame_set(scene.frame_start + 1)
    pose = _random_pose(np.random.default_rng(3), scale=0.2)
    body_io.apply_pose(obj, skel, pose)
    assert bpy.ops.mocap.initialise(source='ARMATURE', fit_images=False) == {'FINISHED'}
    assert scene.mocap.initialised and obj["mocap_init_frame"] == scene.frame_start + 1
    got = sk.Pose.from_vector(np.array(obj["mocap_init_pose"]))
    np.testing.assert_allclose(got.angles, pose.angles, atol=1e-6)
    np.testing.assert_allclose(got.root_t, pose.root_t, atol=1e-6)
    table = anim_export.fcurve_table(obj.animation_data.action, obj)
    fc = table[('pose.bones["l_elbow"].rotation_euler', 0)]
    assert [k.co[0] for k in fc.keyframe_points] == [scene.frame_start + 1]
    assert fc.keyframe_points[0].co[1] == pytest.approx(pose.angles[sk.DOF["l_forearm.x"] - 6], abs=1e-6)
    # the key reads back as the same pose on another frame change
    scene.frame_set(scene.frame_start)
    np.testing.assert_allclose(body_io.read_pose(obj, skel).angles, pose.angles, atol=1e-6)


def test_initialise_from_file_fits_the_images(take_scene, take):
    from markerless_mocap.blender import body_io
    from markerless_mocap.core.joints import TRC_JOINTS
    scene = take_scene
    assert bpy.ops.mocap.build_body(proportions='FILE', filepath=_init_file(take)) == {'FINISHED'}
    obj = scene.mocap.body_object
    scene.frame_set(scene.frame_start + 2)
    assert bpy.ops.mocap.initialise(source='FILE', filepath=_init_file(take)) == {'FINISHED'}
    assert scene.frame_current == scene.frame_start        # the file's frame 0
    assert obj["mocap_init_frame"] == scene.frame_start
    res = obj["mocap_init_residual"]
    assert 0.0 <= res < 1e3
    skel = body_io.read_skeleton(obj)
    pose = sk.Pose.from_vector(np.array(obj["mocap_init_pose"]))
    J = sk.joint_positions(skel, sk.forward_kinematics(skel, pose), TRC_JOINTS)
    gt = _gt_joints(take)
    err = np.linalg.norm(J - np.array([gt[n] for n in TRC_JOINTS]), axis=1)
    # the image fit ran (it moved the pose off the exact joint fit) and stayed on the actor
    # (core's tracker on this 200x150 take: ~6.5 cm median joint error after the init fit)
    assert 1e-3 < np.median(err) < 0.12
    with pytest.raises(RuntimeError, match="choose an init-joints file"):
        bpy.ops.mocap.initialise(source='FILE', filepath="")


def test_initialise_modal_fits_as_blocking_and_a_cancel_changes_nothing(take_scene, take, monkeypatch):
    """The modal path (the fit in the worker thread, the timer ticked by hand): stopped in
    the middle of the image fit, the scene is as it was (no key, no stored pose, no jump to
    the file's frame); run to the end, it stores the pose the blocking run stores."""
    from test_jobs import ESC, FakeContext, StepGate, assert_ended, modal_operator, scene_state, tick_until_done
    from markerless_mocap.operators.initialise import MOCAP_OT_initialise
    scene = take_scene
    init = _init_file(take)
    assert bpy.ops.mocap.build_body(proportions='FILE', filepath=init) == {'FINISHED'}
    obj = scene.mocap.body_object
    scene.frame_set(scene.frame_start + 2)
    before = scene_state(scene)
    props = dict(source='FILE', filepath=init, fit_images=True)
    # 1 joints, 2-4 the frame's observations, 5- the hierarchical fit's levels: held on its second
    gate = StepGate(monkeypatch, 6)
    op, ctx = modal_operator(MOCAP_OT_initialise, **props), FakeContext(scene)
    assert op.execute(ctx) == {'RUNNING_MODAL'}
    gate.wait()
    assert gate.texts[-1].startswith("fit level 2/")
    assert op.modal(ctx, ESC) == {'RUNNING_MODAL'}
    gate.release()
    assert tick_until_done(op, ctx) == {'CANCELLED'}
    assert_ended(ctx)
    assert scene_state(scene) == before and "mocap_init_pose" not in obj and not scene.mocap.initialised
    monkeypatch.undo()
    # to the end: what the blocking operator stores
    op, ctx = modal_operator(MOCAP_OT_initialise, **props), FakeContext(scene)
    assert op.execute(ctx) == {'RUNNING_MODAL'}
    assert tick_until_done(op, ctx) == {'FINISHED'}
    assert_ended(ctx)
    modal = (list(obj["mocap_init_pose"]), obj["mocap_init_residual"], obj["mocap_init_frame"], scene.frame_current)
    assert scene.mocap.initialised and modal[2] == modal[3] == scene.frame_start
    assert any("Initialised" in m for _, m in op.reports)
    scene.frame_set(scene.frame_start + 2)
    assert bpy.ops.mocap.initialise(**props) == {'FINISHED'}
    assert (list(obj["mocap_init_pose"]), obj["mocap_init_residual"], obj["mocap_init_frame"],
            scene.frame_current) == modal
