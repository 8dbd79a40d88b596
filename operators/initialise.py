"""Initialise: the body's pose on one frame, before tracking (``mocap.initialise``).

The starting pose comes from (``source``):

* ``ARMATURE``: the armature as the artist posed it on the current frame (pose-bone
  channels read back with ``blender.body_io.read_pose``, the inverse of the keying);
* ``MARKERS``: Movie Clip tracks named after the joints (``l_knee`` ...) in at least two
  cameras on the current frame, triangulated (``blender.joint_markers``), then the 44 DOF
  fitted to them (``core.tracker.fit_pose_to_joints``);
* ``FILE``: an init-joints JSON (``{"frame": 0, "units": "m", "joints": {...}}``); its
  ``frame`` is the take frame (scene frame = scene start + frame), the scene jumps there.

Then (``fit_images``) the hierarchical image fit on that frame (``Tracker.initialise`` on
the frame's observations: background from the camera's plate if it has one, else learnt
from the footage).  The result is keyed on that frame, stored on the armature
(``mocap_init_frame`` / ``mocap_init_pose`` / ``mocap_init_residual``, read by Track) and
``scene.mocap.initialised`` is set.
"""
import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, StringProperty

from ..blender import body_io
from ..blender import joint_markers
from ..blender.jobs import busy_message
from ..blender.rig_io import rig_objects
from ..blender.take_inputs import fit_frame, read_inputs, track_ready
from ..core.errors import MocapInputError
from ..core.joints import REQUIRED_INIT_JOINTS
from ..core.pipeline import load_init_joints
from ..core.tracker import fit_pose_to_joints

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


def initialise(scene, obj, source='ARMATURE', filepath="", fit_images=True, config=None):
    """Initialise ``obj`` (a body armature) on one frame; returns ``(frame, pose, info)``
    with ``info`` a dict (``joint_rms_m``, ``residual_px``, ``lost``).  Keys the pose."""
    skel, body, _ = body_io.read_model(obj)
    inputs = read_inputs(scene)
    info = {"joint_rms_m": None, "residual_px": None, "lost": None}
    if source == 'FILE':
        if not filepath:
            raise MocapInputError("initialise: choose an init-joints file")
        f0, joints = load_init_joints(bpy.path.abspath(filepath), inputs.cameras)
        frame = scene.frame_start + f0
        scene.frame_set(frame)
        pose, info["joint_rms_m"] = fit_pose_to_joints(skel, joints)
    elif source == 'MARKERS':
        frame = scene.frame_current
        joints = marker_joints(scene, frame, inputs.cameras)
        pose, info["joint_rms_m"] = fit_pose_to_joints(skel, joints)
    elif source == 'ARMATURE':
        frame = scene.frame_current
        pose = body_io.read_pose(obj, skel)
    else:
        raise MocapInputError(f"initialise: unknown source {source!r}")
    if frame not in inputs.valid_frames():
        raise MocapInputError(f"initialise: frame {frame} has no footage in every camera")
    if fit_images:
        res = fit_frame(inputs, frame, skel, body, pose, config)
        pose = res.pose
        info["residual_px"], info["lost"] = float(res.residual_px), bool(res.lost)
    body_io.apply_pose(obj, skel, pose)
    body_io.key_current_pose(obj, frame)
    obj["mocap_init_frame"] = int(frame)
    obj["mocap_init_pose"] = [float(v) for v in pose.as_vector()]
    obj["mocap_init_residual"] = -1.0 if info["residual_px"] is None else float(
        min(info["residual_px"], 1e3) if np.isfinite(info["residual_px"]) else 1e3)
    scene.mocap.initialised = True
    return frame, pose, info


class MOCAP_OT_initialise(bpy.types.Operator):
    """Initialise the body pose on one frame (from the posed armature, joint markers or a joints
    file), fitted to the images"""

    bl_idname = "mocap.initialise"
    bl_label = "Initialise Pose"
    bl_options = {'REGISTER', 'UNDO'}

    source: EnumProperty(name="From", items=SOURCES, default='ARMATURE')
    filepath: StringProperty(name="Joints File", subtype='FILE_PATH', default="")
    fit_images: BoolProperty(name="Fit to Images", default=True,
                             description="Refine the pose on the frame's images (hierarchical fit)")

    @classmethod
    def poll(cls, context):
        busy = busy_message()
        if busy:
            cls.poll_message_set(busy)
            return False
        scene = context.scene
        ok, why = track_ready(scene)
        if not ok and why not in ("Initialise the body pose first",):
            cls.poll_message_set(why)
            return False
        return True

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        scene = context.scene
        obj = scene.mocap.body_object
        try:
            if context.mode != 'OBJECT' and context.mode != 'POSE':
                bpy.ops.object.mode_set(mode='OBJECT')
            frame, _pose, info = initialise(scene, obj, self.source, self.filepath, self.fit_images)
        except MocapInputError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        msg = f"Initialised {obj.name} on frame {frame}"
        if info["joint_rms_m"] is not None:
            msg += f", joints fitted to {1000 * info['joint_rms_m']:.0f} mm rms"
        if info["residual_px"] is not None:
            msg += f", image residual {info['residual_px']:.2f} px"
        self.report({'WARNING'} if info["lost"] else {'INFO'},
                    msg + (" (the fit looks lost: check the pose)" if info["lost"] else ""))
        return {'FINISHED'}


CLASSES = (
    MOCAP_OT_initialise,
)
