"""Cast shadows told from a dark actor by the other cameras: the floor test.

A background model alone (``features.BackgroundModel``) explains a pixel darker than the
plate with the plate's chroma as the plate in shadow.  An actor in shade (dark trousers
on the side away from a low sun, a teal stripe against a blue-grey wall) looks exactly
like that, so under hard light his legs are taken for their own cast shadow in one camera
after another (docs/method.md §5.1, "Shadows and the floor").

The cameras are calibrated, and a cast shadow lies on the floor. The pixel of camera i
that sees a floor shadow sees it at the floor point X where its ray meets the floor (z =
``floor_z``, the calibration's Z-up world); every other camera j that sees X sees the
same shadow there, or the actor in front of it. A pixel of i that is really a leg a
metre above the floor has a ray that meets the floor behind the leg, at a floor point X
that camera j in general sees lit, as in its plate. So a pixel of camera i that the
plate explains only as a shadow (and darker than the plate by 15% at least at the
camera's exposure of the moment: an exposure drift darkens the whole image alike) is
given back to the actor when at least one other camera sees its floor point X as its own
plate (the direct background probability low, the mask eroded by ``erode`` px against
calibration error and a shadow's soft border). Where no camera sees X as its plate and
one sees a shadow there (a shadow-explained pixel not itself given back to the actor,
darkened alike: the same floor point in the same shadow has the same brightness ratio to
its plate in every camera, which a dark leg over its own shadow has not; the ratios are
compared as 5x5 means, since a noisy camera's single pixels agree by chance), the pixel
is a cast shadow: the silhouette takes it as background even inside the model's
projection, where a limb the prediction put on its own shadow would otherwise hold it.
Where a dark foot stands on its shadow, the few centimetres above the floor cannot be
told apart this way (their floor points are the foot's own in the other cameras): no
shadow is marked around the model's predicted feet.

A pixel whose floor point is behind a wall is seen by camera j as the wall: "lit", so
such a pixel goes to the actor too; and so does a pixel whose floor point no other camera
sees at all (``unseen_is_actor``): the rig's cameras look at the floor the actor is on,
so a floor point none of them sees is far from him, and a ray that meets the floor there
has passed high above the floor around him (the hips and the trunk of an actor in front
of a camera's far wall).  Both are right for a body part, wrong for a shadow cast on a
wall.  The unseen rule is for silhouettes found from the plates alone (the automatic
start's): the tracker's are found around the model's projection
(``features.prior_silhouette``), which holds a body part the test cannot settle, and
there the rule cost accuracy (docs/benchmarks.md, 2026-12-20, the floor test).

Cost: one back-projection of the candidate pixels (shadow-explained ones only) and one
projection into each other camera per frame.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from .camera import Camera
    from .features import ImageCues

#: a pixel's direct background probability above this and its shadow-aware one below it:
#: the plate explains it only as its shadow (a candidate for the test)
SHADOW_P = 0.5
#: a floor point is "as the plate" in a camera where the direct background probability is
#: below this (``features.prior_silhouette``'s sure-background level)
UNCHANGED_P = 0.05
#: a shadow darkens the plate by this fraction at least (at the camera's exposure of the moment)
SHADOW_DARKER = 0.15
#: px: the "as the plate" masks are eroded by this (calibration error, soft shadow borders)
ERODE_PX = 3
#: px: no shadow is marked this close to the model's predicted feet (``feet``)
FOOT_MARGIN_PX = 5
#: a floor point is in the same shadow in two cameras when they darken it alike: the
#: natural logs of their brightness ratios to the plates within this (about 15%)
RATIO_TOL = 0.15
#: px: the ratios compared are their means over a square of this side
RATIO_BOX = 5


def floor_points(camera: Camera, uv: np.ndarray, floor_z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Where the rays of pixels ``uv`` (N, 2) of ``camera`` meet the floor z = ``floor_z``:
    ``(X (N, 3), ok (N,) bool)``; ``ok`` False for a ray parallel to the floor or meeting it
    behind the camera (X is then undefined)."""
    und = camera.undistort_points(np.asarray(uv, np.float64).reshape(-1, 2))
    K = camera.K
    xn = np.stack([(und[:, 0] - K[0, 2]) / K[0, 0], (und[:, 1] - K[1, 2]) / K[1, 1],
                   np.ones(len(und))], axis=1)
    xn[:, 0] -= K[0, 1] / K[0, 0] * xn[:, 1]             # skew (0 for every reader but kept)
    d = xn @ camera.R                                     # world directions (R^T x)
    C = camera.center
    dz = d[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(np.abs(dz) > 1e-9, (floor_z - C[2]) / dz, -1.0)
    ok = t > 0
    X = C + np.where(ok, t, 0.0)[:, None] * d
    return X, ok


def _floor_to_pixels(camera, X, ok):
    """Floor points ``X`` (N, 3) (``ok``: defined) in ``camera``: ``(uv (N, 2), visible (N,))``,
    uv -1 where not visible (behind the camera or undefined); ``Camera.project`` with the
    camera coordinates computed once for both."""
    Xc = camera.to_camera(X)
    vis = ok & (Xc[:, 2] > 1e-9)
    uv = np.full((len(X), 2), -1.0)
    if vis.any():
        uv[vis] = camera.project_normalized(Xc[vis, :2] / Xc[vis, 2:])
    return uv, vis


def _shadow_explained(c):
    """bool (H, W): the pixels the plate explains only as a shadow (direct probability above
    :data:`SHADOW_P`, shadow-aware one below it) that are also darker, by :data:`SHADOW_DARKER`
    at least, than the camera's exposure of the moment makes the plate (the median
    brightness ratio of the image: an exposure drift or a flicker darkens everything alike,
    a shadow only its own pixels)."""
    m = (c.direct > SHADOW_P) & (c.prob < SHADOW_P)
    if c.ratio is not None:
        gain = float(np.median(c.ratio[::4, ::4]))
        m &= c.ratio < gain * (1.0 - SHADOW_DARKER)
    return m


def unchanged_mask(direct: np.ndarray, erode: int = ERODE_PX) -> np.ndarray:
    """uint8 (H, W): 1 where the plate explains the pixel as itself (the direct foreground
    probability below :data:`UNCHANGED_P`), eroded by ``erode`` px."""
    m = (np.asarray(direct) < UNCHANGED_P).astype(np.uint8)
    if erode > 0:
        m = cv2.erode(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * erode + 1,) * 2))
    return m


def floor_shadow_test(cues: Sequence[ImageCues], cameras: Sequence[Camera], floor_z: float = 0.0,
                      erode: int = ERODE_PX, unseen_is_actor: bool = False,
                      feet: Sequence[np.ndarray | None] | None = None) -> tuple[list[ImageCues], list[int]]:
    """The frame's cues (one ``features.ImageCues`` per camera, ``direct`` maps from a
    plate) with the shadow-explained pixels whose floor point another camera sees as its
    plate given back to the actor: their foreground probability becomes the direct one
    (module docstring), and the pixels the cameras agree are a cast shadow as their
    ``shadow`` mask (bool (H, W)).  Cameras without a ``direct`` map (no plate) neither
    change nor vote; with fewer than two plates nothing changes.  ``unseen_is_actor``: a
    shadow-explained pixel whose floor point no other camera sees is given back too
    (module docstring).  ``feet``: None, or per camera the projection of the body model's
    feet at the predicted pose (bool (H, W), ``pipeline.model_priors(cones=...)``): no pixel
    within :data:`FOOT_MARGIN_PX` of it is marked a shadow (a foot on its own shadow).
    Returns
    ``(cues, rescued)``: new ImageCues (the given ones where nothing was tested) and the
    number of pixels given back per camera."""
    cams = list(cameras)
    if len(cams) != len(cues):
        raise ValueError(f"floor_shadow_test: {len(cues)} cameras' cues for {len(cams)} cameras")
    lit = [None if c.direct is None else unchanged_mask(c.direct, erode) for c in cues]
    dark = [None if c.direct is None or c.prob is None else _shadow_explained(c) for c in cues]
    voters = [j for j, m in enumerate(dark) if m is not None]
    # the brightness ratios compared between cameras, averaged over RATIO_BOX px: a noisy
    # camera's single pixels agree with anything darkened by chance
    logr = [None if c.ratio is None or c.direct is None else
            np.log(np.maximum(cv2.blur(c.ratio, (RATIO_BOX, RATIO_BOX)), 1e-3)) for c in cues]
    near_feet = [None] * len(cues)
    if feet is not None:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * FOOT_MARGIN_PX + 1,) * 2)
        near_feet = [None if f is None else cv2.dilate(np.asarray(f, np.uint8), k) > 0 for f in feet]
    # per camera: its shadow-explained pixels and where their floor points are in the others
    where = {}
    for i in voters if len(voters) >= 2 else []:
        rows, cols = np.nonzero(dark[i])
        X, ok = floor_points(cams[i], np.stack([cols, rows], axis=1), floor_z)
        looks = []
        for j in voters:
            if j == i:
                continue
            uv, vis = _floor_to_pixels(cams[j], X, ok)
            u = np.rint(uv[:, 0]).astype(np.int64)
            v = np.rint(uv[:, 1]).astype(np.int64)
            H, W = dark[j].shape
            inside = vis & (u >= 0) & (u < W) & (v >= 0) & (v < H)
            looks.append((j, inside, v[inside], u[inside]))
        seen = np.zeros(rows.size, bool)
        seen_by = np.zeros(rows.size, int)
        for j, inside, v, u in looks:
            seen[inside] |= lit[j][v, u] > 0
            seen_by += inside
        if unseen_is_actor:
            seen |= seen_by == 0
        where[i] = (rows, cols, looks, seen)
    # a camera's shadow-explained pixel given back to the actor is no shadow another camera
    # can point at (the bottom of a leg, seen where another camera's floor point is)
    actor = {}
    for i, (rows, cols, _, seen) in where.items():
        m = np.zeros(dark[i].shape, bool)
        m[rows[seen], cols[seen]] = True
        actor[i] = m
    out, rescued = [], []
    for i, c in enumerate(cues):
        if i not in where:
            out.append(c)
            rescued.append(0)
            continue
        rows, cols, looks, seen = where[i]
        shade = np.zeros(rows.size, bool)
        ri = None if logr[i] is None else logr[i][rows, cols]
        for j, inside, v, u in looks:
            agree = dark[j][v, u] & ~actor[j][v, u]
            if ri is not None and logr[j] is not None:
                # the same floor point darkened alike in both cameras (a leg over its own
                # shadow is darkened otherwise)
                rj = logr[j][v, u]
                agree &= np.abs(ri[inside] - rj) < RATIO_TOL
            shade[inside] |= agree
        shade &= ~seen
        if near_feet[i] is not None:
            shade &= ~near_feet[i][rows, cols]
        n = int(seen.sum())
        rescued.append(n)
        prob = c.prob
        if n:
            prob = c.prob.copy()
            prob[rows[seen], cols[seen]] = c.direct[rows[seen], cols[seen]]
        shadow = np.zeros(c.prob.shape, bool)
        shadow[rows[shade], cols[shade]] = True
        out.append(dataclasses.replace(c, prob=prob, shadow=shadow))
    return out, rescued
