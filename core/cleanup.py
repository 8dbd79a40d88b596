"""Keyframe cleanup maths on per-frame arrays (numpy / scipy only, generic over any skeleton).

Conventions
-----------
* Arrays are ``(F, ...)``: frame axis first.  Angles in radians unless a name says ``_deg``.
* Euler ``order`` is a string of three axis letters, e.g. ``"XYZ"``: the rotation is
  ``R = R_X(a) @ R_Y(b) @ R_Z(c)`` (intrinsic rotations applied in the order written, the BVH
  convention: the channel order on a BVH line is this order).  Tait-Bryan orders (three different
  axes) and proper Euler orders (``"ZXZ"`` ...) are accepted.
* Equivalent Euler triplets: every ``(a + 2 pi i, b + 2 pi j, c + 2 pi k)`` and the other branch
  ``(a + pi, pi - b, c + pi)`` for Tait-Bryan orders (``(a + pi, -b, c + pi)`` for proper Euler orders).
* Column vectors: a world rotation maps local to world coordinates, ``x_world = R @ x_local``.
* NaN marks a missing value everywhere; functions keep NaN frames NaN.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
from scipy import signal
from scipy.spatial.transform import Rotation, Slerp

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

TWO_PI = 2.0 * np.pi
_AXES = {"X": 0, "Y": 1, "Z": 2}


# ----------------------------------------------------------------------------------- Euler angles
def _check_order(order):
    order = str(order).upper()
    if len(order) != 3 or any(c not in _AXES for c in order) or order[0] == order[1] or order[1] == order[2]:
        raise ValueError(f"bad Euler order {order!r}: three axis letters from XYZ, no axis twice in a row")
    return order


def axis_rotation(axis: str, angle: ArrayLike) -> np.ndarray:
    """Rotation matrices about a coordinate axis.

    axis : "X", "Y" or "Z";  angle : array (...,) radians  ->  (..., 3, 3)
    """
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    i = _AXES[axis.upper()]
    j, k = (i + 1) % 3, (i + 2) % 3
    R[..., i, i] = 1.0
    R[..., j, j] = c
    R[..., k, k] = c
    R[..., j, k] = -s
    R[..., k, j] = s
    return R


def euler_to_matrix(angles: ArrayLike, order: str = "XYZ") -> np.ndarray:
    """Euler angles (..., 3) radians -> rotation matrices (..., 3, 3), ``R = R_o0(a) R_o1(b) R_o2(c)``."""
    order = _check_order(order)
    A = np.asarray(angles, dtype=float)
    return axis_rotation(order[0], A[..., 0]) @ axis_rotation(order[1], A[..., 1]) @ axis_rotation(order[2], A[..., 2])


def _alternate(order, e):
    """The other Euler branch for the same rotation (``e`` (..., 3))."""
    e = np.asarray(e, dtype=float)
    alt = np.empty_like(e)
    alt[..., 0] = e[..., 0] + np.pi
    alt[..., 1] = (np.pi - e[..., 1]) if order[0] != order[2] else -e[..., 1]
    alt[..., 2] = e[..., 2] + np.pi
    return alt


def _wrap_near(x, ref):
    """x + 2 pi k closest to ref (elementwise)."""
    return x - TWO_PI * np.round((x - ref) / TWO_PI)


def _closest_equivalent(e, prev, order):
    """Of all Euler triplets equivalent to ``e`` (3,), the one closest (L2) to ``prev`` (3,)."""
    best, best_d = None, np.inf
    for cand in (e, _alternate(order, e)):
        c = _wrap_near(cand, prev)
        d = float(np.sum((c - prev) ** 2))
        if d < best_d:
            best, best_d = c, d
    return best


def unwrap_euler(angles: ArrayLike, order: str = "XYZ") -> np.ndarray:
    """Remove 2 pi jumps and 180-degree branch flips from an Euler angle sequence.

    angles : (F, 3) radians, Euler ``order``.  Per frame the equivalent triplet (any 2 pi shift of
    each angle, on either branch ``(a+pi, pi-b, c+pi)``) closest to the previous frame's result is
    chosen; the first valid frame is kept as given.  Every output frame is the same rotation as
    the input frame.  NaN frames stay NaN and do not break the continuity.  Returns (F, 3).
    """
    order = _check_order(order)
    A = np.array(angles, dtype=float)
    if A.ndim != 2 or A.shape[1] != 3:
        raise ValueError(f"angles must be (F, 3), got {A.shape}")
    prev = None
    for f in range(len(A)):
        if not np.all(np.isfinite(A[f])):
            A[f] = np.nan
            continue
        if prev is not None:
            A[f] = _closest_equivalent(A[f], prev, order)
        prev = A[f]
    return A


def matrix_to_euler(R: ArrayLike, order: str = "XYZ", continuous: bool = True,
                    gimbal_eps: float = 1e-6) -> np.ndarray:
    """Rotation matrices (F, 3, 3) -> Euler angles (F, 3) radians with ``R = R_o0(a) R_o1(b) R_o2(c)``.

    continuous=True: each frame takes the equivalent triplet closest to the previous frame (as
    :func:`unwrap_euler`); near gimbal lock (middle angle within ``gimbal_eps`` of the singular
    value) the first angle is held at the previous frame's value and the third is solved from the
    matrix, so the split between the two coupled angles does not jump.
    """
    order = _check_order(order)
    R = np.asarray(R, dtype=float)
    if R.ndim == 2:
        return matrix_to_euler(R[None], order, continuous, gimbal_eps)[0]
    F = len(R)
    out = np.full((F, 3), np.nan)
    ok = np.all(np.isfinite(R.reshape(F, 9)), axis=1)
    if not ok.any():
        return out
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy's "Gimbal lock detected": handled below
        e = Rotation.from_matrix(R[ok]).as_euler(order, degrees=False)
    out[ok] = e
    if not continuous:
        return out
    tait = order[0] != order[2]
    prev = None
    for f in np.flatnonzero(ok):
        cur = out[f]
        b = cur[1]
        locked = (abs(np.cos(b)) < gimbal_eps) if tait else (abs(np.sin(b)) < gimbal_eps)
        if prev is not None:
            if locked:
                a = prev[0]
                M = axis_rotation(order[1], b).T @ axis_rotation(order[0], a).T @ R[f]
                i = _AXES[order[2]]
                j, k = (i + 1) % 3, (i + 2) % 3
                c = np.arctan2(M[k, j], M[j, j])
                cur = np.array([a, b, c])
                cur[1:] = _wrap_near(cur[1:], prev[1:])
            else:
                cur = _closest_equivalent(cur, prev, order)
        out[f] = cur
        prev = cur
    return out


# ------------------------------------------------------------------------------------ flip repair
def _runs(mask):
    """Start/stop (exclusive) index pairs of True runs in a bool (F,) array."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def repair_flips(angles: ArrayLike, limits: ArrayLike | None = None, jump: float = np.pi / 2, max_run: int = 3,
                 period: float = TWO_PI, match_tol: float = np.pi / 8) -> tuple[np.ndarray, np.ndarray]:
    """Detect and fix isolated angle flips in per-frame angle channels.

    angles : (F, k) radians (or (F,)).  Runs 1..``max_run`` frames long that jump away by more
    than ``jump`` from the previous valid frame and jump back again (the frames around the run agree
    within ``jump``) are spikes.  Each spiked frame is replaced by whichever of these candidates is
    closest to the straight line between the frames bracketing the run, if within ``match_tol`` of
    it: the value shifted by a multiple of ``period`` (2 pi wraps), shifted by pi (half-turn flips),
    the opposite value (sign flip of the representation); if none fits, by the line itself.
    limits : optional (k, 2) [lo, hi] radians: values out of the limits for which a shift by a
    multiple of ``period`` lands inside are shifted; values still out of limits are counted as spikes
    when isolated (same run rule) and repaired the same way.
    Channels are independent; NaN frames are left NaN and skipped.
    Returns (fixed (F, k) same shape as input, repaired bool (F, k)).
    """
    X = np.array(angles, dtype=float)
    one_d = X.ndim == 1
    if one_d:
        X = X[:, None]
    if X.ndim != 2:
        raise ValueError(f"angles must be (F,) or (F, k), got {np.shape(angles)}")
    F, K = X.shape
    repaired = np.zeros((F, K), bool)
    lim = None if limits is None else np.asarray(limits, float).reshape(K, 2)
    for k in range(K):
        valid = np.flatnonzero(np.isfinite(X[:, k]))
        if len(valid) < 3:
            continue
        v = X[valid, k].copy()
        out_of_lim = np.zeros(len(v), bool)
        if lim is not None:
            lo, hi = lim[k]
            for i in range(len(v)):
                if not lo <= v[i] <= hi:
                    c = v[i] + period * np.arange(-3, 4)
                    inside = c[(c >= lo) & (c <= hi)]
                    if len(inside):
                        v[i] = inside[np.argmin(np.abs(inside - v[i]))]
                        repaired[valid[i], k] = True
                    else:
                        out_of_lim[i] = True
        n = len(v)
        i = 1
        while i < n - 1:
            bad_here = abs(v[i] - v[i - 1]) > jump or out_of_lim[i]
            if not bad_here:
                i += 1
                continue
            fixed = False
            for L in range(1, max_run + 1):
                e = i + L  # first frame after the run
                if e >= n:
                    break
                a_val, b_val = v[i - 1], v[e]
                if abs(b_val - a_val) > jump:
                    continue
                run = v[i:e]
                if not (abs(v[e - 1] - b_val) > jump or out_of_lim[e - 1]):
                    continue
                if out_of_lim[i - 1] or out_of_lim[e]:
                    continue
                # a spike run: replace each frame
                t = np.arange(1, L + 1) / (L + 1)
                line = a_val + (b_val - a_val) * t
                for r in range(L):
                    x, p = run[r], line[r]
                    cands = [_wrap_near(x, p), _wrap_near(x + np.pi, p), -x, _wrap_near(-x, p)]
                    good = [c for c in cands if abs(c - p) <= match_tol]
                    if lim is not None:
                        good = [c for c in good if lim[k, 0] <= c <= lim[k, 1]]
                    v[i + r] = min(good, key=lambda c: abs(c - p)) if good else p
                    repaired[valid[i + r], k] = True
                    out_of_lim[i + r] = False
                fixed = True
                i = e
                break
            if not fixed:
                i += 1
        X[valid, k] = v
    return (X[:, 0], repaired[:, 0]) if one_d else (X, repaired)


def _geodesic(Ra, Rb):
    """Rotation angle (radians) between rotation matrices (..., 3, 3)."""
    c = (np.trace(np.swapaxes(Ra, -1, -2) @ Rb, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))


def continuous_rotations(R: ArrayLike, jump: float = np.pi / 2, max_run: int = 3,
                         symmetry_axis: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Repair rotation flips in a sequence of rotation matrices.

    R : (F, 3, 3).  Two repairs, in this order:

    * ``symmetry_axis`` (3,) in the local frame (e.g. a cone's own axis): the pose is ambiguous by a
      half turn about it, so each frame takes whichever of ``R`` and ``R @ Rot(axis, pi)`` is closer
      to the previous (already chosen) frame.  This removes persistent 180-degree flips.
    * isolated spikes: runs of 1..``max_run`` frames whose rotation is more than ``jump`` radians away
      from the previous valid frame, while the frames bracketing the run agree, are replaced by the
      slerp between the bracketing frames.

    NaN frames stay NaN.  Returns (fixed (F, 3, 3), repaired bool (F,)).
    """
    R = np.array(R, dtype=float)
    F = len(R)
    repaired = np.zeros(F, bool)
    valid = np.flatnonzero(np.all(np.isfinite(R.reshape(F, 9)), axis=1))
    if symmetry_axis is not None and len(valid) > 1:
        u = np.asarray(symmetry_axis, float)
        u = u / np.linalg.norm(u)
        H = 2.0 * np.outer(u, u) - np.eye(3)  # half turn about u
        prev = R[valid[0]]
        for f in valid[1:]:
            alt = R[f] @ H
            if _geodesic(prev, alt) < _geodesic(prev, R[f]):
                R[f] = alt
                repaired[f] = True
            prev = R[f]
    n = len(valid)
    i = 1
    while i < n - 1:
        if _geodesic(R[valid[i - 1]], R[valid[i]]) <= jump:
            i += 1
            continue
        done = False
        for L in range(1, max_run + 1):
            e = i + L
            if e >= n:
                break
            fa, fb = valid[i - 1], valid[e]
            if _geodesic(R[fa], R[fb]) > jump:
                continue
            if _geodesic(R[valid[e - 1]], R[fb]) <= jump:
                continue
            sl = Slerp([fa, fb], Rotation.from_matrix(np.stack([R[fa], R[fb]])))
            frames = valid[i:e]
            R[frames] = sl(frames.astype(float)).as_matrix()
            repaired[frames] = True
            i = e
            done = True
            break
        if not done:
            i += 1
    return R, repaired


def continuous_quaternions(q: ArrayLike) -> np.ndarray:
    """Quaternions (F, 4) (any component order) with signs chosen so consecutive frames have a
    non-negative dot product (q and -q are the same rotation).  NaN frames stay NaN."""
    Q = np.array(q, dtype=float)
    prev = None
    for f in range(len(Q)):
        if not np.all(np.isfinite(Q[f])):
            continue
        if prev is not None and np.dot(Q[f], prev) < 0:
            Q[f] = -Q[f]
        prev = Q[f]
    return Q


# ----------------------------------------------------------------------------------- filtering
def butterworth_zero_phase(x: ArrayLike, fps: float, cutoff_hz: float, order: int = 4) -> np.ndarray:
    """Zero-phase low-pass Butterworth filter along the frame axis.

    x : (F, ...) per-frame values; fps : frames per second; cutoff_hz : cut-off frequency (Hz), must be
    below fps / 2.  ``scipy.signal.butter(order, cutoff, fs=fps, output="sos")`` + ``sosfiltfilt``
    per column (forward-backward: no phase lag, magnitude response squared).  Gaps (NaN) inside a
    column are linearly interpolated, the ends held at the nearest valid value, the column is
    filtered, and NaN is restored where it was.  Short sequences use a shorter pad (``padlen =
    min(default, F_valid_span - 1)``); columns with fewer than 3 valid samples are returned as is.
    Returns an array of the same shape.
    """
    X = np.asarray(x, dtype=float)
    if not 0 < cutoff_hz < fps / 2.0:
        raise ValueError(f"cutoff {cutoff_hz} Hz must be in (0, fps/2 = {fps / 2.0}) Hz")
    if X.shape[0] < 3:
        return X.copy()
    sos = signal.butter(order, cutoff_hz, btype="low", fs=fps, output="sos")
    default_pad = 3 * (2 * len(sos) + 1 - min((sos[:, 2] == 0).sum(), (sos[:, 5] == 0).sum()))
    F = X.shape[0]
    cols = X.reshape(F, -1)
    out = cols.copy()
    t = np.arange(F)
    for j in range(cols.shape[1]):
        c = cols[:, j]
        ok = np.isfinite(c)
        if ok.sum() < 3:
            continue
        filled = np.interp(t, t[ok], c[ok])
        first, last = np.flatnonzero(ok)[[0, -1]]
        seg = filled[first:last + 1]
        pad = min(default_pad, len(seg) - 1)
        y = filled.copy()
        y[first:last + 1] = signal.sosfiltfilt(sos, seg, padlen=pad)
        y[~ok] = np.nan
        out[:, j] = y
    return out.reshape(X.shape)


# ----------------------------------------------------------------------------------- key reduction
def hermite_slopes(t: ArrayLike, y: ArrayLike, clamped: bool = True) -> np.ndarray:
    """Tangent slopes (dy/dt) at keys for the "cubic" interpolation of :func:`reduce_keys`.

    t : (n,) increasing key times; y : (n,) or (n, k) key values.  Inner keys: the mean of the two
    adjacent secant slopes (the direction of Blender's AUTO handles on an F-curve, whose neighbours
    are weighted by 1 / time interval); ``clamped``: zero slope at local extrema (Blender's
    AUTO_CLAMPED, no overshoot there).  End keys: the slope of their only secant.
    To reproduce the curve in Blender exactly, set each key's handles at +-1/3 of the adjacent time
    interval along this slope (handle type FREE/ALIGNED): the Bezier is then this cubic Hermite.
    """
    t = np.asarray(t, float)
    Y = np.asarray(y, float)
    sq = Y.ndim == 1
    if sq:
        Y = Y[:, None]
    n = len(t)
    m = np.zeros_like(Y)
    if n < 2:
        return m[:, 0] if sq else m
    s = np.diff(Y, axis=0) / np.diff(t)[:, None]
    m[0], m[-1] = s[0], s[-1]
    if n > 2:
        m[1:-1] = 0.5 * (s[:-1] + s[1:])
        if clamped:
            ext = (s[:-1] * s[1:]) <= 0
            m[1:-1][ext] = 0.0
    return m[:, 0] if sq else m


def interpolate_keys(t: ArrayLike, x: ArrayLike, keys: ArrayLike, method: str = "linear") -> np.ndarray:
    """Evaluate the key curve at every sample time.

    t : (F,) times; x : (F,) or (F, k) values; keys : sorted indices of kept keys (first and last
    included); method "linear" or "cubic" (Hermite with :func:`hermite_slopes`).  Returns x's shape.
    """
    t = np.asarray(t, float)
    X = np.asarray(x, float)
    sq = X.ndim == 1
    if sq:
        X = X[:, None]
    keys = np.asarray(keys, int)
    tk, yk = t[keys], X[keys]
    seg = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, len(keys) - 2)
    t0, t1 = tk[seg], tk[seg + 1]
    h = (t1 - t0)[:, None]
    u = ((t - t0) / (t1 - t0))[:, None]
    y0, y1 = yk[seg], yk[seg + 1]
    if method == "linear":
        out = y0 + (y1 - y0) * u
    elif method == "cubic":
        m = hermite_slopes(tk, yk)
        m0, m1 = m[seg], m[seg + 1]
        h00 = 2 * u**3 - 3 * u**2 + 1
        h10 = u**3 - 2 * u**2 + u
        h01 = -2 * u**3 + 3 * u**2
        h11 = u**3 - u**2
        out = h00 * y0 + h10 * h * m0 + h01 * y1 + h11 * h * m1
    else:
        raise ValueError(f"method must be 'linear' or 'cubic', got {method!r}")
    return out[:, 0] if sq else out


def reduce_keys(t: ArrayLike, x: ArrayLike, tol: ArrayLike, method: str = "linear") -> np.ndarray:
    """Indices of the keys to keep so that the key curve stays within ``tol`` of every sample.

    t : (F,) increasing times; x : (F,) one channel, or (F, k) channels sharing keys (error = max over
    channels of |curve - x|, ``tol`` a scalar or (k,) per channel, in x's units).  method:
    "linear" (straight lines between keys) or "cubic" (Hermite, tangents of :func:`hermite_slopes`).
    Top-down refinement (Ramer-Douglas-Peucker on the vertical error): start from the first and last
    frame; while some segment between kept keys has a sample out of tolerance, add that segment's
    worst sample.  Ends when every sample is within tol (at worst every frame is kept, exact).
    Samples with NaN are ignored for the error (and never chosen as keys).
    Returns sorted int indices (n_keys,).
    """
    t = np.asarray(t, float)
    X = np.asarray(x, float)
    if X.ndim == 1:
        X = X[:, None]
    F = len(t)
    if X.shape[0] != F:
        raise ValueError(f"t has {F} frames, x has {X.shape[0]}")
    tol = np.broadcast_to(np.asarray(tol, float), (X.shape[1],))
    finite = np.all(np.isfinite(X), axis=1)
    idx = np.flatnonzero(finite)
    if len(idx) <= 2:
        return idx
    tv, Xv = t[idx], X[idx]
    keep = {0, len(idx) - 1}
    while True:
        kk = np.array(sorted(keep))
        y = interpolate_keys(tv, Xv, kk, method)
        err = np.max(np.abs(y - Xv) / np.where(tol > 0, tol, 1e-300), axis=1)
        seg = np.clip(np.searchsorted(kk, np.arange(len(idx)), side="right") - 1, 0, len(kk) - 2)
        bad = err > 1.0
        if not bad.any():
            break
        added = False
        for s in np.unique(seg[bad]):
            members = np.flatnonzero((seg == s) & bad)
            w = members[np.argmax(err[members])]
            if w not in keep:
                keep.add(int(w))
                added = True
        if not added:  # only kept keys are "bad" (cannot happen: keys are interpolated exactly)
            break
    return idx[np.array(sorted(keep))]


# ------------------------------------------------------------------------------------------- feet
def foot_contacts(positions: ArrayLike, fps: float, height_thresh: float, speed_thresh: float, min_frames: int = 3,
                  up_axis: int = 2, floor: float = 0.0) -> np.ndarray:
    """Planted-foot detection.

    positions : (F, 3) ankle or toe positions, metres; fps : frames per second; height_thresh : metres
    above ``floor`` along ``up_axis`` (2 = Z up, the project's world); speed_thresh : m/s (speed by
    central differences, one-sided at the ends); min_frames : shorter planted runs are dropped.
    A frame is planted if height < height_thresh and speed < speed_thresh.  NaN frames are not planted.
    Returns bool (F,).
    """
    P = np.asarray(positions, float)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"positions must be (F, 3), got {P.shape}")
    F = len(P)
    if F < 2:
        return np.zeros(F, bool)
    V = np.gradient(P, axis=0) * fps
    speed = np.linalg.norm(V, axis=1)
    h = P[:, up_axis] - floor
    with np.errstate(invalid="ignore"):
        c = (h < height_thresh) & (speed < speed_thresh)
    c &= np.isfinite(speed) & np.isfinite(h)
    for s, e in _runs(c):
        if e - s < min_frames:
            c[s:e] = False
    return c


def lock_feet(positions: ArrayLike, contacts: ArrayLike, blend_frames: int = 4, mode: str = "mean") -> np.ndarray:
    """Target positions that hold a foot still while planted, with smooth blending in and out.

    positions : (F, 3) metres; contacts : bool (F,) (e.g. :func:`foot_contacts`).  Each planted run
    is pinned to one point (``mode`` "mean" of the run, or "first" frame of the run).  Around a run
    the correction (pinned - original) at the run's first / last frame fades to zero over
    ``blend_frames`` frames before / after it with a smoothstep weight, so the target has no jump at
    the boundaries.  Corrections of nearby runs add.  Bending the leg to reach the target is the
    caller's job (see :func:`two_bone_ik`).  Returns (F, 3).
    """
    P = np.asarray(positions, float)
    C = np.asarray(contacts, bool)
    F = len(P)
    if C.shape != (F,):
        raise ValueError(f"contacts must be ({F},), got {C.shape}")
    if mode not in ("mean", "first"):
        raise ValueError(f"mode must be 'mean' or 'first', got {mode!r}")
    b = int(blend_frames)

    def weight(k):  # k = 1..b frames away from the run: 1 -> ~1, b+1 -> 0
        s = 1.0 - k / (b + 1.0)
        return s * s * (3.0 - 2.0 * s)

    offset = np.zeros_like(P)
    pins = []
    for s, e in _runs(C):
        run = P[s:e]
        pin = np.nanmean(run, axis=0) if mode == "mean" else run[0]
        pins.append((s, e, pin))
        d_in, d_out = pin - P[s], pin - P[e - 1]
        for k in range(1, b + 1):
            if s - k >= 0:
                offset[s - k] += weight(k) * d_in
            if e - 1 + k < F:
                offset[e - 1 + k] += weight(k) * d_out
    T = P + offset
    for s, e, pin in pins:  # inside a run the pin is exact even where a neighbour's blend reached it
        T[s:e] = pin
    return T


def two_bone_ik(hip: ArrayLike, knee: ArrayLike, ankle: ArrayLike, target: ArrayLike, pole: ArrayLike | None = None,
                eps: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Analytic two-bone IK keeping segment lengths.

    hip, knee, ankle, target : (..., 3) metres; pole : (..., 3) a point the knee should bend towards
    (default: the current knee).  The new ankle is on the hip->target line at the target when it
    is reachable (distance clamped to [|l1 - l2|, l1 + l2] otherwise, l1 = |knee - hip|,
    l2 = |ankle - knee|); the knee lies in the plane of hip, target and pole, on the pole's side.
    The hip does not move.  Returns (knee_new (..., 3), ankle_new (..., 3)).
    """
    hip, knee, ankle, target = (np.asarray(a, float) for a in (hip, knee, ankle, target))
    pole = knee if pole is None else np.asarray(pole, float)
    l1 = np.linalg.norm(knee - hip, axis=-1)
    l2 = np.linalg.norm(ankle - knee, axis=-1)
    d_vec = target - hip
    d = np.linalg.norm(d_vec, axis=-1)
    u = d_vec / np.maximum(d, eps)[..., None]
    d = np.clip(d, np.abs(l1 - l2) + eps, l1 + l2 - eps)
    a = (l1**2 - l2**2 + d**2) / (2 * d)
    h = np.sqrt(np.maximum(l1**2 - a**2, 0.0))
    w = pole - hip
    v = w - np.sum(w * u, axis=-1, keepdims=True) * u
    nv = np.linalg.norm(v, axis=-1)
    # degenerate pole (on the line): any perpendicular
    alt = np.cross(u, np.broadcast_to(np.array([1.0, 0.0, 0.0]), u.shape))
    small = np.linalg.norm(alt, axis=-1) < 1e-6
    alt = np.where(small[..., None], np.cross(u, np.broadcast_to(np.array([0.0, 1.0, 0.0]), u.shape)), alt)
    v = np.where((nv < eps)[..., None], alt, v)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    knee_new = hip + a[..., None] * u + h[..., None] * v
    ankle_new = hip + d[..., None] * u
    return knee_new, ankle_new


# ------------------------------------------------------------------------------------ joint limits
def joint_limit_violations(angles_deg: Mapping[str, ArrayLike], limits: Mapping[str, Sequence[float]],
                           ) -> list[tuple[int, str, float, float, float]]:
    """Frames where a joint angle leaves its range.

    angles_deg : dict name -> (F,) degrees; limits : dict name -> (lo, hi) degrees.  Names in only
    one of the dicts are ignored; NaN values are not violations.
    Returns a list of (frame, name, value, lo, hi), sorted by frame then name.
    """
    out = []
    for name, (lo, hi) in limits.items():
        if name not in angles_deg:
            continue
        a = np.asarray(angles_deg[name], float)
        with np.errstate(invalid="ignore"):
            bad = np.flatnonzero((a < lo) | (a > hi))
        out += [(int(f), name, float(a[f]), float(lo), float(hi)) for f in bad]
    out.sort(key=lambda r: (r[0], r[1]))
    return out
