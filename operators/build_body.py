"""Build Body: the cone-model armature of the take (``mocap.build_body``, ``mocap.update_cones``).

``mocap.build_body`` creates the armature (``blender.armature.build_armature``: bones named
per H-Anim, twist bones visible, one cone mesh per primitive parented to its bone) for the
17- or 24-primitive model of ``scene.mocap.model_variant``.  Proportions: fitted to joint
centres (``core.tracker.fit_skeleton_to_joints``) when some are available, an init-joints
file or joint markers (``blender.joint_markers``) on the current frame, else the generic
adult scaled to ``height``.  An existing body is never overwritten unless ``replace``
(without it a new armature with a unique name is built and the old one kept).  The new
body is ``scene.mocap.body_object``; it needs initialising (``scene.mocap.initialised`` is
cleared).

Cone sizes live on the bones (custom property ``mocap_cones``: ``a``, ``b``, ``taper``,
``h``, ``offset``, metres); after editing them ``mocap.update_cones`` rebuilds the meshes
(and Track uses the edited sizes).
"""
import bpy
from bpy.props import EnumProperty, FloatProperty, StringProperty

from ..blender import armature
from ..blender import body_io
from ..blender import cameras as rig_cameras
from ..blender.op_helpers import build_in_object_mode, replace_body_property
from ..blender.rig_io import rig_objects
from ..core import body as bd
from ..core import skeleton as sk
from ..core.errors import MocapInputError
from ..core.joints import REQUIRED_INIT_JOINTS
from ..core.pipeline import load_init_joints
from ..core.tracker import fit_pose_to_joints, fit_skeleton_to_joints

PROPORTIONS = (
    ('AUTO', "Automatic", "Joints file if given, else joint markers on the current frame, else the height"),
    ('HEIGHT', "Height", "Generic adult proportions scaled to the height"),
    ('FILE', "Joints File", "Fit the segment lengths to an init-joints JSON file"),
    ('MARKERS', "Joint Markers", "Fit the segment lengths to the joint markers on the current frame"),
)


def _marker_joints(scene):
    from ..blender import joint_markers
    objs = rig_objects(scene)
    if not objs:
        return {}
    cams = rig_cameras.read_rig(objs, scene=scene)
    joints, _ = joint_markers.markers_joints(scene, objs, cams, scene.frame_current)
    return joints


def body_joints(scene, proportions='AUTO', filepath=""):
    """``(joints dict or None, source text)`` used to size the body."""
    if proportions == 'HEIGHT':
        return None, "height"
    if proportions == 'FILE' or (proportions == 'AUTO' and filepath):
        if not filepath:
            raise MocapInputError("build body: choose an init-joints file")
        objs = rig_objects(scene)
        cams = rig_cameras.read_rig(objs, scene=scene) if objs else None
        _, joints = load_init_joints(bpy.path.abspath(filepath), cams)
        return joints, "joints file"
    joints = _marker_joints(scene)
    missing = [n for n in REQUIRED_INIT_JOINTS if n not in joints]
    if not missing:
        return joints, "joint markers"
    if proportions == 'MARKERS':
        raise MocapInputError(f"frame {scene.frame_current}: joint markers missing (or in fewer than two "
                              f"cameras) for {', '.join(missing)}")
    return None, "height"


def build_body(scene, model=None, height=1.75, proportions='AUTO', filepath="", replace=False):
    """Build the body armature; returns ``(object, source text)``.  See the module doc."""
    model = int(model if model is not None else scene.mocap.model_variant)
    if not 1.0 <= height <= 2.5:
        raise MocapInputError(f"build body: height {height:.2f} m is outside 1.0-2.5 m")
    joints, source = body_joints(scene, proportions, filepath)
    skel = fit_skeleton_to_joints(joints) if joints else sk.Skeleton.generic(height)
    body = bd.make_body(skel, model)
    old = scene.mocap.body_object
    name = armature.ARMATURE_NAME
    if old is not None and replace:
        name = old.name
        armature.remove_armature(old)
    obj = armature.build_armature(scene, skel, body, name=name, replace=False)
    body_io.store_model(obj, skel, body, model)
    if joints:
        pose, _ = fit_pose_to_joints(skel, joints)
        body_io.apply_pose(obj, skel, pose)
    scene.mocap.body_object = obj
    scene.mocap.initialised = False
    return obj, source


class MOCAP_OT_build_body(bpy.types.Operator):
    """Build the cone-model armature of the actor (17 or 24 primitives)"""

    bl_idname = "mocap.build_body"
    bl_label = "Build Body"
    bl_options = {'REGISTER', 'UNDO'}

    height: FloatProperty(name="Height", default=1.75, min=1.0, max=2.5, unit='LENGTH',
                          description="Actor height for the generic proportions")
    proportions: EnumProperty(name="Proportions", items=PROPORTIONS, default='AUTO')
    filepath: StringProperty(name="Joints File", subtype='FILE_PATH', default="",
                             description="Init-joints JSON to fit the segment lengths to")
    replace: replace_body_property()

    @classmethod
    def poll(cls, context):
        if getattr(context.scene, "mocap", None) is None:
            cls.poll_message_set("Add-on settings missing")
            return False
        return True

    def execute(self, context):
        scene = context.scene
        built, kept = build_in_object_mode(self, context, lambda: build_body(
            scene, height=self.height, proportions=self.proportions, filepath=self.filepath,
            replace=self.replace))
        if built is None:
            return {'CANCELLED'}
        obj, source = built
        self.report({'INFO'}, f"Built {obj.name}: {scene.mocap.model_variant} primitives, proportions "
                              f"from {source}{kept}")
        return {'FINISHED'}


class MOCAP_OT_update_cones(bpy.types.Operator):
    """Rebuild the cone meshes of the body from the sizes stored on its bones (custom property
    mocap_cones)"""

    bl_idname = "mocap.update_cones"
    bl_label = "Update Cones"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        m = getattr(context.scene, "mocap", None)
        if m is None or m.body_object is None:
            cls.poll_message_set("Build the body first")
            return False
        return True

    def execute(self, context):
        obj = context.scene.mocap.body_object
        try:
            n = body_io.update_cone_meshes(obj)
        except MocapInputError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        self.report({'INFO'}, f"Rebuilt {n} cones of {obj.name}")
        return {'FINISHED'}


CLASSES = (
    MOCAP_OT_build_body,
    MOCAP_OT_update_cones,
)
