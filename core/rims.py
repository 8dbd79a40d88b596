"""Extremal contours (rims) of truncated elliptical cones, their motion, their visibility.

docs/method.md §3-4.  For a cone with frame (R, o), sizes (a, b, k, h) and a camera centre
C, let ``c = R^T (C - o)`` (camera centre in the cone frame).  A generator line at
angle theta is a rim when the viewing ray is tangent to the surface:

    g(theta, c) = F cos theta + G sin theta + H = 0,
    F = -b c1,  G = -a c2,  H = a b (1 + k c3).

With r = hypot(F, G) and phi = atan2(G, F) the roots are theta = phi +- arccos(-H / r):
two rims when r > |H| (camera outside the cone), none otherwise.  This closed form
has no tan(theta/2) singularity at theta = pi.

Sliding Jacobian (docs/method.md §4.2).  Twists are *spatial* (omega; v): the velocity of a
world point p moving with the cone is omega x p + v.  Then ``dc = -R^T (omega x C + v)``
and, with ``m = R dg/dc`` (world) and ``g_theta = dg/dtheta``,

    dtheta = [ (C x m)^T  m^T ] (omega; v) / g_theta

so a rim point at fixed height z moves by ``omega x P + v + R X_theta dtheta``
(rigid term A plus sliding term B).  ``g_theta`` vanishes only for a tangent double
root (camera on the cone's surface); such rims are dropped.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .camera import Camera


@dataclass
class Rims:
    """Rim samples of C cones seen from one camera, 2 rims x N samples per cone.

    Attributes
    ----------
    P : (C, 2, N, 3) world points
    valid : (C, 2) bool, the rim exists (camera outside the cone)
    theta : (C, 2) generator angle of each rim
    z : (C, N) sample heights in the cone frame
    dtheta : (C, 2, 6) d theta / d twist (spatial twist of the cone), zero where invalid
    Xtheta_w : (C, 2, N, 3) world derivative of a sample with respect to theta
    """
    P: np.ndarray
    valid: np.ndarray
    theta: np.ndarray
    z: np.ndarray
    dtheta: np.ndarray
    Xtheta_w: np.ndarray


def sample_heights(h: ArrayLike, n: int, margin: float = 0.06) -> np.ndarray:
    """(C, n) heights along each cone, avoiding the ends by ``margin`` of h."""
    f = np.linspace(margin, 1 - margin, n)
    return np.asarray(h)[:, None] * f[None, :]


def compute_rims(R: np.ndarray, o: np.ndarray, a: np.ndarray, b: np.ndarray, k: np.ndarray, h: np.ndarray,
                 C: ArrayLike, n: int = 8, min_gtheta: float = 1e-9) -> Rims:
    """Rims of cones (R (C,3,3), o (C,3), a, b, k, h (C,)) seen from camera centre C (3,).

    Returns :class:`Rims`.  ``C`` may also be (V, 3), V camera centres at once: every array
    of the result then has a leading axis V (``P`` (V, C, 2, N, 3), ...; :func:`rims_of`
    takes one camera's out).
    """
    C = np.asarray(C, float)
    c = np.einsum("cji,...cj->...ci", R, C[..., None, :] - o)   # R^T (C - o), (..., C, 3)
    F = -b * c[..., 0]
    G = -a * c[..., 1]
    H = a * b * (1 + k * c[..., 2])
    r = np.hypot(F, G)
    ratio = np.where(r > 0, -H / np.maximum(r, 1e-300), 2.0)
    valid1 = np.abs(ratio) < 1.0
    phi = np.arctan2(G, F)
    dl = np.arccos(np.clip(ratio, -1.0, 1.0))
    theta = np.stack([phi + dl, phi - dl], axis=-1)              # (..., C, 2)
    ct, st = np.cos(theta), np.sin(theta)
    g_t = -F[..., None] * st + G[..., None] * ct                 # (..., C, 2)
    valid = valid1[..., None] & (np.abs(g_t) > min_gtheta * (a * b)[:, None])
    z = sample_heights(h, n)                                     # (C, N)
    w = 1 + k[:, None] * z                                       # (C, N)
    aw = (a[:, None] * w)[:, None, :]                            # (C, 1, N)
    bw = (b[:, None] * w)[:, None, :]
    ct3, st3 = ct[..., None], st[..., None]                      # (..., C, 2, 1)
    shape = ct.shape + (n,)
    Xl = np.stack([aw * ct3, bw * st3, np.broadcast_to(z[:, None, :], shape)], axis=-1)   # (..., C, 2, N, 3)
    P = o[:, None, None, :] + np.einsum("cij,...cknj->...ckni", R, Xl)
    Xt = np.stack([-aw * st3, bw * ct3, np.zeros(shape)], axis=-1)
    Xt_w = np.einsum("cij,...cknj->...ckni", R, Xt)
    # d g / d c in the cone frame, then in world
    dgdc = np.stack([-b[:, None] * ct, -a[:, None] * st,
                     np.broadcast_to((a * b * k)[:, None], ct.shape)], axis=-1)   # (..., C, 2, 3)
    m = np.einsum("cij,...ckj->...cki", R, dgdc)
    gt_safe = np.where(valid, g_t, 1.0)
    Cb = np.broadcast_to(C[..., None, None, :], m.shape)
    dtheta = np.concatenate([np.cross(Cb, m), m], axis=-1) / gt_safe[..., None]
    dtheta = np.where(valid[..., None], dtheta, 0.0)
    return Rims(P, valid, theta, np.broadcast_to(z, theta.shape[:-1] + (n,)), dtheta, Xt_w)


def rims_of(rims: Rims, v: int) -> Rims:
    """Camera ``v``'s :class:`Rims` (views) out of :func:`compute_rims` with V centres."""
    return Rims(rims.P[v], rims.valid[v], rims.theta[v], rims.z[v], rims.dtheta[v], rims.Xtheta_w[v])


def rim_point_jacobian(rims: Rims, twists: np.ndarray, sliding: bool = True) -> np.ndarray:
    """d P / d x for every rim sample.

    twists : (C, 6, D) spatial twist Jacobian of each cone (``Kinematics.segment_twists``).
    Returns (C, 2, N, 3, D).  With ``sliding=False`` only the rigid term A is kept.
    """
    om, v = twists[:, None, None, :3, :], twists[:, None, None, 3:, :]   # (C, 1, 1, 3, D)
    P = rims.P[..., None]                                                # (C, 2, N, 3, 1)
    # omega x P + v for every column, component by component
    rig = np.empty(rims.P.shape + (twists.shape[-1],))
    rig[..., 0, :] = om[..., 1, :] * P[..., 2, :] - om[..., 2, :] * P[..., 1, :]
    rig[..., 1, :] = om[..., 2, :] * P[..., 0, :] - om[..., 0, :] * P[..., 2, :]
    rig[..., 2, :] = om[..., 0, :] * P[..., 1, :] - om[..., 1, :] * P[..., 0, :]
    rig += v
    if not sliding:
        return rig
    dth = np.einsum("cks,csd->ckd", rims.dtheta, twists)        # (C, 2, D)
    rig += rims.Xtheta_w[..., None] * dth[:, :, None, None, :]
    return rig


def segment_occluded(C: ArrayLike, P: np.ndarray, R: np.ndarray, o: np.ndarray, a: np.ndarray, b: np.ndarray,
                     k: np.ndarray, h: np.ndarray, own: ArrayLike | None = None, eps: float = 1e-6) -> np.ndarray:
    """Is the open segment from camera centre C to each point P hidden by a cone?

    C (3,) or, one per point, (M, 3); P (M, 3) world points, cones (R (K,3,3), o (K,3), a,
    b, k, h (K,)), own (M,) index of the cone each point belongs to (that cone is skipped;
    -1 = none).
    Exact: ray / quadric intersection with the lateral surface restricted to
    0 <= z <= h, plus the two elliptical caps.  Returns (M,) bool.
    """
    M, K = len(P), len(a)
    hit = np.zeros((M, K), dtype=bool)
    # bounding spheres first: only (point, cone) pairs whose sphere meets the segment
    taper = np.maximum(1.0, np.abs(1 + k * h))
    ctr = o + R[:, :, 2] * (h / 2)[:, None]                                # (K, 3)
    rad = np.sqrt((h / 2) ** 2 + (np.maximum(a, b) * taper) ** 2)
    C = np.asarray(C, float)
    Cm = np.broadcast_to(C, P.shape)                                       # (M, 3)
    d = P - Cm
    dd = np.maximum((d * d).sum(1), 1e-300)
    w = ctr[None] - (C[None] if C.ndim == 1 else C)[:, None]               # (1 or M, K, 3)
    s_ = np.clip((w * d[:, None]).sum(-1) / dd[:, None], 0.0, 1.0)         # (M, K)
    near = ((w - s_[..., None] * d[:, None]) ** 2).sum(-1) <= rad[None] ** 2
    if own is not None:
        own_a = np.asarray(own)
        sel = own_a >= 0
        near[np.nonzero(sel)[0], own_a[sel]] = False
    mi, ki = np.nonzero(near)
    if len(mi) == 0:
        return hit.any(axis=1)
    Rk, ok_, ak, bk, kk, hk = R[ki], o[ki], a[ki], b[ki], k[ki], h[ki]
    q0 = np.einsum("nji,nj->ni", Rk, Cm[mi] - ok_)                         # (n, 3)
    q1 = np.einsum("nji,nj->ni", Rk, P[mi] - ok_)
    dv = q1 - q0
    a2, b2 = ak * ak, bk * bk
    w0 = 1 + kk * q0[:, 2]
    wd = kk * dv[:, 2]
    A = b2 * dv[:, 0] ** 2 + a2 * dv[:, 1] ** 2 - a2 * b2 * wd ** 2
    B = 2 * (b2 * q0[:, 0] * dv[:, 0] + a2 * q0[:, 1] * dv[:, 1] - a2 * b2 * w0 * wd)
    Cq = b2 * q0[:, 0] ** 2 + a2 * q0[:, 1] ** 2 - a2 * b2 * w0 ** 2
    disc = B * B - 4 * A * Cq
    okd = disc >= 0
    sq = np.sqrt(np.where(okd, disc, 0.0))
    hp = np.zeros(len(mi), dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for sgn in (-1.0, 1.0):
            s = np.where(np.abs(A) > 1e-15, (-B + sgn * sq) / (2 * A), -Cq / np.where(B == 0, np.inf, B))
            zz = q0[:, 2] + s * dv[:, 2]
            ww = w0 + s * wd
            hp |= okd & (s > eps) & (s < 1 - eps) & (zz >= 0) & (zz <= hk) & (ww > 0)
        # caps at z = 0 and z = h
        for zc, wc in ((np.zeros_like(hk), np.ones_like(kk)), (hk, 1 + kk * hk)):
            s = (zc - q0[:, 2]) / dv[:, 2]
            x = q0[:, 0] + s * dv[:, 0]
            y = q0[:, 1] + s * dv[:, 1]
            inside = (x / (ak * wc)) ** 2 + (y / (bk * wc)) ** 2 <= 1
            hp |= (s > eps) & (s < 1 - eps) & inside
    hit[mi, ki] = hp
    if own is not None:
        own = np.asarray(own)
        sel = own >= 0
        hit[np.nonzero(sel)[0], own[sel]] = False
    return hit.any(axis=1)


def cone_surface_points(R: np.ndarray, o: np.ndarray, a: np.ndarray, b: np.ndarray, k: np.ndarray, h: np.ndarray,
                        n_theta: int = 24, n_z: int = 6) -> np.ndarray:
    """Points on the lateral surfaces (for drawing and brute-force checks): (C, n_z, n_theta, 3)."""
    th = np.linspace(0, 2 * np.pi, n_theta, endpoint=False)
    f = np.linspace(0, 1, n_z)
    z = h[:, None] * f[None]
    w = 1 + k[:, None] * z
    X = np.stack([a[:, None, None] * w[..., None] * np.cos(th)[None, None],
                  b[:, None, None] * w[..., None] * np.sin(th)[None, None],
                  np.broadcast_to(z[..., None], (len(a), n_z, n_theta))], -1)
    return o[:, None, None] + np.einsum("cij,cztj->czti", R, X)


def body_mask(cam: Camera, R: np.ndarray, o: np.ndarray, a: np.ndarray, b: np.ndarray, k: np.ndarray,
              h: np.ndarray, n_theta: int = 16, n_z: int = 4) -> np.ndarray:
    """The cones' projection in ``cam``'s image: bool (H, W) (``cam.size`` = (W, H)).

    Each truncated elliptical cone is convex, so its image is the convex hull of its
    projected surface points (``cone_surface_points``; base and top rims sampled at
    ``n_theta`` angles, ``n_z`` rings).  A cone with a point at or behind the camera's
    centre is left out (its image is unbounded).  R (C, 3, 3), o (C, 3), a, b, k, h (C,)
    as in :func:`compute_rims`."""
    import cv2
    w, hgt = cam.size
    m = np.zeros((int(hgt), int(w)), np.uint8)
    P = cone_surface_points(R, o, a, b, k, h, n_theta=n_theta, n_z=n_z)
    C = len(a)
    flat = P.reshape(-1, 3)
    depth = cam.to_camera(flat)[:, 2].reshape(C, -1)
    uv = cam.project(flat).reshape(C, -1, 2)
    lim = 4.0 * max(w, hgt)
    for c in range(C):
        if np.any(depth[c] <= 1e-6) or not np.all(np.isfinite(uv[c])):
            continue
        pts = np.clip(np.round(uv[c]), -lim, lim).astype(np.int32)
        cv2.fillConvexPoly(m, cv2.convexHull(pts), 1)
    return m > 0
