"""The rig checked, and refined, on the take's own silhouettes.

A calibration made on another day, or a camera bumped since, puts a camera's view a few
pixels off the others': no pose of the body then projects onto every camera's silhouette,
the fit settles between them, and frames are flagged lost however good the images.  The
silhouettes say so: the visual hull of every *other* camera's silhouettes, projected into
a camera, lands beside that camera's own silhouette by the error.

:func:`rig_agreement` measures it: for each camera, the image shift (pixels) that best
lays the other cameras' hull on its silhouettes over a few frames, and how well they
agree (intersection over union) without and with it.  :func:`refine_rig` turns the
shifts into small rotations of each camera about its own centre (its position is kept:
a rotation of a few tenths of a degree moves the image by the shift at the image centre),
until they agree best: one camera at a time or every camera by half its shift each
round, whichever search ends with the better agreement.  The hull of the others is always fatter than the body, so the
agreement stays below 1; only its gain is the evidence.

Measured on Pose2Sim's Demo_SinglePerson (4 cameras 1080x1920, a Qualisys calibration):
see ``docs/benchmarks.md``.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .camera import Camera


def _voxels(lo, hi, step):
    axes = [np.arange(a, b + 1e-9, step) for a, b in zip(lo, hi)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def _inside(mask, uv):
    h, w = mask.shape
    u = np.round(uv[:, 0]).astype(np.int64)
    v = np.round(uv[:, 1]).astype(np.int64)
    ok = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    out = np.zeros(len(uv), bool)
    out[ok] = mask[v[ok], u[ok]]
    return out


def _raster(uv, shape, close_px):
    h, w = shape
    u = np.round(uv[:, 0]).astype(np.int64)
    v = np.round(uv[:, 1]).astype(np.int64)
    ok = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    img = np.zeros((h, w), np.uint8)
    img[v[ok], u[ok]] = 1
    if close_px > 0:
        k = 2 * int(close_px) + 1
        img = cv2.morphologyEx(img, cv2.MORPH_CLOSE, np.ones((k, k), np.uint8))
    return img.astype(bool)


def _shifted_iou(a, b, dx, dy):
    """IoU of bool mask ``a`` moved by whole pixels (dx, dy) with ``b`` (same shape)."""
    h, w = a.shape
    if abs(dx) >= w or abs(dy) >= h:
        return 0.0
    sa = a[max(0, -dy):h - max(0, dy), max(0, -dx):w - max(0, dx)]
    sb = b[max(0, dy):h - max(0, -dy), max(0, dx):w - max(0, -dx)]
    inter = np.count_nonzero(sa & sb)
    union = np.count_nonzero(a) + np.count_nonzero(b) - inter
    return inter / union if union else 0.0


def rotate_camera(cam: Camera, shift_px: Iterable[float]) -> Camera:
    """``cam`` rotated about its centre so that its image moves by ``shift_px`` (dx, dy)
    at the principal point (a point seen at (u, v) is then seen near (u + dx, v + dy))."""
    dx, dy = (float(s) for s in shift_px)
    ay = np.arctan2(dx, cam.K[0, 0])            # about the camera's y axis: u moves by fx tan(ay)
    ax = -np.arctan2(dy, cam.K[1, 1])           # about its x axis: v moves by -fy tan(ax)
    cy, sy, cx, sx = np.cos(ay), np.sin(ay), np.cos(ax), np.sin(ax)
    Ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    R = Ry @ Rx @ cam.R
    return dataclasses.replace(cam, R=R, t=-R @ cam.center)


def candidate_voxels(cameras: Sequence[Camera], silhouettes: Iterable[Sequence[np.ndarray]],
                     region: tuple[ArrayLike, ArrayLike], voxel: float = 0.015, margin_px: int = 48) -> np.ndarray:
    """The voxels of ``region`` that can be in some camera's others' hull: inside all
    cameras' silhouettes but one, each grown by ``margin_px``, on some frame (the search
    of :func:`rig_agreement` on the rest is then faster and finds the same)."""
    V = _voxels(np.asarray(region[0], float), np.asarray(region[1], float), voxel)
    C = len(cameras)
    UV = [c.project(V) for c in cameras]
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * int(margin_px) + 1,) * 2)
    keep = np.zeros(len(V), bool)
    for sil in silhouettes:
        n = np.zeros(len(V), np.int32)
        for j in range(C):
            grown = cv2.dilate(np.asarray(sil[j], np.uint8), k) > 0
            n += _inside(grown, UV[j])
        keep |= n >= C - 1
    return V[keep]


def rig_agreement(cameras: Sequence[Camera], silhouettes: Sequence[Sequence[np.ndarray]],
                  region: tuple[ArrayLike, ArrayLike], voxel: float = 0.015, search_px: int = 24, close_px: int = 3,
                  voxels: np.ndarray | None = None) -> list[dict[str, Any]]:
    """How well each camera's silhouettes agree with the other cameras'.

    cameras: list of Camera; silhouettes: list over frames of a list over cameras of bool
    (H, W) masks at the cameras' resolution; region: (lo (3,), hi (3,)) world box that
    holds the actor (metres).  For camera i and each frame, the voxels of ``region`` inside
    every other camera's silhouette are projected into camera i; the shift (dx, dy) within
    ``search_px`` that maximises their intersection over union with camera i's silhouette,
    averaged over the frames, is found coarse to fine.

    Returns a list per camera of ``{"shift_px": [dx, dy], "iou": IoU unshifted,
    "iou_shifted": IoU at the shift}``.  Needs three cameras or more.  ``voxels``: the
    world points to carve instead of ``region``'s grid (:func:`candidate_voxels`).
    """
    C = len(cameras)
    if C < 3:
        raise ValueError("rig_agreement needs at least three cameras")
    V = _voxels(np.asarray(region[0], float), np.asarray(region[1], float), voxel) if voxels is None else voxels
    UV = [c.project(V) for c in cameras]
    out = []
    for i in range(C):
        pairs = []
        for sil in silhouettes:
            keep = np.ones(len(V), bool)
            for j in range(C):
                if j != i:
                    keep &= _inside(np.asarray(sil[j], bool), UV[j])
            mine = np.asarray(sil[i], bool)
            hull = _raster(UV[i][keep], mine.shape, close_px)
            ys, xs = np.nonzero(hull | mine)
            if len(ys):                 # the shifts move nothing beyond this box (faster IoUs)
                m = int(search_px) + 1
                y0, y1 = max(0, ys.min() - m), min(mine.shape[0], ys.max() + m + 1)
                x0, x1 = max(0, xs.min() - m), min(mine.shape[1], xs.max() + m + 1)
                hull, mine = hull[y0:y1, x0:x1], mine[y0:y1, x0:x1]
            pairs.append((hull, mine))

        def score(s):
            return float(np.mean([_shifted_iou(h, m, int(s[0]), int(s[1])) for h, m in pairs]))

        base = best = score((0, 0))
        best_s = np.zeros(2, int)
        step = max(1, int(search_px) // 6)
        centre, span = np.zeros(2, int), int(search_px)
        while True:
            for dx in range(-span, span + 1, step):
                for dy in range(-span, span + 1, step):
                    s = centre + (dx, dy)
                    if np.abs(s).max() > search_px:
                        continue
                    v = score(s)
                    if v > best + 1e-9:
                        best, best_s = v, s
            if step == 1:
                break
            centre, span, step = best_s.copy(), step, max(1, step // 3)
        out.append({"shift_px": [float(best_s[0]), float(best_s[1])], "iou": base, "iou_shifted": best})
    return out


#: a shift that gains less agreement (IoU) than this is not evidence that the rig is off:
#: the optimum is flat (a view whose others' hull is much fatter than the body); set above
#: the gains that studio takes with an exact calibration show (docs/benchmarks.md)
MIN_GAIN = 0.015
#: once the rig is found off, a camera keeps moving while its shift gains this much
REFINE_GAIN = 0.002


def evident_shift(a: Mapping[str, Any], min_gain: float = MIN_GAIN) -> np.ndarray:
    """A camera's shift from :func:`rig_agreement` if its gain in agreement is evidence,
    else (0, 0)."""
    return np.asarray(a["shift_px"], float) if a["iou_shifted"] - a["iou"] >= min_gain else np.zeros(2)


def _greedy(cams, silhouettes, region, ag, iterations, tol_px, min_gain, kw):
    """Each round, the one camera whose shift gains the most agreement turned by it."""
    total = np.zeros((len(cams), 2))
    for _ in range(iterations):
        shifts = [evident_shift(a, min_gain) for a in ag]
        gains = [a["iou_shifted"] - a["iou"] if np.hypot(*s) >= tol_px else -np.inf for a, s in zip(ag, shifts)]
        i = int(np.argmax(gains))
        if not np.isfinite(gains[i]):
            break
        cams[i] = rotate_camera(cams[i], shifts[i])
        total[i] += shifts[i]
        ag = rig_agreement(cams, silhouettes, region, **kw)
    return cams, total, ag


def _halves(cams, silhouettes, region, ag, iterations, tol_px, min_gain, kw):
    """Each round, every camera with an evident shift turned by half of it."""
    total = np.zeros((len(cams), 2))
    for _ in range(iterations):
        shifts = np.array([evident_shift(a, min_gain) for a in ag])
        if np.hypot(shifts[:, 0], shifts[:, 1]).max() < tol_px:
            break
        cams = [rotate_camera(c, 0.5 * s) for c, s in zip(cams, shifts)]
        total += 0.5 * shifts
        ag = rig_agreement(cams, silhouettes, region, **kw)
    return cams, total, ag


def refine_rig(cameras: Sequence[Camera], silhouettes: Sequence[Sequence[np.ndarray]],
               region: tuple[ArrayLike, ArrayLike], iterations: int | None = None, tol_px: float = 1.0,
               min_gain: float = REFINE_GAIN, **kw: Any) -> tuple[list[Camera], dict[str, Any]]:
    """Cameras rotated about their centres until their silhouettes agree best
    (:func:`rig_agreement`; the sum over the cameras of their agreement, unshifted).

    Two searches, the better kept: one camera at a time, the one whose shift gains the
    most, turned by its whole shift (two cameras facing each other see one's error alike:
    moving both would split it); and every camera turned by half its shift each round (the
    others' hull carries the others' errors: several cameras a little off).  Only evident
    shifts move a camera (:func:`evident_shift`); each search stops when none is
    ``tol_px`` or more, or after ``iterations`` rounds (default twice the cameras).
    Returns (cameras, report): report["cameras"] per camera its name, total ``shift_px``,
    ``rotation_deg`` (the angle between the old and new orientation), ``iou_before`` /
    ``iou_after`` (the agreement, unshifted, of the given and of the refined rig);
    report["search"] ("one at a time" or "halves"), report["agreement_before"] / ["after"]
    (the sums)."""
    iterations = 2 * len(cameras) if iterations is None else int(iterations)
    if kw.get("voxels") is None:
        kw["voxels"] = candidate_voxels(cameras, silhouettes, region, voxel=kw.get("voxel", 0.015),
                                        margin_px=2 * kw.get("search_px", 24))
    first = rig_agreement(list(cameras), silhouettes, region, **kw)
    runs = []
    for name, search in (("one at a time", _greedy), ("halves", _halves)):
        cams, total, ag = search(list(cameras), silhouettes, region, first, iterations, tol_px, min_gain, kw)
        runs.append((sum(a["iou"] for a in ag), name, cams, total, ag))
    score, name, cams, total, ag = max(runs, key=lambda r: r[0])
    rep = []
    for c0, c1, t, a0, a1 in zip(cameras, cams, total, first, ag):
        ang = np.degrees(np.arccos(np.clip((np.trace(c1.R @ c0.R.T) - 1) / 2, -1.0, 1.0)))
        rep.append({"camera": c0.name, "shift_px": [round(float(t[0]), 1), round(float(t[1]), 1)],
                    "rotation_deg": round(float(ang), 3), "iou_before": round(a0["iou"], 3),
                    "iou_after": round(a1["iou"], 3)})
    return cams, {"cameras": rep, "search": name, "agreement_before": round(sum(a["iou"] for a in first), 3),
                  "agreement_after": round(score, 3)}
