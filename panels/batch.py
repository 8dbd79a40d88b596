"""3D View > Sidebar > Mocap > Batch: a manifest's takes and their status, the batch's
Start / Stop, and Import for a finished take.  Draw only (``blender.batch`` holds the rows
the Load operator read and the running batch refreshes)."""
import bpy

from ..blender import batch as bb

OP_LOAD = "mocap.batch_load"
OP_START = "mocap.batch_start"
OP_STOP = "mocap.batch_stop"
OP_IMPORT = "mocap.batch_import"

STATUS_ICONS = {"done": 'CHECKMARK', "not done": 'DOT', "changed": 'FILE_REFRESH', "missing input": 'ERROR'}


class MOCAP_PT_batch(bpy.types.Panel):
    bl_idname = "MOCAP_PT_batch"
    bl_label = "Batch"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Mocap"
    bl_parent_id = "MOCAP_PT_main"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        m = getattr(context.scene, "mocap", None)
        if m is None:
            return
        layout.prop(m, "batch_manifest")
        row = layout.row(align=True)
        row.operator(OP_LOAD, text="Load", icon='FILE_REFRESH')
        if bb.running():
            row.operator(OP_STOP, text="Stop", icon='CANCEL')
        else:
            row.operator(OP_START, text="Start", icon='PLAY')
        if bb.load_error():
            err = layout.row()
            err.alert = True
            err.label(text=bb.load_error(), icon='ERROR')
        state = bb.state_text()
        if state:
            layout.label(text=state, icon='SORTTIME' if bb.running() else 'INFO')
        rows = bb.rows()
        if rows:
            col = layout.column(align=True)
            for take, status, text in rows:
                r = col.row(align=True)
                r.label(text=f"{take.name}: {status}", icon=STATUS_ICONS.get(status, 'DOT'))
                if status == "done":
                    r.operator(OP_IMPORT, text="", icon='IMPORT').take = take.name
        sub = layout.column(align=True)
        sub.prop(m, "batch_python")
        sub.prop(m, "batch_workers")


CLASSES = (
    MOCAP_PT_batch,
)
