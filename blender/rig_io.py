"""The scene's camera rig as the add-on's settings name it, and calibration files in and out.

``rig_objects(scene)`` is the rig every step reads (its collection is
``scene.mocap.rig_collection``, else ``blender.cameras.DEFAULT_COLLECTION``).
:func:`import_rig_files` / :func:`export_rig_file` are what ``mocap.import_rig`` /
``mocap.export_rig`` and ``cli.py rig`` run: ``core.calib_io`` reads and checks the file
before the scene is touched, ``blender.cameras`` creates, updates and reads the camera
objects.
"""
import os

from ..core import calib_io
from ..core.errors import MocapInputError
from . import cameras as rig_cameras


def rig_collection_name(scene):
    """The name of ``scene``'s rig collection (``scene.mocap.rig_collection``, else the default)."""
    settings = getattr(scene, "mocap", None)
    name = settings.rig_collection if settings is not None else ""
    return name or rig_cameras.DEFAULT_COLLECTION


def rig_objects(scene):
    """The rig's camera objects in calibration order (empty list when no rig)."""
    return rig_cameras.find_rig_objects(scene, rig_collection_name(scene))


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


def export_rig_file(scene, filepath, collection_name=None):
    """Write ``scene``'s rig as TOML to ``filepath`` (atomic); returns the ``list[Camera]``
    written.  Raises MocapInputError when the scene has no rig camera."""
    if collection_name is None:
        collection_name = rig_collection_name(scene)
    objs = rig_cameras.find_rig_objects(scene, collection_name)
    if not objs:
        raise MocapInputError(f"scene {scene.name!r} has no rig camera to export "
                              f"(collection {collection_name!r} is empty or missing)")
    cams = rig_cameras.read_rig(objs, scene=scene)
    calib_io.save_toml(cams, os.fspath(filepath))
    return cams
