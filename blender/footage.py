"""Footage in Blender: find the takes' files, match them to the rig cameras, bind them.

* :func:`list_footage` lists the videos / image-sequence folders of a take folder.
* :func:`match_footage` pairs camera names with footage paths (by name, else by order).
* :func:`bind_footage` loads each file as a Movie Clip, shows it as the camera's
  background image and stores its path / frame offset in ``object.mocap`` (see
  ``blender/props.py``), then sets the scene's fps and frame range.

The consistency checks (frame counts, fps, sizes) are ``core.video.open_footage``'s; run
them before :func:`bind_footage` so that a bad take leaves the scene unchanged.
"""
import os
import re

import bpy

from ..core.errors import FootageError
from ..core.video import IMAGE_EXTENSIONS, natural_key

VIDEO_EXTENSIONS = (".mp4", ".m4v", ".mov", ".avi", ".mkv", ".webm", ".mpg", ".mpeg",
                    ".mts", ".m2ts", ".wmv", ".ogv", ".mxf", ".dv")


def is_video_file(path):
    return os.path.splitext(path)[1].lower() in VIDEO_EXTENSIONS


def _is_image_file(path):
    return os.path.splitext(path)[1].lower() in IMAGE_EXTENSIONS


def _is_image_folder(path):
    try:
        return any(_is_image_file(f) for f in os.listdir(path))
    except OSError:
        return False


def list_footage(folder):
    """Footage items of a take folder, naturally sorted: video files and sub-folders that
    hold images (one image sequence per camera).  Raises FootageError if there is none."""
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        raise FootageError(f"footage folder {folder!r} does not exist")
    items = []
    for name in os.listdir(folder):
        p = os.path.join(folder, name)
        if os.path.isfile(p) and is_video_file(p):
            items.append(p)
        elif os.path.isdir(p) and _is_image_folder(p):
            items.append(p)
    if not items:
        raise FootageError(f"footage folder {folder!r} holds no video file "
                           f"({', '.join(VIDEO_EXTENSIONS[:4])}, ...) and no image-sequence "
                           f"sub-folder")
    return sorted(items, key=lambda p: natural_key(os.path.basename(p.rstrip("/\\"))))


def _stem(path):
    base = os.path.basename(os.fspath(path).rstrip("/\\"))
    return os.path.splitext(base)[0] if os.path.isfile(path) or "." in base else base


def _name_score(cam, path):
    """3: stem == camera name, 2: name appears as a token (not followed / preceded by a
    letter or digit, so 'cam1' does not match 'cam10'), 1: plain substring, 0: none."""
    stem, name = _stem(path).lower(), cam.lower()
    if not name:
        return 0
    if stem == name:
        return 3
    if re.search(r"(?<![0-9a-z])" + re.escape(name) + r"(?![0-9a-z])", stem):
        return 2
    if name in stem:
        return 1
    return 0


def match_footage(camera_names, paths):
    """Pair cameras with footage.

    Parameters: ``camera_names`` list[str] (rig order), ``paths`` list of footage paths.
    Returns ``(mapping, how)``: ``mapping`` dict camera name -> path (every camera), ``how``
    "name" when every camera matched a distinct file whose name contains the camera's
    name, else "order" (paths in natural sorted order, paired with the cameras in rig order;
    only when the counts agree).  Raises FootageError naming the cameras left without
    footage otherwise.
    """
    names = [str(n) for n in camera_names]
    paths = [os.fspath(p) for p in paths]
    if not names:
        raise FootageError("the rig has no cameras: import a camera rig first")
    mapping = {}
    for name in names:
        scored = [(_name_score(name, p), p) for p in paths]
        best = max((s for s, _ in scored), default=0)
        hits = [p for s, p in scored if s == best and s > 0]
        if len(hits) == 1:
            mapping[name] = hits[0]
    if len(mapping) == len(names) and len(set(mapping.values())) == len(names):
        return mapping, "name"
    if len(paths) == len(names):
        ordered = sorted(paths, key=lambda p: natural_key(os.path.basename(p.rstrip("/\\"))))
        return dict(zip(names, ordered)), "order"
    missing = [n for n in names if n not in mapping]
    raise FootageError(
        f"{len(paths)} footage item(s) for {len(names)} camera(s) and no footage named after "
        f"camera(s) {missing}: name the files after the cameras (e.g. {names[0]}.mp4) or give "
        f"one per camera")


def clip_path(path):
    """Path Blender's Movie Clip loader takes: the file itself, or an image folder's first
    image (Blender reads the numbered sequence from it)."""
    path = os.fspath(path)
    if os.path.isdir(path):
        images = sorted((f for f in os.listdir(path) if _is_image_file(f)), key=natural_key)
        if not images:
            raise FootageError(f"image folder {path!r} holds no image files")
        return os.path.join(path, images[0])
    return path


def load_clip(path):
    """Load (or reuse, when already loaded) the Movie Clip of a footage path."""
    return bpy.data.movieclips.load(os.path.abspath(clip_path(path)), check_existing=True)


def set_background_clip(cam_obj, clip, alpha=1.0):
    """Show ``clip`` behind ``cam_obj``'s view (one background image, reused)."""
    data = cam_obj.data
    data.show_background_images = True
    bg = None
    for b in data.background_images:
        if b.source == 'MOVIE_CLIP':
            bg = b
            break
    if bg is None:
        bg = data.background_images.new()
    bg.source = 'MOVIE_CLIP'
    bg.clip = clip
    bg.alpha = float(alpha)
    bg.show_background_image = True
    return bg


def set_scene_timing(scene, fps, frame_count):
    """Scene fps (integer fps + fps_base, 29.97 -> 30 / 1.001) and frame range
    ``[frame_start, frame_start + frame_count - 1]``."""
    if fps:
        rounded = max(1, int(round(fps)))
        scene.render.fps = rounded
        scene.render.fps_base = rounded / float(fps)
    scene.frame_end = scene.frame_start + max(1, int(frame_count)) - 1


def studio_plate(footage_path):
    """The studio layout's plate of ``footage_path``: ``<take>/plates/<same file name>`` next
    to ``<take>/videos/<file>`` when it exists, else None."""
    folder = os.path.dirname(footage_path)
    if os.path.basename(folder) == "videos":
        cand = os.path.join(os.path.dirname(folder), "plates", os.path.basename(footage_path))
        if os.path.exists(cand):
            return cand
    return None


def camera_name(obj):
    """The rig camera name of a camera object (``mocap_name`` on its data, else the
    object name: Blender may have suffixed the object name, e.g. ``cam01.001``)."""
    data = getattr(obj, "data", None)
    name = data.get("mocap_name") if data is not None else None
    return obj.name if name is None else str(name)


def bind_footage(scene, cam_objects, mapping, sources, offsets=None, alpha=1.0, frame_count=None):
    """Bind checked footage to the rig cameras.

    ``cam_objects`` list of camera objects (rig order), ``mapping`` camera name -> path,
    ``sources`` the ``core.video.FrameSource`` list from ``open_footage`` (same order),
    ``offsets`` optional dict name -> frame offset (default: keep the camera's),
    ``frame_count`` the scene frames the footage covers (default: the first camera's
    length; footage of different lengths: ``core.video.common_frames``' end).
    Returns the list of Movie Clips.
    """
    clips = []
    for obj, src in zip(cam_objects, sources):
        name = camera_name(obj)
        path = os.path.abspath(mapping[name])
        clip = load_clip(path)
        settings = obj.mocap
        if offsets and name in offsets:
            settings.frame_offset = int(offsets[name])
        settings.footage_path = path
        settings.footage_frames = int(src.frame_count)
        if not settings.plate_path:          # the studio layout's plate, shown in the panel
            settings.plate_path = studio_plate(path) or ""
        clip.frame_start = scene.frame_start
        clip.frame_offset = settings.frame_offset
        set_background_clip(obj, clip, alpha)
        clips.append(clip)
    if sources:
        fps = next((s.fps for s in sources if s.fps), None)
        n = sources[0].frame_count if frame_count is None else int(frame_count)
        set_scene_timing(scene, fps, n)
        scene.mocap.footage_fps = float(fps or 0.0)
        scene.mocap.footage_frames = int(n)
    return clips


def footage_status(scene, cam_objects):
    """``(ready, text)`` for the panels: e.g. (True, "3 cameras, 120 frames at 25 fps") or
    (False, "no footage for cam02")."""
    if not cam_objects:
        return False, "Import a camera rig first"
    missing = [camera_name(o) for o in cam_objects
               if not getattr(o, "mocap", None) or not o.mocap.footage_path]
    if missing:
        return False, "no footage for " + ", ".join(missing[:3]) + (" ..." if len(missing) > 3 else "")
    gone = [camera_name(o) for o in cam_objects if not os.path.exists(bpy.path.abspath(o.mocap.footage_path))]
    if gone:
        return False, "footage file missing for " + ", ".join(gone[:3])
    m = scene.mocap
    return True, "{} cameras, {} frames at {:g} fps".format(
        len(cam_objects), m.footage_frames, m.footage_fps)
