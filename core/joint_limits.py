"""Joint limits of docs/method.md §11 (thesis Annex B.1, NASA, male 5th-95th percentile) on the model's DOFs.

The thesis uses them to *detect* wrong results (angle flips), not to constrain the fit, and
so does :func:`check`.  The table gives ranges of motion in degrees; we take the **95th
percentile** value (the generous end) of every range, so a violation is a pose very few
people can reach.

Mapping onto ``core.skeleton.DOF_NAMES`` (the open part, chosen here).  Zero of every DOF
is the model's rest pose: standing, arms hanging along the body **palms forward**
(anatomical position), feet flat pointing forward, head straight.  Signs were derived
from the frame axes in ``core.skeleton`` and are checked by FK in tests/blender/test_clean_ops.py:

==========================  ====================================  ==============================
limit                       DOF expression (degrees)              range (deg), source
==========================  ====================================  ==============================
neck_flexion                -(neck.x + head.x)                    [-103 ext, 71 flex]
neck_lateral_bend           neck.y + head.y   (+ = to the right)  [-64, 64]
neck_rotation               head.z            (+ = face to left)  [-100, 100]
<s>_shoulder_flexion        <s>_upper_arm.x   (+ = forward)       [-83 ext, 211 flex]
r_shoulder_abduction        r_upper_arm.y     (+ = abduction)     [-inf, 189]
l_shoulder_abduction        -l_upper_arm.y    (left: -y abducts)  [-inf, 189]
r_shoulder_rotation         r_upper_arm_twist.z (+ = lateral)     [-127 medial, 97 lateral]
l_shoulder_rotation         -l_upper_arm_twist.z                  [-127 medial, 97 lateral]
<s>_elbow_flexion           <s>_forearm.x     (+ = flexion)       [0, 159]
r_forearm_supination        r_forearm.z  (+ = supination, right)  [-(116 + 90), 126 - 90]
l_forearm_supination        -l_forearm.z                          same
<s>_wrist_flexion           <s>_hand.x        (+ = palm-ward)     [-78 ext, 95 flex]
r_wrist_radial              r_hand.y          (+ = radial)        [-48 ulnar, 37 radial]
l_wrist_radial              -l_hand.y                             same
<s>_hip_flexion             <s>_thigh.x       (+ = forward)       [-inf, 148]
r_hip_abduction             r_thigh.y         (+ = abduction)     [-inf, 54]
l_hip_abduction             -l_thigh.y                            same
<s>_knee_flexion            -<s>_shin.x       (knee flexes -x)    [0, 146]
<s>_ankle_dorsiflexion      <s>_foot.x        (+ = toes up)       [-80 plantar, 20 dorsi]
==========================  ====================================  ==============================

Notes on the choices:

* Neck: the table's neck ranges are those of the head on the trunk, shared here by the two
  neck DOFs and the head's own x / y; the rotation (about the vertical) is only ``head.z``.
* Forearm: NASA measures pronation / supination from the neutral "thumb forward" position;
  the model's zero is the anatomical position (palms forward), which is taken as 90 degrees
  of supination from neutral, hence the shift by 90.
* Elbow and knee: flexion is measured from full extension, so the other end is 0
  (hyperextension is not in the table and counts as a violation, up to ``margin_deg``).
* Sides the table does not give (shoulder and hip adduction, hip extension) are unbounded
  (``-inf``); DOFs the table does not cover (abdomen, thorax, clavicles, hip twist, tibial
  twist, foot inversion) are not checked.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from . import skeleton as sk
from .cleanup import joint_limit_violations

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

INF = float("inf")


@dataclass(frozen=True)
class JointLimit:
    """One checked range: ``value = sum(coef * degrees(dof))`` must lie in ``[lo, hi]`` degrees."""
    name: str
    terms: tuple[tuple[str, float], ...]          #: ((dof name, coefficient), ...)
    lo: float
    hi: float
    source: str


def _limits():
    L = [
        JointLimit("neck_flexion", (("neck.x", -1.0), ("head.x", -1.0)), -103.0, 71.0,
                   "neck flexion 35-71, extension 65-103"),
        JointLimit("neck_lateral_bend", (("neck.y", 1.0), ("head.y", 1.0)), -64.0, 64.0,
                   "neck lateral bend 35-64"),
        JointLimit("neck_rotation", (("head.z", 1.0),), -100.0, 100.0, "neck rotation 73-100 each side"),
    ]
    for s in ("l", "r"):
        side = 1.0 if s == "r" else -1.0   # +y moves a limb towards world +x, the actor's right
        L += [
            JointLimit(f"{s}_shoulder_flexion", ((f"{s}_upper_arm.x", 1.0),), -83.0, 211.0,
                       "shoulder flexion 164-211, extension 40-83"),
            JointLimit(f"{s}_shoulder_abduction", ((f"{s}_upper_arm.y", side),), -INF, 189.0,
                       "shoulder abduction 173-189"),
            JointLimit(f"{s}_shoulder_rotation", ((f"{s}_upper_arm_twist.z", side),), -127.0, 97.0,
                       "shoulder lateral rotation 46-97, medial rotation 91-127"),
            JointLimit(f"{s}_elbow_flexion", ((f"{s}_forearm.x", 1.0),), 0.0, 159.0, "elbow flexion 141-159"),
            JointLimit(f"{s}_forearm_supination", ((f"{s}_forearm.z", side),), -(116.0 + 90.0), 126.0 - 90.0,
                       "forearm pronation 78-116, supination 83-126 (from neutral; zero = palms forward)"),
            JointLimit(f"{s}_wrist_flexion", ((f"{s}_hand.x", 1.0),), -78.0, 95.0,
                       "wrist flexion 62-95, extension 40-78"),
            JointLimit(f"{s}_wrist_radial", ((f"{s}_hand.y", side),), -48.0, 37.0,
                       "wrist radial 17-37, ulnar 19-48"),
            JointLimit(f"{s}_hip_flexion", ((f"{s}_thigh.x", 1.0),), -INF, 148.0, "hip flexion 117-148"),
            JointLimit(f"{s}_hip_abduction", ((f"{s}_thigh.y", side),), -INF, 54.0, "hip abduction 27-54"),
            JointLimit(f"{s}_knee_flexion", ((f"{s}_shin.x", -1.0),), 0.0, 146.0, "knee flexion 118-146"),
            JointLimit(f"{s}_ankle_dorsiflexion", ((f"{s}_foot.x", 1.0),), -80.0, 20.0,
                       "ankle plantar 36-80, dorsi 8-20"),
        ]
    for lim in L:
        for d, _ in lim.terms:
            assert d in sk.DOF, d
    return tuple(L)


LIMITS = _limits()
LIMIT = {lim.name: lim for lim in LIMITS}


def _angles(a):
    """(F, 38) joint angles (radians) from (F, 38), (F, 44) pose vectors or a list of Pose."""
    if isinstance(a, (list, tuple)) and a and isinstance(a[0], sk.Pose):
        return np.array([p.angles for p in a], float)
    A = np.asarray(a, float)
    if A.ndim != 2 or A.shape[1] not in (sk.N_ANGLES, sk.N_DOF):
        raise ValueError(f"angles must be (F, {sk.N_ANGLES}) or (F, {sk.N_DOF}), got {A.shape}")
    return A[:, sk.N_ROOT:] if A.shape[1] == sk.N_DOF else A


def limit_values(angles: ArrayLike | Sequence[sk.Pose]) -> dict[str, np.ndarray]:
    """Anatomical angle of every limit: dict limit name -> (F,) degrees.

    angles: (F, 38) radians (order ``ANGLE_DOFS``), (F, 44) pose vectors, or a list of Pose.
    """
    A = _angles(angles)
    out = {}
    for lim in LIMITS:
        v = np.zeros(len(A))
        for d, c in lim.terms:
            v = v + c * np.degrees(A[:, sk.DOF[d] - sk.N_ROOT])
        out[lim.name] = v
    return out


def check(angles: ArrayLike | Sequence[sk.Pose], margin_deg: float = 0.0) -> list[tuple[int, str, float, float, float]]:
    """Frames breaking a joint limit.

    angles: as :func:`limit_values`; margin_deg widens every range on both ends.
    Returns a list of (frame index, limit name, value deg, lo deg, hi deg) sorted by frame.
    """
    lims = {lim.name: (lim.lo - margin_deg, lim.hi + margin_deg) for lim in LIMITS}
    return joint_limit_violations(limit_values(angles), lims)


def summarise(violations: Sequence[tuple[int, str, float, float, float]], max_items: int = 5) -> str:
    """Short text for a UI / CLI report: count, frames per limit (first ``max_items`` limits)."""
    if not violations:
        return "no joint-limit violation"
    by = {}
    for f, n, v, lo, hi in violations:
        by.setdefault(n, []).append((f, v, lo, hi))
    parts = []
    for n in sorted(by, key=lambda k: -len(by[k]))[:max_items]:
        rows = by[n]
        worst = max(rows, key=lambda r: max(r[2] - r[1], r[1] - r[3]))
        parts.append(f"{n}: {len(rows)} frame(s), worst {worst[1]:.0f} deg at frame {worst[0]}")
    more = len(by) - max_items
    return "; ".join(parts) + (f"; and {more} more limit(s)" if more > 0 else "")
