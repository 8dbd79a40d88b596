"""The calibrated rig as Blender camera objects (bpy side of core.blender_camera).

``sync_rig(scene, cameras)`` creates or updates one camera object per
:class:`core.camera.Camera` in a collection; ``read_rig(scene or objects)`` reads them
back.  The OpenCV camera is stored on the camera *data* as custom properties, so it
survives save / load and is available to the tracker:

===================  =====================================================
``mocap_name``       camera name (the key used to match on re-import)
``mocap_index``      position in the calibration (read_rig keeps this order)
``mocap_K``          9 floats, row-major K (double precision)
``mocap_dist``       5 floats k1 k2 p1 p2 k3 (Blender has no distortion); 4 (k1..k4) for
                     a fisheye lens
``mocap_fisheye``    1 for OpenCV's fisheye lens model (core.camera), absent or 0 otherwise
``mocap_size``       [width, height] pixels of this camera's footage
``mocap_pixel_aspect`` [x, y] pixel aspect this camera needs
``mocap_R``, ``mocap_t``  world -> camera pose as synced (double precision)
===================  =====================================================

Render resolution: a Blender scene has **one** resolution and pixel aspect, so
``sync_rig`` sets them from the first camera; the lens / sensor / shift of every
camera are computed for that camera's *own* size, which is stored on it.  A camera
whose size or pixel aspect differs from the scene's shows the right view only after
:func:`use_camera` (sets ``scene.camera`` and the scene's resolution / pixel aspect
from the camera's stored values).

``read_rig`` rule: the camera is always derived from Blender's current parameters
(lens, sensor, shift, ``matrix_world``) with the camera's stored size and pixel
aspect, so moving or editing a camera in Blender is honoured.  Blender stores these in
single precision; when the derived K (or pose) agrees with the stored double-precision
``mocap_K`` (or ``mocap_R``/``mocap_t``) to within float32 round-off (1e-3 px, 1e-5 rad,
1e-5 m), i.e. the camera was not edited, the stored values are returned instead, so an
unedited rig reads back exactly.  Distortion always comes from ``mocap_dist``.
"""
import bpy
import numpy as np
from mathutils import Matrix

from ..core.blender_camera import blender_to_opencv, opencv_to_blender
from ..core.camera import Camera
from ..core.errors import MocapInputError

__all__ = ["sync_rig", "read_rig", "use_camera", "find_rig_objects", "set_camera_pose", "DEFAULT_COLLECTION"]

DEFAULT_COLLECTION = "Mocap Rig"
K_TOL_PX = 1e-3
R_TOL = 1e-5
T_TOL_M = 1e-5


def _scene_collection(scene, name, create=True):
    for coll in scene.collection.children_recursive:
        if coll.name == name:
            return coll
    if not create:
        return None
    coll = bpy.data.collections.new(name)
    scene.collection.children.link(coll)
    return coll


def _mocap_name(obj):
    if obj is None or obj.type != "CAMERA" or obj.data is None:
        return None
    v = obj.data.get("mocap_name")
    return None if v is None else str(v)


def find_rig_objects(scene, collection_name=DEFAULT_COLLECTION):
    """Camera objects of the rig: those in the collection, else every camera object in the
    scene carrying ``mocap_name``; sorted by ``mocap_index`` then name."""
    coll = _scene_collection(scene, collection_name, create=False)
    if coll is not None:
        objs = [o for o in coll.all_objects if o.type == "CAMERA"]
    else:
        objs = [o for o in scene.objects if _mocap_name(o) is not None]

    def key(o):
        idx = o.data.get("mocap_index")
        return (0 if idx is not None else 1, int(idx) if idx is not None else 0, o.name)
    return sorted(objs, key=key)


def _apply(obj, cam, index):
    p = opencv_to_blender(cam)
    data = obj.data
    data.type = "PERSP"
    data.sensor_fit = p["sensor_fit"]
    data.sensor_width = p["sensor_width"]
    data.sensor_height = p["sensor_height"]
    data.lens_unit = "MILLIMETERS"
    data.lens = p["lens"]
    data.shift_x = p["shift_x"]
    data.shift_y = p["shift_y"]
    data.clip_start = p["clip_start"]
    data.clip_end = max(p["clip_end"], float(np.linalg.norm(cam.center)) * 10.0)
    for key in ("lens", "sensor_width", "sensor_height", "shift_x", "shift_y"):
        got = getattr(data, key)
        if abs(got - p[key]) > 1e-5 * max(1.0, abs(p[key])):
            raise MocapInputError(f"sync_rig: camera {cam.name!r}: Blender clamped {key} "
                                  f"{p[key]:.6g} to {got:.6g} (focal length or principal point "
                                  "outside what a Blender camera can represent)")
    obj.matrix_world = Matrix(p["matrix_world"].tolist())
    data["mocap_name"] = cam.name
    data["mocap_index"] = int(index)
    data["mocap_K"] = [float(v) for v in cam.K.ravel()]
    data["mocap_dist"] = [float(v) for v in cam.dist]
    data["mocap_fisheye"] = int(cam.fisheye)
    data["mocap_size"] = [int(cam.size[0]), int(cam.size[1])]
    data["mocap_pixel_aspect"] = [p["pixel_aspect_x"], p["pixel_aspect_y"]]
    data["mocap_R"] = [float(v) for v in cam.R.ravel()]
    data["mocap_t"] = [float(v) for v in cam.t]
    return p


def set_camera_pose(obj, cam):
    """Move the camera object ``obj`` (of the rig) to ``cam``'s pose (``R``, ``t``): its
    ``matrix_world`` and the stored ``mocap_R`` / ``mocap_t``; lens, sensor and the other
    stored values are left as they are (the same intrinsics)."""
    p = opencv_to_blender(cam)
    obj.matrix_world = Matrix(p["matrix_world"].tolist())
    obj.data["mocap_R"] = [float(v) for v in cam.R.ravel()]
    obj.data["mocap_t"] = [float(v) for v in cam.t]


def use_camera(scene, obj):
    """Make ``obj`` the scene camera and set the scene's render resolution (100 %) and
    pixel aspect from the camera's stored ``mocap_size`` / ``mocap_pixel_aspect``."""
    data = obj.data
    r = scene.render
    size = data.get("mocap_size")
    if size is not None:
        r.resolution_x, r.resolution_y = int(size[0]), int(size[1])
        r.resolution_percentage = 100
    asp = data.get("mocap_pixel_aspect")
    if asp is not None:
        r.pixel_aspect_x, r.pixel_aspect_y = float(asp[0]), float(asp[1])
    scene.camera = obj


def sync_rig(scene, cameras, collection_name=DEFAULT_COLLECTION, return_collection=False):
    """Create or update one Blender camera object per Camera; returns the objects in
    ``cameras`` order (and the rig's collection with ``return_collection``: its name has a
    ".001" suffix when another scene of the file holds a collection called ``collection_name``).

    Idempotent: an existing camera object of the scene whose data carries
    ``mocap_name == cam.name`` is updated (and linked into the collection if it was not),
    never duplicated.  New objects / data are named after the camera.  The scene's
    render resolution and pixel aspect are set from the first camera (see module doc);
    ``scene.camera`` is set to the first camera when the scene has none.
    Distortion (not representable in Blender) is stored in ``mocap_dist``.
    """
    cameras = list(cameras)
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise MocapInputError(f"sync_rig: duplicate camera names {names}")
    for c in cameras:
        if c.size is None:
            raise MocapInputError(f"sync_rig: camera {c.name!r} has no image size "
                                  "(load the footage or pass image_size)")
    coll = _scene_collection(scene, collection_name)
    existing = {}
    for o in list(coll.all_objects) + list(scene.objects):
        n = _mocap_name(o)
        if n is not None and n not in existing:
            existing[n] = o
    objs = []
    for i, cam in enumerate(cameras):
        obj = existing.get(cam.name)
        if obj is None:
            data = bpy.data.cameras.new(cam.name)
            obj = bpy.data.objects.new(cam.name, data)
            coll.objects.link(obj)
        elif obj.name not in coll.all_objects:
            coll.objects.link(obj)
        _apply(obj, cam, i)
        objs.append(obj)
    if objs:
        first = objs[0]
        cur = scene.camera
        use_camera(scene, first)
        if cur is not None and cur is not first:
            scene.camera = cur
    return (objs, coll) if return_collection else objs


def _scene_of(obj, scene):
    if scene is not None:
        return scene
    if obj.users_scene:
        return obj.users_scene[0]
    return bpy.context.scene


def _read_one(obj, scene):
    if obj.type != "CAMERA":
        raise MocapInputError(f"read_rig: object {obj.name!r} is not a camera")
    data = obj.data
    if data.type != "PERSP":
        raise MocapInputError(f"read_rig: camera {obj.name!r} is not a perspective camera")
    sc = _scene_of(obj, scene)
    size = data.get("mocap_size")
    if size is None:
        pct = sc.render.resolution_percentage / 100.0
        size = (int(round(sc.render.resolution_x * pct)), int(round(sc.render.resolution_y * pct)))
    asp = data.get("mocap_pixel_aspect")
    if asp is None:
        asp = (sc.render.pixel_aspect_x, sc.render.pixel_aspect_y)
    params = {
        "lens": data.lens, "sensor_width": data.sensor_width, "sensor_height": data.sensor_height,
        "sensor_fit": data.sensor_fit, "shift_x": data.shift_x, "shift_y": data.shift_y,
        "resolution_x": int(size[0]), "resolution_y": int(size[1]),
        "pixel_aspect_x": float(asp[0]), "pixel_aspect_y": float(asp[1]),
        "matrix_world": np.array(obj.matrix_world, dtype=np.float64),
    }
    K, R, t, size = blender_to_opencv(params)
    Ks = data.get("mocap_K")
    if Ks is not None:
        Ks = np.array(Ks, dtype=np.float64).reshape(3, 3)
        if np.abs(Ks - K).max() <= K_TOL_PX:
            K = Ks
    Rs, ts = data.get("mocap_R"), data.get("mocap_t")
    if Rs is not None and ts is not None:
        Rs = np.array(Rs, dtype=np.float64).reshape(3, 3)
        ts = np.array(ts, dtype=np.float64).reshape(3)
        C, Cs = -R.T @ t, -Rs.T @ ts
        if (np.abs(Rs - R).max() <= R_TOL
                and np.linalg.norm(Cs - C) <= T_TOL_M + 1e-6 * np.linalg.norm(Cs)):
            R, t = Rs, ts
    fisheye = bool(data.get("mocap_fisheye", 0))
    dist = data.get("mocap_dist")
    dist = np.zeros(4 if fisheye else 5) if dist is None else np.array(dist, dtype=np.float64)
    name = _mocap_name(obj) or obj.name
    return Camera(name=name, K=K, dist=dist, R=R, t=t, size=size, fisheye=fisheye)


def read_rig(source, collection_name=DEFAULT_COLLECTION, scene=None):
    """Blender camera objects -> ``list[Camera]`` (see the module doc for the rule).

    ``source``: a ``bpy.types.Scene`` (reads :func:`find_rig_objects`) or an iterable
    of camera objects (kept in the given order).  Cameras without the ``mocap_*``
    properties use the scene's render resolution / pixel aspect and zero distortion.
    """
    if isinstance(source, bpy.types.Scene):
        scene = source
        objs = find_rig_objects(source, collection_name)
    else:
        objs = list(source)
    cams = [_read_one(o, scene) for o in objs]
    names = [c.name for c in cams]
    if len(set(names)) != len(names):
        raise MocapInputError(f"read_rig: duplicate camera names {names}")
    return cams
