"""The Initialise job (``mocap.initialise``): the body's pose on one frame, before tracking.

The starting pose comes from (``source``):

* ``ARMATURE``: the armature as the artist posed it on the current frame (pose-bone
  channels read back with ``blender.body_io.read_pose``, the inverse of the keying);
* ``MARKERS``: Movie Clip tracks named after the joints (``l_knee`` ...) in at least two
  cameras on the current frame, triangulated (``blender.joint_markers``), then the 44 DOF
  fitted to them (``core.tracker.fit_pose_to_joints``);
* ``FILE``: an init-joints JSON (``{"frame": 0, "units": "m", "joints": {...}}``); its
  ``frame`` is the take frame (scene frame = scene start + frame), the scene jumps there;
* ``DETECT`` (``mocap.detect_start``, the button for ``--init detect``): the learned person
  detector on every camera's full-resolution image of the current frame, its keypoints
  triangulated (``core.detector.detect_start``), in the worker; then as from a joints file.

Then (``fit_images``) the hierarchical image fit on that frame (``Tracker.initialise`` on
the frame's observations: background from the camera's plate if it has one, else learnt
from the footage).  The result is keyed on that frame, stored on the armature
(``mocap_init_frame`` / ``mocap_init_pose`` / ``mocap_init_residual``, read by Track) and
``scene.mocap.initialised`` is set.  The joints of a start from joints (``FILE``,
``MARKERS``, ``DETECT``) are kept on the armature too (``blender.body_io.store_init_joints``):
Track fits its first pose to them and keeps them in the first frame's fit, as the command
line does with ``--init-joints`` (so the same joints give the same take); an armature pose
start clears them.

Three parts, so the fit can run in a worker thread (``blender.jobs``):
:func:`read_initialise` reads the scene (main thread; every input error is raised here,
before anything runs), :func:`compute_initialise` fits (numpy / OpenCV only, no bpy) and
:func:`apply_initialise` jumps to the frame, keys the pose and stores it (main thread).
Nothing in the scene changes before the apply, so a cancelled or failed job leaves it as it
was.  :func:`initialise` runs the three in a row.
"""
from dataclasses import dataclass

import bpy
import numpy as np

from ..core import detector
from ..core.errors import MocapInputError
from ..core.joints import REQUIRED_INIT_JOINTS
from ..core.pipeline import load_init_joints
from ..core.tracker import fit_pose_to_joints
from . import body_io
from . import joint_markers
from .jobs import Job, JobOperator, job_scene, poll_job_free
from .op_helpers import ensure_object_mode
from .rig_io import rig_objects
from .take_inputs import TakeInputs, fit_frame, full_resolution_images, read_inputs, track_ready

SOURCES = (
    ('ARMATURE', "Armature Pose", "The armature as posed on the current frame"),
    ('MARKERS', "Joint Markers", "Movie Clip tracks named after the joints, in two or more cameras"),
    ('FILE', "Joints File", "Init-joints JSON file (joint centres on one frame)"),
)


def marker_joints(scene, frame, cameras):
    """Triangulated joints from the markers on ``frame``; raises MocapInputError naming the
    required joints that are not marked in two cameras."""
    objs = rig_objects(scene)
    joints, _rms = joint_markers.markers_joints(scene, objs, cameras, frame)
    missing = [n for n in REQUIRED_INIT_JOINTS if n not in joints]
    if missing:
        raise MocapInputError(f"frame {frame}: joint markers missing (or in fewer than two cameras) for "
                              f"{', '.join(missing)}: add Movie Clip tracks named after these joints")
    return joints


@dataclass
class InitialiseInputs:
    """What the fit needs, read from the scene on the main thread (no bpy objects)."""
    object_name: str
    frame: int                    #: scene frame initialised
    skel: object
    body: object
    inputs: TakeInputs
    pose: object = None           #: the start pose (ARMATURE), else None
    joints: dict = None           #: joint centres the pose is fitted to (MARKERS, FILE), else None
    fit_images: bool = True
    config: object = None
    jump: bool = False            #: the scene jumps to ``frame`` (FILE: the file's frame)
    detect: bool = False          #: the joints come from the person detector (DETECT), in the worker


def read_initialise(scene, obj, source='ARMATURE', filepath="", fit_images=True, config=None):
    """:class:`InitialiseInputs` of ``obj`` (a body armature) in ``scene``.  Raises
    MocapInputError (nothing changed)."""
    if obj is None:
        raise MocapInputError("initialise: no body: build the body first")
    skel, body, _ = body_io.read_model(obj)
    inputs = read_inputs(scene)
    pose = joints = None
    if source == 'FILE':
        if not filepath:
            raise MocapInputError("initialise: choose an init-joints file")
        f0, joints = load_init_joints(bpy.path.abspath(filepath), inputs.cameras)
        frame = scene.frame_start + f0
    elif source == 'MARKERS':
        frame = scene.frame_current
        joints = marker_joints(scene, frame, inputs.cameras)
    elif source == 'DETECT':
        if not detector.available():
            raise MocapInputError(f"detect start pose: {detector.unavailable_reason()}")
        frame = scene.frame_current
    elif source == 'ARMATURE':
        frame = scene.frame_current
        pose = body_io.read_pose(obj, skel)
    else:
        raise MocapInputError(f"initialise: unknown source {source!r}")
    if frame not in inputs.valid_frames():
        raise MocapInputError(f"initialise: frame {frame} has no footage in every camera")
    return InitialiseInputs(obj.name, int(frame), skel, body, inputs, pose, joints, bool(fit_images), config,
                            jump=source == 'FILE', detect=source == 'DETECT')


def compute_initialise(inp, progress=None):
    """The initial pose of :class:`InitialiseInputs` ``inp``: ``(pose, info)`` with ``info``
    a dict (``joint_rms_m``, ``residual_px``, ``lost``, ``joints``: those the pose was fitted
    to or None, and for ``DETECT`` ``detector``: ``core.detector.detect_start``'s report).
    No bpy.  ``progress``: optional callable(fraction, message) between the steps (it may
    raise to stop there)."""
    progress = progress or (lambda f, m: None)
    info = {"joint_rms_m": None, "residual_px": None, "lost": None, "joints": inp.joints}
    pose = inp.pose
    lo = 0.0
    if inp.detect:
        progress(0.0, f"person detector on frame {inp.frame}")
        images = full_resolution_images(inp.inputs, inp.frame)
        info["joints"], info["detector"] = detector.detect_start(inp.inputs.cameras, images, inp.frame)
        lo = 0.3
    if info["joints"] is not None:
        progress(lo, "pose from the joints")
        pose, info["joint_rms_m"] = fit_pose_to_joints(inp.skel, info["joints"])
    if inp.fit_images:
        res = fit_frame(inp.inputs, inp.frame, inp.skel, inp.body, pose, inp.config,
                        progress=lambda f, m: progress(lo + 0.05 + (0.95 - lo) * f, m))
        pose = res.pose
        info["residual_px"], info["lost"] = float(res.residual_px), bool(res.lost)
    progress(1.0, "done")
    return pose, info


def apply_initialise(scene, inp, pose, info):
    """Key ``pose`` on the body on ``inp.frame`` (the scene jumps there) and store it as the
    initialised pose (main thread).  Returns the body object; raises MocapInputError when
    it was deleted meanwhile."""
    obj = bpy.data.objects.get(inp.object_name)
    if obj is None or not body_io.is_body(obj):
        raise MocapInputError(f"initialise: the body {inp.object_name!r} was deleted")
    if inp.jump or scene.frame_current != inp.frame:     # (the artist may have moved meanwhile)
        scene.frame_set(inp.frame)
    body_io.apply_pose(obj, inp.skel, pose)
    body_io.key_current_pose(obj, inp.frame)
    obj["mocap_init_frame"] = int(inp.frame)
    obj["mocap_init_pose"] = [float(v) for v in pose.as_vector()]
    obj["mocap_init_residual"] = -1.0 if info["residual_px"] is None else float(
        min(info["residual_px"], 1e3) if np.isfinite(info["residual_px"]) else 1e3)
    body_io.store_init_joints(obj, info.get("joints", inp.joints))
    scene.mocap.initialised = True
    return obj


class InitialiseOperator(JobOperator):
    """What Initialise Pose and Detect Start Pose share (a mixin before bpy.types.Operator):
    the poll (a rig, footage and a body; no job running), a dialog for the options, the job
    (:func:`initialise_job` with :meth:`job_arguments`), and its end: stopped or failed
    reported, else the pose keyed (:func:`apply_initialise_job`) and :meth:`job_applied`
    reports it.  ``job_what`` names the step in messages."""

    job_what = "Initialise"

    @classmethod
    def poll(cls, context):
        return poll_job_free(cls, context, track_ready, allow=("Initialise the body pose first",))

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def job_arguments(self):
        """:func:`initialise_job` keywords after ``scene`` and ``obj``."""
        raise NotImplementedError

    def job_applied(self, scene, obj, info, job):
        """Report the keyed pose (and write what the operator writes); returns the result."""
        raise NotImplementedError

    def execute(self, context):
        scene = context.scene

        def make():
            ensure_object_mode(context, ('OBJECT', 'POSE'))
            return initialise_job(scene, scene.mocap.body_object, label=self.bl_label, **self.job_arguments())
        return self.start_job(context, make)

    def job_done(self, context, job):
        bad = self.job_ended_badly(job, self.job_what)
        if bad:
            return bad
        try:
            scene, obj, info = apply_initialise_job(context, job, self.job_what)
            return self.job_applied(scene, obj, info, job)
        except (MocapInputError, OSError) as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}


def apply_initialise_job(context, job, what):
    """The part of ``job_done`` that Initialise Pose and Detect Start Pose share (main
    thread): object or pose mode, the scene ``job`` was read from, its pose keyed
    (:func:`apply_initialise`).  Returns ``(scene, body object, info)``; raises
    MocapInputError when the scene or the body was deleted meanwhile."""
    scene = job_scene(job, context)
    pose, info = job.result
    ensure_object_mode(context, ('OBJECT', 'POSE'))    # the artist may have left it meanwhile
    if scene is None:
        raise MocapInputError(f"{what.lower()}: scene {job.scene_name!r} was deleted")
    return scene, apply_initialise(scene, job.inputs, pose, info), info


def initialise(scene, obj, source='ARMATURE', filepath="", fit_images=True, config=None):
    """Initialise ``obj`` (a body armature) on one frame, blocking; returns ``(frame, pose,
    info)`` (see :func:`compute_initialise`).  Keys the pose."""
    inp = read_initialise(scene, obj, source, filepath, fit_images, config)
    pose, info = compute_initialise(inp)
    apply_initialise(scene, inp, pose, info)
    return inp.frame, pose, info


def initialise_job(scene, obj, source='ARMATURE', filepath="", fit_images=True, config=None, label="Initialise"):
    """A thread :class:`blender.jobs.Job` initialising ``obj``: read now (raises
    MocapInputError), fitted in the worker; its ``result`` is ``(pose, info)`` and
    ``job.inputs`` the :class:`InitialiseInputs` for :func:`apply_initialise`."""
    inp = read_initialise(scene, obj, source, filepath, fit_images, config)
    job = Job(lambda j: compute_initialise(inp, j.progress()), label=label, scene=scene)
    job.inputs = inp
    return job
