"""Mocap > Clean Up: clean the tracked armature's action into a new action (blender.clean)."""
import bpy
from bpy.props import BoolProperty, FloatProperty

from ..blender import anim_export as ax
from ..blender import clean as bc
from ..core.errors import MocapInputError


class MOCAP_OT_clean(bpy.types.Operator):
    """Unwrap / repair flips, report joint limits, low-pass, lock feet and reduce keys into a NEW action (the raw one is kept)"""

    bl_idname = "mocap.clean"
    bl_label = "Clean Up Motion"
    bl_options = {'REGISTER', 'UNDO'}

    repair_flips: BoolProperty(name="Repair Flips", default=True)
    unwrap: BoolProperty(name="Unwrap Euler", default=True)
    cutoff_trunk: FloatProperty(name="Trunk Cutoff (Hz)", default=6.0, min=0.0, description="0 = no filtering")
    cutoff_head: FloatProperty(name="Head Cutoff (Hz)", default=6.0, min=0.0)
    cutoff_arms: FloatProperty(name="Arms Cutoff (Hz)", default=6.0, min=0.0)
    cutoff_legs: FloatProperty(name="Legs Cutoff (Hz)", default=6.0, min=0.0)
    lock_feet: BoolProperty(name="Lock Feet", default=False, description="Remove foot sliding while a foot is planted")
    contact_height: FloatProperty(name="Contact Height", default=0.05, min=0.0, unit='LENGTH')
    contact_speed: FloatProperty(name="Contact Speed (m/s)", default=0.4, min=0.0)
    reduce_keys: BoolProperty(name="Reduce Keys", default=True)
    tolerance_deg: FloatProperty(name="Tolerance (deg)", default=0.5, min=0.0)
    tolerance_mm: FloatProperty(name="Tolerance (mm)", default=1.0, min=0.0)

    @classmethod
    def poll(cls, context):
        obj = ax.find_body(context)
        if obj is None:
            cls.poll_message_set("No tracked mocap armature")
            return False
        if obj.animation_data is None or obj.animation_data.action is None:
            cls.poll_message_set("Track the take first")
            return False
        return True

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        obj = ax.find_body(context)
        opts = bc.CleanOptions(**{k: getattr(self, k) for k in (
            "repair_flips", "unwrap", "cutoff_trunk", "cutoff_head", "cutoff_arms", "cutoff_legs", "lock_feet",
            "contact_height", "contact_speed", "reduce_keys", "tolerance_deg", "tolerance_mm")})
        try:
            rep = bc.clean_action(obj, opts)
        except MocapInputError as ex:
            self.report({'ERROR'}, str(ex))
            return {'CANCELLED'}
        self.report({'WARNING'} if rep.violations else {'INFO'}, rep.text())
        return {'FINISHED'}


CLASSES = (MOCAP_OT_clean,)
