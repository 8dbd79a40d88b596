"""Export the tracked armature with Blender's own FBX exporter (bpy side).

Axis presets: Blender's FBX exporter writes Y-up, -Z forward by default, which is
what Unity expects; Unreal imports FBX with its own axis conversion from the same
file, so the same settings serve both (``"unity"`` / ``"unreal"`` differ only in the
unit scale option: Unreal works in centimetres).
"""
import os

import bpy

from ..core.fileio import atomic_path

PRESETS = {
    "unity": dict(axis_forward="-Z", axis_up="Y", apply_scale_options="FBX_SCALE_UNITS"),
    "unreal": dict(axis_forward="-Z", axis_up="Y", apply_scale_options="FBX_SCALE_ALL", global_scale=1.0),
    "blender": dict(axis_forward="Y", axis_up="Z", apply_scale_options="FBX_SCALE_NONE"),
}


def export_fbx(path, obj, preset="unity"):
    """Write ``obj`` (an armature with its action) to ``path`` as FBX, atomically."""
    if preset not in PRESETS:
        raise ValueError(f"FBX preset must be one of {', '.join(PRESETS)}")
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    path = os.path.abspath(path)
    with atomic_path(path) as tmp:
        res = bpy.ops.export_scene.fbx(
            filepath=tmp, use_selection=True, object_types={"ARMATURE"}, add_leaf_bones=False,
            bake_anim=True, bake_anim_use_all_actions=False, bake_anim_use_nla_strips=False,
            bake_anim_simplify_factor=0.0, primary_bone_axis="Y", secondary_bone_axis="X",
            **PRESETS[preset])
        if "FINISHED" not in res:
            raise RuntimeError(f"FBX export of {obj.name} to {path} failed")
    return path


def find_body(scene):
    """The tracked cone-model armature of ``scene`` (the one flagged ``mocap_body``), or None."""
    for o in scene.objects:
        if o.type == "ARMATURE" and o.get("mocap_body"):
            return o
    return None
