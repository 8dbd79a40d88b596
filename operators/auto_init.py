"""Automatic Start: find, orient, pose and size the actor on the current frame from the
silhouettes alone (``mocap.auto_initialise``), the button for ``--init auto``.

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

Unlike ``--init auto``, the button sees one frame: it cannot run the front / back check
over the first frames, so the report's ``runner_up_yaw_deg`` and ``score_margin`` say
how close the other facing came.
"""
import json

import bpy
from bpy.props import BoolProperty

from ..blender import armature
from ..blender import body_io
from ..blender.jobs import busy_message
from ..blender.op_helpers import build_in_object_mode, replace_body_property
from ..blender.take_inputs import footage_ready, frame_observations, read_inputs, tracker_config
from ..core.autoinit import auto_initialise, describe_start
from ..core.errors import MocapInputError
from ..core.pipeline import with_pixel_scale


def auto_start(scene, frame=None, replace=False, use_body=False):
    """Run the automatic start on ``frame`` (default: the current frame) and build the body
    armature from it.  ``use_body``: find, orient and pose the scene's body model (its
    lengths and cones, e.g. a loaded body model) instead of sizing a generic one.  Returns
    ``(object, report dict)``; raises MocapInputError / FootageError (nothing changed) when
    it cannot start."""
    frame = scene.frame_current if frame is None else int(frame)
    actor = None
    if use_body:
        mine = scene.mocap.body_object
        if not body_io.is_body(mine):
            raise MocapInputError("automatic start: Use Body Sizes needs a body armature (Load Body Model)")
        skel0, body0, model0 = body_io.read_model(mine)
        actor = (skel0, body0)
    inputs = read_inputs(scene)
    if frame not in inputs.valid_frames():
        raise MocapInputError(f"automatic start: frame {frame} has no footage in every camera")
    model = int(scene.mocap.model_variant) if actor is None else model0
    config = with_pixel_scale(tracker_config(scene.mocap), inputs.work_cameras)
    images, obs = frame_observations(inputs, frame)
    try:
        skel, body, pose, report = auto_initialise(inputs.work_cameras, obs, model=model, images=images,
                                                   config=config, actor_model=actor)
    except MocapInputError as e:
        raise MocapInputError(f"frame {frame}: {e}") from e
    report.pop("alternative", None)
    old = scene.mocap.body_object
    name = old.name if (old is not None and replace) else armature.ARMATURE_NAME
    if old is not None and replace:
        armature.remove_armature(old)
    obj = armature.build_armature(scene, skel, body, name=name, replace=False)
    body_io.store_model(obj, skel, body, model)
    if actor is not None:
        obj[body_io.KEEP_SIZES] = True
    body_io.apply_pose(obj, skel, pose)
    body_io.key_current_pose(obj, frame)
    obj["mocap_init_frame"] = frame
    obj["mocap_init_pose"] = [float(v) for v in pose.as_vector()]
    obj["mocap_init_residual"] = float(min(report["residual_px"], 1e3))
    obj["mocap_auto_init"] = json.dumps(report)
    scene.mocap.body_object = obj
    scene.mocap.initialised = True
    return obj, report


class MOCAP_OT_auto_initialise(bpy.types.Operator):
    """Find, orient, pose and size the actor on the current frame from the silhouettes alone
    (the actor standing in an A- or T-pose); builds a new body armature"""

    bl_idname = "mocap.auto_initialise"
    bl_label = "Automatic Start"
    bl_options = {'REGISTER', 'UNDO'}

    replace: replace_body_property()
    use_body: BoolProperty(name="Use Body Sizes", default=False,
                           description="Find, orient and pose the scene's body as it is (this actor's "
                                       "loaded body model) instead of sizing a generic model")

    @classmethod
    def poll(cls, context):
        busy = busy_message()
        if busy:
            cls.poll_message_set(busy)
            return False
        if getattr(context.scene, "mocap", None) is None:
            cls.poll_message_set("Add-on settings missing")
            return False
        ok, why = footage_ready(context.scene)
        if not ok:
            cls.poll_message_set(why)
        return ok

    def execute(self, context):
        scene = context.scene
        built, kept = build_in_object_mode(self, context, lambda: auto_start(
            scene, replace=self.replace, use_body=self.use_body))
        if built is None:
            return {'CANCELLED'}
        obj, rep = built
        text, confident = describe_start(rep)
        msg = f"Automatic start on frame {scene.frame_current}: {obj.name}, {text}"
        self.report({'INFO'} if confident else {'WARNING'}, msg + kept)
        return {'FINISHED'}


CLASSES = (
    MOCAP_OT_auto_initialise,
)
