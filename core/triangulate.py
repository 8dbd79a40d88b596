"""Triangulation of joint markers clicked (or detected) in several calibrated views.

docs/method.md §8.2, thesis §5.5.2: the user marks joint centres in >= 2 views; each joint is
reconstructed by linear triangulation (DLT on the *undistorted* pixels, so the
pinhole model holds exactly), then refined by Gauss-Newton on the reprojection error
through the full camera model (distortion included, analytic Jacobian of
:meth:`core.camera.Camera.project_jacobian`).

Units: metres (world), pixels (image, (0, 0) = centre of the top-left pixel).
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from .errors import MocapInputError
from .lm import least_squares_lm

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .camera import Camera


def _projection_matrix(cam):
    """(3, 4) pinhole projection K [R | t] of a camera (distortion not included)."""
    return cam.K @ np.hstack([cam.R, cam.t.reshape(3, 1)])


def dlt(P_list: Iterable[np.ndarray], uv_list: ArrayLike) -> np.ndarray:
    """Linear (DLT) triangulation of one point.

    P_list : sequence of (3, 4) projection matrices; uv_list : (V, 2) ideal pinhole pixels.
    Each row pair of ``A`` is normalised so that every view weighs alike.  Returns (3,).
    """
    rows = []
    for P, (u, v) in zip(P_list, np.asarray(uv_list, float)):
        for r in (u * P[2] - P[0], v * P[2] - P[1]):
            rows.append(r / max(np.linalg.norm(r), 1e-300))
    _, _, Vt = np.linalg.svd(np.array(rows))
    X = Vt[-1]
    if abs(X[3]) < 1e-12:
        raise MocapInputError("triangulation: the rays are parallel (point at infinity)")
    return X[:3] / X[3]


def refine_point(cams: Sequence[Camera], uv: ArrayLike, X0: ArrayLike,
                 iters: int = 15) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton (Levenberg damping) on the reprojection error of one point.

    cams : V cameras, uv (V, 2) observed (distorted) pixels, X0 (3,) start.
    :func:`core.lm.least_squares_lm` with one trial per iteration: damping 1e-4, /10 (at
    least 1e-9) after an accepted step, x10 after a rejected one, ``diag(A) + 1e-12``;
    stops on an accepted step under 1e-9 m or when the damping passes 1e6.
    Returns (X (3,), residuals (V, 2) pixels).
    """
    uv = np.asarray(uv, float)
    X = np.asarray(X0, float).copy()

    def resid(Xp, jac=True):     # residuals (2V,) and their Jacobian (2V, 3), both always
        out = np.empty((len(cams), 2))
        J = np.empty((len(cams), 2, 3))
        for i, c in enumerate(cams):
            p, Jc = c.project_jacobian(Xp[None])
            out[i] = p[0] - uv[i]
            J[i] = Jc[0]
        return out.ravel(), J.reshape(-1, 3)

    X, info = least_squares_lm(resid, X, max_iter=iters, max_trials=1, lam0=1e-4, lam_up=10,
                               lam_down=10, lam_min=1e-9, lam_max=1e6, diag_shift=1e-12, xtol=1e-9,
                               stop_on_failure=False, sqnorm=lambda r: (r ** 2).sum())
    r = info["r"] if info["r"] is not None else resid(X)[0]
    return X, r.reshape(-1, 2)


def triangulate_point(cams: Sequence[Camera], uv: ArrayLike, refine: bool = True) -> tuple[np.ndarray, float]:
    """One point seen in >= 2 cameras: cams (V,), uv (V, 2) distorted pixels.

    Returns (X (3,) metres, rms reprojection error in pixels).  Raises MocapInputError
    when fewer than 2 views are given or the point triangulates behind a camera.
    """
    uv = np.asarray(uv, float).reshape(-1, 2)
    if len(cams) < 2:
        raise MocapInputError("triangulation needs the point in at least 2 cameras")
    ideal = np.array([c.undistort_points(p[None])[0] for c, p in zip(cams, uv)])
    X = dlt([_projection_matrix(c) for c in cams], ideal)
    if refine:
        X, r = refine_point(cams, uv, X)
    else:
        r = np.array([c.project(X[None])[0] for c in cams]) - uv
    behind = [c.name for c in cams if c.to_camera(X[None])[0, 2] <= 0]
    if behind:
        raise MocapInputError(f"triangulation: point lands behind camera(s) {', '.join(behind)} "
                              f"(mismatched marks?)")
    return X, float(np.sqrt(np.mean(np.sum(r ** 2, axis=1))))


def triangulate_joints(cameras: Iterable[Camera], marks: Mapping[str, Mapping[str, Sequence[float]]],
                       refine: bool = True, return_rms: bool = False,
                       ) -> dict[str, np.ndarray] | tuple[dict[str, np.ndarray], dict[str, float]]:
    """Triangulate joint marks.

    Parameters
    ----------
    cameras : list of core.camera.Camera
    marks : dict joint name -> dict camera name -> (u, v) pixels (as seen, distorted)
    refine : nonlinear refinement of the reprojection error after the DLT
    return_rms : also return dict joint -> reprojection RMS (pixels)

    Returns dict joint -> (3,) world position in metres (and the RMS dict).
    Raises MocapInputError naming the joint when it is marked in fewer than 2 cameras,
    or naming the camera when a mark refers to an unknown camera.
    """
    by_name = {c.name: c for c in cameras}
    out, rms = {}, {}
    for joint, views in marks.items():
        unknown = [n for n in views if n not in by_name]
        if unknown:
            raise MocapInputError(f"joint {joint!r} marked in unknown camera(s) {', '.join(map(str, unknown))} "
                                  f"(calibration has {', '.join(by_name)})")
        if len(views) < 2:
            raise MocapInputError(f"joint {joint!r} is marked in {len(views)} camera(s) "
                                  f"({', '.join(views) or 'none'}): at least 2 are needed to triangulate it")
        cams = [by_name[n] for n in views]
        uv = np.array([views[n] for n in views], float)
        if uv.shape != (len(cams), 2) or not np.all(np.isfinite(uv)):
            raise MocapInputError(f"joint {joint!r}: marks must be finite (u, v) pixel pairs")
        try:
            X, e = triangulate_point(cams, uv, refine=refine)
        except MocapInputError as err:
            raise MocapInputError(f"joint {joint!r}: {err}") from err
        out[joint], rms[joint] = X, e
    return (out, rms) if return_rms else out
