"""Per-joint confidence of a tracked frame: how well the images support the cones that
place each joint of ``core.joints.TRC_JOINTS``.

Computed from the evaluation the tracker already makes of every frame's final pose
(``Tracker.evaluate`` / ``ChamferCost(..., keep_projection=True)``), nothing is
re-projected:

* **support of a group of cones** (one cone, or the cones of a segment): over every
  camera, the fraction of the group's visible, in-image rim samples that lie within the
  near tolerance of an image contour (``TrackerConfig.near_px * px``, the tolerance of the
  lost test), times ``min(cameras, 2) / 2``, where ``cameras`` counts the cameras that see
  at least :data:`MIN_SAMPLES` of the group's rim samples.  A group seen in one camera
  only gets at most 0.5 (one view does not place it in depth), one seen in none 0.
* **segment support**: the group of the cones attached to the segment (``body.seg``;
  the twist frames of the gimbal split count with their limb: the upper-arm cone hangs
  on ``l_upper_arm_twist``).
* **joint confidence**: the *geometric mean* of the supports of the two sides that meet
  at the joint (:data:`JOINT_SIDES`: a knee joins thigh and shin, a wrist forearm and
  hand, a shoulder the trunk (thorax + clavicle) and the upper arm).  A side the images
  do not support at all takes the joint to 0 (like a minimum), a side merely weaker
  pulls it down by the square root (the hands and feet, which rigid cones model poorly,
  do not dominate the wrists and ankles the way a minimum would).

All values are in [0, 1].
"""
from __future__ import annotations

import os
from collections.abc import Collection, Sequence
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np

from . import skeleton as sk
from .joints import TRC_JOINTS

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .body import Body
    from .cost import Evaluation

#: a camera "sees" a group of cones when at least this many of its rim samples are
#: visible in the image there (a cone has 2 * n_samples = 16 by default)
MIN_SAMPLES = 4
#: cameras needed for full support (a single view does not place a cone in depth)
MIN_CAMERAS = 2

#: joint -> the two sides meeting there, each a tuple of segment names (twist frames of
#: the named limb segments are added, :func:`side_segments`)
JOINT_SIDES = {
    "sacroiliac": (("pelvis",), ("abdomen",)),
    "l_hip": (("pelvis",), ("l_thigh",)),
    "r_hip": (("pelvis",), ("r_thigh",)),
    "l_knee": (("l_thigh",), ("l_shin",)),
    "r_knee": (("r_thigh",), ("r_shin",)),
    "l_ankle": (("l_shin",), ("l_foot",)),
    "r_ankle": (("r_shin",), ("r_foot",)),
    "vc7": (("thorax",), ("neck",)),
    "skullbase": (("neck",), ("head",)),
    "l_shoulder": (("thorax", "l_clavicle"), ("l_upper_arm",)),
    "r_shoulder": (("thorax", "r_clavicle"), ("r_upper_arm",)),
    "l_elbow": (("l_upper_arm",), ("l_forearm",)),
    "r_elbow": (("r_upper_arm",), ("r_forearm",)),
    "l_wrist": (("l_forearm",), ("l_hand",)),
    "r_wrist": (("r_forearm",), ("r_hand",)),
}
assert tuple(JOINT_SIDES) == TRC_JOINTS


def side_segments(names: Collection[str]) -> list[int]:
    """Segment indices of ``names`` plus their twist frames (segments without a joint whose
    parent is named)."""
    idx = {sk.SEG[n] for n in names}
    for i, (_, parent, _, joint) in enumerate(sk.SEGMENTS):
        if joint is None and parent in names:
            idx.add(i)
    return sorted(idx)


def sample_counts(ev: Evaluation, n_cones: int, tol_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Per camera and cone: (visible (K, C), near (K, C)) counts of rim samples -- visible
    and inside the image, and of those, within ``tol_px`` of an image contour.

    ``ev``: a ``core.cost.Evaluation`` (its ``model_dist`` and ``model_cone``, K cameras)."""
    K = len(ev.model_dist)
    vis = np.zeros((K, n_cones), int)
    near = np.zeros((K, n_cones), int)
    for k, (d, c) in enumerate(zip(ev.model_dist, ev.model_cone)):
        c = np.asarray(c, int)
        vis[k] = np.bincount(c, minlength=n_cones)[:n_cones]
        near[k] = np.bincount(c[np.asarray(d) < tol_px], minlength=n_cones)[:n_cones]
    return vis, near


def group_support(vis: np.ndarray, near: np.ndarray, groups: np.ndarray, min_samples: int = MIN_SAMPLES,
                  min_cameras: int = MIN_CAMERAS) -> np.ndarray:
    """Support (G,) in [0, 1] of G groups of cones: ``groups`` (C, G) 0/1, ``vis`` / ``near``
    (K, C) from :func:`sample_counts`.  Near fraction over all cameras times
    ``min(cameras seeing the group, min_cameras) / min_cameras``."""
    V = vis @ groups                     # (K, G) samples per camera and group
    N = near @ groups
    tot = V.sum(0)
    frac = np.where(tot > 0, N.sum(0) / np.maximum(tot, 1), 0.0)
    cams = (V >= min_samples).sum(0)
    return frac * np.minimum(cams, min_cameras) / min_cameras


def side_groups(body: Body) -> np.ndarray:
    """(C, 2 J) 0/1: the cones of each joint's two sides (J = 15), side a then side b."""
    return _side_groups(tuple(int(s) for s in body.seg))


@lru_cache(maxsize=8)
def _side_groups(seg):
    seg = np.asarray(seg)
    cols = [np.isin(seg, side_segments(names)).astype(float) for j in TRC_JOINTS for names in JOINT_SIDES[j]]
    out = np.stack(cols, 1)
    out.flags.writeable = False
    return out


def frame_confidence(ev: Evaluation, body: Body, tol_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Confidence of one frame from its evaluation ``ev`` (``Evaluation`` of the final pose,
    with ``model_cone``) of the cones ``body`` (C cones), near tolerance ``tol_px`` (px).

    Returns ``(joints (15,), cones (C,))``: per ``TRC_JOINTS`` joint the geometric mean of
    its two sides' supports, per cone its own support (module docstring).  A side without
    any cone (a body that lacks them) counts as unsupported."""
    C = len(body)
    vis, near = sample_counts(ev, C, tol_px)
    cones = group_support(vis, near, np.eye(C))
    sides = group_support(vis, near, side_groups(body)).reshape(len(TRC_JOINTS), 2)
    return np.sqrt(sides[:, 0] * sides[:, 1]), cones


# ----------------------------------------------------------------------------- the take's file

#: the confidence written beside the take's TRC (same rows: TRC ``Frame#`` and ``Time``)
#: the limbs of :func:`weakest_limb`: name -> the joints whose confidence is the limb's support
LIMB_JOINTS = {"l_arm": ("l_elbow", "l_wrist"), "r_arm": ("r_elbow", "r_wrist"),
               "l_leg": ("l_knee", "l_ankle"), "r_leg": ("r_knee", "r_ankle")}


def weakest_limb(joint_conf: ArrayLike) -> tuple[str, float]:
    """The limb the images support least, relative to the others: ``(name, ratio)``, where a
    limb's support is the mean confidence of its joints (:data:`LIMB_JOINTS`) and ``ratio``
    is the weakest limb's support over the median of the other three limbs' (1.0 when they
    have none).  Relative, because what a limb's outline and edges give varies with the
    footage (a real camera's limbs are supported about half as well as a render's), while a
    lost limb is supported far less than the other limbs of the same frame."""
    jc = np.asarray(joint_conf, float)
    sup = {k: float(np.mean([jc[TRC_JOINTS.index(j)] for j in js])) for k, js in LIMB_JOINTS.items()}
    name = min(sup, key=sup.get)
    ref = float(np.median([v for k, v in sup.items() if k != name]))
    return name, (sup[name] / ref if ref > 0 else 1.0)


CSV_FILE = "take_confidence.csv"


def write_confidence_csv(path: str | os.PathLike, names: Sequence[str], conf: ArrayLike, fps: float,
                         first_frame: int = 1, digits: int = 3) -> None:
    """Per-frame joint confidence as CSV: ``frame,time,<name>,...``, one row per frame.

    ``conf`` (F, J) in [0, 1], NaN = not evaluated (empty cell).  ``frame`` and ``time`` are
    the TRC's ``Frame#`` and ``Time`` of the same row (``core.trc.write_trc`` with the same
    ``fps`` and ``first_frame``), so the two files join row for row; the TRC itself is
    left as it is (its readers expect X/Y/Z triplets only)."""
    from .fileio import atomic_write_text
    C = np.asarray(conf, float).reshape(-1, len(names))
    lines = [",".join(["frame", "time", *names])]
    for f, row in enumerate(C):
        cells = [str(first_frame + f), f"{f / fps:.5f}"]
        cells += [f"{v:.{digits}f}" if np.isfinite(v) else "" for v in row]
        lines.append(",".join(cells))
    atomic_write_text(path, "\n".join(lines) + "\n")


def read_confidence_csv(path: str | os.PathLike) -> dict[str, Any]:
    """Read :func:`write_confidence_csv`'s file: dict ``names`` (list), ``frames`` (F,) int,
    ``times`` (F,), ``confidence`` (F, J) float (NaN = empty cell)."""
    with open(path, encoding="utf-8") as f:
        rows = [ln.split(",") for ln in f.read().splitlines() if ln.strip()]
    head, body = rows[0], rows[1:]
    A = np.array([[float(c) if c.strip() else np.nan for c in r] for r in body], float).reshape(len(body), len(head))
    return {"names": head[2:], "frames": A[:, 0].astype(int), "times": A[:, 1], "confidence": A[:, 2:]}
