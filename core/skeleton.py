"""The kinematic chain: 44 degrees of freedom, forward kinematics and the spatial Jacobian.

Layout (docs/method.md §1, thesis §3.5-3.6, §4.1).  Five sub-chains rooted at the pelvis
(trunk, two arms, two legs).  Every segment frame has its local **z axis along the
segment**, pointing to the child joint; joint rotations are Cardan angles
``R = Rx(a) Ry(b) Rz(c)`` restricted to the joint's DOF (the BVH "X Y Z" order).

Segments (23 frames: the thesis's body parts plus the gimbal-lock split of the two
3-DOF limb roots, whose twist about the bone lives on a second, coincident frame)::

    pelvis (root, 6)    abdomen (x)    thorax (y z)    neck (x y)    head (x y z)
    l/r_clavicle (y)    l/r_upper_arm (x y)   l/r_upper_arm_twist (z)
    l/r_forearm (x z: flexion, pronation)     l/r_hand (x y)
    l/r_thigh (x y)     l/r_thigh_twist (z)   l/r_shin (x z: flexion, tibial twist)
    l/r_foot (x z: flexion, inversion)

DOF: pelvis 6, trunk 1 + 2 + 2 + 3 = 8, arms 2 x (1 + 3 + 2 + 2) = 16,
legs 2 x (3 + 2 + 2) = 14: **44**.  The thesis couples the abdomen DOF to pelvis and
sternum (open); here it is an independent DOF with a small prior pulling it to zero
in the tracker, which is the simplest reading that keeps the count at 44.

Rest pose (all angles zero, root rotation identity): standing, facing +y, z up,
arms hanging along the body, feet pointing forward.  Frame axes in the rest pose:
trunk z up and x to the actor's right; limbs z down and x to the actor's right
(so +x rotation is flexion/forward for arms, hips and feet, the knee flexes with -x);
clavicles z lateral, x up (+y rotation raises the shoulder on both sides).

Root parametrisation.  The pose vector ``x`` (44,) is ``[dt (3), w (3), angles (38)]``
relative to a reference root ``(R_ref, t_ref)``: ``t = t_ref + dt`` and
``R = expm([w]x) @ R_ref`` (a world-frame rotation vector), so the root never meets
gimbal lock.  :class:`Pose` stores the absolute root (R, t) and the 38 joint angles.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

#: (name, parent name, dof axes, H-Anim joint at the segment origin)
SEGMENTS = (
    ("pelvis", None, "", "sacroiliac"),
    ("abdomen", "pelvis", "x", "vl5"),
    ("thorax", "abdomen", "yz", "vt10"),
    ("neck", "thorax", "xy", "vc7"),
    ("head", "neck", "xyz", "skullbase"),
    ("l_clavicle", "thorax", "y", "l_sternoclavicular"),
    ("l_upper_arm", "l_clavicle", "xy", "l_shoulder"),
    ("l_upper_arm_twist", "l_upper_arm", "z", None),
    ("l_forearm", "l_upper_arm_twist", "xz", "l_elbow"),
    ("l_hand", "l_forearm", "xy", "l_wrist"),
    ("r_clavicle", "thorax", "y", "r_sternoclavicular"),
    ("r_upper_arm", "r_clavicle", "xy", "r_shoulder"),
    ("r_upper_arm_twist", "r_upper_arm", "z", None),
    ("r_forearm", "r_upper_arm_twist", "xz", "r_elbow"),
    ("r_hand", "r_forearm", "xy", "r_wrist"),
    ("l_thigh", "pelvis", "xy", "l_hip"),
    ("l_thigh_twist", "l_thigh", "z", None),
    ("l_shin", "l_thigh_twist", "xz", "l_knee"),
    ("l_foot", "l_shin", "xz", "l_ankle"),
    ("r_thigh", "pelvis", "xy", "r_hip"),
    ("r_thigh_twist", "r_thigh", "z", None),
    ("r_shin", "r_thigh_twist", "xz", "r_knee"),
    ("r_foot", "r_shin", "xz", "r_ankle"),
)

SEGMENT_NAMES = tuple(s[0] for s in SEGMENTS)
SEG = {n: i for i, n in enumerate(SEGMENT_NAMES)}
N_SEG = len(SEGMENTS)
N_ROOT = 6
#: (segment index, axis index 0..2) of every joint angle, in pose-vector order after the root
ANGLE_DOFS = tuple((i, "xyz".index(ax)) for i, s in enumerate(SEGMENTS) for ax in s[2])
N_ANGLES = len(ANGLE_DOFS)
N_DOF = N_ROOT + N_ANGLES
assert N_DOF == 44

#: names of the pose-vector entries
DOF_NAMES = ("root_dx", "root_dy", "root_dz", "root_wx", "root_wy", "root_wz") + tuple(
    f"{SEGMENT_NAMES[s]}.{'xyz'[a]}" for s, a in ANGLE_DOFS)
DOF = {n: i for i, n in enumerate(DOF_NAMES)}

#: H-Anim joint name -> segment whose origin is that joint
JOINT_SEGMENT = {s[3]: i for i, s in enumerate(SEGMENTS) if s[3]}

#: end points of distal segments (for BVH end sites and cone lengths)
END_SITES = {"head": "skull_tip", "l_hand": "l_hand_tip", "r_hand": "r_hand_tip",
             "l_foot": "l_toetip", "r_foot": "r_toetip"}


def _parents():
    out = []
    for _, p, _, _ in SEGMENTS:
        out.append(-1 if p is None else SEG[p])
    return np.array(out, dtype=int)


PARENTS = _parents()


def _ancestor_mask():
    """(N_SEG, N_DOF) bool: DOF j moves segment s."""
    m = np.zeros((N_SEG, N_DOF), dtype=bool)
    for s in range(N_SEG):
        chain = []
        c = s
        while c >= 0:
            chain.append(c)
            c = PARENTS[c]
        m[s, :N_ROOT] = True
        for k, (seg, _) in enumerate(ANGLE_DOFS):
            if seg in chain:
                m[s, N_ROOT + k] = True
    return m


ANCESTOR_MASK = _ancestor_mask()


# ----------------------------------------------------------------------------- rotations

def rot_axis(axis: int, angle: float) -> np.ndarray:
    """Rotation matrix (3, 3) about coordinate axis 0/1/2 by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    if axis == 0:
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == 1:
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def skew(w: ArrayLike) -> np.ndarray:
    """[w]x for w (..., 3) -> (..., 3, 3)."""
    w = np.asarray(w, dtype=float)
    z = np.zeros(w.shape[:-1])
    return np.stack([
        np.stack([z, -w[..., 2], w[..., 1]], -1),
        np.stack([w[..., 2], z, -w[..., 0]], -1),
        np.stack([-w[..., 1], w[..., 0], z], -1)], -2)


def expm_so3(w: ArrayLike) -> np.ndarray:
    """Rodrigues: rotation matrix of the rotation vector ``w`` (3,)."""
    w = np.asarray(w, dtype=float)
    th = np.linalg.norm(w)
    K = skew(w)
    if th < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th ** 2 * K @ K


def logm_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) of a rotation matrix (inverse of :func:`expm_so3`)."""
    c = np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)
    th = np.arccos(c)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-7:
        return 0.5 * v
    if np.pi - th < 1e-4:
        # near pi: axis from the symmetric part
        M = (R + np.eye(3)) / 2
        ax = np.sqrt(np.clip(np.diag(M), 0, None))
        i = int(np.argmax(ax))
        ax = M[:, i] / max(np.sqrt(M[i, i]), 1e-12)
        if ax @ v < 0:
            ax = -ax
        return th * ax / np.linalg.norm(ax)
    return th / (2 * np.sin(th)) * v


def so3_left_jacobian(w: ArrayLike) -> np.ndarray:
    """Left Jacobian J_l(w) (3, 3): the world angular velocity of ``expm([w]) R0`` is
    ``J_l(w) @ dw``."""
    w = np.asarray(w, dtype=float)
    th = np.linalg.norm(w)
    K = skew(w)
    if th < 1e-6:
        return np.eye(3) + 0.5 * K + K @ K / 6.0
    return (np.eye(3) + (1 - np.cos(th)) / th ** 2 * K
            + (th - np.sin(th)) / th ** 3 * K @ K)


def frame_from_zx(z: ArrayLike, x: ArrayLike) -> np.ndarray:
    """Rotation whose columns are (x', y', z) with z given and x' = x made orthogonal."""
    z = np.asarray(z, float)
    z = z / np.linalg.norm(z)
    x = np.asarray(x, float)
    x = x - (x @ z) * z
    x = x / np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


# ----------------------------------------------------------------------------- proportions

def generic_lengths(height: float = 1.75) -> dict[str, float]:
    """Generic adult proportions (metres) scaled to ``height`` (standing, floor to head top).

    Keys: see :func:`rest_joint_positions`.  Ratios from standard anthropometric tables
    (Winter / Drillis-Contini) rounded; they are only a starting point for the fit.  The
    arm follows Winter's table (upper arm 0.186 H, forearm 0.146 H, hand 0.108 H: shoulder
    at 0.818 H, elbow 0.630 H, wrist 0.485 H).  The skull base is at 0.9 H and the head
    0.1 H long, so the standing height (core.body.stature) is ``height`` (the head was
    0.19 m once, and the model stood taller than asked: docs/benchmarks.md, 2026-12-17).
    """
    s = height / 1.75
    L = dict(
        hip_width=0.18, thigh=0.43, shin=0.43, ankle_height=0.075, foot=0.17, foot_drop=0.06,
        abdomen_offset=0.10, abdomen=0.15, thorax=0.30, neck=0.09, head=0.175,
        shoulder_width=0.36, clavicle_drop=0.05, clavicle_inset=0.02,
        upper_arm=0.325, forearm=0.255, hand=0.19,
    )
    return {k: v * s for k, v in L.items()}


def rest_joint_positions(L: Mapping[str, float]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Rest-pose positions (pelvis origin at 0) of every segment origin and end site.

    Returns ``(origins (N_SEG, 3), ends dict name -> (3,))`` in the pelvis frame, which
    in the rest pose is the world frame (x actor's right, y forward, z up).
    """
    P = {}
    hw, sw = L["hip_width"] / 2, L["shoulder_width"] / 2
    P["pelvis"] = np.zeros(3)
    P["abdomen"] = np.array([0, 0, L["abdomen_offset"]])
    P["thorax"] = P["abdomen"] + [0, 0, L["abdomen"]]
    P["neck"] = P["thorax"] + [0, 0, L["thorax"]]
    P["head"] = P["neck"] + [0, 0, L["neck"]]
    ends = {"skull_tip": P["head"] + [0, 0, L["head"]]}
    for side, sx in (("l", -1.0), ("r", 1.0)):
        sh_z = P["neck"][2] - L["clavicle_drop"]
        P[f"{side}_clavicle"] = np.array([sx * L["clavicle_inset"], 0, sh_z])
        P[f"{side}_upper_arm"] = np.array([sx * sw, 0, sh_z])
        P[f"{side}_upper_arm_twist"] = P[f"{side}_upper_arm"].copy()
        P[f"{side}_forearm"] = P[f"{side}_upper_arm"] + [0, 0, -L["upper_arm"]]
        P[f"{side}_hand"] = P[f"{side}_forearm"] + [0, 0, -L["forearm"]]
        ends[f"{side}_hand_tip"] = P[f"{side}_hand"] + [0, 0, -L["hand"]]
        P[f"{side}_thigh"] = np.array([sx * hw, 0, 0])
        P[f"{side}_thigh_twist"] = P[f"{side}_thigh"].copy()
        P[f"{side}_shin"] = P[f"{side}_thigh"] + [0, 0, -L["thigh"]]
        P[f"{side}_foot"] = P[f"{side}_shin"] + [0, 0, -L["shin"]]
        ends[f"{side}_toetip"] = P[f"{side}_foot"] + [0, L["foot"], -L["foot_drop"]]
    return np.array([P[n] for n in SEGMENT_NAMES], dtype=float), ends


def rest_orientations(origins: np.ndarray, ends: Mapping[str, np.ndarray]) -> np.ndarray:
    """World orientation (N_SEG, 3, 3) of every segment frame in the rest pose."""
    W = np.zeros((N_SEG, 3, 3))
    up, down, right = np.array([0, 0, 1.0]), np.array([0, 0, -1.0]), np.array([1.0, 0, 0])
    for i, n in enumerate(SEGMENT_NAMES):
        if n in ("pelvis", "abdomen", "thorax", "neck", "head"):
            W[i] = frame_from_zx(up, right)
        elif n.endswith("clavicle"):
            sx = -1.0 if n.startswith("l_") else 1.0
            W[i] = frame_from_zx([sx, 0, 0], up)
        elif n.endswith("foot"):
            side = n[0]
            W[i] = frame_from_zx(ends[f"{side}_toetip"] - origins[i], right)
        else:
            W[i] = frame_from_zx(down, right)
    return W


# ----------------------------------------------------------------------------- skeleton

@dataclass
class Skeleton:
    """Chain geometry: fixed offsets and rest rotations of every segment.

    Attributes
    ----------
    lengths : dict of the proportions used (metres), see :func:`generic_lengths`
    offsets : (N_SEG, 3) origin of each segment in its parent's frame (root: 0)
    R0 : (N_SEG, 3, 3) rest rotation parent frame -> segment frame (root: identity)
    seg_length : (N_SEG,) extent of each segment along its own z (to the child joint or end site)
    rest_origins : (N_SEG, 3) rest-pose origins relative to the pelvis
    rest_W : (N_SEG, 3, 3) rest-pose world orientations
    end_offsets : dict segment index -> (3,) end site in that segment's frame
    """
    lengths: dict[str, float]
    offsets: np.ndarray = field(repr=False)
    R0: np.ndarray = field(repr=False)
    seg_length: np.ndarray = field(repr=False)
    rest_origins: np.ndarray = field(repr=False)
    rest_W: np.ndarray = field(repr=False)
    end_offsets: dict[int, np.ndarray] = field(repr=False)

    @classmethod
    def from_lengths(cls, lengths: Mapping[str, float]) -> Skeleton:
        L = dict(generic_lengths())
        L.update(lengths)
        origins, ends = rest_joint_positions(L)
        W = rest_orientations(origins, ends)
        offsets = np.zeros((N_SEG, 3))
        R0 = np.tile(np.eye(3), (N_SEG, 1, 1))
        for i in range(N_SEG):
            p = PARENTS[i]
            if p < 0:
                R0[i] = W[i]
                continue
            offsets[i] = W[p].T @ (origins[i] - origins[p])
            R0[i] = W[p].T @ W[i]
        seg_len = np.zeros(N_SEG)
        children = {i: [c for c in range(N_SEG) if PARENTS[c] == i] for i in range(N_SEG)}
        end_offsets = {}
        for i, n in enumerate(SEGMENT_NAMES):
            if n in END_SITES:
                e = W[i].T @ (ends[END_SITES[n]] - origins[i])
                end_offsets[i] = e
                seg_len[i] = e[2]
            else:
                # along-z extent to the child on the axis (first child with a lateral offset ~0)
                zs = [W[i].T @ (origins[c] - origins[i]) for c in children[i]]
                axial = [z[2] for z in zs if np.hypot(z[0], z[1]) < 1e-6 and z[2] > 1e-6]
                seg_len[i] = max(axial) if axial else 0.0
        return cls(L, offsets, R0, seg_len, origins, W, end_offsets)

    @classmethod
    def generic(cls, height: float = 1.75) -> Skeleton:
        return cls.from_lengths(generic_lengths(height))


@dataclass
class Pose:
    """An absolute body pose.

    root_R (3, 3) pelvis orientation in world (rest = identity: facing +y), root_t (3,)
    pelvis origin (sacroiliac) in world, angles (38,) joint angles in radians, order
    :data:`ANGLE_DOFS`.
    """
    root_R: np.ndarray
    root_t: np.ndarray
    angles: np.ndarray

    @classmethod
    def rest(cls, root_t: ArrayLike = (0, 0, 0.93), yaw: float = 0.0) -> Pose:
        return cls(rot_axis(2, yaw), np.asarray(root_t, float), np.zeros(N_ANGLES))

    def copy(self) -> Pose:
        return Pose(self.root_R.copy(), self.root_t.copy(), self.angles.copy())

    def apply(self, x: np.ndarray) -> Pose:
        """Pose for the relative parameter vector ``x`` (44,) (see module docstring)."""
        return Pose(expm_so3(x[3:6]) @ self.root_R, self.root_t + x[:3], self.angles + x[6:])

    def as_vector(self) -> np.ndarray:
        """(44,) absolute vector [t, rotvec(R), angles] for storage and prediction."""
        return np.concatenate([self.root_t, logm_so3(self.root_R), self.angles])

    @classmethod
    def from_vector(cls, v: ArrayLike) -> Pose:
        v = np.asarray(v, float)
        return cls(expm_so3(v[3:6]), v[:3].copy(), v[6:].copy())


@dataclass
class Kinematics:
    """Result of forward kinematics for one pose.

    Attributes
    ----------
    R : (N_SEG, 3, 3) world orientation of every segment frame
    o : (N_SEG, 3) world origin of every segment frame
    axes : (N_DOF, 3) world axis of every DOF (translation DOF: the unit translation)
    points : (N_DOF, 3) a world point on every rotation axis (translation DOF: unused)
    """
    R: np.ndarray
    o: np.ndarray
    axes: np.ndarray
    points: np.ndarray

    def point_jacobian(self, P: ArrayLike, seg: ArrayLike) -> np.ndarray:
        """Derivative of world points rigidly attached to segments.

        P (N, 3) world points, seg (N,) segment index of each -> (N, 3, N_DOF) dP/dx.
        """
        P = np.asarray(P, float)
        mask = ANCESTOR_MASK[np.asarray(seg)]                        # (N, D)
        d = np.cross(self.axes[None, :, :], P[:, None, :] - self.points[None, :, :])  # (N, D, 3)
        d[:, :3, :] = np.eye(3)[None]
        d *= mask[:, :, None]
        return d.transpose(0, 2, 1)

    def segment_twists(self, seg: ArrayLike) -> np.ndarray:
        """Spatial twists (omega; v) of segments: seg (N,) -> (N, 6, N_DOF).

        The velocity of a world point p moving with the segment is omega x p + v.
        """
        seg = np.asarray(seg)
        mask = ANCESTOR_MASK[seg][:, None, :]
        om = self.axes.T.copy()                         # (3, D)
        v = np.cross(self.points, self.axes).T          # p x w = -w x p  -> (3, D)
        om[:, :3] = 0.0
        v[:, :3] = np.eye(3)
        T = np.concatenate([om, v], axis=0)[None]       # (1, 6, D)
        return T * mask


def forward_kinematics(skel: Skeleton, pose: Pose, x: np.ndarray | None = None) -> Kinematics:
    """Forward kinematics of ``pose`` (optionally displaced by the relative vector ``x``).

    Returns a :class:`Kinematics`.  The rotation axes are those of ``d/dx`` at ``x``:
    root rotation columns use the left Jacobian of the exponential map, so
    ``Kinematics.point_jacobian`` is the exact derivative with respect to ``x``.
    """
    if x is None:
        x = np.zeros(N_DOF)
    w = x[3:6]
    Rroot = expm_so3(w) @ pose.root_R
    troot = pose.root_t + x[:3]
    ang = pose.angles + x[6:]
    R = np.empty((N_SEG, 3, 3))
    o = np.empty((N_SEG, 3))
    axes = np.zeros((N_DOF, 3))
    points = np.zeros((N_DOF, 3))
    axes[:3] = np.eye(3)
    axes[3:6] = so3_left_jacobian(w).T      # column j of J_l is the world axis of w_j
    points[3:6] = troot
    R[0] = Rroot
    o[0] = troot
    k = N_ROOT
    for i in range(1, N_SEG):
        p = PARENTS[i]
        Ri = R[p] @ skel.R0[i]
        o[i] = o[p] + R[p] @ skel.offsets[i]
        for ax in SEGMENTS[i][2]:
            a = "xyz".index(ax)
            axes[k] = Ri[:, a]
            points[k] = o[i]
            Ri = Ri @ rot_axis(a, ang[k - N_ROOT])
            k += 1
        R[i] = Ri
    return Kinematics(R, o, axes, points)


def joint_positions(skel: Skeleton, kin: Kinematics, names: Iterable[str]) -> np.ndarray:
    """World positions (len(names), 3) of H-Anim joints (segment origins)."""
    return np.array([kin.o[JOINT_SEGMENT[n]] for n in names])


def end_positions(skel: Skeleton, kin: Kinematics) -> dict[str, np.ndarray]:
    """World positions of the end sites: dict END_SITES name -> (3,)."""
    return {END_SITES[SEGMENT_NAMES[i]]: kin.o[i] + kin.R[i] @ e for i, e in skel.end_offsets.items()}
