"""OpenCV pinhole camera with Brown-Conrady distortion: projection and its analytic Jacobian.

Conventions (see docs/architecture.md):

* world -> camera: ``X_cam = R @ X_world + t`` (metres); camera axes x right, y down, z forward.
* pixels (u, v): (0, 0) is the *centre* of the top-left pixel, u to the right, v down.
* distortion ``dist = (k1, k2, p1, p2, k3)`` in OpenCV's order and model::

      x, y = X/Z, Y/Z;  r2 = x^2 + y^2;  radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3
      xd = x radial + 2 p1 x y + p2 (r2 + 2 x^2)
      yd = y radial + p1 (r2 + 2 y^2) + 2 p2 x y
      u = fx xd + cx;  v = fy yd + cy

  exactly what ``cv2.projectPoints`` computes.  Skew (``K[0, 1]``) must be zero:
  ``cv2.projectPoints`` ignores it, so a non-zero skew would silently disagree.
* ``fisheye=True``: OpenCV's fisheye (Kannala-Brandt, equidistant) model instead, with
  ``dist = (k1, k2, k3, k4)`` (anipose's ``fisheye = true`` calibrations)::

      a, b = X/Z, Y/Z;  r = sqrt(a^2 + b^2);  theta = atan(r)
      theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)
      xd, yd = (theta_d / r) (a, b);  u = fx xd + cx;  v = fy yd + cy

  exactly what ``cv2.fisheye.projectPoints`` computes (for points in front of the camera).

All point methods are vectorised over ``(N, 3)`` / ``(N, 2)`` arrays (no Python loops).
Points behind the camera (Z <= 0) are projected anyway, as OpenCV does; use
:meth:`Camera.in_front` to mask them.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = ["Camera", "rodrigues", "rotation_to_rodrigues", "look_at_rotation"]


def rodrigues(rvec: ArrayLike) -> np.ndarray:
    """Rodrigues vector (3,) radians -> rotation matrix (3, 3) float64."""
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    return R


def rotation_to_rodrigues(R: ArrayLike) -> np.ndarray:
    """Rotation matrix (3, 3) -> Rodrigues vector (3,) radians."""
    rvec, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64).reshape(3, 3))
    return rvec.reshape(3)


def look_at_rotation(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> np.ndarray:
    """World -> camera rotation (3, 3) of an OpenCV camera at ``eye`` looking at ``target``.

    Camera z points from ``eye`` to ``target``; camera y (image down) is as close as
    possible to ``-up`` (so ``up`` appears up in the image).  Raises ValueError when the
    viewing direction is parallel to ``up`` or ``eye == target``.
    """
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    nz = np.linalg.norm(z)
    if nz == 0:
        raise ValueError("look_at: eye and target coincide")
    z = z / nz
    x = np.cross(-np.asarray(up, dtype=np.float64), z)
    nx = np.linalg.norm(x)
    if nx < 1e-9:
        raise ValueError("look_at: viewing direction parallel to 'up'")
    x = x / nx
    y = np.cross(z, x)
    return np.stack([x, y, z])


def _cv2_undistort_points(uv, K, dist, criteria):
    """``undistortPoints`` with termination ``criteria`` and ``P = K``, whichever OpenCV runs:
    4.x has it as ``cv2.undistortPointsIter``; OpenCV 5 dropped that name and gave
    ``cv2.undistortPoints`` a ``criteria`` argument instead (the same iteration)."""
    if hasattr(cv2, "undistortPointsIter"):
        return cv2.undistortPointsIter(uv, K, dist, None, K, criteria)
    return cv2.undistortPoints(uv, K, dist, R=None, P=K, criteria=criteria)


@dataclass(eq=False)
class Camera:
    """A calibrated camera (OpenCV model).

    Attributes
    ----------
    name : str
    K : (3, 3) float64 intrinsics ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, pixels.
    dist : (5,) float64 ``k1, k2, p1, p2, k3`` (4 values are padded with k3 = 0); with
        ``fisheye``, (4,) ``k1, k2, k3, k4`` of OpenCV's fisheye model.
    R : (3, 3) float64 world -> camera rotation.
    t : (3,) float64 world -> camera translation, metres.
    size : ``(width, height)`` ints, pixels, or ``None`` when the calibration file does
        not store it (EasyMocap): the footage supplies it via :meth:`with_size`.
    fisheye : bool, OpenCV's fisheye lens model (module docstring) instead of Brown-Conrady.

    ``Camera`` compares by identity; use :meth:`isclose` to compare values.
    """
    name: str
    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    size: tuple[int, int] | None = None
    fisheye: bool = False

    def __post_init__(self):
        self.name = str(self.name)
        self.fisheye = bool(self.fisheye)
        self.K = np.array(self.K, dtype=np.float64).reshape(3, 3)
        d = np.array(self.dist if self.dist is not None else np.zeros(4 if self.fisheye else 5),
                     dtype=np.float64).ravel()
        if self.fisheye:
            if d.size != 4:
                raise ValueError(f"camera {self.name!r}: a fisheye camera has 4 distortion values "
                                 f"(k1..k4), got {d.size}")
        elif d.size == 4:
            d = np.concatenate([d, [0.0]])
        if not self.fisheye and d.size != 5:
            raise ValueError(f"camera {self.name!r}: dist must have 4 or 5 values, got {d.size}")
        self.dist = d
        self.R = np.array(self.R, dtype=np.float64).reshape(3, 3)
        self.t = np.array(self.t, dtype=np.float64).reshape(3)
        if self.size is not None:
            w, h = self.size
            self.size = (int(round(float(w))), int(round(float(h))))
        if abs(self.K[0, 1]) > 1e-12 * max(1.0, abs(self.K[0, 0])):
            raise ValueError(f"camera {self.name!r}: non-zero skew K[0,1]={self.K[0, 1]} is not supported")

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_rvec(cls, name: str, K: ArrayLike, dist: ArrayLike | None, rvec: ArrayLike, t: ArrayLike,
                  size: Sequence[float] | None = None) -> Camera:
        """Build from a Rodrigues vector (3,) world -> camera."""
        return cls(name=name, K=K, dist=dist, R=rodrigues(rvec), t=t, size=size)

    @classmethod
    def from_intrinsics(cls, name: str, size: Sequence[float], fx: float, fy: float | None = None,
                        cx: float | None = None, cy: float | None = None, dist: ArrayLike | None = None,
                        R: ArrayLike | None = None, t: ArrayLike | None = None) -> Camera:
        """Build from focal lengths and principal point in pixels.

        ``cx, cy`` default to the image centre ``((w - 1) / 2, (h - 1) / 2)`` in the
        pixel-centre convention; ``fy`` defaults to ``fx``.
        """
        w, h = size
        fy = fx if fy is None else fy
        cx = (w - 1) / 2.0 if cx is None else cx
        cy = (h - 1) / 2.0 if cy is None else cy
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return cls(name=name, K=K, dist=np.zeros(5) if dist is None else dist,
                   R=np.eye(3) if R is None else R, t=np.zeros(3) if t is None else t, size=size)

    @classmethod
    def look_at(cls, name: str, eye: ArrayLike, target: ArrayLike, size: Sequence[float], fx: float,
                fy: float | None = None, cx: float | None = None, cy: float | None = None,
                dist: ArrayLike | None = None, up: ArrayLike = (0.0, 0.0, 1.0)) -> Camera:
        """Camera at ``eye`` (3,) metres looking at ``target`` (3,), ``up`` up in the image."""
        R = look_at_rotation(eye, target, up)
        t = -R @ np.asarray(eye, dtype=np.float64)
        return cls.from_intrinsics(name, size, fx, fy, cx, cy, dist, R, t)

    # ------------------------------------------------------------------ properties
    @property
    def center(self) -> np.ndarray:
        """Camera centre in world coordinates (3,), metres: ``-R.T @ t``."""
        return -self.R.T @ self.t

    @property
    def rvec(self) -> np.ndarray:
        """Rodrigues vector (3,) of ``R``."""
        return rotation_to_rodrigues(self.R)

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def has_distortion(self) -> bool:
        """True unless the camera is an ideal pinhole (a fisheye camera always distorts)."""
        return self.fisheye or bool(np.any(self.dist != 0))

    # ------------------------------------------------------------------ geometry
    def to_camera(self, X: ArrayLike) -> np.ndarray:
        """World points ``(..., 3)`` -> camera coordinates ``(..., 3)`` (metres)."""
        X = np.asarray(X, dtype=np.float64)
        return X @ self.R.T + self.t

    def image_down(self, min_tilt: float = 0.3) -> np.ndarray | None:
        """Unit image direction ``(2,)`` (u, v) of the world's down (-Z, the calibration
        convention) at the principal point, or None when the camera looks within
        ``min_tilt`` (sine of the angle) of straight up or down, where the image has no
        down.  ``(0, 1)`` for an upright camera; ``(1, 0)`` or ``(-1, 0)`` for one rolled
        90 degrees (portrait-mounted)."""
        d = -self.R[:, 2]                   # world -Z in camera coordinates
        if np.hypot(d[0], d[1]) < min_tilt:
            return None
        v = np.array([self.fx * d[0], self.fy * d[1]])
        return v / np.linalg.norm(v)

    def in_front(self, X: ArrayLike, min_depth: float = 1e-9) -> np.ndarray:
        """Bool ``(N,)``: camera depth Z of each world point ``(N, 3)`` > ``min_depth``."""
        return self.to_camera(X)[..., 2] > min_depth

    def _fisheye(self, x, y, jac=False):
        """OpenCV fisheye: ideal (x, y) -> distorted (xd, yd); with ``jac`` also the 2x2
        derivative ``(dxd_dx, dxd_dy, dyd_dx, dyd_dy)``."""
        k1, k2, k3, k4 = self.dist
        r2 = x * x + y * y
        r = np.sqrt(r2)
        th = np.arctan(r)
        t2 = th * th
        poly = 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))
        thd = th * poly
        small = r < 1e-8
        rs = np.where(small, 1.0, r)
        s = np.where(small, 1.0, thd / rs)                 # theta_d / r -> 1 at the centre
        xd, yd = s * x, s * y
        if not jac:
            return xd, yd
        dthd = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)))
        ds_dr = (dthd / (1.0 + r2) * rs - thd) / (rs * rs)
        q = np.where(small, 2.0 * (k1 - 1.0 / 3.0), ds_dr / rs)   # (ds/dr) / r, its limit at r = 0
        return xd, yd, (s + q * x * x, q * x * y, q * x * y, s + q * y * y)

    def _distort(self, x, y):
        k1, k2, p1, p2, k3 = self.dist
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xy = x * y
        xd = x * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * xy
        return xd, yd, r2, radial

    def project_normalized(self, xn: ArrayLike) -> np.ndarray:
        """Ideal normalised coordinates ``(N, 2)`` (x = X/Z, y = Y/Z) -> distorted pixels ``(N, 2)``."""
        xn = np.asarray(xn, dtype=np.float64)
        if self.fisheye:
            xd, yd = self._fisheye(xn[..., 0], xn[..., 1])
        else:
            xd, yd, _, _ = self._distort(xn[..., 0], xn[..., 1])
        K = self.K
        return np.stack([K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=-1)

    def project(self, X: ArrayLike) -> np.ndarray:
        """World points ``(N, 3)`` metres -> pixels ``(N, 2)``, identical to ``cv2.projectPoints``
        (``cv2.fisheye.projectPoints`` for a fisheye camera)."""
        Xc = self.to_camera(X)
        z = Xc[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = Xc[..., :2] / z[..., None]
        return self.project_normalized(xn)

    def project_jacobian(self, X: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Pixels and their analytic derivative w.r.t. the world point.

        Parameters
        ----------
        X : (N, 3) world points, metres.

        Returns
        -------
        uv : (N, 2) pixels (same as :meth:`project`).
        J : (N, 2, 3) ``d(u, v) / d(X_world)`` in pixels per metre, through the full
            distortion model.
        """
        X = np.asarray(X, dtype=np.float64)
        Xc = self.to_camera(X)
        iz = 1.0 / Xc[..., 2]
        x = Xc[..., 0] * iz
        y = Xc[..., 1] * iz
        K = self.K
        fx, fy = K[0, 0], K[1, 1]
        if self.fisheye:
            xd, yd, (dxd_dx, dxd_dy, dyd_dx, dyd_dy) = self._fisheye(x, y, jac=True)
        else:
            k1, k2, p1, p2, k3 = self.dist
            xd, yd, r2, radial = self._distort(x, y)
            # d radial / d r2
            D = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
            dxd_dx = radial + 2.0 * x * x * D + 2.0 * p1 * y + 6.0 * p2 * x
            dxd_dy = 2.0 * x * y * D + 2.0 * p1 * x + 2.0 * p2 * y
            dyd_dx = 2.0 * x * y * D + 2.0 * p1 * x + 2.0 * p2 * y
            dyd_dy = radial + 2.0 * y * y * D + 6.0 * p1 * y + 2.0 * p2 * x
        uv = np.stack([fx * xd + K[0, 2], fy * yd + K[1, 2]], axis=-1)
        # d(x, y) / d Xc = [[1/Z, 0, -x/Z], [0, 1/Z, -y/Z]]
        # d(u) / d Xc = fx * (dxd_dx * dx/dXc + dxd_dy * dy/dXc)
        n = x.shape
        Jc = np.empty(n + (2, 3))
        Jc[..., 0, 0] = fx * dxd_dx * iz
        Jc[..., 0, 1] = fx * dxd_dy * iz
        Jc[..., 0, 2] = -fx * (dxd_dx * x + dxd_dy * y) * iz
        Jc[..., 1, 0] = fy * dyd_dx * iz
        Jc[..., 1, 1] = fy * dyd_dy * iz
        Jc[..., 1, 2] = -fy * (dyd_dx * x + dyd_dy * y) * iz
        return uv, Jc @ self.R

    def undistort_points(self, uv: ArrayLike, iterations: int = 40) -> np.ndarray:
        """Distorted pixels ``(N, 2)`` -> ideal pinhole pixels ``(N, 2)`` with the same K.

        ``cv2.undistortPoints(uv, K, dist, P=K)``, but with ``iterations`` fixed-point
        iterations (OpenCV's default of 5 leaves sub-pixel errors for strong distortion).
        """
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 1, 2)
        if self.fisheye:
            return self._undistort_fisheye(uv.reshape(-1, 2), iterations)
        if not self.has_distortion:
            return uv.reshape(-1, 2).copy()
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, int(iterations), 1e-12)
        return _cv2_undistort_points(uv, self.K, self.dist, crit).reshape(-1, 2)

    def _undistort_fisheye(self, uv, iterations):
        """Fisheye inverse: Newton on theta_d = theta (1 + k1 theta^2 + ...) per point
        (``cv2.fisheye.undistortPoints(uv, K, D, P=K)``, iterated to convergence)."""
        k1, k2, k3, k4 = self.dist
        K = self.K
        xd = (uv[:, 0] - K[0, 2]) / K[0, 0]
        yd = (uv[:, 1] - K[1, 2]) / K[1, 1]
        thd = np.minimum(np.hypot(xd, yd), np.pi / 2)
        th = thd.copy()
        for _ in range(int(iterations)):
            t2 = th * th
            f = th * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - thd
            df = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)))
            step = f / np.where(np.abs(df) > 1e-12, df, 1e-12)
            th = np.clip(th - step, 0.0, np.pi / 2 - 1e-9)
            if np.abs(step).max(initial=0.0) < 1e-14:
                break
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(thd > 1e-12, np.tan(th) / thd, 1.0)
        return np.stack([K[0, 0] * xd * scale + K[0, 2], K[1, 1] * yd * scale + K[1, 2]], axis=-1)

    # ------------------------------------------------------------------ image size
    def with_size(self, size: Iterable[float]) -> Camera:
        """Copy with ``size = (w, h)`` and the **same** K (declares the image size).

        Use when the calibration did not store the size (EasyMocap) or when footage is
        cropped at its right / bottom edge.  For resized footage use :meth:`resized`.
        """
        return replace(self, K=self.K.copy(), dist=self.dist.copy(), R=self.R.copy(),
                       t=self.t.copy(), size=tuple(size))

    def resized(self, size: Iterable[float]) -> Camera:
        """Copy for footage resized (as by ``cv2.resize``) from ``self.size`` to ``size``.

        With per-axis factors ``s = new / old``, pixel centres map as
        ``u' = (u + 0.5) s - 0.5``: ``fx' = s_x fx``, ``cx' = (cx + 0.5) s_x - 0.5`` (same
        for y).  Distortion acts on normalised coordinates and is unchanged.
        """
        if self.size is None:
            raise ValueError(f"camera {self.name!r}: cannot resize a camera without an image size")
        w, h = self.size
        nw, nh = (int(round(float(v))) for v in size)
        sx, sy = nw / w, nh / h
        K = self.K.copy()
        K[0, 0] *= sx
        K[1, 1] *= sy
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
        return replace(self, K=K, dist=self.dist.copy(), R=self.R.copy(), t=self.t.copy(),
                       size=(nw, nh))

    def scaled(self, factor: float) -> Camera:
        """Copy for footage scaled by ``factor``: size ``round(w * factor), round(h * factor)``.

        K is rescaled with the exact per-axis ratio of the rounded sizes (see :meth:`resized`).
        """
        if self.size is None:
            raise ValueError(f"camera {self.name!r}: cannot scale a camera without an image size")
        w, h = self.size
        return self.resized((max(1, int(round(w * factor))), max(1, int(round(h * factor)))))

    # ------------------------------------------------------------------ comparison
    def isclose(self, other: Camera, atol: float = 1e-9, rtol: float = 1e-9) -> bool:
        """Same name and size, and K, dist, R, t equal within tolerances."""
        return (self.name == other.name and self.size == other.size and self.fisheye == other.fisheye
                and np.allclose(self.K, other.K, rtol=rtol, atol=atol)
                and np.allclose(self.dist, other.dist, rtol=rtol, atol=atol)
                and np.allclose(self.R, other.R, rtol=rtol, atol=atol)
                and np.allclose(self.t, other.t, rtol=rtol, atol=atol))

    def __repr__(self):
        return (f"Camera(name={self.name!r}, size={self.size}, {'fisheye, ' if self.fisheye else ''}"
                f"fx={self.fx:.3f}, fy={self.fy:.3f}, "
                f"cx={self.cx:.3f}, cy={self.cy:.3f}, center={np.round(self.center, 4).tolist()})")
