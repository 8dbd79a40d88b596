"""The Track job (``mocap.track``): fit the body to every frame of the take in a worker thread.

Main thread / worker split.  :func:`make_job` reads everything it needs from Blender on
the main thread (``blender.take_inputs.read_inputs``: rig cameras, footage paths and
offsets, plates; the body's skeleton and cones, the initialised pose) into a
:class:`TrackJob`; the worker thread only runs numpy / OpenCV
(``blender.take_inputs.track_take``) and posts one item per frame on the job's queue,
which the main thread drains (``TrackJob.drain``, ``blender.jobs``).  On finish or cancel
:func:`finish_job` keys every frame tracked so far (bulk F-curve writes,
``blender.anim_export.key_body``) in a NEW action (the artist's action is kept), with the
per-frame residual as the animated custom property ``mocap_residual`` and each joint's
confidence (``core.confidence``) as ``mocap_confidence`` on the bone it drives.

The first tracked frame is fitted hierarchically (``Tracker.initialise``): from the pose
fitted to the joints the body was initialised from (a joints file, joint markers, the
detector), which stay in that fit, when it is the initialised frame, as the command line
does with ``--init-joints``; else from the initialised pose.  The next ones from the
prediction.  Before the first frame the rig is checked (and refined) as set in the Track
panel (``scene.mocap.refine_rig``, ``core.pipeline.check_rig``, the command line's
``--refine-rig``): a refined rig is tracked with, and kept on the scene for the panel and
``mocap.apply_refined_rig`` (``blender.rig_check``); the camera objects are not moved.
"""
import dataclasses
import time
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..core import skeleton as sk
from ..core.errors import FootageError, MocapInputError
from ..core.joints import TRC_JOINTS
from . import anim_export, armature
from . import body_io
from . import rig_check
from .jobs import Job, scene_key
from .take_inputs import TakeInputs, read_inputs, track_take, tracker_config

#: residuals that are not finite (no visible contour sample) are keyed as this (px)
RESIDUAL_CAP_PX = 1000.0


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


@dataclass(eq=False)
class TrackJob(Job):
    """One tracking run, a thread job (``blender.jobs``).  :meth:`work` is the worker body
    (no bpy); :meth:`drain` (main thread) moves the queued per-frame results into
    ``frames`` / ``poses`` / ``residuals`` / ``lost``.  ``step_hook(job, n_done)``
    (optional) is called on the worker after each frame.  Cancelling stops the tracker
    between frames (``core.pipeline.track_loop``'s ``cancel``); the frames tracked so far
    stay."""
    inputs: TakeInputs
    scene_frames: list
    skel: object
    body: object
    pose0: object
    object_name: str = ""
    config: object = None
    model_prior: bool = True       #: core.pipeline.track_loop's switch
    segmenter: str = "auto"        #: core.pipeline.track_loop's switch (auto: without plates, when it can run)
    floor_shadows: bool = True     #: core.pipeline.track_loop's switch (the floor test on cast shadows)
    init_joints: dict = None       #: the joints the first pose is fitted to (and kept in its fit), or None
    refine_rig: str = "auto"       #: core.pipeline.check_rig's mode (the Track panel's Refine Rig)
    check_lengths: bool = False    #: refuse a body whose lengths are not the init joints' (a loaded model)
    step_hook: object = None
    scene_name: str = ""           #: blender.jobs.scene_key of the scene it was read from
    scene_uid: int = None
    label: str = "Tracking"
    frames: list = field(default_factory=list)
    poses: list = field(default_factory=list)
    residuals: list = field(default_factory=list)
    confidence: list = field(default_factory=list)  #: per frame, (15,) TRC_JOINTS confidence (NaN: none)
    lost: list = field(default_factory=list)
    warnings: list = field(default_factory=list)   #: core.pipeline.start_warning's text, if any
    sized_body: object = None      #: cones sized to the silhouettes on the first frame
    rig: dict = None               #: core.pipeline.check_rig's report (rig checked / refined), or None
    last_residual: float = -1.0    #: of the last frame drained, capped (the panel's figure)

    def __post_init__(self):
        self._work = None
        self._init_job()

    @property
    def total(self):
        return len(self.scene_frames)

    def work(self):
        """Worker body: track and post ``("frame", f, pose, residual, lost, joint confidence
        (15,) or None)`` items (``("rig", report)``, ``("body", sized body)`` and
        ``("warning", text)`` with the first frame)."""
        for state, f, res, _ in track_take(self.inputs, self.scene_frames, self.skel, self.body,
                                           self.pose0, self.config, self.cancel_event,
                                           self.model_prior, self.segmenter, init_joints=self.init_joints,
                                           refine_rig=self.refine_rig, check_lengths=self.check_lengths,
                                           floor_shadows=self.floor_shadows):
            if len(state.frames) == 1 and state.rig is not None:
                self.post(("rig", state.rig))
            if len(state.frames) == 1 and state.body is not self.body:
                self.post(("body", state.body))
            if len(state.frames) == 1:
                for w in state.warnings:
                    self.post(("warning", w))
            self.post(("frame", f, res.pose, float(res.residual_px), bool(res.lost), res.joint_confidence))
            if self.step_hook is not None:
                self.step_hook(self, len(state.frames))

    def on_item(self, item):
        if item[0] == "frame":
            _, f, pose, r, lost, conf = item
            self.frames.append(f)
            self.poses.append(pose)
            self.residuals.append(r)
            self.confidence.append(np.full(len(TRC_JOINTS), np.nan) if conf is None
                                   else np.asarray(conf, float))
            if lost:
                self.lost.append(f)
            self.last_residual = float(r) if np.isfinite(r) else RESIDUAL_CAP_PX
            self.fraction = len(self.frames) / max(1, self.total)
            self.text = f"{len(self.frames)}/{self.total} frames"
            return 1
        if item[0] == "body":
            self.sized_body = item[1]
        elif item[0] == "rig":
            self.rig = item[1]
        elif item[0] == "warning":
            self.warnings.append(item[1])
        else:
            return Job.on_item(self, item)
        return 0

    def status_text(self):
        return progress_text(len(self.frames), self.total, time.perf_counter() - self.started,
                             self.last_residual)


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
    keep = bool(obj.get(body_io.KEEP_SIZES))      # this actor's model (the command line's --body-model)
    if config is None:
        config = tracker_config(scene.mocap)
        if keep:                                  # its cones stay as they are
            config = dataclasses.replace(config, size_from_silhouettes=False)
    # the joints of the start stay in the first frame's fit when that is the initialised frame
    joints = body_io.read_init_joints(obj) if frames[0] == int(obj.get("mocap_init_frame", frames[0])) else None
    return TrackJob(inputs, frames, skel, body, pose0, object_name=obj.name, config=config,
                    init_joints=joints, refine_rig=str(scene.mocap.refine_rig), check_lengths=keep,
                    model_prior=bool(scene.mocap.use_model_prior), segmenter=str(scene.mocap.segmenter),
                    floor_shadows=bool(scene.mocap.use_floor_test), scene_name=scene.name, scene_uid=scene_key(scene)[1])


def finish_job(scene, job):
    """Key every frame tracked so far on the body (new action), update ``scene.mocap``.
    Returns the new action (None when no frame was tracked).  Main thread."""
    job.drain()
    m = scene.mocap
    obj = bpy.data.objects.get(job.object_name) or m.body_object
    if job.frames:                   # this run's rig check replaces the last one's (none: cleared)
        rig_check.store(scene, job.rig, job.inputs.cameras)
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
