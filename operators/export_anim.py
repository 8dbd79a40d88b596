"""Mocap > Export Motion: BVH (H-Anim or the armature's own hierarchy), FBX (Unity / Unreal), TRC."""
import os

import bpy
from bpy.props import EnumProperty, FloatProperty, StringProperty

from ..blender import anim_export as ax
from ..core.errors import MocapInputError

FORMATS = (("BVH_HANIM", "BVH (H-Anim)", "Rest = all angles zero, joint frames aligned with the world", ".bvh"),
           ("BVH_ARMATURE", "BVH (armature)", "The armature's own hierarchy, Blender's BVH exporter", ".bvh"),
           ("FBX", "FBX", "For game engines (axis / unit preset)", ".fbx"),
           ("TRC", "TRC", "Joint centres for OpenSim / Pose2Sim", ".trc"))
EXT = {f[0]: f[3] for f in FORMATS}


class MOCAP_OT_export_motion(bpy.types.Operator):
    """Export the tracked motion (BVH, FBX or TRC); frame rate and range kept"""

    bl_idname = "mocap.export_motion"
    bl_label = "Export Motion"
    bl_options = {'REGISTER'}

    filepath: StringProperty(subtype='FILE_PATH')
    format: EnumProperty(name="Format", items=[f[:3] for f in FORMATS], default="BVH_HANIM")
    preset: EnumProperty(name="FBX Preset", items=(("unity", "Unity", ""), ("unreal", "Unreal", "")), default="unity")
    bvh_scale: FloatProperty(name="BVH Scale", default=100.0, min=1e-6, description="100 writes centimetres")

    @classmethod
    def poll(cls, context):
        obj = ax.find_body(context)
        if obj is None or obj.animation_data is None or obj.animation_data.action is None:
            cls.poll_message_set("Track the take first")
            return False
        return True

    def invoke(self, context, event):
        if not self.filepath:
            base = os.path.splitext(bpy.data.filepath)[0] if bpy.data.filepath else "take"
            self.filepath = base + EXT[self.format]
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    def execute(self, context):
        obj = ax.find_body(context)
        path = bpy.path.abspath(self.filepath)
        if not path.lower().endswith(EXT[self.format]):
            path += EXT[self.format]
        try:
            if self.format == "BVH_HANIM":
                ax.export_bvh_hanim(obj, path, scale=self.bvh_scale)
            elif self.format == "BVH_ARMATURE":
                ax.export_bvh_armature(obj, path, global_scale=self.bvh_scale)
            elif self.format == "FBX":
                ax.export_fbx_motion(obj, path, self.preset)
            else:
                ax.export_trc(obj, path)
        except MocapInputError as ex:
            self.report({'ERROR'}, str(ex))
            return {'CANCELLED'}
        except OSError as ex:
            self.report({'ERROR'}, f"cannot write {path!r}: {ex}")
            return {'CANCELLED'}
        self.report({'INFO'}, f"Exported {obj.name} to {path}")
        return {'FINISHED'}


CLASSES = (MOCAP_OT_export_motion,)
