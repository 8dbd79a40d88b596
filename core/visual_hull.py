"""The visual hull of the actor: a voxel grid carved by the silhouettes (thesis §5.4,
docs/method.md §8.4).

:func:`visual_hull`: a voxel grid over the volume seen by >= 3 cameras (2 when only 2
have a silhouette), carved by the silhouettes (coarse 8 cm grid on dilated silhouettes,
then a 3 cm grid around what survived; largest connected component).  Gives the floor
(:func:`hull_floor`), the stature (hull height) and the root position (centroid of the
voxels at hip height).  World is Z up (the calibration convention).  Used by the
automatic start (core.autoinit) and the re-initialisation of a lost track
(core.orientation.reinitialise).
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import MocapInputError

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .camera import Camera


def _carve(cameras, sils, pts, min_views=2, misses=1):
    """Keep points (P, 3) seen by >= ``min_views`` cameras and inside the silhouette of
    all of them but at most ``misses`` (silhouettes lose dark hair, shoes and hands in
    some views; a strict intersection would carve them away).  ``misses`` only applies
    to points seen by >= 3 cameras.  Returns (P,) bool."""
    inside = np.zeros(len(pts), int)
    views = np.zeros(len(pts), int)
    for cam, sil in zip(cameras, sils):
        if sil is None:
            continue
        H, W = sil.shape
        front = cam.to_camera(pts)[:, 2] > 0.1
        uv = np.full((len(pts), 2), -1.0)
        uv[front] = cam.project(pts[front])
        u, v = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
        inimg = front & (u >= 0) & (u < W) & (v >= 0) & (v < H)
        views += inimg
        ok = np.zeros(len(pts), bool)
        ok[inimg] = sil[v[inimg], u[inimg]]
        inside += ok
    allowed = np.where(views >= 3, misses, 0)
    return (views >= min_views) & (inside >= views - allowed)


def hull_floor(z: ArrayLike, voxel: float, share: float = 0.1, feet: float = 0.25) -> float:
    """Height (m) of the bottom face of the lowest voxel layer that holds at least ``share``
    of the largest layer within ``feet`` metres of the bottom (the feet's cross-section).

    z : (P,) voxel-centre heights on a grid of step ``voxel``.  A few stray voxels under
    the feet -- a contact shadow carved consistently in three views -- are not the floor;
    taking the lowest voxel put it too low on a studio take (docs/benchmarks.md)."""
    z = np.asarray(z, float)
    levels, counts = np.unique(np.round((z - z.min()) / voxel).astype(int), return_counts=True)
    low = levels <= int(round(feet / voxel))          # levels count up from 0 at the bottom
    first = levels[np.nonzero(counts >= share * counts[low].max())[0][0]]
    return float(z.min() + first * voxel - voxel / 2)


def visual_hull(cameras: Sequence[Camera], sils: Sequence[np.ndarray | None], coarse: float = 0.08,
                fine: float = 0.03, z_range: Sequence[float] | None = None,
                floor_z: float | None = None) -> dict[str, Any]:
    """Coarse visual hull of the actor.

    cameras : list of Camera; sils : list of (H, W) bool silhouettes (None = no view).
    z_range : (zmin, zmax) metres; default (-0.3, highest camera + 0.5).
    floor_z : the floor's height if known.  Default (open choice): z = 0 when the hull's
        lowest voxel layer holding a tenth of the feet's cross-section lies within
        [-0.05, 0.25] m (calibration boards put the world origin on the floor; the shoes
        are often missing from silhouettes), else that layer.
    Returns dict with ``points`` (P, 3) fine voxel centres, ``voxel`` (m), ``floor``,
    ``top``, ``height`` (m), ``centroid`` (3,), ``root_xy`` (2,), ``axes`` (2, 2)
    horizontal principal directions (major first).  Raises MocapInputError when fewer
    than 2 cameras have a silhouette or nothing survives the carving.
    """
    import cv2
    from scipy import ndimage
    have = [c.name for c, s in zip(cameras, sils) if s is not None and s.any()]
    if len(have) < 2:
        raise MocapInputError(f"automatic initialisation: the actor's silhouette is found in "
                              f"{len(have)} camera(s) ({', '.join(have) or 'none'}); need at least 2")
    sils = [s if (s is not None and s.any()) else None for s in sils]
    C = np.array([c.center for c in cameras])
    lo, hi = C[:, :2].min(0), C[:, :2].max(0)
    if z_range is None:
        z_range = (-0.3, float(C[:, 2].max()) + 0.5)

    def grid(lo3, hi3, step):
        axes = [np.arange(lo3[i] + step / 2, hi3[i], step) for i in range(3)]
        g = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
        return g, axes

    dil = lambda s, r: None if s is None else cv2.dilate(s.astype(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8)).astype(bool)  # noqa: E731
    g, _ = grid(np.r_[lo, z_range[0]], np.r_[hi, z_range[1]], coarse)
    # seen by >= 3 cameras when there are: two facing cameras alone leave long phantoms
    mv = min(3, len(have))
    k = _carve(cameras, [dil(s, 6) for s in sils], g.reshape(-1, 3), min_views=mv).reshape(g.shape[:3])
    lab, n = ndimage.label(k)
    if n == 0:
        raise MocapInputError("automatic initialisation: the silhouettes do not intersect in 3-D "
                              "(visual hull empty): check the calibration and the background plates")
    sizes = ndimage.sum(k, lab, index=np.arange(1, n + 1))
    sel = g[lab == (1 + int(np.argmax(sizes)))]
    lo3, hi3 = sel.min(0) - coarse, sel.max(0) + coarse
    g, axes = grid(lo3, hi3, fine)
    shape = g.shape[:3]
    k = _carve(cameras, [dil(s, 1) for s in sils], g.reshape(-1, 3), min_views=mv).reshape(shape)
    lab, n = ndimage.label(k)
    if n == 0:
        raise MocapInputError("automatic initialisation: the visual hull is empty at 3 cm resolution")
    sizes = ndimage.sum(k, lab, index=np.arange(1, n + 1))
    big = lab == (1 + int(np.argmax(sizes)))
    P = g[big]
    floor, top = hull_floor(P[:, 2], fine), float(P[:, 2].max() + fine / 2)
    if floor_z is not None:
        floor = float(floor_z)
    elif -0.05 <= floor <= 0.25:
        floor = 0.0          # shoes are often lost in the silhouettes: the world floor z = 0
    height = top - floor
    band = np.abs(P[:, 2] - (floor + 0.52 * height)) < 0.1 * height
    root_xy = (P[band] if band.sum() > 5 else P)[:, :2].mean(0)
    Q = P[:, :2] - P[:, :2].mean(0)
    w, V = np.linalg.eigh(Q.T @ Q / max(len(Q), 1))
    return {"points": P, "voxel": fine, "floor": floor, "top": top, "height": height,
            "centroid": P.mean(0), "root_xy": root_xy, "axes": V[:, ::-1].T,
            "n_voxels": int(len(P))}
