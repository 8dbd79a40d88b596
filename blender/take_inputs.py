"""The take as the tracker sees it, read from the scene on the main thread (``TakeInputs``),
and the pure numpy / OpenCV work on it that the jobs run in their worker threads.

:func:`read_inputs` reads the rig cameras with their footage paths, frame offsets, frame
counts and plates (no bpy objects are kept); :func:`frame_observations`,
:func:`fit_frame` and :func:`track_take` never touch bpy.  :func:`footage_ready` /
:func:`track_ready` are the polls' "ready, or why not".

Frames.  Scene frame ``f`` reads footage image ``f - scene.frame_start + offset`` of each
camera (``object.mocap.frame_offset``).

One code path with the command line (``core.pipeline.track_frames``): :func:`track_take`
runs the same start (``core.pipeline.take_start``: the first pose fitted to the init joints
when the body was initialised from joints, which then stay in the first frame's fit), the
same preparation (``core.pipeline.prepare_take``: the tracker's configuration, the
backgrounds, the rig check / refinement) and the same per-frame loop
(``core.pipeline.track_loop``, same yield contract); only the body is the armature's (edited
cone sizes) and each scene frame is read through the cameras' frame offsets.  The
backgrounds of a take without plates are learnt from the frames every camera has
(:meth:`TakeInputs.take_sources`), as the command line aligns its footage.
"""
import os
from dataclasses import dataclass

import bpy

from ..core.errors import FootageError, MocapInputError
from ..core.pipeline import (WORK_ACTOR_PX, TakeResult, background_models, learnt_from_take, observe,
                             prepare_take, scaled_sources, take_start, track_loop, with_pixel_scale,
                             working_cameras)
from ..core.tracker import Tracker, TrackerConfig, config_from_switches
from ..core.video import FrameSource, OffsetSource, open_plate
from . import cameras as rig_cameras
from . import footage as bfootage
from .rig_io import rig_objects


def plate_path(cam_obj, footage_path):
    """Empty-room plate of a camera: its Plate field (``obj.mocap.plate_path``), else the
    object's custom property ``mocap_plate_path`` (older scenes), else the studio layout
    (``blender.footage.studio_plate``); None when there is none (background learnt from the footage)."""
    p = getattr(getattr(cam_obj, "mocap", None), "plate_path", "") or cam_obj.get("mocap_plate_path")
    if p:
        p = bpy.path.abspath(str(p))
        if not os.path.exists(p):
            raise FootageError(f"plate {p!r} of camera {bfootage.camera_name(cam_obj)} does not exist")
        return p
    return bfootage.studio_plate(footage_path)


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

    def take_sources(self, sources):
        """``sources`` (rig order, from :meth:`open`) seen as the take: frame ``k`` of each is
        its footage image of the ``k``-th scene frame every camera has (offsets applied), all
        as long as that common range, as the command line aligns its footage
        (``core.video.align_footage``).  The frame counts are the sources' own."""
        lo = max(self.scene_start - int(o) for o in self.offsets)
        hi = min(self.scene_start - int(o) + s.frame_count for o, s in zip(self.offsets, sources))
        if hi <= lo:
            raise FootageError("no scene frame has footage in every camera with these frame offsets")
        return [OffsetSource(s, self.video_index(ci, lo), hi - lo) for ci, s in enumerate(sources)]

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
        plates.append(plate_path(obj, p) if scene.mocap.use_plates else None)
    return TakeInputs(cams, paths, offsets, counts, plates, int(scene.frame_start),
                      int(scene.mocap.work_actor_px))


def _backgrounds(inputs, sources, plates):
    """One background model per camera: from its plate, else learnt from the frames every
    camera has (:meth:`TakeInputs.take_sources`)."""
    take = inputs.take_sources(sources)
    return background_models(None if learnt_from_take(plates) else plates, take, range(take[0].frame_count))


def full_resolution_images(inputs, scene_frame):
    """Every camera's footage image of one scene frame at the calibration's resolution
    (what ``inputs.cameras`` see; the working resolution does not apply), the footage
    closed again.  No bpy."""
    sources = []
    try:
        for cam, p in zip(inputs.cameras, inputs.paths):
            try:
                sources.append(FrameSource(p))
            except MocapInputError as e:
                raise FootageError(f"footage of camera {cam.name}: {e}") from e
        return inputs.read_images(sources, scene_frame)
    finally:
        for s in sources:
            s.close()


def frame_observations(inputs, scene_frame, progress=None):
    """``(images, CameraObs list)`` of one scene frame (backgrounds from the plates, else
    learnt from the footage); the footage is closed again.  Pure numpy / OpenCV (no bpy).
    ``progress``: optional callable(fraction, message) between the steps (it may raise to
    stop there: a job's cancel)."""
    progress = progress or (lambda f, m: None)
    progress(0.0, "opening the footage")
    sources, plates = inputs.open()
    try:
        progress(0.1, "background models")
        bgs = _backgrounds(inputs, sources, plates)
        progress(0.7, f"silhouettes of frame {scene_frame}")
        images = inputs.read_images(sources, scene_frame)
        return images, observe(images, inputs.work_cameras, bgs)
    finally:
        for s in sources + [p for p in plates if p is not None]:
            s.close()


def fit_frame(inputs, scene_frame, skel, body, pose0, config=None, progress=None):
    """Hierarchical image fit (``Tracker.initialise``) of ``pose0`` on one scene frame.
    Returns the tracker's FrameResult.  Pure numpy / OpenCV (no bpy).  ``progress`` as
    :func:`frame_observations`' (the observations take its first 40 %, the fit the rest)."""
    progress = progress or (lambda f, m: None)
    _, obs = frame_observations(inputs, scene_frame, lambda f, m: progress(0.4 * f, m))
    tracker = Tracker(skel, body, with_pixel_scale(config, inputs.work_cameras))
    return tracker.initialise(obs, pose0, progress=lambda f, m: progress(0.4 + 0.6 * f, m))


def track_take(inputs, scene_frames, skel, body, pose0, config=None, cancel=None, model_prior=True,
               segmenter="auto", init_joints=None, refine_rig="off", check_lengths=False, floor_shadows=True):
    """Generator over ``scene_frames``: yields ``(state, scene_frame, FrameResult, joints
    (15, 3))`` like ``core.pipeline.track_frames``, through the same code
    (``core.pipeline.take_start``, ``prepare_take``, ``track_loop``); ``state`` is the same
    ``core.pipeline.TakeResult`` every time (its ``frames`` are scene frames; ``state.rig``
    the rig check's report, ``state.init_rms_m`` the joint fit's).

    ``init_joints`` (dict name -> (3,) m, the joints the body was initialised from): the
    first pose is fitted to them (``pose0`` is then not used) and they stay in the first
    frame's fit, as on the command line; ``check_lengths``: refuse a skeleton whose lengths
    are not the joints' (a loaded body model: the command line's ``--body-model``).
    ``refine_rig``: ``core.pipeline.check_rig``'s mode.  ``cancel`` (a ``threading.Event``)
    is checked before each frame; ``model_prior``, ``segmenter``, ``floor_shadows`` as
    ``core.pipeline.track_loop``'s.  No bpy."""
    sources, plates = inputs.open()
    try:
        skel, body, pose0, rms = take_start(skel, body, None if init_joints else pose0, init_joints,
                                            check_lengths=check_lengths)

        def read(f):
            return inputs.read_images(sources, f)
        start = prepare_take(inputs.work_cameras, inputs.take_sources(sources), scene_frames, skel, pose0,
                             plates=plates, init_joints=init_joints, config=config, segmenter=segmenter,
                             refine_rig=refine_rig, read_images=read)
        state = TakeResult(skel=skel, body=body, init_rms_m=rms, config=start.config, rig=start.rig)
        yield from track_loop(Tracker(skel, body, start.config), state, scene_frames, read, start.cameras,
                              start.bgs, pose0, plates=plates, init_joints=init_joints, cancel=cancel,
                              model_prior=model_prior, segmenter=segmenter, floor_shadows=floor_shadows)
    finally:
        for s in sources + [p for p in plates if p is not None]:
            s.close()


def tracker_config(settings):
    """TrackerConfig from the scene's switches (``scene.mocap``) and footage frame rate."""
    return config_from_switches(collisions=settings.use_collisions, oriented_edges=settings.use_oriented_edges,
                                particle_filters=settings.use_particle_filters, sizing=settings.use_sizing,
                                mirror_hypotheses=settings.use_limb_flips, straighten=settings.use_straighten,
                                reinit=settings.use_reinit,
                                fps=settings.footage_fps or TrackerConfig.fps)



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
