"""Stop: cancel the running long job (``mocap.stop_job``), the panel's Stop button.

Track, Initialise, Automatic Start and Rehearse run as jobs (``blender.jobs``); this asks
the running one to stop at its next step boundary (the modal operator then ends it: Track
keys the frames tracked so far, the others change nothing).  ESC does the same.
"""
import bpy

from ..blender.jobs import active_job


class MOCAP_OT_stop_job(bpy.types.Operator):
    """Stop the running mocap job after its current step (Track keeps the frames tracked so far;
    Initialise, Automatic Start and Rehearse change nothing)"""

    bl_idname = "mocap.stop_job"
    bl_label = "Stop"

    @classmethod
    def poll(cls, context):
        if active_job() is None:
            cls.poll_message_set("No mocap job is running")
            return False
        return True

    def execute(self, context):
        job = active_job()
        job.cancel()
        self.report({'INFO'}, f"Stopping {job.label.lower()} after the current step...")
        return {'FINISHED'}


CLASSES = (
    MOCAP_OT_stop_job,
)
