"""BVH motion files (Biovision hierarchy): writer, reader, forward kinematics, H-Anim conversion.

Generic over any skeleton (a tree of named joints).  numpy / scipy only.

Conventions
-----------
* Column vectors.  A joint's local rotation ``R_l`` (3, 3) maps the joint's frame to its parent's;
  world rotation ``G_l = G_parent @ R_l``; world position ``p_l = p_parent + G_parent @ OFFSET_l``.
* Rotation channels written in the order ``o0 o1 o2`` mean ``R_l = R_o0(a0) @ R_o1(a1) @ R_o2(a2)``
  (intrinsic, in the order of the channels on the line: the BVH convention, also Blender's importer);
  angles in degrees in the file.  Any order (and any subset of rotation channels) is read.
* Root: when it has position channels they are the root's absolute position in the file's frame and
  the root OFFSET is not added (the convention of Blender's importer, ``location = channels -
  rest_head``).  :func:`hanim_from_world` writes a zero root OFFSET so every reader agrees.  A
  root without position channels sits at its OFFSET.  Position channels on non-root joints replace
  that joint's OFFSET; the reader accepts them only when they are constant over the take (then they
  become the OFFSET).
* Units: metres in memory when writing; the file holds ``metres * scale`` (e.g. ``scale=100`` writes
  centimetres).  :func:`read_bvh` returns file units unless given the same ``scale`` to divide by.
  BVH has no portable place for a unit, so :func:`write_bvh` returns the scale in its summary for
  the caller to record.
* Joints are written depth first (children in the order of their index); the reader returns them
  in the file's order, so compare by name after a round trip of a skeleton not already in that order.
"""
from __future__ import annotations

import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .cleanup import axis_rotation, matrix_to_euler
from .errors import MocapInputError
from .fileio import atomic_write_text

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

POS_CHANNELS = ("Xposition", "Yposition", "Zposition")


def default_channels(parents: Iterable[int], order: str = "XYZ") -> list[tuple[str, ...]]:
    """Channel names per joint: root 3 positions + 3 rotations, others 3 rotations, in ``order``."""
    rot = tuple(f"{c}rotation" for c in order.upper())
    return [POS_CHANNELS + rot if p < 0 else rot for p in parents]


@dataclass
class BvhSkeleton:
    """A BVH hierarchy.

    names : list of J str;  parents : (J,) int, -1 for the root (exactly one root);
    offsets : (J, 3) joint position relative to the parent in the rest pose (all angles zero),
    in the units of the file / caller;  end_sites : dict {joint index: offset (3,)} of the "End Site"
    of leaf joints (relative to that joint);  channels : list of J tuples of channel names
    (e.g. ``("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")``).
    """

    names: list[str]
    parents: np.ndarray
    offsets: np.ndarray
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)
    channels: list[tuple[str, ...]] | None = None

    def __post_init__(self):
        self.names = [str(n) for n in self.names]
        self.parents = np.asarray(self.parents, dtype=int).reshape(-1)
        self.offsets = np.asarray(self.offsets, dtype=float).reshape(-1, 3)
        self.end_sites = {int(k): np.asarray(v, dtype=float).reshape(3) for k, v in (self.end_sites or {}).items()}
        J = len(self.names)
        if len(self.parents) != J or len(self.offsets) != J:
            raise ValueError(f"names ({J}), parents ({len(self.parents)}), offsets ({len(self.offsets)}) differ in length")
        if np.sum(self.parents < 0) != 1:
            raise ValueError(f"a BVH skeleton needs exactly one root, parents = {self.parents.tolist()}")
        if np.any(self.parents >= J):
            raise ValueError(f"parent index out of range, parents = {self.parents.tolist()}")
        if len(set(self.names)) != J:
            raise ValueError("joint names must be unique")
        if any(re.search(r"\s|[{}]", n) or not n for n in self.names):
            raise ValueError(f"joint names must be non-empty without spaces or braces: {self.names}")
        if self.channels is None:
            self.channels = default_channels(self.parents)
        self.channels = [tuple(c) for c in self.channels]
        self.topological_order()  # raises on a cycle

    @property
    def root(self) -> int:
        return int(np.flatnonzero(self.parents < 0)[0])

    def children(self, j: int) -> list[int]:
        return [int(c) for c in np.flatnonzero(self.parents == j)]

    def topological_order(self) -> list[int]:
        """Depth-first order from the root (children by increasing index): list of J indices."""
        order, stack = [], [self.root]
        while stack:
            j = stack.pop()
            order.append(j)
            stack.extend(reversed(self.children(j)))
        if len(order) != len(self.names):
            raise ValueError(f"parents do not form a tree: {self.parents.tolist()}")
        return order


# ---------------------------------------------------------------------------------- kinematics
def forward_kinematics(skel: BvhSkeleton, root_positions: ArrayLike,
                       local_rotations: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """World joint positions and rotations.

    skel : BvhSkeleton; root_positions : (F, 3) (same units as the offsets); local_rotations :
    (F, J, 3, 3).  Returns (positions (F, J, 3), rotations (F, J, 3, 3)) with the conventions of
    the module docstring.
    """
    Rl = np.asarray(local_rotations, float)
    P0 = np.asarray(root_positions, float)
    F, J = Rl.shape[:2]
    if Rl.shape != (F, len(skel.names), 3, 3) or P0.shape != (F, 3):
        raise ValueError(f"expected root_positions (F,3), local_rotations (F,{len(skel.names)},3,3); "
                         f"got {P0.shape}, {Rl.shape}")
    G = np.empty_like(Rl)
    X = np.empty((F, J, 3))
    for j in skel.topological_order():
        p = skel.parents[j]
        if p < 0:
            G[:, j] = Rl[:, j]
            X[:, j] = P0
        else:
            G[:, j] = G[:, p] @ Rl[:, j]
            X[:, j] = X[:, p] + G[:, p] @ skel.offsets[j]
    return X, G


def end_site_positions(skel: BvhSkeleton, world_positions: np.ndarray,
                       world_rotations: np.ndarray) -> dict[int, np.ndarray]:
    """World positions of the end sites: dict {joint index: (F, 3)}."""
    return {j: world_positions[:, j] + world_rotations[:, j] @ o for j, o in skel.end_sites.items()}


def hanim_from_world(names: Sequence[str], parents: ArrayLike, world_positions: ArrayLike,
                     world_rotations: ArrayLike, rest_frame_positions: ArrayLike,
                     rest_frame_rotations: ArrayLike, end_sites: Mapping[int, ArrayLike] | None = None,
                     ) -> tuple[BvhSkeleton, np.ndarray, np.ndarray]:
    """Convert a kinematic chain's own world frames to an H-Anim style BVH (docs/method.md §12).

    names : J str; parents : (J,) int (-1 root); world_positions (F, J, 3) metres and
    world_rotations (F, J, 3, 3) of the chain's own joint frames at each frame; rest_frame_positions
    (J, 3) and rest_frame_rotations (J, 3, 3): the same in the rest configuration; end_sites :
    optional dict {leaf joint index: rest world position (3,)} (head top, hand / toe tips).

    In the BVH rest pose (all angles zero) every joint frame is a pure translation of the world
    frame: ``OFFSET_l = X_l(rest) - X_parent(rest)`` (root OFFSET zero, see module docstring);
    the BVH world rotation is ``B_l(t) = W_l(t) W_l(rest)^T``; the local rotation is
    ``B_parent(t)^T B_l(t)``; root position = its world position.  When each child joint is fixed in
    its parent's frame (a kinematic chain), FK of the result reproduces ``world_positions`` exactly,
    and an end site fixed in its joint's frame is reproduced too.
    Returns (BvhSkeleton, root_positions (F, 3), local_rotations (F, J, 3, 3)).
    """
    X = np.asarray(world_positions, float)
    W = np.asarray(world_rotations, float)
    X0 = np.asarray(rest_frame_positions, float)
    W0 = np.asarray(rest_frame_rotations, float)
    parents = np.asarray(parents, int)
    F, J = X.shape[:2]
    if W.shape != (F, J, 3, 3) or X0.shape != (J, 3) or W0.shape != (J, 3, 3) or len(parents) != J:
        raise ValueError(f"shapes: positions {X.shape}, rotations {W.shape}, rest {X0.shape} {W0.shape}, "
                         f"parents {parents.shape}")
    offsets = np.zeros((J, 3))
    for j in range(J):
        if parents[j] >= 0:
            offsets[j] = X0[j] - X0[parents[j]]
    ends = {}
    for j, pos in (end_sites or {}).items():
        j = int(j)
        if np.any(parents == j):
            raise ValueError(f"end site on joint {names[j]!r} which has children (BVH end sites are on leaves)")
        ends[j] = np.asarray(pos, float).reshape(3) - X0[j]
    skel = BvhSkeleton(list(names), parents, offsets, ends)
    B = W @ np.swapaxes(W0, -1, -2)[None]  # (F, J, 3, 3)
    L = np.empty_like(B)
    for j in range(J):
        p = parents[j]
        L[:, j] = B[:, j] if p < 0 else np.swapaxes(B[:, p], -1, -2) @ B[:, j]
    return skel, X[:, skel.root].copy(), L


# -------------------------------------------------------------------------------------- writing
def write_bvh(path: str | os.PathLike, skel: BvhSkeleton, root_positions: ArrayLike, local_rotations: ArrayLike,
              fps: float, order: str | None = "XYZ", scale: float = 1.0, precision: int = 6) -> dict[str, Any]:
    """Write a BVH file atomically.

    path : output file; skel : BvhSkeleton (offsets in metres, or whatever unit ``scale`` converts
    from); root_positions (F, 3); local_rotations (F, J, 3, 3); fps : frames per second.
    order : rotation channel order for every joint (``"XYZ"`` writes "Xrotation Yrotation Zrotation",
    R = Rx Ry Rz), or None to keep each joint's order from ``skel.channels``.  The root gets
    "Xposition Yposition Zposition" + rotations, the others rotations only.  Angles are in degrees
    with Euler continuity per joint (each frame takes the equivalent triplet closest to the previous
    frame's, 2 pi shifts and the (a+pi, pi-b, c+pi) branch; see cleanup.matrix_to_euler).
    scale multiplies positions and offsets (100 writes centimetres).  precision: decimals of the
    angles in degrees; lengths get the same resolution in centimetres (6 decimals at scale 100, 8 at 1).
    Returns a summary dict {path, frames, joints, fps, scale, order}.
    """
    Rl = np.asarray(local_rotations, float)
    P0 = np.asarray(root_positions, float)
    J = len(skel.names)
    if Rl.ndim != 4 or Rl.shape[1:] != (J, 3, 3) or P0.shape != (Rl.shape[0], 3):
        raise ValueError(f"expected root_positions (F,3), local_rotations (F,{J},3,3); got {P0.shape}, {Rl.shape}")
    if not (np.all(np.isfinite(Rl)) and np.all(np.isfinite(P0))):
        bad = np.flatnonzero(~(np.isfinite(Rl).reshape(len(Rl), -1).all(1) & np.isfinite(P0).all(1)))
        raise MocapInputError(f"BVH {path}: non-finite pose at frame(s) {bad[:10].tolist()} (BVH cannot hold gaps)")
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    F = len(Rl)
    dfs = skel.topological_order()
    orders = {}
    for j in range(J):
        if order is not None:
            orders[j] = order.upper()
        else:
            rot = "".join(c[0].upper() for c in skel.channels[j] if c.lower().endswith("rotation"))
            orders[j] = rot if len(rot) == 3 else "XYZ"
    # angles: ``precision`` decimals of a degree; lengths: the same resolution in centimetres
    pos_decimals = precision + max(0, int(round(2 - np.log10(scale)))) if scale > 0 else precision

    def num(v, dec=precision):
        s = f"{v:.{dec}f}"
        return "0." + "0" * dec if s.lstrip("-").strip("0.") == "" else s

    def nump(v):
        return num(v, pos_decimals)

    lines = ["HIERARCHY"]

    def emit(j, depth):
        ind = "\t" * depth
        kw = "ROOT" if skel.parents[j] < 0 else "JOINT"
        off = skel.offsets[j] * scale
        lines.append(f"{ind}{kw} {skel.names[j]}")
        lines.append(ind + "{")
        lines.append(f"{ind}\tOFFSET " + " ".join(nump(v) for v in off))
        ch = (POS_CHANNELS if skel.parents[j] < 0 else ()) + tuple(f"{c}rotation" for c in orders[j])
        lines.append(f"{ind}\tCHANNELS {len(ch)} " + " ".join(ch))
        kids = skel.children(j)
        for c in kids:
            emit(c, depth + 1)
        if j in skel.end_sites:
            lines.append(f"{ind}\tEnd Site")
            lines.append(f"{ind}\t" + "{")
            lines.append(f"{ind}\t\tOFFSET " + " ".join(nump(v) for v in skel.end_sites[j] * scale))
            lines.append(f"{ind}\t" + "}")
        lines.append(ind + "}")

    emit(skel.root, 0)
    cols = []
    for j in dfs:
        if skel.parents[j] < 0:
            cols.append(P0 * scale)
        cols.append(np.degrees(matrix_to_euler(Rl[:, j], orders[j], continuous=True)))
    M = np.concatenate(cols, axis=1)
    lines += ["MOTION", f"Frames: {F}", f"Frame Time: {1.0 / fps:.8f}"]
    is_pos = np.zeros(M.shape[1], bool)
    is_pos[:3] = True  # the root comes first (depth-first order): its 3 position columns
    lines += [" ".join(nump(v) if p else num(v) for v, p in zip(row, is_pos)) for row in M]
    atomic_write_text(path, "\n".join(lines) + "\n")
    return {"path": os.fspath(path), "frames": F, "joints": J, "fps": float(fps), "scale": float(scale),
            "order": order}


# -------------------------------------------------------------------------------------- reading
def read_bvh(path: str | os.PathLike, scale: float = 1.0) -> tuple[BvhSkeleton, np.ndarray, np.ndarray, float]:
    """Read a BVH file.

    Any rotation channel order / subset per joint; root position channels in any order.
    scale : positions and offsets are divided by it (1.0 = file units; 100 reads a centimetre file
    written with ``scale=100`` back in metres).
    Returns (BvhSkeleton (channels as in the file), root_positions (F, 3), local_rotations
    (F, J, 3, 3), fps).  Raises MocapInputError naming the file (and line / frame) on bad input.
    """
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            text = f.read()
    except OSError as e:
        raise MocapInputError(f"BVH {path}: cannot read ({e})") from e
    head, _, motion = _split_motion(path, text)
    toks = head.split()
    if not toks or toks[0] != "HIERARCHY":
        raise MocapInputError(f"BVH {path}: does not start with HIERARCHY")
    names, parents, offsets, channels, ends = [], [], [], [], {}
    i = 1
    stack = []

    def need(n):
        if i + n > len(toks):
            raise MocapInputError(f"BVH {path}: hierarchy ends unexpectedly")

    def floats(a, n):
        try:
            return [float(v) for v in toks[a:a + n]]
        except ValueError as e:
            raise MocapInputError(f"BVH {path}: bad number in hierarchy near {toks[a:a + n]}") from e

    pending_end = False
    while i < len(toks):
        t = toks[i]
        if t in ("ROOT", "JOINT"):
            need(2)
            if t == "ROOT" and names:
                raise MocapInputError(f"BVH {path}: several ROOT hierarchies are not supported")
            names.append(toks[i + 1])
            parents.append(stack[-1] if stack else -1)
            offsets.append(np.zeros(3))
            channels.append(())
            i += 2
        elif t == "End":
            need(2)
            if toks[i + 1] != "Site":
                raise MocapInputError(f"BVH {path}: 'End' not followed by 'Site'")
            pending_end = True
            i += 2
        elif t == "{":
            if pending_end:
                stack.append(("end", stack[-1] if stack else None))
                pending_end = False
            else:
                if not names:
                    raise MocapInputError(f"BVH {path}: '{{' before any joint")
                stack.append(len(names) - 1)
            i += 1
        elif t == "}":
            if not stack:
                raise MocapInputError(f"BVH {path}: unbalanced '}}'")
            stack.pop()
            i += 1
        elif t == "OFFSET":
            need(4)
            o = np.array(floats(i + 1, 3))
            if stack and isinstance(stack[-1], tuple):
                ends[stack[-1][1]] = o
            elif stack:
                offsets[stack[-1]] = o
            i += 4
        elif t == "CHANNELS":
            need(2)
            try:
                n = int(toks[i + 1])
            except ValueError as e:
                raise MocapInputError(f"BVH {path}: bad CHANNELS count {toks[i + 1]!r}") from e
            need(2 + n)
            ch = tuple(toks[i + 2:i + 2 + n])
            for c in ch:
                if c.lower() not in {a.lower() for a in POS_CHANNELS + ("Xrotation", "Yrotation", "Zrotation")}:
                    raise MocapInputError(f"BVH {path}: unknown channel {c!r} on joint {names[stack[-1]]!r}")
            channels[stack[-1]] = tuple(c[0].upper() + c[1:].lower() for c in ch)
            i += 2 + n
        else:
            raise MocapInputError(f"BVH {path}: unexpected token {t!r} in hierarchy")
    if stack or not names:
        raise MocapInputError(f"BVH {path}: unbalanced braces or no joints in hierarchy")

    # motion section
    mlines = [ln for ln in motion.splitlines()]
    k = 0
    while k < len(mlines) and not mlines[k].strip():
        k += 1
    m = re.match(r"\s*Frames:\s*(\d+)", mlines[k] if k < len(mlines) else "")
    if not m:
        raise MocapInputError(f"BVH {path}: missing 'Frames:' after MOTION")
    F = int(m.group(1))
    m2 = re.match(r"\s*Frame\s+Time:\s*([-+0-9.eE]+)", mlines[k + 1] if k + 1 < len(mlines) else "")
    if not m2 or not float(m2.group(1)) > 0:
        raise MocapInputError(f"BVH {path}: missing or bad 'Frame Time:'")
    fps = 1.0 / float(m2.group(1))
    rows = [ln for ln in mlines[k + 2:] if ln.strip()]
    nch = sum(len(c) for c in channels)
    if len(rows) < F:
        raise MocapInputError(f"BVH {path}: header says {F} frames, file has {len(rows)} data lines")
    data = np.empty((F, nch))
    for f in range(F):
        try:
            vals = [float(v) for v in rows[f].split()]
        except ValueError as e:
            raise MocapInputError(f"BVH {path}: bad number in frame {f}") from e
        if len(vals) != nch:
            raise MocapInputError(f"BVH {path}: frame {f} has {len(vals)} values, expected {nch}")
        data[f] = vals

    J = len(names)
    par = np.array(parents, int)
    offsets = np.array(offsets, float) / scale
    ends = {j: o / scale for j, o in ends.items()}
    skel = BvhSkeleton(names, par, offsets, ends, channels)
    R = np.tile(np.eye(3), (F, J, 1, 1))
    root_pos = np.tile(offsets[skel.root], (F, 1))
    col = 0
    for j in skel.topological_order():
        ch = channels[j]
        block = data[:, col:col + len(ch)]
        col += len(ch)
        pos_idx = [n for n, c in enumerate(ch) if c.endswith("position")]
        if pos_idx:
            pos = np.tile(offsets[j], (F, 1)) if par[j] >= 0 else root_pos.copy()
            for n in pos_idx:
                pos[:, "XYZ".index(ch[n][0])] = block[:, n] / scale
            if par[j] < 0:
                root_pos = pos
            else:
                if np.ptp(pos, axis=0).max() > 1e-6 * max(1.0, np.abs(pos).max()):
                    raise MocapInputError(f"BVH {path}: joint {names[j]!r} has animated position channels "
                                          "(only the root may translate)")
                skel.offsets[j] = pos[0]
        Rj = np.tile(np.eye(3), (F, 1, 1))
        for n, c in enumerate(ch):
            if c.endswith("rotation"):
                Rj = Rj @ axis_rotation(c[0], np.radians(block[:, n]))
        R[:, j] = Rj
    return skel, root_pos, R, fps


def _split_motion(path, text):
    m = re.search(r"^\s*MOTION\s*$", text, flags=re.M)
    if not m:
        raise MocapInputError(f"BVH {path}: no MOTION section")
    return text[:m.start()], "MOTION", text[m.end():]
