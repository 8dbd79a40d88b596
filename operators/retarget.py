"""Mocap > Retarget: bake the tracked motion onto another armature through a bone map (blender.retarget)."""
import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, StringProperty

from ..blender import anim_export as ax
from ..blender import retarget as rt
from ..core.errors import MocapInputError

MAP_ITEMS = (("auto", "Automatic", "Match bones by name (case, separators, sides, synonyms)"),
             ("rigify", "Rigify", "DEF- / ORG- bones of a Rigify human"),
             ("mixamo", "Mixamo", "mixamorig: bones"),
             ("hanim", "H-Anim BVH", "The project's BVH skeleton (imported)"))


class MOCAP_OT_retarget(bpy.types.Operator):
    """Retarget the tracked motion onto another armature (world-space rotation transfer), baked into a new action"""

    bl_idname = "mocap.retarget"
    bl_label = "Retarget Motion"
    bl_options = {'REGISTER', 'UNDO'}

    target: StringProperty(name="Target Armature", description="Armature to receive the motion")
    bone_map: EnumProperty(name="Bone Map", items=MAP_ITEMS, default="auto")
    scale: FloatProperty(name="Scale", default=1.0, min=0.01, description="Multiplies the leg-length ratio for root motion")
    root_motion: BoolProperty(name="Root Motion", default=True)

    @classmethod
    def poll(cls, context):
        if ax.find_body(context) is None:
            cls.poll_message_set("No tracked mocap armature")
            return False
        return True

    def invoke(self, context, event):
        body = ax.find_body(context)
        act = context.active_object
        if not self.target and act is not None and act.type == 'ARMATURE' and act != body:
            self.target = act.name
        return context.window_manager.invoke_props_dialog(self)

    def draw(self, context):
        layout = self.layout
        layout.prop_search(self, "target", context.scene, "objects")
        layout.prop(self, "bone_map")
        layout.prop(self, "scale")
        layout.prop(self, "root_motion")

    def execute(self, context):
        body = ax.find_body(context)
        tgt = context.scene.objects.get(self.target)
        if tgt is None or tgt.type != 'ARMATURE' or tgt == body:
            self.report({'ERROR'}, f"choose a target armature other than {body.name!r} (got {self.target!r})")
            return {'CANCELLED'}
        try:
            act, info = rt.retarget(context.scene, body, tgt, kind=self.bone_map, scale=self.scale,
                                    root_motion=self.root_motion)
        except MocapInputError as ex:
            self.report({'ERROR'}, str(ex))
            return {'CANCELLED'}
        self.report({'INFO'}, f"{len(info['map'])} bones, {info['frames']} frames -> action {act.name!r} on {tgt.name!r}")
        return {'FINISHED'}


CLASSES = (MOCAP_OT_retarget,)
