"""Track: fit the body to every frame of the take (``mocap.track``).

Thin: ``blender.track_job.make_job`` reads the take, the body and the initialised pose on
the main thread; the job (``blender.jobs``) tracks in a worker thread (numpy / OpenCV
only) while this modal operator shows its progress (``scene.mocap.tracked_frames`` /
``last_residual`` for the panel, frames per second and time left in the status bar).  ESC,
right click or the panel's Stop button (``mocap.stop_job``) stop the tracker between
frames; on finish or stop ``blender.track_job.finish_job`` keys every frame tracked so far
in a new action.  Under ``bpy.app.background`` the same job runs blocking.  The rig check
before the first frame (the panel's Refine Rig) is reported: a refined rig was tracked
with, the camera objects are unchanged (``mocap.apply_refined_rig`` turns them).
"""
import bpy
from bpy.props import BoolProperty, IntProperty

from ..blender import rig_check
from ..blender.jobs import JobOperator, job_scene, poll_job_free
from ..blender.take_inputs import track_ready
from ..blender.track_job import finish_job, make_job
from ..core.errors import MocapInputError


class MOCAP_OT_track(JobOperator, bpy.types.Operator):
    """Track the body through the frame range (ESC or right click to stop; the frames
    tracked so far are kept), keying a new action"""

    bl_idname = "mocap.track"
    bl_label = "Track"
    bl_options = {'REGISTER', 'UNDO'}

    use_custom_range: BoolProperty(name="Custom Range", default=False,
                                   description="Track frame_start..frame_end instead of the "
                                               "footage / scene range")
    frame_start: IntProperty(name="Start", default=1)
    frame_end: IntProperty(name="End", default=1)

    job_cancel_events = frozenset({'ESC', 'RIGHTMOUSE'})

    @classmethod
    def poll(cls, context):
        return poll_job_free(cls, context, track_ready)

    def execute(self, context):
        a, b = (self.frame_start, self.frame_end) if self.use_custom_range else (None, None)
        try:
            job = make_job(context.scene, a, b)
        except MocapInputError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        context.scene.mocap.tracked_frames = 0
        context.scene.mocap.last_residual = -1.0
        return self.run_job(context, job)

    def invoke(self, context, event):
        return self.execute(context)

    def job_update(self, context, job):
        scene = job_scene(job, context)
        if scene is not None and job.frames:
            scene.mocap.tracked_frames = len(job.frames)
            scene.mocap.last_residual = job.last_residual

    def job_done(self, context, job):
        scene = job_scene(job, context)
        if scene is None:
            self.report({'ERROR'}, f"scene {job.scene_name!r} was deleted while it was tracked")
            return {'CANCELLED'}
        act = finish_job(scene, job)
        if job.error is not None:
            self.report({'ERROR'}, f"Tracking failed after {len(job.frames)} frame(s): {job.error[0]}")
        n = len(job.frames)
        msg = "{} {} of {} frames".format("Stopped after" if job.cancelled else "Tracked", n, job.total)
        if act is not None:
            msg += f", keyed in action {act.name!r}, last residual {scene.mocap.last_residual:.2f} px"
        said = rig_check.report_text(rig_check.load(scene)) if job.frames else None
        if said is not None:
            self.report({said[0]}, said[1])
        for w in job.warnings:
            self.report({'WARNING'}, w)
        if job.lost:
            self.report({'WARNING'}, f"{msg}; lost frames: {scene.mocap.lost_frames}")
        else:
            self.report({'INFO'}, msg)
        return {'FINISHED'} if act is not None else {'CANCELLED'}


CLASSES = (
    MOCAP_OT_track,
)
