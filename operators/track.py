"""Track: fit the body to every frame of the take (``mocap.track``, ``mocap.track_cancel``).

Thin: ``blender.track_job.make_job`` reads the take, the body and the initialised pose on
the main thread, the job's worker thread tracks (numpy / OpenCV only), this modal operator
drains its queue on a timer (progress bar, ``scene.mocap.tracked_frames`` /
``last_residual`` for the panel, frames per second in the status bar); ESC / right click or
``mocap.track_cancel`` stop the worker between frames, and on finish or cancel
``blender.track_job.finish_job`` keys every frame tracked so far in a new action.  Under
``bpy.app.background`` (no timers / modal handlers) ``execute`` runs the same job blocking.
"""
import time

import bpy
import numpy as np
from bpy.props import BoolProperty, IntProperty

from ..blender.take_inputs import track_ready
from ..blender.track_job import (RESIDUAL_CAP_PX, _ACTIVE, active_job, finish_job, make_job,
                                 progress_text)
from ..core.errors import MocapInputError

TIMER_STEP_S = 0.1


class MOCAP_OT_track(bpy.types.Operator):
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

    _timer = None
    _job = None

    @classmethod
    def poll(cls, context):
        if active_job() is not None:
            cls.poll_message_set("Tracking is already running")
            return False
        ok, why = track_ready(context.scene)
        if not ok:
            cls.poll_message_set(why)
        return ok

    def _make(self, context):
        a, b = (self.frame_start, self.frame_end) if self.use_custom_range else (None, None)
        return make_job(context.scene, a, b)

    def _finish(self, context, job):
        scene = context.scene
        act = finish_job(scene, job)
        if job.error is not None:
            self.report({'ERROR'}, f"Tracking failed after {len(job.frames)} frame(s): {job.error[0]}")
        n = len(job.frames)
        msg = "{} {} of {} frames".format("Stopped after" if job.cancelled else "Tracked", n, job.total)
        if act is not None:
            msg += f", keyed in action {act.name!r}, last residual {scene.mocap.last_residual:.2f} px"
        for w in job.warnings:
            self.report({'WARNING'}, w)
        if job.lost:
            self.report({'WARNING'}, f"{msg}; lost frames: {scene.mocap.lost_frames}")
        else:
            self.report({'INFO'}, msg)
        return act

    def execute(self, context):
        try:
            job = self._make(context)
        except MocapInputError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        if bpy.app.background or context.window is None:
            job.run()                     # blocking: no timers / modal handlers under -b
            job.drain()
            act = self._finish(context, job)
            return {'FINISHED'} if act is not None else {'CANCELLED'}
        self._job = job
        _ACTIVE["job"] = job
        wm = context.window_manager
        wm.progress_begin(0, max(1, job.total))
        context.scene.mocap.tracked_frames = 0
        context.scene.mocap.last_residual = -1.0
        job.start()
        self._timer = wm.event_timer_add(TIMER_STEP_S, window=context.window)
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def invoke(self, context, event):
        return self.execute(context)

    def _cleanup(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        _ACTIVE["job"] = None
        if context.workspace is not None:
            context.workspace.status_text_set(None)

    def modal(self, context, event):
        job = self._job
        if event.type in {'ESC', 'RIGHTMOUSE'} and event.value == 'PRESS':
            job.cancel()
            self.report({'INFO'}, "Stopping the tracker after the current frame...")
            return {'RUNNING_MODAL'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        if job.drain():
            m = context.scene.mocap
            m.tracked_frames = len(job.frames)
            r = job.residuals[-1]
            m.last_residual = float(r) if np.isfinite(r) else RESIDUAL_CAP_PX
            context.window_manager.progress_update(len(job.frames))
            if context.workspace is not None:
                context.workspace.status_text_set(
                    progress_text(len(job.frames), job.total, time.perf_counter() - job.started, m.last_residual))
            for area in context.screen.areas if context.screen else ():
                area.tag_redraw()
        if not job.done:
            return {'RUNNING_MODAL'}
        if job.thread is not None:
            job.thread.join()
        self._cleanup(context)
        act = self._finish(context, job)
        return {'FINISHED'} if act is not None else {'CANCELLED'}

    def cancel(self, context):
        # Blender ends the modal operator (e.g. file load): stop the worker, keep nothing.
        if self._job is not None:
            self._job.cancel()
            if self._job.thread is not None:
                self._job.thread.join()
        self._cleanup(context)


class MOCAP_OT_track_cancel(bpy.types.Operator):
    """Stop the running tracker after the current frame (the frames tracked so far are kept)"""

    bl_idname = "mocap.track_cancel"
    bl_label = "Stop Tracking"

    @classmethod
    def poll(cls, context):
        if active_job() is None:
            cls.poll_message_set("Tracking is not running")
            return False
        return True

    def execute(self, context):
        active_job().cancel()
        return {'FINISHED'}


CLASSES = (
    MOCAP_OT_track,
    MOCAP_OT_track_cancel,
)
