import numpy as np
import pytest

from markerless_mocap.core.blender_camera import blender_to_opencv, opencv_to_blender
from markerless_mocap.core.camera import Camera


def _rig():
    """Zero-distortion cameras: landscape / portrait, fx != fy both ways, off-centre points."""
    return [
        Camera.look_at("land", (4.0, -3.0, 1.5), (0, 0, 1), (640, 360), 500.0, 560.0, 300.3, 200.7),
        Camera.look_at("port", (-3.0, -4.0, 2.0), (0, 0.5, 1), (360, 640), 620.0, 540.0, 170.2, 350.1),
        Camera.look_at("sq_wide", (0.5, 5.0, 3.0), (0, 0, 1), (500, 480), 400.0, 470.0, 260.0, 230.0),
        Camera.look_at("tall_px", (5.0, 2.0, 0.8), (0, 0, 1), (480, 500), 450.0, 380.0, 232.0, 255.5),
    ]


def _points(n=40, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-0.6, 0.6, (n, 3)) + [0.0, 0.2, 1.0]


def test_numpy_round_trip_is_exact():
    for cam in _rig():
        params = opencv_to_blender(cam)
        K, R, t, size = blender_to_opencv(params)
        assert size == cam.size
        np.testing.assert_allclose(K, cam.K, atol=1e-9)
        np.testing.assert_allclose(R, cam.R, atol=1e-12)
        np.testing.assert_allclose(t, cam.t, atol=1e-12)
        assert min(params["pixel_aspect_x"], params["pixel_aspect_y"]) == 1.0
        w, h = cam.size
        ax, ay = params["pixel_aspect_x"], params["pixel_aspect_y"]
        assert params["sensor_fit"] == ("HORIZONTAL" if ax * w >= ay * h else "VERTICAL")
        M = params["matrix_world"]
        np.testing.assert_allclose(M[:3, 3], cam.center, atol=1e-12)
        # Blender camera looks along its -z: the optical axis direction
        np.testing.assert_allclose(-M[:3, 2], cam.R[2], atol=1e-12)
    # object scale in matrix_world is ignored
    cam = _rig()[0]
    params = opencv_to_blender(cam)
    params["matrix_world"] = params["matrix_world"] @ np.diag([2.0, 2.0, 2.0, 1.0])
    _, R, t, _ = blender_to_opencv(params)
    np.testing.assert_allclose(R, cam.R, atol=1e-12)
    np.testing.assert_allclose(t, cam.t, atol=1e-12)


def test_shift_is_a_fraction_of_the_larger_side():
    cam = Camera.from_intrinsics("c", (800, 400), 500.0, cx=399.5 - 80.0, cy=199.5 + 40.0)
    p = opencv_to_blender(cam)
    assert p["shift_x"] == pytest.approx(80.0 / 800) and p["shift_y"] == pytest.approx(40.0 / 800)
    cam = Camera.from_intrinsics("c", (400, 800), 500.0, cx=199.5 - 80.0, cy=399.5 + 40.0)
    p = opencv_to_blender(cam)
    assert p["shift_x"] == pytest.approx(80.0 / 800) and p["shift_y"] == pytest.approx(40.0 / 800)
    centred = opencv_to_blender(Camera.from_intrinsics("c", (640, 480), 500.0))
    assert centred["shift_x"] == 0.0 and centred["shift_y"] == 0.0  # centre = (w-1)/2


# ---------------------------------------------------------------------- bpy
bpy = pytest.importorskip("bpy")


@pytest.fixture
def scene():
    sc = bpy.data.scenes.new("test_blender_camera")
    yield sc
    for coll in list(sc.collection.children_recursive):
        for o in list(coll.objects):
            data = o.data
            bpy.data.objects.remove(o)
            if data is not None and data.users == 0:
                bpy.data.cameras.remove(data)
        bpy.data.collections.remove(coll)
    bpy.data.scenes.remove(sc)


def _blender_pixels(sc, obj, X, size):
    """bpy_extras.world_to_camera_view -> OpenCV pixels (pixel-centre convention).

    Normalised (0, 0) is the bottom-left *corner* of the frame and (1, 1) the top-right
    one, so u = x W - 0.5 and v = (1 - y) H - 0.5."""
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector
    w, h = size
    n = np.array([tuple(world_to_camera_view(sc, obj, Vector(x))) for x in X])
    return np.column_stack([n[:, 0] * w - 0.5, (1.0 - n[:, 1]) * h - 0.5]), n[:, 2]


def test_blender_projection_agrees_with_camera_project(scene):
    from markerless_mocap.blender.cameras import sync_rig, use_camera
    cams = _rig()
    objs = sync_rig(scene, cams)
    X = _points()
    worst = 0.0
    for cam, obj in zip(cams, objs):
        use_camera(scene, obj)
        assert (scene.render.resolution_x, scene.render.resolution_y) == cam.size
        uv_b, depth = _blender_pixels(scene, obj, X, cam.size)
        uv = cam.project(X)
        np.testing.assert_allclose(depth, cam.to_camera(X)[:, 2], rtol=1e-5)
        err = np.abs(uv_b - uv).max()
        worst = max(worst, err)
        assert err < 0.1, (cam.name, err)
    assert worst < 1e-3  # measured ~4e-5 px (Blender's float32)
    # the half-pixel convention: the world point seen at OpenCV (-0.5, -0.5) is Blender's corner (0, 1)
    cam, obj = cams[1], objs[1]
    use_camera(scene, obj)
    corner_ray = np.linalg.solve(cam.K, [-0.5, -0.5, 1.0])
    Xc = cam.center + cam.R.T @ (3.0 * corner_ray)
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector
    n = world_to_camera_view(scene, obj, Vector(Xc))
    assert abs(n.x) < 1e-5 and abs(n.y - 1.0) < 1e-5


def test_auto_sensor_fit_rule_matches_blender(scene):
    """blender_to_opencv's reading of sensor_fit AUTO (sensor_width always) against bpy."""
    from markerless_mocap.blender.cameras import sync_rig, use_camera
    cam = _rig()[1]  # portrait: AUTO resolves to vertical fit, sized by sensor_width
    obj = sync_rig(scene, [cam])[0]
    obj.data.sensor_fit = "AUTO"
    obj.data.sensor_width = 24.0
    obj.data.sensor_height = 99.0  # ignored by AUTO
    use_camera(scene, obj)
    p = {k: getattr(obj.data, k) for k in ("lens", "sensor_width", "sensor_height", "sensor_fit",
                                           "shift_x", "shift_y")}
    p.update(resolution_x=cam.size[0], resolution_y=cam.size[1],
             pixel_aspect_x=scene.render.pixel_aspect_x, pixel_aspect_y=scene.render.pixel_aspect_y,
             matrix_world=np.array(obj.matrix_world))
    K, R, t, size = blender_to_opencv(p)
    other = Camera("auto", K, None, R, t, size)
    X = _points()
    uv_b, _ = _blender_pixels(scene, obj, X, cam.size)
    assert np.abs(uv_b - other.project(X)).max() < 1e-3
    assert abs(K[0, 0] - cam.fx) > 10  # the sensor change did change the focal length


def test_read_rig_round_trip_resync_and_edits(scene, tmp_path):
    from markerless_mocap.blender.cameras import read_rig, sync_rig
    cams = _rig()
    cams[0] = Camera(cams[0].name, cams[0].K, [-0.2, 0.05, 0.001, -0.002, 0.01],
                     cams[0].R, cams[0].t, cams[0].size)
    objs = sync_rig(scene, cams)
    assert (scene.render.resolution_x, scene.render.resolution_y) == cams[0].size
    back = read_rig(scene)
    assert [c.name for c in back] == [c.name for c in cams]
    for a, b in zip(cams, back):
        assert b.size == a.size
        np.testing.assert_allclose(b.K, a.K, atol=1e-6)
        np.testing.assert_allclose(b.R, a.R, atol=1e-6)
        np.testing.assert_allclose(b.t, a.t, atol=1e-6)
        np.testing.assert_array_equal(b.dist, a.dist)
    assert read_rig(list(reversed(objs)))[0].name == cams[-1].name

    # re-sync: same objects, no duplicates, updated in place
    n_obj, n_cam = len(bpy.data.objects), len(bpy.data.cameras)
    moved = Camera.look_at("port", (-3.5, -4.0, 2.2), (0, 0.5, 1), (360, 640), 600.0, 540.0, 171.0, 352.0)
    cams2 = [cams[0], moved] + cams[2:]
    objs2, coll = sync_rig(scene, cams2, return_collection=True)
    assert [o.name for o in objs2] == [o.name for o in objs]
    assert len(bpy.data.objects) == n_obj and len(bpy.data.cameras) == n_cam
    # this test's scene may share the file with another scene's "Mocap Rig" (then ".001")
    assert coll.name.startswith("Mocap Rig") and coll.name in scene.collection.children
    assert len(coll.objects) == len(cams)
    b1 = read_rig(scene)[1]
    np.testing.assert_allclose(b1.center, moved.center, atol=1e-6)
    np.testing.assert_allclose(b1.K, moved.K, atol=1e-6)

    # an edit in Blender is honoured (derived from Blender's parameters)
    from mathutils import Matrix
    o = objs2[2]
    o.matrix_world = Matrix.Translation((0.3, 0.0, 0.0)) @ o.matrix_world
    o.data.lens *= 1.1
    e = read_rig(scene)[2]
    np.testing.assert_allclose(e.center, cams2[2].center + [0.3, 0, 0], atol=1e-5)
    assert e.fx == pytest.approx(cams2[2].fx * 1.1, rel=1e-5)
    np.testing.assert_allclose(e.cx, cams2[2].cx, atol=1e-3)

    # distortion survives a .blend write / read
    path = str(tmp_path / "rig.blend")
    bpy.data.libraries.write(path, {objs2[0].data})
    with bpy.data.libraries.load(path) as (src, dst):
        dst.cameras = list(src.cameras)
    loaded = dst.cameras[0]
    try:
        np.testing.assert_allclose(list(loaded["mocap_dist"]), cams[0].dist)
        np.testing.assert_allclose(np.array(loaded["mocap_K"]).reshape(3, 3), cams[0].K)
        assert loaded["mocap_name"] == "land" and list(loaded["mocap_size"]) == [640, 360]
    finally:
        bpy.data.cameras.remove(loaded)


def test_wide_angle_and_what_blender_cannot_represent(scene):
    from markerless_mocap.blender.cameras import sync_rig
    from markerless_mocap.core.errors import MocapInputError
    # extreme wide angle (lens would be 0.56 mm < Blender's 1 mm): the sensor is enlarged
    wide = Camera.look_at("wide", (3.0, 0.5, 1.2), (0, 0, 1), (640, 360), 10.0, 12.0, 300.0, 170.0)
    obj = sync_rig(scene, [wide])[0]
    assert obj.data.lens == pytest.approx(1.0) and obj.data.sensor_width > 36.0
    uv_b, _ = _blender_pixels(scene, obj, _points(), wide.size)
    assert np.abs(uv_b - wide.project(_points())).max() < 1e-3
    with pytest.raises(ValueError, match="pixel aspect"):
        opencv_to_blender(Camera.from_intrinsics("px", (640, 360), 500.0, fy=2.0))
    with pytest.raises(MocapInputError, match="no image size"):
        sync_rig(scene, [Camera("nosize", np.diag([500.0, 500.0, 1.0]))])
