"""Motion export of the tracked armature (blender.anim_export): BVH (H-Anim), FBX, TRC round trips."""
import numpy as np
import pytest

from markerless_mocap.core import skeleton as sk

bpy = pytest.importorskip("bpy")

SKEL = sk.Skeleton.generic(1.8)
F = 7
START = 5


def _poses(rng):
    out = []
    for f in range(F):
        p = sk.Pose.rest(root_t=(0.2 + 0.05 * f, -0.3, 0.95), yaw=0.4 + 0.15 * f)
        p.root_R = sk.expm_so3(rng.normal(0, 0.15, 3)) @ p.root_R
        p.angles = rng.normal(0, 0.35, sk.N_ANGLES)
        out.append(p)
    return out


@pytest.fixture()
def take():
    import addon_utils
    from markerless_mocap.blender import anim_export as ax
    from markerless_mocap.blender import armature as barm
    from markerless_mocap.core import body as bd
    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable("io_anim_bvh", default_set=True)
    addon_utils.enable("io_scene_fbx", default_set=True)
    scene = bpy.context.scene
    scene.render.fps = 25
    obj = barm.build_armature(scene, SKEL, bd.make_body(SKEL, 17))
    poses = _poses(np.random.default_rng(4))
    ax.key_body(obj, SKEL, poses, np.arange(START, START + F))
    heads = {}
    for f in range(F):
        scene.frame_set(START + f)
        heads[f] = {pb.name: np.array(obj.matrix_world @ pb.head) for pb in obj.pose.bones}
    return scene, obj, poses, heads


def _import_bvh(path):
    bpy.ops.import_anim.bvh(filepath=str(path), target="ARMATURE", global_scale=0.01, frame_start=1,
                            use_fps_scale=False, update_scene_fps=False, update_scene_duration=True,
                            rotate_mode="NATIVE", axis_forward="Y", axis_up="Z")
    return bpy.context.view_layer.objects.active


def test_hanim_bvh_round_trip_blender_and_pypi(take, tmp_path):
    from bvh import Bvh

    from markerless_mocap.blender import anim_export as ax
    scene, obj, poses, heads = take
    p = tmp_path / "take.bvh"
    out = ax.export_bvh_hanim(obj, p)
    assert out["frames"] == F and out["fps"] == 25 and out["first_frame"] == START
    # Blender's own importer
    imp = _import_bvh(p)
    assert imp is not obj and imp.type == "ARMATURE"
    worst = 0.0
    for f in range(F):
        scene.frame_set(1 + f)
        for pb in imp.pose.bones:
            got = np.array(imp.matrix_world @ pb.head)
            worst = max(worst, np.linalg.norm(got - heads[f][pb.name]))
    assert len(imp.pose.bones) == sk.N_SEG - 4          # twist bones merged into their joints
    assert worst < 5e-4, worst
    # the PyPI parser + FK with the BVH convention (R = Rx Ry Rz, channels in file order)
    m = Bvh(p.read_text())
    assert m.nframes == F and m.frame_time == pytest.approx(1 / 25)
    names = m.get_joints_names()
    from markerless_mocap.core.cleanup import axis_rotation
    worst = 0.0
    for f in range(F):
        G, X = {}, {}
        for n in names:
            chans = m.joint_channels(n)
            vals = np.array(m.frame_joint_channels(f, n, chans), float)
            R = np.eye(3)
            for c, v in zip(chans, vals):
                if c.endswith("rotation"):
                    R = R @ axis_rotation(c[0], np.radians(v))
            par = m.joint_parent(n)
            if par is None:
                X[n] = np.array([vals[chans.index(c)] for c in ("Xposition", "Yposition", "Zposition")]) / 100
                G[n] = R
            else:
                X[n] = X[par.name] + G[par.name] @ (np.array(m.joint_offset(n), float) / 100)
                G[n] = G[par.name] @ R
            worst = max(worst, np.linalg.norm(X[n] - heads[f][n]))
    assert worst < 5e-4, worst


def test_armature_bvh_through_blender_exporter(take, tmp_path):
    from markerless_mocap.blender import anim_export as ax
    scene, obj, poses, heads = take
    p = tmp_path / "own.bvh"
    out = ax.export_bvh_armature(obj, p)
    assert out["frames"] == F and p.exists()
    text = p.read_text()
    assert "JOINT l_shoulder_twist" in text and f"Frames: {F}" in text
    assert not [f for f in tmp_path.iterdir() if ".part" in f.name]


def test_fbx_round_trip(take, tmp_path):
    from markerless_mocap.blender import anim_export as ax
    from markerless_mocap.blender import armature as barm
    scene, obj, poses, heads = take
    p = tmp_path / "take.fbx"
    ax.export_fbx_motion(obj, str(p), preset="unity")
    assert p.exists()
    before = set(bpy.data.objects)
    bpy.ops.import_scene.fbx(filepath=str(p), anim_offset=0.0)   # the default adds one frame
    imp = [o for o in bpy.data.objects if o not in before and o.type == "ARMATURE"][0]
    # hierarchy kept
    for n in barm.BONE_NAMES:
        b, b0 = imp.data.bones[n], obj.data.bones[n]
        assert (b.parent.name if b.parent else None) == (b0.parent.name if b0.parent else None)
    act = imp.animation_data.action
    fr = ax.action_frames(act)
    assert len(fr) == F and fr[0] == START
    shift = 0
    worst = 0.0
    for f in range(F):
        scene.frame_set(START + f + shift)
        for n in barm.BONE_NAMES:
            got = np.array(imp.matrix_world @ imp.pose.bones[n].head)   # importer converts Y up back to Z up
            worst = max(worst, np.linalg.norm(got - heads[f][n]))
    print(f"FBX round trip: worst joint error {1000 * worst:.3f} mm")
    assert worst < 5e-4, worst


def test_trc_equals_keyed_joints(take, tmp_path):
    from markerless_mocap.blender import anim_export as ax
    from markerless_mocap.core.joints import TRC_JOINTS
    from markerless_mocap.core.trc import read_trc
    scene, obj, poses, heads = take
    p = tmp_path / "take.trc"
    ax.export_trc(obj, p)
    d = read_trc(p)
    assert d["names"] == list(TRC_JOINTS) and d["fps"] == 25 and list(d["frames"]) == list(range(START, START + F))
    J = np.array([sk.joint_positions(SKEL, sk.forward_kinematics(SKEL, q), TRC_JOINTS) for q in poses])
    assert np.abs(d["positions"] - J).max() < 2e-6
    # and equal to Blender's pose-bone heads (sacroiliac = the root bone's head)
    for f in range(F):
        assert np.linalg.norm(d["positions"][f, 0] - heads[f]["HumanoidRoot"]) < 1e-5
        assert np.linalg.norm(d["positions"][f, TRC_JOINTS.index("l_wrist")] - heads[f]["l_wrist"]) < 1e-5


def test_export_refuses_a_non_mocap_armature(tmp_path):
    from markerless_mocap.blender import anim_export as ax
    from markerless_mocap.core.errors import MocapInputError
    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = bpy.data.armatures.new("x")
    o = bpy.data.objects.new("x", arm)
    bpy.context.scene.collection.objects.link(o)
    with pytest.raises(MocapInputError, match="not a tracked"):
        ax.export_trc(o, tmp_path / "a.trc")
    assert not list(tmp_path.iterdir())


def test_joint_confidence_is_keyed_on_the_bones_it_drives():
    """blender.armature.key_poses(confidence=...): one ``mocap_confidence`` curve per TRC
    joint on the bone rotating at it, one key per frame with the values given (a frame
    without a value, NaN, gets no key), bulk-written in the bone's group."""
    from markerless_mocap.blender import anim_export as ax
    from markerless_mocap.blender import armature as barm
    from markerless_mocap.core import body as bd
    from markerless_mocap.core.joints import TRC_JOINTS
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    obj = barm.build_armature(scene, SKEL, bd.make_body(SKEL, 17))
    rng = np.random.default_rng(7)
    conf = rng.uniform(0, 1, (F, len(TRC_JOINTS)))
    conf[3, TRC_JOINTS.index("r_wrist")] = np.nan
    frames = np.arange(START, START + F)
    act = barm.key_poses(obj, SKEL, list(range(F)), _poses(rng), residuals=np.ones(F), scene_frames=frames,
                         confidence=conf)
    table = ax.fcurve_table(act, obj)
    bones = {}
    for j, name in enumerate(TRC_JOINTS):
        fc = table[(ax.confidence_path(name), 0)]
        bones[name] = fc.data_path.split('"')[1]
        keys = np.array([k.co for k in fc.keyframe_points])
        want = np.isfinite(conf[:, j])
        assert keys[:, 0].tolist() == frames[want].astype(float).tolist(), name
        np.testing.assert_allclose(keys[:, 1], conf[want, j], atol=1e-6)
        assert fc.group.name == bones[name]
        scene.frame_set(int(frames[0]))
        assert obj.pose.bones[bones[name]][ax.CONFIDENCE_PROP] == pytest.approx(conf[0, j], abs=1e-6)
    assert bones["l_elbow"] == "l_elbow" and bones["r_knee"] == "r_knee" and bones["sacroiliac"] == "HumanoidRoot"
    assert len(set(bones.values())) == len(TRC_JOINTS)


# --------------------------------------------------------------- File > Export (the operator)
@pytest.fixture()
def body_scene(scene):
    """The add-on registered, a tracked armature keyed, the exporters it relies on enabled."""
    import addon_utils
    from markerless_mocap.blender import anim_export as ax
    from markerless_mocap.blender import armature as barm
    from markerless_mocap.core import body as bd
    addon_utils.enable("io_anim_bvh", default_set=True)
    addon_utils.enable("io_scene_fbx", default_set=True)
    scene.render.fps = 25
    obj = barm.build_armature(scene, SKEL, bd.make_body(SKEL, 17))
    ax.key_body(obj, SKEL, _poses(np.random.default_rng(4)), np.arange(START, START + F))
    scene.mocap.body_object = obj
    return scene, obj


def test_export_path_follows_the_format():
    from types import SimpleNamespace

    from markerless_mocap.operators import export_anim as ea
    op = ea.MOCAP_OT_export_motion
    for path, fmt, want in (("/x/take.bvh", "FBX", "/x/take.fbx"), ("/x/take.fbx", "TRC", "/x/take.trc"),
                            ("/x/TAKE.FBX", "BVH_ARMATURE", "/x/TAKE.bvh"), ("/x/take", "BVH_HANIM", "/x/take.bvh"),
                            ("/x/take.v2", "TRC", "/x/take.v2.trc"), ("/x/", "FBX", "/x/")):
        ns = SimpleNamespace(filepath=path, format=fmt)
        assert op.check(ns, None) == (want != path) and ns.filepath == want, (path, fmt, ns.filepath)
        assert op.check(ns, None) is False                       # stable once right
    assert op.filename_ext.fget(SimpleNamespace(format="TRC")) == ".trc"   # what ExportHelper.invoke reads


def test_export_operator_writes_every_format(body_scene, tmp_path):
    from markerless_mocap.core.trc import read_trc
    scene, obj = body_scene
    rna = bpy.ops.mocap.export_motion.get_rna_type()
    assert rna.properties["filepath"].is_skip_save                 # an exported path is not remembered
    assert "cli.py" not in rna.description
    asked = tmp_path / "take.bvh"                                  # the name the browser started with
    for fmt, name in (("BVH_HANIM", "take.bvh"), ("FBX", "take.fbx"), ("TRC", "take.trc")):
        assert bpy.ops.mocap.export_motion(filepath=str(asked), format=fmt) == {'FINISHED'}, fmt
        assert (tmp_path / name).stat().st_size > 100, fmt
    assert sorted(p.name for p in tmp_path.iterdir()) == ["take.bvh", "take.fbx", "take.trc"]
    assert read_trc(tmp_path / "take.trc")["frames"][0] == START
    # an existing file is replaced only when asked
    before = asked.read_bytes()
    with pytest.raises(RuntimeError, match="exists: tick Overwrite"):
        bpy.ops.mocap.export_motion(filepath=str(asked), format="BVH_ARMATURE")
    assert asked.read_bytes() == before
    assert bpy.ops.mocap.export_motion(filepath=str(asked), format="BVH_ARMATURE", overwrite=True) == {'FINISHED'}
    assert "JOINT l_shoulder_twist" in asked.read_text()
    assert not [p for p in tmp_path.iterdir() if ".part" in p.name]


def test_file_export_menu_entry_comes_and_goes(addon, body_scene):
    def entries():
        seen = []
        layout = type("L", (), {"operator": lambda self, idname, text="": seen.append((idname, text))})()
        for draw in getattr(bpy.types.TOPBAR_MT_file_export.draw, "_draw_funcs", []):
            if draw is addon._menu_export:
                draw(type("M", (), {"layout": layout})(), bpy.context)
        return seen
    assert ("mocap.export_motion", "Mocap Motion (.bvh/.fbx/.trc)") in entries()
    assert bpy.ops.mocap.export_motion.poll()
    addon.unregister()
    try:
        assert entries() == [] and not hasattr(bpy.types, "MOCAP_OT_export_motion")
    finally:
        addon.register()
    assert ("mocap.export_motion", "Mocap Motion (.bvh/.fbx/.trc)") in entries()
