"""Mocap > Clean / Retarget / Export > Take Actions: the body's actions and the last clean report.  Draw only.

A child of ``MOCAP_PT_output`` (panels/main.py), whose buttons run the operators; this
panel shows which action the body plays (raw or cleaned), the actions kept, and the joint-limit
report stored on a cleaned action by ``blender.clean``.
"""
import bpy

from ..blender import anim_export as ax


class MOCAP_PT_animation(bpy.types.Panel):
    bl_idname = "MOCAP_PT_animation"
    bl_label = "Take Actions"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Mocap"
    bl_parent_id = "MOCAP_PT_output"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        obj = ax.find_body(context)
        if obj is None:
            layout.label(text="No tracked armature", icon='INFO')
            return
        ad = obj.animation_data
        if ad is None or ad.action is None:
            layout.label(text=f"{obj.name}: no action", icon='INFO')
            return
        act = ad.action
        layout.template_ID(ad, "action")
        fr = ax.action_frames(act)
        layout.label(text=f"Frames {fr[0]}-{fr[-1]} at {ax.scene_fps(context.scene):g} fps")
        src = act.get("mocap_clean_source")
        if src:
            layout.label(text=f"Cleaned from {src}", icon='BRUSH_DATA')
            layout.label(text=f"Flips repaired: {act.get('mocap_flips_repaired', 0)}")
            row = layout.row()
            row.alert = bool(act.get("mocap_limit_violations_raw", 0))
            row.label(text=f"Limit violations: raw {act.get('mocap_limit_violations_raw', 0)}, "
                           f"cleaned {act.get('mocap_limit_violations', 0)}", icon='ERROR' if row.alert else 'CHECKMARK')
            text = act.get("mocap_limit_report", "")
            col = layout.column(align=True)
            for part in str(text).split("; ")[:6]:
                col.label(text=part)
        else:
            layout.label(text="Raw track (not cleaned)", icon='ACTION')


CLASSES = (MOCAP_PT_animation,)
