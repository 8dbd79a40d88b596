"""mocap.bone_map_* and mocap.retarget in background Blender: the target armature's bone map
is a list filled from a map, edited, saved to and loaded from a JSON preset, and Retarget
uses it when it has pairs; the Retarget panel draws it.

Undo: ``bpy.ops.ed.undo`` has no window under background bpy (see test_operators_body.py);
the operators that change the list declare ``{'REGISTER', 'UNDO'}``.
"""
import json

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from test_retarget import MIXAMO_NAMES, SKEL, _bone_list, _build_rig, _motion, _rig_points  # noqa: E402


@pytest.fixture
def rigs(scene):
    from markerless_mocap.blender import anim_export as ax
    from markerless_mocap.blender import armature as barm
    from markerless_mocap.core import body as bd
    rng = np.random.default_rng(3)
    src = barm.build_armature(scene, SKEL, bd.make_body(SKEL, 17))
    ax.key_body(src, SKEL, _motion(8, rng), np.arange(1, 9))
    scene.mocap.body_object = src
    P, ends = _rig_points(0.95, rng)
    tgt = _build_rig(scene, "Hero", _bone_list(P, ends, MIXAMO_NAMES), rng=rng)
    bpy.context.view_layer.objects.active = tgt
    return scene, src, tgt


def _rows(tgt):
    from markerless_mocap.blender import retarget as rt
    return rt.stored_rows(tgt)


def test_list_filled_edited_used_saved_and_loaded(rigs, tmp_path):
    from markerless_mocap.blender import anim_export as ax
    from markerless_mocap.blender import retarget as rt
    scene, src, tgt = rigs
    assert not bpy.ops.mocap.bone_map_fill.poll()           # no target chosen yet
    scene.mocap.retarget_target = tgt
    scene.mocap.retarget_map = "mixamo"
    assert bpy.ops.mocap.bone_map_fill() == {'FINISHED'}
    assert _rows(tgt) == rt.bone_map(src, tgt, "mixamo") and len(_rows(tgt)) == 19
    # edit: drop the left hand, point the head at the neck's child by hand, add a row and fill it
    pairs = tgt.mocap.bone_pairs
    tgt.mocap.bone_pairs_index = [p.source for p in pairs].index("l_wrist")
    assert bpy.ops.mocap.bone_map_remove() == {'FINISHED'}
    assert "l_wrist" not in [p.source for p in pairs] and len(pairs) == 18
    assert bpy.ops.mocap.bone_map_add() == {'FINISHED'}
    new = pairs[tgt.mocap.bone_pairs_index]
    assert (new.source, new.target) == ("", "")
    new.source, new.target = "l_wrist", "mixamorig:LeftHand"
    pairs.remove([p.source for p in pairs].index("skullbase"))
    edited = _rows(tgt)
    assert len(edited) == 18 and ("l_wrist", "mixamorig:LeftHand", "") in edited
    # Retarget uses the list (not the map named on the operator)
    assert bpy.ops.mocap.retarget(target=tgt.name, bone_map="hanim") == {'FINISHED'}
    keyed = {p.split('"')[1] for p, _ in ax.fcurve_table(tgt.animation_data.action, tgt)}
    assert keyed == {t for _, t, _ in edited} and "mixamorig:Head" not in keyed
    # preset round trip
    path = tmp_path / "hero.json"
    assert bpy.ops.mocap.bone_map_save(filepath=str(path)) == {'FINISHED'}
    doc = json.loads(path.read_text())
    assert doc["format"] == "markerless-mocap bone map" and len(doc["pairs"]) == 18
    for op in (bpy.ops.mocap.bone_map_save, bpy.ops.mocap.bone_map_load):   # paths are not remembered
        assert op.get_rna_type().properties["filepath"].is_skip_save
    before = path.read_bytes()
    with pytest.raises(RuntimeError, match="exists: tick Overwrite"):
        bpy.ops.mocap.bone_map_save(filepath=str(path))
    assert path.read_bytes() == before
    assert bpy.ops.mocap.bone_map_clear() == {'FINISHED'} and _rows(tgt) == []
    assert not bpy.ops.mocap.bone_map_save.poll()            # nothing to save
    assert bpy.ops.mocap.bone_map_load(filepath=str(path)) == {'FINISHED'}
    assert _rows(tgt) == edited
    assert not [f for f in tmp_path.iterdir() if ".part" in f.name]


def test_fill_replaces_only_when_confirmed_and_bad_presets_change_nothing(rigs, tmp_path):
    scene, src, tgt = rigs
    scene.mocap.retarget_target = tgt
    scene.mocap.retarget_map = "mixamo"
    assert bpy.ops.mocap.bone_map_fill() == {'FINISHED'}
    tgt.mocap.bone_pairs[0].target = "mixamorig:Spine"       # the artist's edit
    edited = _rows(tgt)
    with pytest.raises(RuntimeError, match="already has 19 pairs"):
        bpy.ops.mocap.bone_map_fill()
    assert _rows(tgt) == edited
    bad = tmp_path / "bad.json"
    bad.write_text('{"pairs": [1, 2]}')
    with pytest.raises(RuntimeError, match="is not a bone map preset"):
        bpy.ops.mocap.bone_map_load(filepath=str(bad))
    bad.write_text("{not json")
    with pytest.raises(RuntimeError, match="not valid JSON"):
        bpy.ops.mocap.bone_map_load(filepath=str(bad))
    assert _rows(tgt) == edited
    assert bpy.ops.mocap.bone_map_fill(replace=True) == {'FINISHED'}
    assert _rows(tgt) != edited and len(_rows(tgt)) == 19


def test_retarget_refuses_a_list_naming_missing_bones(rigs):
    from markerless_mocap.blender import retarget as rt
    scene, src, tgt = rigs
    rt.store_rows(tgt, rt.bone_map(src, tgt, "mixamo") + [("l_hip", "mixamorig:NoSuchBone", "")])
    with pytest.raises(RuntimeError, match="NoSuchBone"):
        bpy.ops.mocap.retarget(target=tgt.name)
    assert tgt.animation_data is None or tgt.animation_data.action is None   # nothing keyed


class _Layout:
    """Records a panel's draw() calls; checks property names exist."""

    def __init__(self, log):
        self.log = log
        self.alert = self.enabled = self.active = True

    def _child(self, *a, **k):
        return _Layout(self.log)

    row = column = box = split = _child

    def label(self, text="", **k):
        self.log.append(("label", text))

    def operator(self, idname, text="", **k):
        assert hasattr(bpy.types, "MOCAP_OT_" + idname.split(".")[1]), idname
        self.log.append(("operator", idname))
        return type("OpProps", (), {})()

    def prop(self, data, name, **k):
        assert name in data.bl_rna.properties, name
        self.log.append(("prop", name))

    def template_list(self, ui, list_id, data, prop, active_data, active_prop, **k):
        assert hasattr(bpy.types, ui) and prop in data.bl_rna.properties and active_prop in data.bl_rna.properties
        self.log.append(("list", prop))

    def separator(self, **k):
        pass


def test_retarget_panel_draws_the_list(rigs):
    from markerless_mocap.panels import retarget as panel
    scene, src, tgt = rigs
    log = []
    ctx = type("Ctx", (), {"scene": scene})()
    panel.MOCAP_PT_retarget.draw(type("P", (), {"layout": _Layout(log)})(), ctx)
    assert ("label", "Choose the armature to receive the motion") in log and ("list", "bone_pairs") not in log
    scene.mocap.retarget_target = tgt
    log.clear()
    panel.MOCAP_PT_retarget.draw(type("P", (), {"layout": _Layout(log)})(), ctx)
    ops = [t for kind, t in log if kind == "operator"]
    assert ("list", "bone_pairs") in log and ("label", "Empty list: Retarget uses the map chosen above") in log
    for idname in ("mocap.bone_map_fill", "mocap.bone_map_add", "mocap.bone_map_remove", "mocap.bone_map_load",
                   "mocap.bone_map_save", "mocap.retarget"):
        assert idname in ops, idname
    bpy.ops.mocap.bone_map_fill()
    log.clear()
    panel.MOCAP_PT_retarget.draw(type("P", (), {"layout": _Layout(log)})(), ctx)
    assert ("label", "Retarget uses these 19 pairs") in log


def test_cli_uses_the_list_saved_on_the_target_or_a_preset(rigs, tmp_path):
    """``cli.py retarget`` without ``--map``: the bone list saved with the target rig; with
    ``--map-preset``: the preset's pairs.  The take has an armature of the same name already,
    so the appended one is renamed (and ``--target-object`` still finds it)."""
    import os
    import subprocess
    import sys

    from markerless_mocap.blender import retarget as rt
    from markerless_mocap.core import retarget_maps as rm
    scene, src, tgt = rigs
    rows = [r for r in rt.bone_map(src, tgt, "mixamo") if r[0] != "skullbase"]
    rt.store_rows(tgt, rows)
    take, rig = tmp_path / "take.blend", tmp_path / "hero.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(take), copy=True)
    bpy.data.libraries.write(str(rig), {tgt}, fake_user=True)
    preset = tmp_path / "map.json"
    rm.write_preset(str(preset), rows[:12])
    cli = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "cli.py")
    for extra, n, used in (([], 18, "Hero.001's bone list"), (["--map-preset", str(preset)], 12, "preset"),
                           (["--map", "mixamo"], 19, "mixamo")):
        out = tmp_path / f"out{n}.blend"
        r = subprocess.run([sys.executable, cli, "retarget", "--blend", str(take), "--target", str(rig),
                            "--target-object", "Hero", "--out", str(out), *extra],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stdout + r.stderr
        assert f"retarget: {n} bones ({used}" in r.stdout, r.stdout
        assert out.exists()
