"""Track: fit the body to every frame of the take, in a worker thread (``mocap.track``).

Main thread / worker split.  :func:`make_job` reads everything it needs from Blender on
the main thread (rig cameras, footage paths and offsets, plates, the body's skeleton and
cones, the initialised pose) into a :class:`TrackJob`; the worker thread only runs numpy /
OpenCV (:func:`track_take`) and puts one item per frame on a ``queue.Queue``.  The modal
operator drains the queue on a timer (progress bar, ``scene.mocap.tracked_frames`` /
``last_residual`` for the panel), ESC / right click or ``mocap.track_cancel`` stop the
worker between frames, and on finish or cancel :func:`finish_job` keys every frame tracked
so far (bulk F-curve writes, ``blender.anim_export.key_body``) in a NEW action (the artist's action is kept), with the
per-frame residual as the animated custom property ``mocap_residual`` and each joint's
confidence (``core.confidence``) as ``mocap_confidence`` on the bone it drives.  Under
``bpy.app.background`` (no timers / modal handlers) ``execute`` runs the same job blocking.

Frames.  Scene frame ``f`` reads footage image ``f - scene.frame_start + offset`` of each
camera (``object.mocap.frame_offset``).  The first tracked frame is fitted hierarchically
from the initialised pose (``Tracker.initialise``), the next ones from the prediction.

Why not ``core.pipeline.track_frames``: it sizes the skeleton and the cones from joint
centres itself and initialises from them; here the body is the armature's (edited cone
sizes, the artist's initialisation), so :func:`track_take` runs the same per-frame loop
(``core.pipeline.track_loop``, same yield contract) from a given skeleton, body and pose,
reading each scene frame through the cameras' frame offsets.
"""
import dataclasses
import os
import queue
import threading
import time
import traceback
from dataclasses import dataclass, field

import bpy
import numpy as np
from bpy.props import BoolProperty, IntProperty

from ..blender import anim_export, armature
from ..blender import body_io
from ..blender import cameras as rig_cameras
from ..blender import footage as bfootage
from ..core import skeleton as sk
from ..core.errors import FootageError, MocapInputError
from ..core.joints import TRC_JOINTS
from ..core.pipeline import (WORK_ACTOR_PX, TakeResult, background_models, learnt_from_take, observe,
                             scaled_sources, take_config, track_loop, with_pixel_scale, working_cameras)
from ..core.tracker import Tracker, TrackerConfig, config_from_switches
from ..core.video import FrameSource, open_plate
from ..blender.rig_io import rig_objects

#: residuals that are not finite (no visible contour sample) are keyed as this (px)
RESIDUAL_CAP_PX = 1000.0
TIMER_STEP_S = 0.1


# ----------------------------------------------------------------------------- inputs

def plate_path(cam_obj, footage_path):
    """Empty-room plate of a camera: the object's custom property ``mocap_plate_path`` when
    set, else the studio layout ``<take>/plates/<same file name>`` next to
    ``<take>/videos/<file>``; None when there is none (background learnt from the footage)."""
    p = cam_obj.get("mocap_plate_path")
    if p:
        p = bpy.path.abspath(str(p))
        if not os.path.exists(p):
            raise FootageError(f"plate {p!r} of camera {bfootage.camera_name(cam_obj)} does not exist")
        return p
    folder = os.path.dirname(footage_path)
    if os.path.basename(folder) == "videos":
        cand = os.path.join(os.path.dirname(folder), "plates", os.path.basename(footage_path))
        if os.path.isfile(cand):
            return cand
    return None


@dataclass
class TakeInputs:
    """What the worker needs from the scene, read on the main thread (no bpy objects)."""
    cameras: list                 #: core.camera.Camera, rig order
    paths: list                   #: absolute footage paths
    offsets: list                 #: frame offsets (footage frame = scene frame - start + offset)
    counts: list                  #: footage frame counts (0: unknown)
    plates: list                  #: plate paths or None
    scene_start: int
    work_actor_px: int = WORK_ACTOR_PX   #: working resolution (core.pipeline.working_rig; 0: full)

    @property
    def work_cameras(self):
        """The cameras at the working resolution (what the features and the fit see)."""
        return working_cameras(self.cameras, self.work_actor_px)[0]

    def video_index(self, ci, scene_frame):
        return int(scene_frame) - self.scene_start + int(self.offsets[ci])

    def valid_frames(self):
        """Scene frames at which every camera has a footage image."""
        lo = max(self.scene_start - o for o in self.offsets)
        hi = min(self.scene_start - o + n - 1 for o, n in zip(self.offsets, self.counts))
        return range(lo, hi + 1)

    def open(self):
        """(sources, plates) FrameSources at the working resolution (frames of larger
        footage resized on reading); the caller closes them."""
        sources, plates = [], []
        try:
            for cam, p in zip(self.cameras, self.paths):
                try:
                    sources.append(FrameSource(p))
                except MocapInputError as e:
                    raise FootageError(f"footage of camera {cam.name}: {e}") from e
            for cam, p in zip(self.cameras, self.plates):
                if p is None:
                    plates.append(None)
                    continue
                plates.append(open_plate(p, cam)[0])
        except Exception:
            for s in sources + [q for q in plates if q is not None]:
                s.close()
            raise
        return scaled_sources(*working_cameras(self.cameras, self.work_actor_px), sources, plates)

    def read_images(self, sources, scene_frame):
        imgs = []
        for ci, (cam, src) in enumerate(zip(self.cameras, sources)):
            i = self.video_index(ci, scene_frame)
            if not 0 <= i < src.frame_count:
                raise FootageError(f"scene frame {scene_frame}: camera {cam.name} has no footage frame {i} "
                                   f"({self.paths[ci]} has {src.frame_count}, offset {self.offsets[ci]})")
            imgs.append(src.read(i))
        return imgs


def read_inputs(scene):
    """:class:`TakeInputs` of ``scene`` (rig cameras with their footage).  Raises
    MocapInputError / FootageError naming the camera that lacks footage."""
    objs = rig_objects(scene)
    if not objs:
        raise MocapInputError("no camera rig in the scene: import a camera rig first")
    cams = rig_cameras.read_rig(objs, scene=scene)
    paths, offsets, counts, plates = [], [], [], []
    for obj, cam in zip(objs, cams):
        p = obj.mocap.footage_path
        if not p:
            raise FootageError(f"no footage for {cam.name}: import the footage first")
        p = os.path.abspath(bpy.path.abspath(p))
        if not os.path.exists(p):
            raise FootageError(f"footage {p!r} of camera {cam.name} does not exist")
        paths.append(p)
        offsets.append(int(obj.mocap.frame_offset))
        counts.append(int(obj.mocap.footage_frames) or int(scene.mocap.footage_frames))
        plates.append(plate_path(obj, p))
    return TakeInputs(cams, paths, offsets, counts, plates, int(scene.frame_start),
                      int(scene.mocap.work_actor_px))


def _backgrounds(inputs, sources, plates):
    n = min(s.frame_count for s in sources)
    return background_models(None if learnt_from_take(plates) else plates, sources, range(0, n))


def frame_observations(inputs, scene_frame):
    """``(images, CameraObs list)`` of one scene frame (backgrounds from the plates, else
    learnt from the footage); the footage is closed again.  Pure numpy / OpenCV (no bpy)."""
    sources, plates = inputs.open()
    try:
        bgs = _backgrounds(inputs, sources, plates)
        images = inputs.read_images(sources, scene_frame)
        return images, observe(images, inputs.work_cameras, bgs)
    finally:
        for s in sources + [p for p in plates if p is not None]:
            s.close()


def fit_frame(inputs, scene_frame, skel, body, pose0, config=None):
    """Hierarchical image fit (``Tracker.initialise``) of ``pose0`` on one scene frame.
    Returns the tracker's FrameResult.  Pure numpy / OpenCV (no bpy)."""
    _, obs = frame_observations(inputs, scene_frame)
    return Tracker(skel, body, with_pixel_scale(config, inputs.work_cameras)).initialise(obs, pose0)


def track_take(inputs, scene_frames, skel, body, pose0, config=None, cancel=None, model_prior=True,
               segmenter="auto"):
    """Generator over ``scene_frames``: yields ``(state, scene_frame, FrameResult, joints
    (15, 3))`` like ``core.pipeline.track_frames``; ``state`` is the same
    ``core.pipeline.TakeResult`` every time (its ``frames`` are scene frames).
    ``cancel`` (a ``threading.Event``) is checked before each frame; ``model_prior`` as
    ``core.pipeline.track_loop``'s.  No bpy."""
    cams = inputs.work_cameras
    sources, plates = inputs.open()
    try:
        cfg = take_config(config, cams, sources)
        state = TakeResult(skel=skel, body=body, config=cfg)
        bgs = _backgrounds(inputs, sources, plates)
        yield from track_loop(Tracker(skel, body, cfg), state, scene_frames,
                              lambda f: inputs.read_images(sources, f), cams, bgs, pose0, plates=plates,
                              cancel=cancel, model_prior=model_prior, segmenter=segmenter)
    finally:
        for s in sources + [p for p in plates if p is not None]:
            s.close()


# ----------------------------------------------------------------------------- the job

def frame_ranges_text(frames):
    """``[12, 13, 14, 15, 40]`` -> ``"12-15, 40"``."""
    frames = sorted(int(f) for f in frames)
    parts, i = [], 0
    while i < len(frames):
        j = i
        while j + 1 < len(frames) and frames[j + 1] == frames[j] + 1:
            j += 1
        parts.append(str(frames[i]) if i == j else f"{frames[i]}-{frames[j]}")
        i = j + 1
    return ", ".join(parts)


@dataclass
class TrackJob:
    """One tracking run.  ``run()`` is the worker body (no bpy); ``drain()`` (main thread)
    moves the queued per-frame results into ``frames`` / ``poses`` / ``residuals`` /
    ``lost``.  ``step_hook(job, n_done)`` (optional) is called on the worker after each
    frame."""
    inputs: TakeInputs
    scene_frames: list
    skel: object
    body: object
    pose0: object
    object_name: str = ""
    config: object = None
    model_prior: bool = True       #: core.pipeline.track_loop's switch
    segmenter: str = "auto"        #: core.pipeline.track_loop's switch (auto: without plates, when it can run)
    step_hook: object = None
    queue: object = field(default_factory=queue.Queue)
    cancel_event: object = field(default_factory=threading.Event)
    thread: object = None
    frames: list = field(default_factory=list)
    poses: list = field(default_factory=list)
    residuals: list = field(default_factory=list)
    confidence: list = field(default_factory=list)  #: per frame, (15,) TRC_JOINTS confidence (NaN: none)
    lost: list = field(default_factory=list)
    warnings: list = field(default_factory=list)   #: core.pipeline.start_warning's text, if any
    error: object = None
    done: bool = False
    started: float = 0.0
    sized_body: object = None      #: cones sized to the silhouettes on the first frame

    @property
    def total(self):
        return len(self.scene_frames)

    @property
    def cancelled(self):
        return self.cancel_event.is_set()

    def run(self):
        """Worker body: track and queue ``("frame", f, pose, residual, lost, joint confidence
        (15,) or None)`` items, then
        ``("error", exception, traceback text)`` if something failed, then ``("done",)``."""
        self.started = time.perf_counter()
        try:
            for state, f, res, _ in track_take(self.inputs, self.scene_frames, self.skel, self.body,
                                               self.pose0, self.config, self.cancel_event,
                                               self.model_prior, self.segmenter):
                if len(state.frames) == 1 and state.body is not self.body:
                    self.queue.put(("body", state.body))
                if len(state.frames) == 1:
                    for w in state.warnings:
                        self.queue.put(("warning", w))
                self.queue.put(("frame", f, res.pose, float(res.residual_px), bool(res.lost),
                                res.joint_confidence))
                if self.step_hook is not None:
                    self.step_hook(self, len(state.frames))
        except Exception as e:     # reported on the main thread
            self.queue.put(("error", e, traceback.format_exc()))
        finally:
            self.queue.put(("done",))

    def start(self):
        self.thread = threading.Thread(target=self.run, name="mocap-track", daemon=True)
        self.thread.start()
        return self

    def cancel(self):
        self.cancel_event.set()

    def drain(self):
        """Consume the queue (never blocks); returns the number of new frames."""
        n = 0
        while True:
            try:
                item = self.queue.get_nowait()
            except queue.Empty:
                return n
            if item[0] == "frame":
                _, f, pose, r, lost, conf = item
                self.frames.append(f)
                self.poses.append(pose)
                self.residuals.append(r)
                self.confidence.append(np.full(len(TRC_JOINTS), np.nan) if conf is None
                                       else np.asarray(conf, float))
                if lost:
                    self.lost.append(f)
                n += 1
            elif item[0] == "body":
                self.sized_body = item[1]
            elif item[0] == "warning":
                self.warnings.append(item[1])
            elif item[0] == "error":
                self.error = (item[1], item[2])
            else:
                self.done = True

    def wait(self, timeout=None):
        if self.thread is not None:
            self.thread.join(timeout)
        self.drain()


def scene_frames_to_track(scene, inputs, frame_start=None, frame_end=None):
    """Scene frames to track: ``frame_start..frame_end`` when given, else the footage's
    frames (``scene.mocap.frame_range_source == 'FOOTAGE'``) or the scene's range, clipped
    to the frames every camera has footage for.  Raises FootageError when a requested frame
    has no footage."""
    valid = inputs.valid_frames()
    if frame_start is not None or frame_end is not None:
        a = scene.frame_start if frame_start is None else int(frame_start)
        b = scene.frame_end if frame_end is None else int(frame_end)
        if a > b:
            raise MocapInputError(f"frame range {a}-{b} is empty")
        bad = [f for f in (a, b) if f not in valid]
        if bad:
            raise FootageError(f"frame {bad[0]} has no footage in every camera "
                               f"(frames {valid.start}-{valid.stop - 1} have)")
        return list(range(a, b + 1))
    if scene.mocap.frame_range_source == 'SCENE':
        frames = [f for f in range(scene.frame_start, scene.frame_end + 1) if f in valid]
    else:
        frames = list(valid)
    if not frames:
        raise FootageError("no frame of the range has footage in every camera")
    return frames


def make_job(scene, frame_start=None, frame_end=None, config=None):
    """A :class:`TrackJob` for ``scene`` (main thread: reads the body, rig and footage)."""
    obj = scene.mocap.body_object
    if obj is None:
        raise MocapInputError("no body: build the body first")
    if not scene.mocap.initialised or "mocap_init_pose" not in obj:
        raise MocapInputError(f"body {obj.name!r} is not initialised: run Initialise first")
    skel, body, _ = body_io.read_model(obj)
    pose0 = sk.Pose.from_vector(np.array(obj["mocap_init_pose"], float))
    inputs = read_inputs(scene)
    frames = scene_frames_to_track(scene, inputs, frame_start, frame_end)
    if config is None:
        config = tracker_config(scene.mocap)
        if obj.get(body_io.KEEP_SIZES):      # this actor's model: its cones stay as they are
            config = dataclasses.replace(config, size_from_silhouettes=False)
    return TrackJob(inputs, frames, skel, body, pose0, object_name=obj.name, config=config)


def tracker_config(settings):
    """TrackerConfig from the scene's switches (``scene.mocap``) and footage frame rate."""
    return config_from_switches(collisions=settings.use_collisions, oriented_edges=settings.use_oriented_edges,
                                particle_filters=settings.use_particle_filters, sizing=settings.use_sizing,
                                mirror_hypotheses=settings.use_limb_flips, straighten=settings.use_straighten,
                                reinit=settings.use_reinit,
                                fps=settings.footage_fps or TrackerConfig.fps)


def finish_job(scene, job):
    """Key every frame tracked so far on the body (new action), update ``scene.mocap``.
    Returns the new action (None when no frame was tracked).  Main thread."""
    job.drain()
    m = scene.mocap
    obj = bpy.data.objects.get(job.object_name) or m.body_object
    m.tracked_frames = len(job.frames)
    m.lost_frames = frame_ranges_text(job.lost)
    if not job.frames:
        m.last_residual = -1.0
        return None
    res = np.asarray(job.residuals, float)
    res = np.where(np.isfinite(res), np.minimum(res, RESIDUAL_CAP_PX), RESIDUAL_CAP_PX)
    m.last_residual = float(res[-1])
    order = np.argsort(job.frames, kind="stable")
    frames = [job.frames[i] for i in order]
    poses = [job.poses[i] for i in order]
    # armature.key_poses calls anim_utils.action_ensure_channelbag_for_slot, which bpy 4.5
    # lacks: key through blender.anim_export (same channels, same bulk writes, 4.2-5.x).
    act = anim_export.key_body(obj, job.skel, poses, frames, action_name=f"{obj.name} track")
    obj["mocap_residual"] = float(res[order][0])
    anim_export.write_curve(anim_export.ensure_fcurves(act, obj), '["mocap_residual"]', 0,
                            np.asarray(frames, float), res[order], group="Mocap")
    if len(job.confidence) == len(job.frames):
        anim_export.key_confidence(obj, act, frames, np.array(job.confidence, float)[order])
    if job.sized_body is not None:
        # the cone sizes the fit used (sized to the silhouettes) go back on the bones and meshes
        armature.store_body(obj, job.sized_body)
        body_io.update_cone_meshes(obj)
    act["mocap_frames"] = [int(f) for f in frames]
    act["mocap_lost"] = [int(f) for f in sorted(job.lost)]
    return act


# ----------------------------------------------------------------------------- operators

_ACTIVE = {"job": None}


def active_job():
    """The job of the running modal Track operator, or None."""
    return _ACTIVE["job"]


def footage_ready(scene):
    """``(ready, why)`` for poll: a camera rig with footage for every camera."""
    objs = rig_objects(scene)
    if not objs:
        return False, "Import a camera rig first"
    ok, why = bfootage.footage_status(scene, objs)
    if not ok:
        return False, why[0].upper() + why[1:]
    return True, ""


def track_ready(scene):
    """``(ready, why)`` for poll: rig, footage for every camera, body, initialised."""
    ok, why = footage_ready(scene)
    if not ok:
        return False, why
    m = getattr(scene, "mocap", None)
    if m is None or m.body_object is None:
        return False, "Build the body first"
    if not m.initialised:
        return False, "Initialise the body pose first"
    return True, ""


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


def progress_text(done, total, elapsed_s, residual_px):
    """The status bar's line while a take is tracked: frames done of ``total``, frames per
    second so far (the first frame's start included), time left at that rate, the last
    residual."""
    text = f"Mocap: tracked {done}/{total} frames"
    if done > 0 and elapsed_s > 0:
        rate = done / elapsed_s
        left = max(0, total - done) / rate
        mins, secs = divmod(int(round(left)), 60)
        text += f", {rate:.2f} frames/s, " + (f"{mins} min {secs:02d} s" if mins else f"{secs} s") + " left"
    return text + f", residual {residual_px:.2f} px (ESC to stop)"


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
