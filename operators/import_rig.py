"""File > Import > Mocap Camera Rig: a calibration file -> Blender cameras.

Thin: ``core.calib_io.load_calibration`` reads the file (every check happens there,
before the scene is touched), then ``blender.cameras.sync_rig`` creates or updates one
camera object per calibrated camera (re-importing updates, never duplicates).
EasyMocap's ``intri.yml`` / ``extri.yml`` pair: pick either file, the other is found as a
sibling (or give it as ``extra_filepath``).
"""
import os

import bpy
from bpy.props import EnumProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from ..blender import cameras as rig_cameras
from ..core import calib_io
from ..core.errors import MocapInputError

CALIBRATION_EXTENSIONS = (".toml", ".yml", ".yaml", ".txt", ".xml")


def import_rig_files(scene, filepath, extra=None, units="auto", image_size=None,
                     collection_name=None):
    """Load a calibration and sync it into ``scene``'s rig; returns the camera objects.

    ``filepath`` calibration file, ``extra`` the other file of an EasyMocap pair (None:
    sibling found automatically), ``units`` "auto" / "m" / "mm", ``image_size`` (w, h)
    for formats that do not store it (EasyMocap) or None.  Raises MocapInputError (the
    scene is then unchanged: everything is loaded and checked before the first change).
    """
    filepath = os.fspath(filepath)
    if not os.path.isfile(filepath):
        raise MocapInputError(f"calibration file {filepath!r} does not exist")
    if extra is not None and not os.path.isfile(os.fspath(extra)):
        raise MocapInputError(f"calibration file {os.fspath(extra)!r} does not exist")
    cams = calib_io.load_calibration(filepath, extra=extra, units=units, image_size=image_size)
    missing = [c.name for c in cams if c.size is None]
    if missing:
        raise MocapInputError(
            f"{filepath}: no image size for camera(s) {missing} (this format does not store "
            f"it): give the image width and height")
    if collection_name is None:
        collection_name = rig_collection_name(scene)
    objs, coll = rig_cameras.sync_rig(scene, cams, collection_name=collection_name, return_collection=True)
    settings = getattr(scene, "mocap", None)
    if settings is not None:
        settings.calibration_path = os.path.abspath(filepath)
        # the collection's real name: Blender suffixes it (".001") when another scene of the
        # file has a collection of that name
        settings.rig_collection = coll.name
    return objs


def rig_collection_name(scene):
    """The name of ``scene``'s rig collection (``scene.mocap.rig_collection``, else the default)."""
    settings = getattr(scene, "mocap", None)
    name = settings.rig_collection if settings is not None else ""
    return name or rig_cameras.DEFAULT_COLLECTION


def rig_objects(scene):
    """The rig's camera objects in calibration order (empty list when no rig)."""
    return rig_cameras.find_rig_objects(scene, rig_collection_name(scene))


class MOCAP_OT_import_rig(bpy.types.Operator, ImportHelper):
    """Import a multi-camera calibration (Pose2Sim / anipose / FreeMoCap TOML, EasyMocap /
    OpenCV yml, Qualisys) as Blender cameras"""

    bl_idname = "mocap.import_rig"
    bl_label = "Import Camera Rig"
    bl_options = {'REGISTER', 'UNDO'}

    filename_ext = ".toml"
    filter_glob: StringProperty(default="*.toml;*.yml;*.yaml;*.txt;*.xml", options={'HIDDEN'})
    extra_filepath: StringProperty(
        name="Second File",
        description=("Other file of an EasyMocap intri.yml / extri.yml pair (empty: the "
                     "sibling is found automatically)"),
        subtype='FILE_PATH', default="",
    )
    units: EnumProperty(
        name="Units",
        description="Length unit of the calibration's translations",
        items=(
            ('AUTO', "Auto", "Millimetres when the cameras are more than 50 units away, else metres"),
            ('M', "Metres", "Translations are in metres"),
            ('MM', "Millimetres", "Translations are in millimetres"),
        ),
        default='AUTO',
    )
    image_width: IntProperty(
        name="Image Width", min=0, default=0,
        description="Footage width in pixels, for formats that do not store it (0: from the file)")
    image_height: IntProperty(
        name="Image Height", min=0, default=0,
        description="Footage height in pixels, for formats that do not store it (0: from the file)")

    @classmethod
    def poll(cls, context):
        if context.scene is None:
            cls.poll_message_set("No active scene")
            return False
        if context.mode != 'OBJECT':
            cls.poll_message_set("Switch to Object Mode first")
            return False
        return True

    def invoke(self, context, event):
        if self.properties.is_property_set("filepath") and self.filepath:
            # Dropped on the 3D View (FileHandler): import straight away (undoable).
            return self.execute(context)
        return ImportHelper.invoke(self, context, event)

    def execute(self, context):
        size = None
        if self.image_width > 0 and self.image_height > 0:
            size = (self.image_width, self.image_height)
        try:
            objs = import_rig_files(
                context.scene, bpy.path.abspath(self.filepath),
                extra=bpy.path.abspath(self.extra_filepath) if self.extra_filepath else None,
                units=self.units.lower(), image_size=size)
        except MocapInputError as ex:
            self.report({'ERROR'}, str(ex))
            return {'CANCELLED'}
        self.report({'INFO'}, "Imported {} camera(s) from {}".format(
            len(objs), os.path.basename(self.filepath)))
        return {'FINISHED'}

    def draw(self, _context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(self, "units")
        layout.prop(self, "extra_filepath")
        col = layout.column(align=True)
        col.prop(self, "image_width")
        col.prop(self, "image_height")


CLASSES = (MOCAP_OT_import_rig,)
