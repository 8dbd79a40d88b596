"""The body: truncated elliptical cones attached to the chain's segments (docs/method.md §2).

Cone local frame (a translated copy of its segment's frame): base ellipse in z = 0,
axis +z, height h::

    X(theta, z) = (a (1 + k z) cos theta, b (1 + k z) sin theta, z),  0 <= z <= h
    1 + k h = taper  (top semi-axes = taper * base semi-axes)

``a`` is the semi-axis along the segment's local x (the actor's left-right axis in
the rest pose), ``b`` along local y (front-back for the trunk, back-front for limbs).

Two models: the simple 17-primitive one and the full 24-primitive one (adds
shoulders, finger tips, ankles and the skull top).  Primitives stop short of the
joints: contours there are not observable and are not modelled (thesis §4.2).
Generic sizes are for a 1.75 m adult; :func:`make_body` scales lengths with the
skeleton's segments and girths with ``girth``.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import skeleton as sk

# name, segment, z0, z1 (fractions of the segment length, or metres if the segment
# length is 0 / negative values allowed), lateral offset (dx, dy) m, a, b (m, 1.75 m adult), taper
_PRIMS_17 = (
    ("pelvis", "pelvis", -0.09, 0.10, (0.0, -0.005), 0.165, 0.110, 0.92, "abs"),
    ("abdomen", "abdomen", 0.0, 1.0, (0.0, -0.005), 0.145, 0.100, 1.05, "frac"),
    ("thorax", "thorax", 0.0, 0.88, (0.0, 0.0), 0.155, 0.105, 1.10, "frac"),
    ("neck", "neck", 0.0, 1.0, (0.0, 0.0), 0.055, 0.055, 1.0, "frac"),
    ("head", "head", 0.0, 1.0, (0.0, 0.02), 0.078, 0.098, 0.85, "frac"),
    ("l_upper_arm", "l_upper_arm_twist", 0.10, 0.93, (0.0, 0.0), 0.050, 0.052, 0.80, "frac"),
    ("l_forearm", "l_forearm", 0.06, 0.95, (0.0, 0.0), 0.043, 0.040, 0.70, "frac"),
    ("l_hand", "l_hand", 0.05, 0.85, (0.0, 0.0), 0.022, 0.045, 0.85, "frac"),
    ("r_upper_arm", "r_upper_arm_twist", 0.10, 0.93, (0.0, 0.0), 0.050, 0.052, 0.80, "frac"),
    ("r_forearm", "r_forearm", 0.06, 0.95, (0.0, 0.0), 0.043, 0.040, 0.70, "frac"),
    ("r_hand", "r_hand", 0.05, 0.85, (0.0, 0.0), 0.022, 0.045, 0.85, "frac"),
    ("l_thigh", "l_thigh_twist", 0.10, 0.93, (0.0, 0.0), 0.082, 0.085, 0.65, "frac"),
    ("l_shin", "l_shin", 0.06, 0.92, (0.0, 0.005), 0.055, 0.058, 0.60, "frac"),
    ("l_foot", "l_foot", -0.20, 1.0, (0.0, 0.03), 0.045, 0.035, 0.85, "frac"),
    ("r_thigh", "r_thigh_twist", 0.10, 0.93, (0.0, 0.0), 0.082, 0.085, 0.65, "frac"),
    ("r_shin", "r_shin", 0.06, 0.92, (0.0, 0.005), 0.055, 0.058, 0.60, "frac"),
    ("r_foot", "r_foot", -0.20, 1.0, (0.0, 0.03), 0.045, 0.035, 0.85, "frac"),
)
_PRIMS_EXTRA = (
    ("l_shoulder", "l_clavicle", 0.35, 1.05, (-0.01, 0.0), 0.050, 0.055, 0.9, "frac"),
    ("r_shoulder", "r_clavicle", 0.35, 1.05, (-0.01, 0.0), 0.050, 0.055, 0.9, "frac"),
    ("l_fingers", "l_hand", 0.85, 1.0, (0.0, 0.0), 0.018, 0.038, 0.7, "frac"),
    ("r_fingers", "r_hand", 0.85, 1.0, (0.0, 0.0), 0.018, 0.038, 0.7, "frac"),
    ("l_ankle", "l_shin", 0.93, 1.0, (0.0, 0.0), 0.040, 0.045, 1.0, "frac"),
    ("r_ankle", "r_shin", 0.93, 1.0, (0.0, 0.0), 0.040, 0.045, 1.0, "frac"),
    ("skull_top", "head", 1.0, 1.12, (0.0, 0.02), 0.066, 0.083, 0.5, "frac"),
)

MODELS = {17: _PRIMS_17, 24: _PRIMS_17 + _PRIMS_EXTRA}


@dataclass
class Body:
    """A set of C cones.

    Attributes (all (C,) unless said)
    ----------
    names : tuple of str
    seg : int segment index each cone is attached to
    offset : (C, 3) cone-frame origin (base centre) in the segment frame
    a, b : base semi-axes (m); k : taper rate (1/m); h : height (m)
    """
    names: tuple[str, ...]
    seg: np.ndarray
    offset: np.ndarray
    a: np.ndarray
    b: np.ndarray
    k: np.ndarray
    h: np.ndarray

    def __len__(self):
        return len(self.names)

    @property
    def taper(self) -> np.ndarray:
        return 1 + self.k * self.h

    def copy(self) -> Body:
        return Body(tuple(self.names), self.seg.copy(), self.offset.copy(), self.a.copy(),
                    self.b.copy(), self.k.copy(), self.h.copy())

    def index(self, name: str) -> int:
        return self.names.index(name)

    def world_frames(self, kin: sk.Kinematics) -> tuple[np.ndarray, np.ndarray]:
        """Cone frames in world: (R (C,3,3), o (C,3)) from a :class:`skeleton.Kinematics`."""
        R = kin.R[self.seg]
        o = kin.o[self.seg] + np.einsum("cij,cj->ci", R, self.offset)
        return R, o

    def to_dict(self) -> dict[str, list]:
        return {"names": list(self.names), "seg": [sk.SEGMENT_NAMES[s] for s in self.seg],
                "offset": self.offset.tolist(), "a": self.a.tolist(), "b": self.b.tolist(),
                "taper": self.taper.tolist(), "h": self.h.tolist()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Body:
        h = np.asarray(d["h"], float)
        taper = np.asarray(d["taper"], float)
        return cls(tuple(d["names"]), np.array([sk.SEG[s] for s in d["seg"]]),
                   np.asarray(d["offset"], float), np.asarray(d["a"], float),
                   np.asarray(d["b"], float), (taper - 1) / h, h)


def stature(skel: sk.Skeleton) -> float:
    """Standing height (m) of ``skel`` in the rest pose: sole to the top of the head."""
    return float(skel.rest_origins[sk.SEG["head"]][2] - skel.rest_origins[sk.SEG["l_foot"]][2]
                 + skel.lengths["head"] + skel.lengths["ankle_height"])


def make_body(skel: sk.Skeleton, model: int = 17, girth: float = 1.0) -> Body:
    """Cones for ``skel`` (a :class:`skeleton.Skeleton`).

    Lengths follow the skeleton's segments; base semi-axes are the generic adult values
    scaled by ``girth`` times the skeleton's height ratio to 1.75 m.
    """
    if model not in MODELS:
        raise ValueError(f"body model must be 17 or 24, got {model!r}")
    prims = MODELS[model]
    s = stature(skel) / 1.75 * girth
    names, seg, off, a, b, k, h = [], [], [], [], [], [], []
    for name, segname, z0, z1, (dx, dy), aa, bb, taper, mode in prims:
        si = sk.SEG[segname]
        L = skel.seg_length[si]
        if mode == "frac":
            z0, z1 = z0 * L, z1 * L
        hh = z1 - z0
        names.append(name)
        seg.append(si)
        off.append((dx, dy, z0))
        a.append(aa * s)
        b.append(bb * s)
        h.append(hh)
        k.append((taper - 1) / hh)
    return Body(tuple(names), np.array(seg), np.array(off, float), np.array(a), np.array(b),
                np.array(k), np.array(h))
