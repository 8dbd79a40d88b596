"""mocap.save_body_model / mocap.load_body_model / mocap.mark_body_asset: the actor's sized
model written to a file and read back into a new armature, and reused as a Blender asset
from another .blend; Track keeps the cones of such a body."""
import json
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from test_operators_body import take, take_scene  # noqa: E402,F401  (fixtures)


def _edited_body(scene):
    """A generic body whose cones the artist edited (thighs wider, forearms thinner)."""
    from markerless_mocap.blender import armature, body_io
    assert bpy.ops.mocap.build_body(proportions='HEIGHT', height=1.68) == {'FINISHED'}
    obj = scene.mocap.body_object
    skel, body, _ = body_io.read_model(obj)
    for n, f in (("l_thigh", 1.2), ("r_thigh", 1.2), ("l_forearm", 0.8)):
        i = body.index(n)
        body.a[i] *= f
        body.b[i] *= f
    armature.store_body(obj, body)
    return obj, skel, body


def _same_model(obj, skel, body):
    from markerless_mocap.blender import body_io
    s2, b2, _ = body_io.read_model(obj)
    assert s2.lengths == pytest.approx(skel.lengths, abs=1e-9)
    assert b2.names == body.names
    for k in ("a", "b", "k", "h", "offset"):
        np.testing.assert_allclose(getattr(b2, k), getattr(body, k), atol=1e-9, err_msg=k)


def test_poll_says_why(scene):
    assert not bpy.ops.mocap.save_body_model.poll()
    assert not bpy.ops.mocap.mark_body_asset.poll()
    assert bpy.ops.mocap.load_body_model.poll()


def test_save_and_load_round_trip(scene, tmp_path):
    from markerless_mocap.blender import body_io
    from markerless_mocap.core.sizing import load_body_model
    mine, skel, body = _edited_body(scene)
    path = tmp_path / "actor.json"
    assert bpy.ops.mocap.save_body_model(filepath=str(path)) == {'FINISHED'}
    s2, b2 = load_body_model(str(path))                      # the file the CLI reads
    assert s2.lengths == pytest.approx(skel.lengths) and np.allclose(b2.a, body.a)
    # an existing file is only replaced when asked
    before = path.read_bytes()
    with pytest.raises(RuntimeError, match="exists: tick Overwrite"):
        bpy.ops.mocap.save_body_model(filepath=str(path))
    assert path.read_bytes() == before
    assert bpy.ops.mocap.save_body_model(filepath=str(path), overwrite=True) == {'FINISHED'}
    # loading builds a new armature; the artist's body is kept
    n_obj = len(bpy.data.objects)
    assert bpy.ops.mocap.load_body_model(filepath=str(path)) == {'FINISHED'}
    obj = scene.mocap.body_object
    assert obj is not mine and mine.name in bpy.data.objects and len(bpy.data.objects) > n_obj
    assert obj.name.startswith("actor")
    _same_model(obj, skel, body)
    assert obj.get(body_io.KEEP_SIZES) and not scene.mocap.initialised
    assert len([c for c in obj.children if "mocap_cone" in c]) == len(body)


def test_a_wrong_file_changes_nothing(scene, tmp_path):
    bad = tmp_path / "report.json"
    bad.write_text(json.dumps({"frames": 3}))
    n_obj = len(bpy.data.objects)
    with pytest.raises(RuntimeError, match="report.json is not a body model file"):
        bpy.ops.mocap.load_body_model(filepath=str(bad))
    with pytest.raises(RuntimeError, match="nope.json"):
        bpy.ops.mocap.load_body_model(filepath=str(tmp_path / "nope.json"))
    assert len(bpy.data.objects) == n_obj and scene.mocap.body_object is None


def test_body_asset_reused_in_another_file(scene, tmp_path):
    from markerless_mocap.blender import body_io
    from markerless_mocap.operators.body_model import ASSET_TAG
    obj, skel, body = _edited_body(scene)
    assert bpy.ops.mocap.mark_body_asset() == {'FINISHED'}
    assert obj.asset_data is not None and ASSET_TAG in obj.asset_data.tags
    from markerless_mocap.core.body import stature
    assert f"{stature(skel):.2f} m, 17 cones" in obj.asset_data.description
    lib = tmp_path / "actors.blend"
    name = obj.name
    bpy.ops.wm.save_as_mainfile(filepath=str(lib), copy=True)
    # another take's file: the asset is appended from the library, as the Asset Browser does
    bpy.ops.wm.read_homefile(use_empty=True)
    with bpy.data.libraries.load(str(lib), assets_only=True) as (src, dst):
        assert name in src.objects
        dst.objects = [name]
    new = dst.objects[0]
    bpy.context.scene.collection.objects.link(new)
    bpy.context.scene.mocap.body_object = new
    _same_model(new, skel, body)
    assert new.get(body_io.KEEP_SIZES)
    assert body_io.update_cone_meshes(new) == len(body)     # meshes rebuilt from the bones' sizes


def test_track_keeps_the_cones_of_a_kept_body(take_scene, take):
    from markerless_mocap.blender import body_io
    from markerless_mocap.blender import track_job as T
    scene = take_scene
    init = os.path.join(take, "gt", "init_joints.json")
    assert bpy.ops.mocap.build_body(proportions='FILE', filepath=init) == {'FINISHED'}
    scene.frame_set(scene.frame_start)
    assert bpy.ops.mocap.initialise(source='FILE', filepath=init) == {'FINISHED'}
    obj = scene.mocap.body_object
    assert T.make_job(scene).config.size_from_silhouettes          # a new body is sized
    obj[body_io.KEEP_SIZES] = True
    assert not T.make_job(scene).config.size_from_silhouettes      # this actor's model is not


def test_body_panel_draws_the_model_buttons(scene):
    from test_operators_footage import StubLayout
    from markerless_mocap.panels import main as panels
    _edited_body(scene)
    log = []
    ctx = type("Ctx", (), {"scene": scene})()
    for cls in (panels.MOCAP_PT_body, panels.MOCAP_PT_initialise):
        cls.draw(type("P", (), {"layout": StubLayout(log)})(), ctx)
    ops = [t for kind, t in log if kind == "operator"]
    for idname in ("mocap.load_body_model", "mocap.save_body_model", "mocap.mark_body_asset"):
        assert idname in ops
    assert ops.count("mocap.auto_initialise") == 2          # generic, and with this body
    assert ("label", "Cones sized on the first tracked frame") in log
    bpy.ops.mocap.mark_body_asset()
    log.clear()
    panels.MOCAP_PT_body.draw(type("P", (), {"layout": StubLayout(log)})(), ctx)
    assert ("prop", '["mocap_keep_sizes"]') in log
