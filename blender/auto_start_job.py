"""The Automatic Start job (``mocap.auto_initialise``, the button for ``--init auto``): find,
orient, pose and size the actor on one frame from the silhouettes alone.

Reads the rig and footage of the scene (``blender.take_inputs.read_inputs``), computes the
frame's silhouettes and edges (``core.pipeline.observe``, background from each camera's
plate if it has one, else learnt from the footage) and runs
``core.autoinit.auto_initialise``: visual hull, orientation search of a generic A-pose
model, hierarchical fit, leg length from floor contact, cone sizing (or, with
``use_body``, the scene's body model found, oriented and posed as it is).  The result is a
new body armature (the scene's existing body is kept unless ``replace``), posed and keyed
on the frame, stored as initialised for Track, with the start's confidence report on the
armature (custom property ``mocap_auto_init``, JSON).  When it cannot start (no actor in
two cameras, a hull that is not a standing person, a poor fit) it reports why and changes
nothing.

Three parts, so the search can run in a worker thread (``blender.jobs``):
:func:`read_auto_start` reads the scene (main thread), :func:`compute_auto_start` finds
the actor (numpy / OpenCV only, no bpy), :func:`apply_auto_start` builds the armature
(main thread).  Nothing in the scene changes before the apply.  :func:`auto_start` runs the
three in a row.

Unlike ``--init auto``, the button sees one frame: it cannot run the front / back check
over the first frames, so the report's ``runner_up_yaw_deg`` and ``score_margin`` say
how close the other facing came.
"""
import json
from dataclasses import dataclass

from ..core.autoinit import auto_initialise
from ..core.errors import MocapInputError
from ..core.pipeline import with_pixel_scale
from . import armature
from . import body_io
from .jobs import Job
from .take_inputs import TakeInputs, frame_observations, read_inputs, tracker_config


@dataclass
class AutoStartInputs:
    """What the search needs, read from the scene on the main thread (no bpy objects)."""
    frame: int
    inputs: TakeInputs
    model: int                    #: 17 / 24 primitives of the new body
    config: object                #: TrackerConfig at the working resolution's pixel scale
    actor: tuple = None           #: (Skeleton, Body) of the scene's body with ``use_body``, else None
    replace: bool = False


def read_auto_start(scene, frame=None, replace=False, use_body=False):
    """:class:`AutoStartInputs` for ``frame`` (default: the current frame) of ``scene``.
    ``use_body``: find, orient and pose the scene's body model (its lengths and cones, e.g.
    a loaded body model) instead of sizing a generic one.  Raises MocapInputError /
    FootageError (nothing changed)."""
    frame = scene.frame_current if frame is None else int(frame)
    actor = None
    model = int(scene.mocap.model_variant)
    if use_body:
        mine = scene.mocap.body_object
        if not body_io.is_body(mine):
            raise MocapInputError("automatic start: Use Body Sizes needs a body armature (Load Body Model)")
        skel0, body0, model = body_io.read_model(mine)
        actor = (skel0, body0)
    inputs = read_inputs(scene)
    if frame not in inputs.valid_frames():
        raise MocapInputError(f"automatic start: frame {frame} has no footage in every camera")
    config = with_pixel_scale(tracker_config(scene.mocap), inputs.work_cameras)
    return AutoStartInputs(frame, inputs, model, config, actor, bool(replace))


def compute_auto_start(inp, progress=None):
    """``(skel, body, pose, report dict)`` of the actor on ``inp.frame`` (the report without
    its ``alternative`` pose).  No bpy.  Raises MocapInputError naming the frame when it
    cannot start.  ``progress``: optional callable(fraction, message) between the steps
    (it may raise to stop there)."""
    progress = progress or (lambda f, m: None)
    images, obs = frame_observations(inp.inputs, inp.frame, lambda f, m: progress(0.25 * f, m))
    try:
        skel, body, pose, report = auto_initialise(inp.inputs.work_cameras, obs, model=inp.model, images=images,
                                                   config=inp.config, actor_model=inp.actor,
                                                   progress=lambda f, m: progress(0.25 + 0.75 * f, m))
    except MocapInputError as e:
        from ..core import detector
        hint = ("; an actor who is not in an A- or T-pose can be started by Build Body, then Detect Start "
                "Pose (the person detector, any standing pose)" if detector.available() else "")
        raise MocapInputError(f"frame {inp.frame}: {e}{hint}") from e
    report.pop("alternative", None)
    return skel, body, pose, report


def apply_auto_start(scene, inp, skel, body, pose, report):
    """Build the body armature of the start (the scene's body replaced when
    ``inp.replace``), pose and key it on ``inp.frame``, store it as initialised (main
    thread).  Returns the object."""
    old = scene.mocap.body_object
    name = old.name if (old is not None and inp.replace) else armature.ARMATURE_NAME
    if old is not None and inp.replace:
        armature.remove_armature(old)
    obj = armature.build_armature(scene, skel, body, name=name, replace=False)
    body_io.store_model(obj, skel, body, inp.model)
    if inp.actor is not None:
        obj[body_io.KEEP_SIZES] = True
    body_io.apply_pose(obj, skel, pose)
    body_io.key_current_pose(obj, inp.frame)
    obj["mocap_init_frame"] = inp.frame
    obj["mocap_init_pose"] = [float(v) for v in pose.as_vector()]
    obj["mocap_init_residual"] = float(min(report["residual_px"], 1e3))
    obj["mocap_auto_init"] = json.dumps(report)
    body_io.store_init_joints(obj, None)      # a start from the silhouettes, no joints
    scene.mocap.body_object = obj
    scene.mocap.initialised = True
    return obj


def auto_start(scene, frame=None, replace=False, use_body=False):
    """Run the automatic start on ``frame`` (default: the current frame) and build the body
    armature from it, blocking.  Returns ``(object, report dict)``; raises MocapInputError /
    FootageError (nothing changed) when it cannot start."""
    inp = read_auto_start(scene, frame, replace, use_body)
    skel, body, pose, report = compute_auto_start(inp)
    return apply_auto_start(scene, inp, skel, body, pose, report), report


def auto_start_job(scene, frame=None, replace=False, use_body=False):
    """A thread :class:`blender.jobs.Job` of the automatic start: read now (raises
    MocapInputError), searched in the worker; its ``result`` is ``(skel, body, pose,
    report)`` and ``job.inputs`` the :class:`AutoStartInputs` for :func:`apply_auto_start`."""
    inp = read_auto_start(scene, frame, replace, use_body)
    job = Job(lambda j: compute_auto_start(inp, j.progress()), label="Automatic Start", scene=scene)
    job.inputs = inp
    return job
