"""Batch: list a manifest's takes and their status, track them in the background, bring a
finished one into the scene (``blender.batch`` does the work).

``mocap.batch_load`` reads the manifest of the Batch section, ``mocap.batch_start`` starts
the batch process (one tracker process per take, Dask), ``mocap.batch_stop`` stops it, and
``mocap.batch_import`` appends a done take's armature and cameras from its take.blend.
"""
import bpy
from bpy.props import StringProperty

from ..blender import batch as bb
from ..core.errors import MocapInputError


class MOCAP_OT_batch_load(bpy.types.Operator):
    """Read the batch manifest and list its takes, each done or not from its outputs' fingerprint
    (the same inputs and settings)"""

    bl_idname = "mocap.batch_load"
    bl_label = "Load Manifest"

    @classmethod
    def poll(cls, context):
        if not context.scene.mocap.batch_manifest:
            cls.poll_message_set("Choose a manifest first")
            return False
        return True

    def execute(self, context):
        try:
            rows = bb.load(context.scene.mocap.batch_manifest)
        except MocapInputError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        done = sum(1 for _t, status, _x in rows if status == "done")
        self.report({'INFO'}, f"{len(rows)} takes, {done} done")
        return {'FINISHED'}


class MOCAP_OT_batch_start(bpy.types.Operator):
    """Track the manifest's takes in the background (a process of its own, one tracker per take);
    takes already done with the same inputs and settings are skipped"""

    bl_idname = "mocap.batch_start"
    bl_label = "Start Batch"

    @classmethod
    def poll(cls, context):
        if bb.running():
            cls.poll_message_set("A batch is running")
            return False
        if not context.scene.mocap.batch_manifest:
            cls.poll_message_set("Choose a manifest first")
            return False
        return True

    def execute(self, context):
        m = context.scene.mocap
        try:
            proc = bb.start(m.batch_manifest, m.batch_python, m.batch_workers)
        except MocapInputError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        self.report({'INFO'}, f"Batch started (process {proc.pid}); log: {bb.log_file()}")
        return {'FINISHED'}


class MOCAP_OT_batch_stop(bpy.types.Operator):
    """Stop the running batch: the takes being tracked stay not done (their outputs untouched)"""

    bl_idname = "mocap.batch_stop"
    bl_label = "Stop Batch"

    @classmethod
    def poll(cls, context):
        if not bb.running():
            cls.poll_message_set("No batch is running")
            return False
        return True

    def execute(self, context):
        bb.stop()
        self.report({'INFO'}, "Batch stopped")
        return {'FINISHED'}


class MOCAP_OT_batch_import(bpy.types.Operator):
    """Bring a finished take into this scene: its armature and cameras from its take.blend, in a
    collection of the take's name (or its BVH)"""

    bl_idname = "mocap.batch_import"
    bl_label = "Import Take"
    bl_options = {'REGISTER', 'UNDO'}

    take: StringProperty(name="Take", description="Name of the take in the loaded manifest")

    def execute(self, context):
        try:
            take, status = bb.find_take(self.take)
            if status != "done":
                raise MocapInputError(f"take {take.name} is not done ({status})")
            objs = bb.import_take(context.scene, take)
        except MocapInputError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        self.report({'INFO'}, f"Imported take {take.name}: {len(objs)} objects")
        return {'FINISHED'}


CLASSES = (
    MOCAP_OT_batch_load,
    MOCAP_OT_batch_start,
    MOCAP_OT_batch_stop,
    MOCAP_OT_batch_import,
)
