"""File > Import > Mocap Footage: one video / image sequence per rig camera.

Pick a take folder (its videos and image-sequence sub-folders) or several files.  Each is
matched to a rig camera by name (the file name contains the camera name, e.g.
``take1_cam01.mp4`` -> ``cam01``), else, when the counts agree, by sorted order (reported).
``core.video.open_footage`` checks frame counts, fps and image sizes first; on any problem
the operator reports it and the scene is left unchanged.  Footage at another resolution than
its camera's calibration, or a few pixels cropped or padded, is fitted (the camera object
follows the footage's size) and the report says what was done.  Then each footage becomes a Movie
Clip shown as its camera's background image, its path and frame offset are stored in
``object.mocap`` (for the tracker), and the scene's fps and frame range follow the footage
(lengths may differ by a few frames: the range is the frames every camera has, with the
cameras' frame offsets).
"""
import os

import bpy
from bpy.props import BoolProperty, CollectionProperty, FloatProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from ..blender import cameras as rig_cameras
from ..blender import footage as bfootage
from ..blender.rig_io import rig_collection_name, rig_objects
from ..core import video
from ..core.errors import FootageError, MocapInputError


def footage_paths(directory, filenames=()):
    """Footage items from a file-browser selection: the selected files (videos or images
    inside image-sequence folders count as their folder), else the folder's content."""
    directory = os.fspath(directory or "")
    names = [f for f in filenames if f]
    if not names:
        return bfootage.list_footage(directory)
    items = []
    for f in names:
        p = os.path.join(directory, f)
        if not os.path.exists(p):
            raise FootageError(f"footage {p!r} does not exist")
        if os.path.isfile(p) and not bfootage.is_video_file(p):
            # An image: the camera's footage is its folder (an image sequence).
            p = os.path.dirname(p)
        if p not in items:
            items.append(p)
    return items


def import_footage(scene, paths, fps=30.0):
    """Match ``paths`` to ``scene``'s rig cameras, check them and bind them.

    ``fps`` is the frame rate of image sequences when no video of the rig states one
    (mixed with videos, sequences take the videos' rate: ``core.video.take_fps``).

    Returns ``(mapping, how, sources_info, notes)``: camera name -> path, "name" /
    "order", a list of ``(camera, frame_count, fps, (w, h))`` and what the user should
    know: rig cameras whose calibrated image size is not their footage's (the same picture
    at another resolution, or a few pixels cropped / padded:
    ``core.video.fit_camera_to_footage``; the camera objects follow the footage's size),
    footage lengths that differ (the scene range is the frames every camera has, with the
    cameras' frame offsets: ``core.video.common_frames``; lengths more than 10% apart with
    no offset set are refused).  Raises MocapInputError
    (FootageError) before any change to the scene.
    """
    objs = rig_objects(scene)
    if not objs:
        raise MocapInputError("no camera rig in the scene: import a camera rig first")
    cams = rig_cameras.read_rig(objs, scene=scene)
    names = [c.name for c in cams]
    mapping, how = bfootage.match_footage(names, paths)
    sources = video.open_footage({n: mapping[n] for n in names}, cams, fps=None, check_size=False,
                                 same_length=False)
    try:
        video.take_fps(names, sources, None, default=fps, how=None)
        fitted, notes = video.fit_cameras_to_footage(cams, sources)
        _, end, length_note = video.common_frames(
            names, [s.frame_count for s in sources], [int(o.mocap.frame_offset) for o in objs],
            how="set their Frame Offset (Footage panel) and import again")
        notes += [length_note] if length_note else []
        info = [(n, s.frame_count, s.fps, tuple(s.size)) for n, s in zip(names, sources)]
        if notes:
            rig_cameras.sync_rig(scene, fitted, collection_name=rig_collection_name(scene))
        bfootage.bind_footage(scene, objs, mapping, sources, frame_count=end)
    finally:
        for s in sources:
            s.close()
    return mapping, how, info, notes


class MOCAP_OT_import_footage(bpy.types.Operator, ImportHelper):
    """Load one video or image sequence per rig camera as its background footage"""

    bl_idname = "mocap.import_footage"
    bl_label = "Import Footage"
    bl_options = {'REGISTER', 'UNDO'}

    directory: StringProperty(subtype='DIR_PATH', options={'HIDDEN', 'SKIP_SAVE'})
    files: CollectionProperty(type=bpy.types.OperatorFileListElement,
                              options={'HIDDEN', 'SKIP_SAVE'})
    filter_movie: BoolProperty(default=True, options={'HIDDEN'})
    filter_image: BoolProperty(default=True, options={'HIDDEN'})
    filter_folder: BoolProperty(default=True, options={'HIDDEN'})
    sequence_fps: FloatProperty(
        name="Image Sequence FPS", default=30.0, min=1.0, max=1000.0,
        description="Frame rate given to image sequences when no video carries one "
                    "(sequences imported with videos take the videos' rate)")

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
        directory = bpy.path.abspath(self.directory) if self.directory else ""
        if not directory and self.filepath:
            directory = os.path.dirname(bpy.path.abspath(self.filepath))
        try:
            paths = footage_paths(directory, [f.name for f in self.files])
            mapping, how, info, notes = import_footage(context.scene, paths, fps=self.sequence_fps)
        except MocapInputError as ex:
            self.report({'ERROR'}, str(ex))
            return {'CANCELLED'}
        if how == "order":
            self.report({'WARNING'}, "File names do not name the cameras; matched by sorted "
                        "order: " + ", ".join("{} <- {}".format(n, os.path.basename(p))
                                              for n, p in mapping.items()))
        for note in notes:
            self.report({'WARNING'}, note)
        n, frames, fps, size = info[0]
        self.report({'INFO'}, "Footage for {} camera(s): {} frames at {:g} fps".format(
            len(info), frames, fps or 0.0))
        return {'FINISHED'}


CLASSES = (MOCAP_OT_import_footage,)
