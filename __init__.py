"""Markerless Mocap: Blender registration only.

Everything else lives in sub-packages (``core`` engine, ``blender`` bpy helpers,
``operators``, ``panels``).  Each operator / panel module exposes a ``CLASSES`` tuple,
registered in the order listed here.  To add an operator module ``operators/<name>.py``,
add its name to ``OPERATOR_NAMES`` (one line); it is imported explicitly (an ImportError is
an error, never skipped).
"""
import importlib

import bpy

from .blender import props
from .panels import animation as animation_panel
from .panels import batch as batch_panel
from .panels import main as main_panel
from .panels import retarget as retarget_panel

# operators/<name>.py, one line each, in registration order (each exposes ``CLASSES``).
OPERATOR_NAMES = (
    "import_rig",
    "export_rig",
    "import_footage",
    "studio",
    "build_body",
    "body_model",
    "initialise",
    "auto_init",
    "detect_start",
    "track",
    "apply_refined_rig",
    "clean",
    "retarget",
    "bone_map",
    "export_anim",
    "stop_job",
    "batch",
)
OPERATOR_MODULES = tuple(importlib.import_module("." + name, __package__ + ".operators")
                         for name in OPERATOR_NAMES)
PANEL_MODULES = (
    main_panel,
    animation_panel,   # sub-panels of main_panel's MOCAP_PT_output: after it
    retarget_panel,
    batch_panel,       # a sub-panel of main_panel's MOCAP_PT_main
)


class MOCAP_FH_calibration(bpy.types.FileHandler):
    """Drop a calibration file on the 3D View to import it as the camera rig."""

    bl_idname = "MOCAP_FH_calibration"
    bl_label = "Mocap camera rig"
    bl_import_operator = "mocap.import_rig"
    bl_file_extensions = ".toml;.yml;.yaml;.txt"

    @classmethod
    def poll_drop(cls, context):
        area = context.area
        return area is not None and area.type == 'VIEW_3D'


def _menu_import(self, _context):
    self.layout.operator("mocap.import_rig", text="Mocap Camera Rig (.toml/.yml/.txt)")
    self.layout.operator("mocap.import_footage", text="Mocap Footage (videos / image sequences)")


def _menu_export(self, _context):
    self.layout.operator("mocap.export_rig", text="Mocap Camera Rig (.toml)")
    self.layout.operator("mocap.export_motion", text="Mocap Motion (.bvh/.fbx/.trc)")


def _all_classes():
    classes = list(props.CLASSES)
    for mod in OPERATOR_MODULES:
        classes.extend(mod.CLASSES)
    for mod in PANEL_MODULES:
        classes.extend(mod.CLASSES)
    classes.append(MOCAP_FH_calibration)
    return classes


def register():
    for cls in _all_classes():
        bpy.utils.register_class(cls)
    props.register_pointers()
    bpy.types.TOPBAR_MT_file_import.append(_menu_import)
    bpy.types.TOPBAR_MT_file_export.append(_menu_export)


def unregister():
    bpy.types.TOPBAR_MT_file_export.remove(_menu_export)
    bpy.types.TOPBAR_MT_file_import.remove(_menu_import)
    props.unregister_pointers()
    for cls in reversed(_all_classes()):
        bpy.utils.unregister_class(cls)
