"""Triangulation of joint marks: exact without noise, refinement beats DLT with distortion, errors."""
import numpy as np
import pytest

from markerless_mocap.core.camera import Camera
from markerless_mocap.core.errors import MocapInputError
from markerless_mocap.core.triangulate import triangulate_joints, triangulate_point


def _rig(dist=None):
    cams = []
    for i, az in enumerate(np.radians([0, 80, 170, 260])):
        eye = np.array([4.0 * np.cos(az), 4.0 * np.sin(az), 1.8 + 0.2 * i])
        cams.append(Camera.look_at(f"cam{i + 1:02d}", eye, (0, 0, 1.0), (800, 600), fx=700.0,
                                   dist=dist))
    return cams


def _marks(cams, pts, rng=None, sigma=0.0):
    marks = {}
    for j, X in pts.items():
        d = {}
        for c in cams:
            uv = c.project(X[None])[0]
            if rng is not None:
                uv = uv + rng.normal(0, sigma, 2)
            d[c.name] = uv
        marks[j] = d
    return marks


def _assert_exact(cams, seed):
    """Ten seeded points in the rig's volume, marked without noise, come back exactly."""
    rng = np.random.default_rng(seed)
    pts = {f"j{i}": rng.uniform([-0.5, -0.5, 0.2], [0.5, 0.5, 1.8]) for i in range(10)}
    out, rms = triangulate_joints(cams, _marks(cams, pts), return_rms=True)
    for j in pts:
        assert np.linalg.norm(out[j] - pts[j]) < 1e-7
        assert rms[j] < 1e-5


def test_exact_without_noise_with_distortion():
    _assert_exact(_rig(dist=np.array([-0.25, 0.08, 0.001, -0.001, 0.0])), seed=0)


def test_exact_without_noise_through_fisheye_lenses():
    """Fisheye cameras (OpenCV's model, a GoPro-like lens): the DLT on undistorted pixels
    and the refinement through the lens model recover the points."""
    import dataclasses
    cams = [dataclasses.replace(c, dist=np.array([0.12, -0.03, 0.008, -0.001]), fisheye=True,
                                K=c.K * [[0.5], [0.5], [1.0]] + [[0, 0, 200.0], [0, 0, 150.0], [0, 0, 0]])
            for c in _rig()]
    _assert_exact(cams, seed=1)


def test_noise_accuracy_and_refinement():
    cams = _rig()
    rng = np.random.default_rng(1)
    pts = {f"j{i}": rng.uniform([-0.5, -0.5, 0.2], [0.5, 0.5, 1.8]) for i in range(40)}
    marks = _marks(cams, pts, rng, sigma=1.0)
    out, rms = triangulate_joints(cams, marks, return_rms=True)
    lin = triangulate_joints(cams, marks, refine=False)
    err = np.array([np.linalg.norm(out[j] - pts[j]) for j in pts])
    assert err.mean() < 0.006            # 1 px at ~700 px focal, 4 m: a few mm
    # the refinement minimises the reprojection error: never worse than the DLT
    for j in pts:
        cs = [c for c in cams]
        uv = np.array([marks[j][c.name] for c in cs])
        e_ref = np.sum((np.array([c.project(out[j][None])[0] for c in cs]) - uv) ** 2)
        e_lin = np.sum((np.array([c.project(lin[j][None])[0] for c in cs]) - uv) ** 2)
        assert e_ref <= e_lin + 1e-9
        assert 0.2 < rms[j] < 3.0


def test_two_views_and_errors():
    cams = _rig()
    X = np.array([0.1, 0.2, 1.0])
    uv = np.array([c.project(X[None])[0] for c in cams[:2]])
    Y, e = triangulate_point(cams[:2], uv)
    assert np.linalg.norm(Y - X) < 1e-8 and e < 1e-6
    with pytest.raises(MocapInputError, match="l_knee.*1 camera"):
        triangulate_joints(cams, {"l_knee": {"cam01": (400, 300)}})
    with pytest.raises(MocapInputError, match="unknown camera.*camX"):
        triangulate_joints(cams, {"l_knee": {"cam01": (400, 300), "camX": (1, 2)}})
