"""Apply Refined Rig: turn the rig's camera objects as the last Track's rig check refined
them (``mocap.apply_refined_rig``).

Thin: ``blender.rig_check.apply_refined_rig``.  Track tracks with the refined cameras but
never moves the camera objects (the calibration is the artist's); this is the explicit,
undoable step that does, when the artist wants the scene's cameras (their views, an
exported rig) to be the refined ones.  Refused when a camera was moved since the check.
"""
import bpy

from ..blender import rig_check
from ..blender.jobs import poll_job_free
from ..core.errors import MocapInputError


class MOCAP_OT_apply_refined_rig(bpy.types.Operator):
    """Turn the rig's camera objects about their centres as the last Track's rig check refined
    them (undoable)"""

    bl_idname = "mocap.apply_refined_rig"
    bl_label = "Apply Refined Rig"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        if not poll_job_free(cls, context):
            return False
        rec = rig_check.load(context.scene)
        if not rig_check.can_apply(rec):
            cls.poll_message_set("Applied already" if rec and rec.get("applied")
                                 else "No refined rig: Track with Refine Rig Auto or On")
            return False
        return True

    def execute(self, context):
        try:
            turned = rig_check.apply_refined_rig(context.scene)
        except MocapInputError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        self.report({'INFO'}, "Turned the rig's cameras about their centres: "
                    + ", ".join(f"{n} {d:.2f} deg" for n, d in turned))
        return {'FINISHED'}


CLASSES = (
    MOCAP_OT_apply_refined_rig,
)
