"""The visual report: projected model contours over the footage, error plots, an HTML page.

Drawn with OpenCV only (no plotting library): PNG images plus one ``report.html`` that
shows them, so a person looks at pictures rather than reading numbers.
"""
from __future__ import annotations

import html
import json
import os
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from . import skeleton as sk
from .cost import visible_rim_samples
from .fileio import atomic_path, atomic_write_text

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .body import Body
    from .camera import Camera

GREEN, GREY, RED, BLUE = (60, 220, 60), (150, 150, 150), (40, 40, 230), (230, 120, 30)
#: visible rims of cones the images support poorly (``confidence`` of :func:`draw_model`):
#: orange under ``CONF_FAIR``, magenta under ``CONF_LOW`` (not red: the ground truth is)
ORANGE, MAGENTA = (0, 150, 255), (200, 0, 230)
CONF_FAIR, CONF_LOW = 0.5, 0.25


def rim_colour(confidence: float | None = None) -> tuple[int, int, int]:
    """Colour of a cone's visible rims: green, or by its confidence (:data:`CONF_FAIR`,
    :data:`CONF_LOW`) when one is given."""
    if confidence is None or not np.isfinite(confidence) or confidence >= CONF_FAIR:
        return GREEN
    return ORANGE if confidence >= CONF_LOW else MAGENTA


def draw_model(img: np.ndarray, skel: sk.Skeleton, body: Body, pose: sk.Pose, cam: Camera, n: int = 8,
               joints: ArrayLike | None = None, gt: ArrayLike | None = None,
               confidence: Sequence[float] | np.ndarray | None = None) -> np.ndarray:
    """Draw the pose's projected rims on a copy of ``img`` (BGR): visible green, hidden grey;
    joints (J,3) estimated in blue, ground truth (J,3) in red when given.  ``confidence``
    (C,) per cone (``core.confidence``, the frame's ``cone_confidence``): the visible rims
    of a cone under :data:`CONF_FAIR` are drawn orange, under :data:`CONF_LOW` magenta."""
    out = img.copy()
    kin = sk.forward_kinematics(skel, pose)
    R, o = body.world_frames(kin)
    rim, P, vis = visible_rim_samples(R, o, body, cam, n)
    front = cam.to_camera(P)[:, 2] > 0.05
    uv = np.full((len(P), 2), np.nan)
    uv[front] = cam.project(P[front])
    uv = uv.reshape(len(body), 2, n, 2)
    vis = vis.reshape(len(body), 2, n)
    ok = np.repeat(rim.valid[..., None], n, axis=2) & front.reshape(len(body), 2, n)
    for c in range(len(body)):
        seen = rim_colour(None if confidence is None else float(confidence[c]))
        for r in range(2):
            for i in range(n - 1):
                if ok[c, r, i] and ok[c, r, i + 1]:
                    shown = vis[c, r, i] and vis[c, r, i + 1]
                    p0 = tuple(np.round(uv[c, r, i]).astype(int))
                    p1 = tuple(np.round(uv[c, r, i + 1]).astype(int))
                    cv2.line(out, p0, p1, seen if shown else GREY, 2 if shown else 1, cv2.LINE_AA)
    for pts, col in ((gt, RED), (joints, BLUE)):
        if pts is None:
            continue
        pts = np.asarray(pts, float)
        good = np.isfinite(pts).all(1) & (cam.to_camera(np.nan_to_num(pts))[:, 2] > 0)
        for p in cam.project(pts[good]):
            cv2.circle(out, tuple(np.round(p).astype(int)), 4, col, -1, cv2.LINE_AA)
    return out


def crop_to_points(img: np.ndarray, cam: Camera, points: ArrayLike, margin: float = 0.3) -> np.ndarray:
    """Crop ``img`` to the projection of ``points`` (J,3) plus ``margin`` of the box size
    (the actor fills the tile instead of a corner of a wide view)."""
    P = np.asarray(points, float)
    P = P[np.isfinite(P).all(1)]
    if len(P) == 0:
        return img
    uv = cam.project(P)
    (u0, v0), (u1, v1) = uv.min(0), uv.max(0)
    h = (v1 - v0) * (1 + 2 * margin)
    w = max(u1 - u0, 0.6 * h) * (1 + margin)
    cu, cv_ = (u0 + u1) / 2, (v0 + v1) / 2
    H, W = img.shape[:2]
    a, b = int(max(0, cu - w / 2)), int(min(W, cu + w / 2))
    c, d = int(max(0, cv_ - h / 2)), int(min(H, cv_ + h / 2))
    if b - a < 8 or d - c < 8:
        return img
    return img[c:d, a:b]


def plot_series(series: Sequence[Sequence[float] | np.ndarray], labels: Sequence[str],
                size: tuple[int, int] = (900, 320), title: str = "", ylabel: str = "",
                colors: Sequence[tuple[int, int, int]] | None = None, marks: Iterable[float] = ()) -> np.ndarray:
    """A line plot as a BGR image.  series: list of (F,) arrays; marks: x positions to flag."""
    w, h = size
    img = np.full((h, w, 3), 255, np.uint8)
    L, R, T, B = 60, 20, 30, 40
    colors = colors or [BLUE, RED, GREEN, (0, 0, 0)]
    allv = np.concatenate([np.asarray(s, float)[np.isfinite(s)] for s in series if len(s)] or [np.zeros(1)])
    ymax = float(np.percentile(allv, 99)) * 1.15 if allv.size else 1.0
    ymax = ymax if ymax > 0 else 1.0
    n = max(len(s) for s in series)
    X = lambda i: int(L + (w - L - R) * i / max(n - 1, 1))  # noqa: E731
    Y = lambda v: int(h - B - (h - T - B) * min(v, ymax) / ymax)  # noqa: E731
    for k in range(6):
        v = ymax * k / 5
        cv2.line(img, (L, Y(v)), (w - R, Y(v)), (230, 230, 230), 1)
        cv2.putText(img, f"{v:.1f}", (5, Y(v) + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (80, 80, 80), 1)
    for m in marks:
        cv2.line(img, (X(m), T), (X(m), h - B), (200, 200, 255), 3)
    step = max(1, int(np.ceil(n / 10)))
    for i in range(0, n, step):
        cv2.line(img, (X(i), h - B), (X(i), h - B + 4), (80, 80, 80), 1)
        cv2.putText(img, str(i), (X(i) - 6, h - B + 16), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (80, 80, 80), 1)
    for s, col, lab in zip(series, colors, labels):
        s = np.asarray(s, float)
        pts = [(X(i), Y(v)) for i, v in enumerate(s) if np.isfinite(v)]
        for p0, p1 in zip(pts[:-1], pts[1:]):
            cv2.line(img, p0, p1, col, 2, cv2.LINE_AA)
    for k, (col, lab) in enumerate(zip(colors, labels)):
        cv2.putText(img, lab, (L + 10 + 220 * k, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, col, 1, cv2.LINE_AA)
    cv2.putText(img, title + "  (x: frame)", (L, h - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, ylabel, (5, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def write_png(path: str | os.PathLike, img: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        if not cv2.imwrite(tmp if tmp.endswith(".png") else tmp + ".png", img):
            raise OSError(f"cannot write {path}")
        if not tmp.endswith(".png"):
            os.replace(tmp + ".png", tmp)


def write_html(path: str | os.PathLike, title: str, figures: Iterable[tuple[str, str]],
               table: Mapping[str, Any]) -> None:
    """figures: list of (caption, relative png path); table: dict of figures to print."""
    rows = "".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(_fmt(v))}</td></tr>"
                   for k, v in table.items())
    figs = "".join(f'<figure><img src="{html.escape(p)}" style="max-width:100%"><figcaption>'
                   f"{html.escape(c)}</figcaption></figure>" for c, p in figures)
    doc = (f"<!doctype html><meta charset=utf-8><title>{html.escape(title)}</title>"
           f"<style>body{{font-family:sans-serif;max-width:1300px;margin:auto}}"
           f"th{{text-align:left;padding-right:2em}}figure{{margin:1em 0}}</style>"
           f"<h1>{html.escape(title)}</h1><table>{rows}</table>{figs}")
    atomic_write_text(path, doc)


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.3f}"
    if isinstance(v, (list, dict)):
        return json.dumps(v)[:300]
    return str(v)
