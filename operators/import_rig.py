"""File > Import > Mocap Camera Rig: a calibration file -> Blender cameras.

Thin: ``blender.rig_io.import_rig_files``: ``core.calib_io.load_calibration`` reads the file
(every check happens there, before the scene is touched), then ``blender.cameras.sync_rig``
creates or updates one camera object per calibrated camera (re-importing updates, never
duplicates).
EasyMocap's ``intri.yml`` / ``extri.yml`` pair: pick either file, the other is found as a
sibling (or give it as ``extra_filepath``).
"""
import os

import bpy
from bpy.props import EnumProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from ..blender.rig_io import import_rig_files
from ..core.errors import MocapInputError

CALIBRATION_EXTENSIONS = (".toml", ".yml", ".yaml", ".txt", ".xml")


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
