"""File > Export > Mocap Camera Rig: the Blender rig cameras -> Pose2Sim / anipose TOML.

Thin: ``blender.rig_io.export_rig_file``: ``blender.cameras.read_rig`` (honours cameras moved
or edited in Blender), then ``core.calib_io.save_toml`` (atomic write).
"""
import bpy
from bpy.props import StringProperty
from bpy_extras.io_utils import ExportHelper

from ..blender.rig_io import export_rig_file, rig_objects
from ..core.errors import MocapInputError


class MOCAP_OT_export_rig(bpy.types.Operator, ExportHelper):
    """Export the rig cameras as a Pose2Sim / anipose TOML calibration"""

    bl_idname = "mocap.export_rig"
    bl_label = "Export Camera Rig"
    bl_options = {'REGISTER'}

    filename_ext = ".toml"
    filter_glob: StringProperty(default="*.toml", options={'HIDDEN'})

    @classmethod
    def poll(cls, context):
        if context.scene is None:
            cls.poll_message_set("No active scene")
            return False
        if not rig_objects(context.scene):
            cls.poll_message_set("Import a camera rig first")
            return False
        return True

    def execute(self, context):
        path = bpy.path.abspath(self.filepath)
        try:
            cams = export_rig_file(context.scene, path)
        except MocapInputError as ex:
            self.report({'ERROR'}, str(ex))
            return {'CANCELLED'}
        except OSError as ex:
            self.report({'ERROR'}, f"cannot write {path!r}: {ex}")
            return {'CANCELLED'}
        self.report({'INFO'}, "Exported {} camera(s) to {}".format(len(cams), path))
        return {'FINISHED'}


CLASSES = (MOCAP_OT_export_rig,)
