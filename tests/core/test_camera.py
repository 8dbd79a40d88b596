import cv2
import numpy as np
import pytest

from markerless_mocap.core.camera import Camera, look_at_rotation, rodrigues


def _cam(dist=(-0.21, 0.07, 0.0012, -0.0008, -0.01), size=(640, 360), seed=0):
    rng = np.random.default_rng(seed)
    R = rodrigues(rng.normal(scale=0.4, size=3))
    t = np.array([0.1, -0.2, 4.0])
    K = [[520.0, 0.0, 322.3], [0.0, 515.5, 177.8], [0.0, 0.0, 1.0]]
    return Camera("c", K, dist, R, t, size)


def _points(cam, n=200, seed=1):
    rng = np.random.default_rng(seed)
    Xc = np.column_stack([rng.uniform(-1.2, 1.2, n), rng.uniform(-0.8, 0.8, n), rng.uniform(2.0, 6.0, n)])
    return (Xc - cam.t) @ cam.R  # camera -> world


@pytest.mark.parametrize("dist", [(0, 0, 0, 0, 0), (-0.21, 0.07, 0.0012, -0.0008, -0.01),
                                  (0.3, -0.4, -0.004, 0.003, 0.2)])
def test_project_equals_cv2(dist):
    cam = _cam(dist)
    X = _points(cam)
    ref, _ = cv2.projectPoints(X.reshape(-1, 1, 3), cam.rvec, cam.t, cam.K, cam.dist)
    np.testing.assert_allclose(cam.project(X), ref.reshape(-1, 2), rtol=0, atol=1e-8)


def test_four_distortions_are_padded_and_validated():
    c = Camera("a", np.eye(3) * [[500], [500], [1]], [0.1, 0.01, 0.0, 0.0])
    assert c.dist.shape == (5,) and c.dist[4] == 0.0
    with pytest.raises(ValueError):
        Camera("a", np.eye(3), [0.1, 0.2, 0.3])
    with pytest.raises(ValueError):
        Camera("a", [[500, 1.0, 0], [0, 500, 0], [0, 0, 1]])


def _checked_jacobian(cam, X, h=1e-6):
    """``cam.project_jacobian(X)``'s J, asserted equal to central differences of ``project``."""
    uv, J = cam.project_jacobian(X)
    np.testing.assert_allclose(uv, cam.project(X), atol=1e-12)
    Jfd = np.empty_like(J)
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        Jfd[:, :, k] = (cam.project(X + e) - cam.project(X - e)) / (2 * h)
    assert np.abs(J - Jfd).max() < 1e-6 * np.abs(J).max()
    return J


def test_jacobian_matches_central_differences():
    cam = _cam((0.3, -0.4, -0.004, 0.003, 0.2))
    X = _points(cam, n=50)
    J = _checked_jacobian(cam, X)
    # and a non-trivial Jacobian: distortion changes it
    _, J0 = Camera("n", cam.K, None, cam.R, cam.t, cam.size).project_jacobian(X)
    assert np.abs(J - J0).max() > 1.0


def test_undistort_points_inverts_distortion():
    cam = _cam((-0.21, 0.07, 0.0012, -0.0008, -0.01))
    X = _points(cam)
    uv = cam.project(X)
    ideal = Camera("p", cam.K, None, cam.R, cam.t, cam.size).project(X)
    np.testing.assert_allclose(cam.undistort_points(uv), ideal, atol=1e-6)
    # mild distortion: same as OpenCV's default call
    mild = _cam((-0.02, 0.001, 0.0, 0.0, 0.0))
    uvm = mild.project(X)
    ref = cv2.undistortPoints(uvm.reshape(-1, 1, 2), mild.K, mild.dist, P=mild.K).reshape(-1, 2)
    np.testing.assert_allclose(mild.undistort_points(uvm), ref, atol=1e-3)


def test_single_point_and_batch_shapes():
    cam = _cam()
    X = _points(cam, n=6).reshape(2, 3, 3)
    uv, J = cam.project_jacobian(X)
    assert uv.shape == (2, 3, 2) and J.shape == (2, 3, 2, 3)
    np.testing.assert_allclose(uv.reshape(-1, 2), cam.project(X.reshape(-1, 3)), atol=1e-12)
    assert cam.project(X[0, 0]).shape == (2,)


def test_center_in_front_and_to_camera():
    cam = _cam()
    X = _points(cam, n=20)
    np.testing.assert_allclose(cam.to_camera(cam.center), 0, atol=1e-12)
    assert cam.in_front(X).all()
    behind = 2 * cam.center - X
    assert not cam.in_front(behind).any()
    assert cam.in_front(X[:0]).shape == (0,)
    assert cam.project(X[:0]).shape == (0, 2)


def test_look_at_puts_target_on_principal_point_and_up_is_up():
    cam = Camera.look_at("l", (3.0, -4.0, 1.5), (0.0, 0.0, 1.0), (800, 600), 700.0, cx=410.0, cy=290.0)
    np.testing.assert_allclose(cam.project(np.array([[0.0, 0.0, 1.0]])), [[410.0, 290.0]], atol=1e-9)
    above = cam.project(np.array([[0.0, 0.0, 1.5]]))
    assert above[0, 1] < 290.0 - 10
    R = look_at_rotation((3.0, -4.0, 1.5), (0.0, 0.0, 1.0))
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) > 0
    with pytest.raises(ValueError):
        look_at_rotation((0, 0, 3), (0, 0, 0))


def test_image_down_upright_rolled_overhead_and_against_projection():
    up = Camera.look_at("c", (0, -4, 1.5), (0, 0, 1.0), (640, 480), fx=500.0)
    assert np.allclose(up.image_down(), (0, 1), atol=1e-9)
    # portrait-mounted, image up = world -x: u = v x z points up (world +z), so down is -u
    rolled = Camera.look_at("c", (0, -4, 1.5), (0, 0, 1.0), (480, 640), fx=500.0, up=(-1.0, 0.0, 0.0))
    assert np.allclose(rolled.image_down(), (-1, 0), atol=1e-9)
    overhead = Camera.look_at("c", (0, 0, 4.0), (0, 0, 0.0), (640, 480), fx=500.0, up=(0.0, 1.0, 0.0))
    assert overhead.image_down() is None
    # any orientation: the image of a short drop below a point on the optical axis
    rng = np.random.default_rng(7)
    for _ in range(20):
        R = rodrigues(rng.normal(size=3))
        cam = Camera.from_intrinsics("c", (640, 480), 500.0, 450.0, R=R, t=rng.normal(size=3))
        d = cam.image_down()
        if d is None:
            assert np.hypot(*R[:2, 2]) < 0.3
            continue
        X = cam.center + 3.0 * R[2]                     # on the optical axis, 3 m ahead
        uv = cam.project(np.stack([X, X - [0, 0, 1e-4]]))
        v = uv[1] - uv[0]
        assert np.allclose(d, v / np.linalg.norm(v), atol=1e-5)


def test_resized_follows_opencv_resize_pixel_centres():
    # a sub-pixel Gaussian blob; its centroid after cv2.resize is where resized() says
    w, h, u0, v0 = 40, 30, 13.3, 17.6
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.exp(-((xx - u0) ** 2 + (yy - v0) ** 2) / (2 * 2.0 ** 2))
    for nw, nh in [(80, 60), (100, 45)]:
        big = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_LINEAR)
        Y, Xg = np.mgrid[0:nh, 0:nw]
        cu, cv_ = (big * Xg).sum() / big.sum(), (big * Y).sum() / big.sum()
        K = np.array([[100.0, 0, u0], [0, 100.0, v0], [0, 0, 1]])
        cam = Camera("r", K, None, np.eye(3), [0, 0, 1.0], (w, h)).resized((nw, nh))
        # the point on the optical axis projects to (cx, cy): compare with the blob centroid
        assert abs(cam.cx - cu) < 0.05 and abs(cam.cy - cv_) < 0.05
        assert cam.size == (nw, nh)
        assert cam.fx == pytest.approx(100.0 * nw / w) and cam.fy == pytest.approx(100.0 * nh / h)


def test_scaled_and_with_size():
    cam = _cam()
    half = cam.scaled(0.5)
    assert half.size == (320, 180)
    X = _points(cam, n=30)
    np.testing.assert_allclose(half.project(X), (cam.project(X) + 0.5) * 0.5 - 0.5, atol=1e-9)
    s = Camera("n", cam.K, cam.dist, cam.R, cam.t, None).with_size((640, 360))
    assert s.size == (640, 360) and np.array_equal(s.K, cam.K)
    with pytest.raises(ValueError):
        Camera("n", cam.K, None, cam.R, cam.t, None).scaled(2)


def test_project_is_vectorised_and_fast():
    import time
    cam = _cam()
    X = _points(cam, n=100_000, seed=3)
    t0 = time.perf_counter()
    cam.project_jacobian(X)
    assert time.perf_counter() - t0 < 1.0  # ~20 ms measured; a Python loop would take seconds


FISHEYE_D = (0.12, -0.03, 0.008, -0.001)       # a GoPro-like Kannala-Brandt lens


def _fisheye(D=FISHEYE_D):
    c = _cam()
    return Camera("fe", [[300.0, 0.0, 321.0], [0.0, 299.0, 182.0], [0.0, 0.0, 1.0]], D, c.R, c.t,
                  (640, 360), fisheye=True)


def _wide_points(cam, n=300, seed=4, max_deg=80.0):
    """World points up to ``max_deg`` off the optical axis (a fisheye's field), plus the axis."""
    rng = np.random.default_rng(seed)
    th = np.radians(rng.uniform(0, max_deg, n))
    ph = rng.uniform(-np.pi, np.pi, n)
    d = rng.uniform(1.0, 6.0, n)
    Xc = np.column_stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)]) * d[:, None]
    Xc = np.vstack([Xc, [[0.0, 0.0, 2.0]]])
    return (Xc - cam.t) @ cam.R


def test_fisheye_projection_equals_cv2_fisheye():
    cam = _fisheye()
    X = _wide_points(cam)
    ref, _ = cv2.fisheye.projectPoints(X.reshape(-1, 1, 3), cam.rvec, cam.t, cam.K, np.array(FISHEYE_D))
    np.testing.assert_allclose(cam.project(X), ref.reshape(-1, 2), rtol=0, atol=1e-7)
    assert cam.has_distortion and _fisheye((0, 0, 0, 0)).has_distortion     # equidistant is not a pinhole
    with pytest.raises(ValueError, match="4 distortion values"):
        Camera("fe", cam.K, (0.1, 0.0, 0.0, 0.0, 0.0), fisheye=True)


def test_fisheye_jacobian_matches_central_differences():
    cam = _fisheye()
    X = _wide_points(cam, n=60)
    J = _checked_jacobian(cam, X)
    assert np.all(np.isfinite(J[-1]))                       # on the optical axis (r = 0)
    pin = Camera("p", cam.K, None, cam.R, cam.t, cam.size)
    assert np.abs(J - pin.project_jacobian(X)[1]).max() > 10.0


def test_fisheye_undistort_inverts_and_matches_cv2():
    cam = _fisheye()
    X = _wide_points(cam, max_deg=75.0)
    pin = Camera("p", cam.K, None, cam.R, cam.t, cam.size)
    ideal = cam.undistort_points(cam.project(X))
    np.testing.assert_allclose(ideal, pin.project(X), atol=1e-6)
    uv = cam.project(X[:40])
    ref = cv2.fisheye.undistortPoints(uv.reshape(-1, 1, 2), cam.K, np.array(FISHEYE_D), P=cam.K,
                                      criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12))
    np.testing.assert_allclose(ideal[:40], ref.reshape(-1, 2), atol=1e-4)
    half = cam.resized((320, 180))                           # resizing keeps the lens model
    assert half.fisheye and np.allclose(half.project(X), (cam.project(X) + 0.5) * 0.5 - 0.5, atol=1e-9)
