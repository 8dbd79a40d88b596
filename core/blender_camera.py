"""OpenCV camera <-> Blender camera parameters (pure numpy, no bpy).

Blender's perspective projection (``BKE_camera_params_compute_viewplane``), for a render
of ``W x H`` pixels with pixel aspect ``(ax, ay)`` and ``ycor = ay / ax``:

* sensor fit: HORIZONTAL -> ``viewfac = W`` and the sensor size used is
  ``sensor_width``; VERTICAL -> ``viewfac = ycor * H`` with ``sensor_height``; AUTO
  resolves to HORIZONTAL when ``ax W >= ay H`` else VERTICAL, but always uses
  ``sensor_width`` as the sensor size;
* the view plane, in units of one pixel *width*, is ``x in [-W/2, W/2] + shift_x * viewfac``
  and ``y in [-ycor H/2, ycor H/2] + shift_y * viewfac`` (y up) at distance
  ``lens / sensor * viewfac`` -- so shifts are fractions of ``viewfac``, i.e. of the
  larger image side (in pixel-aspect-corrected units);
* a pixel is ``ycor`` times taller than wide, so ``fy = fx / ycor``.

With OpenCV's pixel-centre convention ((0, 0) = centre of the top-left pixel, the
image spanning ``[-0.5, W - 0.5]``) this gives::

    fx = lens / sensor * viewfac          fy = fx / ycor
    cx = (W - 1) / 2 - shift_x * viewfac  cy = (H - 1) / 2 + shift_y * viewfac / ycor

A Blender camera looks along its local -z with y up: its axes are OpenCV's turned
180 degrees about x, so ``matrix_world = [[R.T @ diag(1, -1, -1), C], [0, 0, 0, 1]]``
(camera -> world, C = camera centre).  Blender has no lens distortion: ``dist`` is
carried in the parameter dict under ``"dist"`` only so the caller can store it.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .camera import Camera

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = ["opencv_to_blender", "blender_to_opencv", "camera_from_blender", "FLIP_YZ",
           "DEFAULT_SENSOR_MM"]

#: OpenCV camera axes -> Blender camera axes (180 degrees about x).
FLIP_YZ = np.diag([1.0, -1.0, -1.0])
#: Size of the sensor's larger side, millimetres (only the ratio lens / sensor matters).
DEFAULT_SENSOR_MM = 36.0


def opencv_to_blender(cam: Camera, sensor_size: float = DEFAULT_SENSOR_MM, clip_start: float = 0.01,
                      clip_end: float = 1000.0) -> dict[str, Any]:
    """Blender camera parameters reproducing an OpenCV camera (without distortion).

    Parameters
    ----------
    cam : core.camera.Camera with a known ``size``.
    sensor_size : float, mm -- size given to the fitted sensor side (enlarged when the
        lens would otherwise fall below Blender's 1 mm minimum).
    clip_start, clip_end : float, metres.

    Returns
    -------
    dict with ``lens`` (mm), ``sensor_width``, ``sensor_height`` (mm), ``sensor_fit``
    ('HORIZONTAL' or 'VERTICAL', chosen as Blender's AUTO would), ``shift_x``,
    ``shift_y``, ``resolution_x``, ``resolution_y`` (pixels), ``pixel_aspect_x``,
    ``pixel_aspect_y`` (the smaller is 1), ``matrix_world`` (4, 4) camera -> world in
    Blender's camera convention, ``clip_start``, ``clip_end``, plus ``dist`` (5,) and
    ``name`` (not Blender parameters: keep them aside).
    """
    if cam.size is None:
        raise ValueError(f"camera {cam.name!r}: image size unknown (use Camera.with_size)")
    w, h = cam.size
    fx, fy, cx, cy = cam.fx, cam.fy, cam.cx, cam.cy
    if fx >= fy:
        ax, ay = 1.0, fx / fy
    else:
        ax, ay = fy / fx, 1.0
    ycor = ay / ax  # == fx / fy
    if max(ax, ay) > 200.0:
        raise ValueError(f"camera {cam.name!r}: fx / fy = {fx / fy:.4g}: Blender's pixel aspect is limited to 200")
    vf = float(w) if ax * w >= ay * h else ycor * h
    # Blender's lens cannot go below 1 mm: enlarge the sensor for extreme wide angles
    sensor_size = max(float(sensor_size), vf / fx)
    if ax * w >= ay * h:
        fit = "HORIZONTAL"
        viewfac = float(w)
        sensor_w = float(sensor_size)
        sensor_h = sensor_w * (ay * h) / (ax * w)
        lens = fx * sensor_w / viewfac
    else:
        fit = "VERTICAL"
        viewfac = ycor * h
        sensor_h = float(sensor_size)
        sensor_w = sensor_h * (ax * w) / (ay * h)
        lens = fx * sensor_h / viewfac
    shift_x = ((w - 1) / 2.0 - cx) / viewfac
    shift_y = (cy - (h - 1) / 2.0) * ycor / viewfac
    M = np.eye(4)
    M[:3, :3] = cam.R.T @ FLIP_YZ
    M[:3, 3] = cam.center
    return {
        "lens": float(lens), "sensor_width": float(sensor_w), "sensor_height": float(sensor_h),
        "sensor_fit": fit, "shift_x": float(shift_x), "shift_y": float(shift_y),
        "resolution_x": int(w), "resolution_y": int(h),
        "pixel_aspect_x": float(ax), "pixel_aspect_y": float(ay),
        "matrix_world": M, "clip_start": float(clip_start), "clip_end": float(clip_end),
        "dist": cam.dist.copy(), "name": cam.name,
    }


def _rotation_from_matrix_world(M):
    """Rotation part (3, 3) of a 4x4 camera -> world matrix: scale removed, orthonormalised."""
    A = np.asarray(M, dtype=np.float64)[:3, :3]
    U, _, Vt = np.linalg.svd(A)
    Rb = U @ Vt
    if np.linalg.det(Rb) < 0:
        raise ValueError("matrix_world has a mirroring (negative) scale")
    return Rb


def blender_to_opencv(params: dict[str, Any] | object) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, int]]:
    """Exact inverse of :func:`opencv_to_blender`.

    ``params``: dict (or object with attributes) holding ``lens``, ``sensor_width``,
    ``sensor_height``, ``sensor_fit`` ('AUTO', 'HORIZONTAL', 'VERTICAL'), ``shift_x``,
    ``shift_y``, ``resolution_x``, ``resolution_y``, ``pixel_aspect_x``,
    ``pixel_aspect_y``, ``matrix_world`` (4, 4; any positive object scale is removed).

    Returns ``(K (3, 3), R (3, 3) world -> camera, t (3,) metres, size (w, h))``.
    """
    g = params.get if isinstance(params, dict) else (lambda k, d=None: getattr(params, k, d))
    w, h = int(g("resolution_x")), int(g("resolution_y"))
    ax, ay = float(g("pixel_aspect_x", 1.0)), float(g("pixel_aspect_y", 1.0))
    ycor = ay / ax
    fit = g("sensor_fit", "AUTO")
    lens = float(g("lens"))
    sw, sh = float(g("sensor_width")), float(g("sensor_height"))
    if fit == "AUTO":
        sensor = sw
        fit = "HORIZONTAL" if ax * w >= ay * h else "VERTICAL"
    elif fit == "VERTICAL":
        sensor = sh
    elif fit == "HORIZONTAL":
        sensor = sw
    else:
        raise ValueError(f"unknown sensor_fit {fit!r}")
    viewfac = float(w) if fit == "HORIZONTAL" else ycor * h
    fx = lens / sensor * viewfac
    fy = fx / ycor
    cx = (w - 1) / 2.0 - float(g("shift_x", 0.0)) * viewfac
    cy = (h - 1) / 2.0 + float(g("shift_y", 0.0)) * viewfac / ycor
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    M = np.asarray(g("matrix_world"), dtype=np.float64)
    Rb = _rotation_from_matrix_world(M)
    R = FLIP_YZ @ Rb.T
    C = M[:3, 3]
    t = -R @ C
    return K, R, t, (w, h)


def camera_from_blender(params: dict[str, Any] | object, name: str | None = None,
                        dist: ArrayLike | None = None) -> Camera:
    """:func:`blender_to_opencv` wrapped into a Camera (distortion supplied by the caller)."""
    K, R, t, size = blender_to_opencv(params)
    if name is None:
        name = params.get("name", "camera") if isinstance(params, dict) else "camera"
    if dist is None and isinstance(params, dict):
        dist = params.get("dist")
    return Camera(name=name, K=K, dist=np.zeros(5) if dist is None else dist, R=R, t=t, size=size)
