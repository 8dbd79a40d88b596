"""Joint markers: Movie Clip tracks named after the joints, triangulated to 3-D.

The artist places, in each camera's Movie Clip (the footage bound by Import Footage), a
track named after a joint of ``core.joints.TRC_JOINTS`` (``l_knee``, ...) with a marker
on the frame to initialise.  A joint seen in at least two cameras is triangulated with
the cameras' calibration (``core.triangulate``: DLT over undistorted pixels, refined on
the reprojection error).

Conventions.  A Blender marker ``co`` is normalised to the clip size with (0, 0) the
bottom-left *corner* of the image; OpenCV pixels have (0, 0) the centre of the top-left
pixel, so ``u = x W - 0.5``, ``v = (1 - y) H - 0.5`` (:func:`marker_to_pixel`).  The clip
frame of scene frame ``f`` is ``f - clip.frame_start + 1`` (Blender's remap; the clip's
``frame_offset`` selects which footage image is shown there, the markers sit on that image).
"""
import numpy as np

from ..core.errors import MocapInputError
from ..core.joints import TRC_JOINTS
from ..core.triangulate import triangulate_point


# ----------------------------------------------------------------------------- no bpy

def triangulate_joints(cameras, observations, max_rms_px=None):
    """Triangulate the joints seen in >= 2 cameras (``core.triangulate.triangulate_point``:
    DLT on undistorted pixels + reprojection refinement through the full camera model).

    ``cameras`` list of core.camera.Camera; ``observations`` dict joint -> {camera name:
    (u, v) OpenCV pixels, as seen in the footage}.  Returns ``(joints dict name -> (3,)
    metres, rms dict name -> px)``; joints in fewer than 2 (known) cameras are left out.
    With ``max_rms_px``, a joint whose reprojection rms exceeds it raises MocapInputError
    (a marker on the wrong joint / frame).
    """
    by_name = {c.name: c for c in cameras}
    joints, rms = {}, {}
    for joint, obs in observations.items():
        names = [n for n in obs if n in by_name]
        if len(names) < 2:
            continue
        uv = np.array([obs[n] for n in names], float)
        try:
            X, e = triangulate_point([by_name[n] for n in names], uv)
        except MocapInputError as err:
            raise MocapInputError(f"joint marker {joint!r}: {err}") from err
        if max_rms_px is not None and e > max_rms_px:
            raise MocapInputError(f"joint marker {joint!r}: the markers of cameras {', '.join(names)} "
                                  f"disagree by {e:.1f} px rms (max {max_rms_px:g}): check them")
        joints[joint], rms[joint] = X, e
    return joints, rms


def marker_to_pixel(co, size):
    """Blender normalised marker ``co`` (x, y) -> OpenCV pixel (u, v) for ``size`` (W, H)."""
    W, H = size
    return np.array([co[0] * W - 0.5, (1.0 - co[1]) * H - 0.5])


def pixel_to_marker(uv, size):
    """Inverse of :func:`marker_to_pixel`."""
    W, H = size
    return np.array([(uv[0] + 0.5) / W, 1.0 - (uv[1] + 0.5) / H])


# ----------------------------------------------------------------------------- bpy side

def camera_clip(cam_obj):
    """The Movie Clip shown behind a rig camera (Import Footage sets it), or None."""
    data = getattr(cam_obj, "data", None)
    if data is None or not hasattr(data, "background_images"):
        return None
    for bg in data.background_images:
        if bg.source == 'MOVIE_CLIP' and bg.clip is not None:
            return bg.clip
    return None


def clip_frame(clip, scene_frame):
    """Clip frame (marker frame number) of a scene frame."""
    return int(scene_frame) - int(clip.frame_start) + 1


def marker_observations(cam_objects, scene_frame, camera_names=None):
    """``{joint: {camera name: (u, v)}}`` from the tracks named after TRC_JOINTS in each
    camera's Movie Clip, on ``scene_frame`` (muted / missing markers are skipped).

    ``camera_names`` (same order as ``cam_objects``) default to the ``mocap_name`` of the
    camera data, else the object name.  Pixel size: the camera's calibrated size
    (``mocap_size``), else the clip's size.
    """
    out = {}
    for k, obj in enumerate(cam_objects):
        clip = camera_clip(obj)
        if clip is None:
            continue
        if camera_names is not None:
            name = camera_names[k]
        else:
            name = str(obj.data.get("mocap_name", obj.name))
        size = obj.data.get("mocap_size")
        size = (int(size[0]), int(size[1])) if size is not None else tuple(clip.size)
        if size[0] <= 0 or size[1] <= 0:
            continue
        cf = clip_frame(clip, scene_frame)
        for track in clip.tracking.tracks:
            if track.name not in TRC_JOINTS:
                continue
            m = track.markers.find_frame(cf, exact=True)
            if m is None or m.mute:
                continue
            out.setdefault(track.name, {})[name] = tuple(marker_to_pixel(m.co, size))
    return out


def markers_joints(scene, cam_objects, cameras, scene_frame, max_rms_px=20.0):
    """Triangulated joints on ``scene_frame`` from the joint markers; ``(joints, rms)``
    (see :func:`triangulate_joints`)."""
    obs = marker_observations(cam_objects, scene_frame, [c.name for c in cameras])
    return triangulate_joints(cameras, obs, max_rms_px=max_rms_px)


def add_joint_marker(clip, joint, scene_frame, uv, size):
    """Put a marker for ``joint`` at OpenCV pixel ``uv`` on ``scene_frame`` (creating the
    track named ``joint`` if needed).  Returns the track (used by tests and scripts)."""
    if joint not in TRC_JOINTS:
        raise MocapInputError(f"unknown joint {joint!r} (known: {', '.join(TRC_JOINTS)})")
    track = clip.tracking.tracks.get(joint)
    if track is None:
        track = clip.tracking.tracks.new(name=joint, frame=clip_frame(clip, scene_frame))
    m = track.markers.find_frame(clip_frame(clip, scene_frame), exact=True)
    if m is None:
        m = track.markers.insert(clip_frame(clip, scene_frame), tuple(pixel_to_marker(uv, size)))
    m.co = tuple(pixel_to_marker(uv, size))
    m.mute = False
    return track
