"""The actor's body model, saved once and reused for every take of the same actor
(``mocap.save_body_model``, ``mocap.load_body_model``, ``mocap.mark_body_asset``).

* **Save Body Model** writes the scene's body armature (segment lengths and the cone sizes
  stored on its bones, edits included) as a body-model JSON file
  (``core.sizing.save_body_model``, the file ``cli.py track`` writes as ``body_model.json``
  and reads with ``--body-model``).  An existing file is only replaced with ``overwrite``.
* **Load Body Model** builds a new body armature from such a file (the scene's body is
  kept unless ``replace``); it needs initialising (Initialise Pose, or Automatic Start with
  *Use Body Sizes*, which finds, orients and poses it without re-sizing).

A loaded or asset-marked body is flagged ``mocap_keep_sizes`` (``blender.body_io.KEEP_SIZES``,
a check box in the Body panel): Track then does not re-size its cones to the first frame's
silhouettes.
* **Mark Body as Asset** marks the body armature as an asset (tagged ``mocap body``, the
  actor's stature in the description): saved in a library .blend, it appears in the Asset
  Browser of every file, and dragged into another take it is a body armature again (the
  sizes travel on its bones; Update Cones rebuilds the cone meshes if they were left
  behind).
"""
import os

import bpy
from bpy.props import BoolProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from ..blender import armature
from ..blender import body_io
from ..blender.jobs import poll_job_free
from ..blender.op_helpers import build_in_object_mode, replace_body_property
from ..core import body as bd
from ..core.errors import MocapInputError
from ..core.sizing import load_body_model, save_body_model

ASSET_TAG = "mocap body"


def _body(scene):
    obj = getattr(getattr(scene, "mocap", None), "body_object", None)
    if not body_io.is_body(obj):
        raise MocapInputError("the scene has no body armature (Build Body, Automatic Start or Load Body Model)")
    return obj


def save_model_file(scene, filepath, overwrite=False):
    """Write the scene's body model to ``filepath``; returns the armature.  Refuses to
    replace an existing file unless ``overwrite``."""
    obj = _body(scene)
    if os.path.exists(filepath) and not overwrite:
        raise MocapInputError(f"{filepath} exists: tick Overwrite to replace it")
    skel, body, model = body_io.read_model(obj)
    save_body_model(filepath, skel, body, extra={"armature": obj.name, "model": model,
                                                 "blend_file": bpy.data.filepath or None})
    return obj


def load_model_file(scene, filepath, replace=False):
    """Build a body armature from a body-model file; returns it (the scene's body).  The
    file is read and checked before anything in the scene changes."""
    skel, body = load_body_model(filepath)
    model = len(body)
    if model not in bd.MODELS:
        raise MocapInputError(f"body model {filepath}: {model} cones (expected 17 or 24)")
    old = scene.mocap.body_object
    name = os.path.splitext(os.path.basename(filepath))[0] or armature.ARMATURE_NAME
    if old is not None and replace:
        name = old.name
        armature.remove_armature(old)
    obj = armature.build_armature(scene, skel, body, name=name, replace=False)
    body_io.store_model(obj, skel, body, model)
    obj[body_io.KEEP_SIZES] = True
    scene.mocap.body_object = obj
    scene.mocap.model_variant = str(model)
    scene.mocap.initialised = False
    return obj


def mark_asset(scene):
    """Mark the scene's body armature as an asset (tag ``ASSET_TAG``); returns it."""
    obj = _body(scene)
    skel, body, model = body_io.read_model(obj)
    if obj.asset_data is None:
        obj.asset_mark()
    obj.asset_data.description = (f"Markerless Mocap body model: {bd.stature(skel):.2f} m, "
                                  f"{model} cones")
    if ASSET_TAG not in obj.asset_data.tags:
        obj.asset_data.tags.new(ASSET_TAG)
    obj[body_io.KEEP_SIZES] = True          # wherever it is reused, it is this actor's model
    return obj


def _poll_body(cls, context):
    if not poll_job_free(cls, context):
        return False
    obj = getattr(getattr(context.scene, "mocap", None), "body_object", None)
    if not body_io.is_body(obj):
        cls.poll_message_set("Build or load the body first")
        return False
    return True


class MOCAP_OT_save_body_model(bpy.types.Operator, ExportHelper):
    """Save the body (segment lengths and cone sizes) as a body-model file, to start the
    next takes of this actor with it (Load Body Model)"""

    bl_idname = "mocap.save_body_model"
    bl_label = "Save Body Model"
    bl_options = {'REGISTER'}

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={'HIDDEN'})
    overwrite: BoolProperty(name="Overwrite", default=False, description="Replace an existing file")

    @classmethod
    def poll(cls, context):
        return _poll_body(cls, context)

    def execute(self, context):
        path = bpy.path.abspath(self.filepath)
        try:
            obj = save_model_file(context.scene, path, overwrite=self.overwrite)
        except MocapInputError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        except OSError as e:
            self.report({'ERROR'}, f"cannot write {path}: {e}")
            return {'CANCELLED'}
        self.report({'INFO'}, f"Saved the body model of {obj.name} to {path}")
        return {'FINISHED'}


class MOCAP_OT_load_body_model(bpy.types.Operator, ImportHelper):
    """Build a body armature from a body-model file saved from an earlier take of this actor"""

    bl_idname = "mocap.load_body_model"
    bl_label = "Load Body Model"
    bl_options = {'REGISTER', 'UNDO'}

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={'HIDDEN'})
    replace: replace_body_property()

    @classmethod
    def poll(cls, context):
        return poll_job_free(cls, context, need_settings=True)

    def execute(self, context):
        obj, kept = build_in_object_mode(self, context, lambda: load_model_file(
            context.scene, bpy.path.abspath(self.filepath), replace=self.replace))
        if obj is None:
            return {'CANCELLED'}
        self.report({'INFO'}, f"Built {obj.name} from {self.filepath}: initialise its pose before "
                              f"tracking{kept}")
        return {'FINISHED'}


class MOCAP_OT_mark_body_asset(bpy.types.Operator):
    """Mark the body armature as an asset: saved in an asset library, this actor's body is in
    the Asset Browser of every take"""

    bl_idname = "mocap.mark_body_asset"
    bl_label = "Mark Body as Asset"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return _poll_body(cls, context)

    def execute(self, context):
        try:
            obj = mark_asset(context.scene)
        except MocapInputError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        self.report({'INFO'}, f"{obj.name} is an asset ({obj.asset_data.description}); save the file "
                              f"in an asset library to reuse it")
        return {'FINISHED'}


CLASSES = (
    MOCAP_OT_save_body_model,
    MOCAP_OT_load_body_model,
    MOCAP_OT_mark_body_asset,
)
