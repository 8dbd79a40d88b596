"""Collisions between the body's cones: a repulsion residual for the LM (docs/method.md §9, thesis §7).

Pipeline per evaluation (all vectorised over cone pairs):

1. **Oriented bounding boxes** of the truncated cones (:func:`cone_boxes`) and the
   15-axis separating-axis test (:func:`obb_overlap`, with the absolute values of the
   erratum).  Only non-adjacent pairs whose boxes overlap go further.
2. **Interpenetration depth**.  For the depth, each cone is modelled as the union of
   spheres centred on its axis whose radius varies linearly like the cone's,
   ``rho(z) = rho0 (1 + k z)`` with ``rho0 = (a + b) / 2`` the cone's **mean
   semi-axis** (choice for the thesis's "radius of the cone at that point").  The
   signed distance of two such "tapered capsules" is

       D = min_{s, t in [0,1]} |P1(s) P2(t)| - rho1(s) - rho2(t),
       P1 = A + s u,  P2 = C + t v   (the two axis segments)

   i.e. the thesis's D = |P1P2| - R1 - R2, with (P1, P2) the points of deepest
   approach *including* the radii.  For untapered cones these are exactly the
   closest points of the axes (:func:`closest_points_segments`, thesis formulas with
   the erratum on t); for tapered cones the function is still convex in (s, t), the
   minimiser is found in closed form (interior stationary point, else the best of the
   four edges), and - unlike "closest axis points, then the radius there" - D stays
   continuous when two tapered axes pass through parallel (arm along the trunk,
   thighs side by side), where the axis closest points jump from one end to the other.
   Because (s, t) minimise D itself, the **envelope theorem** is exact:
   ``dD/dx = n . (dP2 - dP1)`` with ``n = P1P2 / |P1P2|`` and dP the motion of P1, P2
   as points rigidly attached to their cones' segments (Kinematics.point_jacobian).
   The root DOFs move both points alike and contribute exactly zero.
3. **Adjacent (jointed) pairs** - a cone and the nearest cone up its parent chain -
   always touch near the joint, so the full test would always fire.  Thesis rule: the
   mid-point of one axis must stay outside the other cone, D = |P1P2| - R2 with P2 the
   point of the other (tapered-capsule) axis minimising it.  Here the rule is applied
   **both ways** (mid-point of the child against the parent and of the parent against
   the child), giving two tests per adjacent pair.
4. **Penalty** (open in the thesis).  With the penetration ``p = -D - slack`` (metres)
   and the limit ``L``, the residual is ``r = w * phi(p)``::

       phi(p) = 0             p <= 0
              = p^2 / (2 L)   0 < p <= L       (near zero for slight contact)
              = p - L / 2     p > L            (steep: cost grows as p^2)

   C^1 in p, so Gauss-Newton sees a continuous Jacobian ``-w phi'(p) dD/dx``.
   ``weight`` is per metre: the default 1000 makes a penetration 1 cm past the limit
   cost like a 10 px chamfer residual.

Default exclusions.  Pairs made of two trunk-column cones (pelvis, abdomen, thorax,
neck, head) are not tested: they are short and squat, the capsule model of them is
poor (its spherical end caps reach far past the flat ends) and their relative motion
is bounded by the joint limits anyway.

Built-in overlaps.  The generic 17-cone body (``make_body(Skeleton.generic(), 17)``)
in the rest pose has the hands inside the thighs (the hands hang at x = +-0.18 m, the
thighs reach x = +-0.17 m: about 1.4 cm of overlap with the true elliptical sections,
1.9 cm with the mean-radius capsules used here).  :meth:`CollisionModel.tolerate_overlaps`
records such rest-pose overlaps as a per-test ``slack`` so that they are not penalised.

End caps.  A capsule drawn on the full axis would have spherical caps reaching a
radius past the cone's flat ends (forearm end above the thigh top, thigh top below the
abdomen: false contacts in the rest pose).  Each capsule's axis is therefore inset by
its end radius (at most 0.45 h) so the caps stop at the end faces
(:meth:`CollisionModel.capsules`).  The gating boxes used in :meth:`CollisionModel.depths`
contain the capsules (mean radius may exceed the short semi-axis), so the box test is
a pure speed-up and never makes the penalty discontinuous; :func:`cone_boxes` gives the
cones' own tight boxes.

Shapes: C cones, P tests (pairs + 2 per adjacent pair), x (44,) pose displacement.
Units: metres.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from . import skeleton as sk

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .body import Body

__all__ = ["cone_boxes", "obb_overlap", "closest_points_segments", "capsule_distance",
           "CollisionModel", "TRUNK_CONES"]

TRUNK_CONES = ("pelvis", "abdomen", "thorax", "neck", "head")

_EPS = 1e-12


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


# ----------------------------------------------------------------------------- boxes

def cone_boxes(R: ArrayLike, o: ArrayLike, a: ArrayLike, b: ArrayLike, k: ArrayLike,
               h: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Oriented bounding boxes of truncated elliptical cones.

    R (C,3,3) cone frames in world (columns = local x, y, z axes), o (C,3) base centres,
    a, b (C,) base semi-axes, k (C,) taper rate (1/m), h (C,) heights (m).
    Returns ``(centers (C,3), axes (C,3,3), half_extents (C,3))``; ``axes[c][:, i]`` is
    the box's i-th axis (the cone frame's columns), half extents along them in metres.
    """
    R = np.asarray(R, float)
    o = np.asarray(o, float)
    a, b, k, h = (np.asarray(v, float) for v in (a, b, k, h))
    top = np.abs(1 + k * h)
    half = np.stack([a * np.maximum(1.0, top), b * np.maximum(1.0, top), 0.5 * h], axis=-1)
    centers = o + R[..., :, 2] * (0.5 * h)[..., None]
    return centers, R.copy(), half


def obb_overlap(c1: ArrayLike, A1: ArrayLike, e1: ArrayLike, c2: ArrayLike, A2: ArrayLike,
                e2: ArrayLike) -> np.ndarray:
    """Separating-axis test of oriented boxes (Gottschalk's 15 axes, with |.|, erratum).

    c (..., 3) centres, A (..., 3, 3) axes as columns, e (..., 3) half extents (any
    common batch shape).  Returns bool (...): True where the boxes overlap (touching
    counts as overlapping).  Axis l separates when
    ``|t.l| > sum_i e1_i |a1_i.l| + sum_j e2_j |a2_j.l|`` (t = c2 - c1).
    """
    c1, A1, e1, c2, A2, e2 = (np.asarray(v, float) for v in (c1, A1, e1, c2, A2, e2))
    Rm = np.einsum("...ki,...kj->...ij", A1, A2)            # a1_i . a2_j
    t = np.einsum("...ki,...k->...i", A1, c2 - c1)          # in A1's frame
    # epsilon: near-parallel edges give near-zero cross axes; never let noise separate them
    AR = np.abs(Rm) + 1e-9
    sep = np.zeros(t.shape[:-1], bool)
    for i in range(3):                                      # axes of box 1
        sep |= np.abs(t[..., i]) > e1[..., i] + _dot(e2, AR[..., i, :])
    for j in range(3):                                      # axes of box 2
        sep |= np.abs(_dot(t, Rm[..., :, j])) > _dot(e1, AR[..., :, j]) + e2[..., j]
    for i in range(3):                                      # a1_i x a2_j
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            ra = e1[..., i1] * AR[..., i2, j] + e1[..., i2] * AR[..., i1, j]
            rb = e2[..., j1] * AR[..., i, j2] + e2[..., j2] * AR[..., i, j1]
            lhs = np.abs(t[..., i2] * Rm[..., i1, j] - t[..., i1] * Rm[..., i2, j])
            sep |= lhs > ra + rb
    return ~sep


# ----------------------------------------------------------------------------- segments

def closest_points_segments(A: ArrayLike, u: ArrayLike, C: ArrayLike, v: ArrayLike, parallel_tol: float = 1e-10,
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Closest points of the segments ``A + s u`` and ``C + t v``, s, t in [0, 1].

    A, u, C, v (N,3) (or (3,)).  Unclamped solution (docs/method.md §9, erratum on t)::

        w0 = C - A,  den = (u.v)^2 - |u|^2 |v|^2
        s = ((w0.v)(u.v) - (w0.u)|v|^2) / den,  t = (|u|^2 (w0.v) - (u.v)(w0.u)) / den

    then s is clamped to [0,1], t re-solved for that s and clamped, and s re-solved for
    that t and clamped (exact for segments).  Near-parallel (|den| <= parallel_tol
    |u|^2 |v|^2): s is the middle of the overlap of the two segments along u (or the
    nearest end), then t, s re-solved as above.
    Returns ``(s (N,), t (N,), P1 (N,3), P2 (N,3))``.
    """
    A, u, C, v = (np.asarray(x, float) for x in (A, u, C, v))
    uu, vv, uv = _dot(u, u), _dot(v, v), _dot(u, v)
    w0 = C - A
    w0u, w0v = _dot(w0, u), _dot(w0, v)
    den = uv * uv - uu * vv
    par = np.abs(den) <= parallel_tol * uu * vv
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(par, 0.0, (w0v * uv - w0u * vv) / np.where(par, 1.0, den))
        # parallel: middle of the overlap of C..C+v projected on A..A+u
        sc0 = w0u / np.maximum(uu, _EPS)
        sc1 = (w0u + uv) / np.maximum(uu, _EPS)
        lo = np.maximum(0.0, np.minimum(sc0, sc1))
        hi = np.minimum(1.0, np.maximum(sc0, sc1))
        s_par = np.where(lo <= hi, 0.5 * (lo + hi), np.where(np.minimum(sc0, sc1) > 1.0, 1.0, 0.0))
    s = np.where(par, s_par, s)
    s = np.clip(s, 0.0, 1.0)
    # t minimising |A + s u - C - t v| for this s: t = (A + s u - C).v / |v|^2
    t = np.clip((s * uv - w0v) / np.maximum(vv, _EPS), 0.0, 1.0)
    # s re-solved for that t: s = (C + t v - A).u / |u|^2
    s = np.clip((w0u + t * uv) / np.maximum(uu, _EPS), 0.0, 1.0)
    P1 = A + s[..., None] * u
    P2 = C + t[..., None] * v
    return s, t, P1, P2


def _min_1d(p, v, kappa):
    """argmin over t in [0,1] of ``|p - t v| - kappa t`` (convex; requires kappa^2 < |v|^2).

    p, v (N,3), kappa (N,).  Closed form: t0 the foot of the perpendicular, shifted by
    kappa d_perp / (|v| sqrt(|v|^2 - kappa^2)), clamped.
    """
    vv = np.maximum(_dot(v, v), _EPS)
    pv = _dot(p, v)
    t0 = pv / vv
    dperp2 = np.maximum(_dot(p, p) - pv * pv / vv, 0.0)
    tau = kappa * np.sqrt(dperp2) / (np.sqrt(vv) * np.sqrt(np.maximum(vv - kappa * kappa, _EPS)))
    return np.clip(t0 + tau, 0.0, 1.0)


def capsule_distance(A: ArrayLike, u: ArrayLike, r1: ArrayLike, k1: ArrayLike, C: ArrayLike, v: ArrayLike,
                     r2: ArrayLike, k2: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Signed distance of two tapered capsules (convex, closed form).

    Capsule 1: spheres of radius ``r1 + k1 s`` centred at ``A + s u``, s in [0,1]
    (k1 = radius change over the whole axis, metres); capsule 2 likewise with C, v,
    r2, k2 and t.  All (N,3) / (N,).  Returns ``(D (N,), s, t, P1 (N,3), P2 (N,3))``
    with ``D = |P1P2| - (r1 + k1 s) - (r2 + k2 t)`` minimal over the square (negative:
    interpenetration depth).  Requires |k1| < |u| and |k2| < |v| (cone half-angle
    below 45 deg).
    """
    A, u, C, v = (np.asarray(x, float) for x in (A, u, C, v))
    r1, k1, r2, k2 = (np.broadcast_to(np.asarray(x, float), A.shape[:-1]) for x in (r1, k1, r2, k2))
    w0 = A - C                                    # w(s, t) = w0 + s u - t v = P1 - P2

    def f(s, t):
        w = w0 + s[..., None] * u - t[..., None] * v
        return np.sqrt(_dot(w, w)) - k1 * s - k2 * t

    cands = []
    # four edges: s = 0 / 1 over t, t = 0 / 1 over s
    for se in (0.0, 1.0):
        p = w0 + se * u
        t = _min_1d(p, v, k2)
        cands.append((np.full_like(t, se), t))
    for te in (0.0, 1.0):
        p = -(w0 - te * v)
        s = _min_1d(p, u, k1)
        cands.append((s, np.full_like(s, te)))
    # interior stationary point: B^T w/|w| = (k1, k2), B = [u, -v]
    uu, vv, uv = _dot(u, u), _dot(v, v), _dot(u, v)
    det = uu * vv - uv * uv
    ok = det > 1e-10 * uu * vv
    detc = np.where(ok, det, 1.0)
    # G = [[uu, -uv], [-uv, vv]],  G^-1 = [[vv, uv], [uv, uu]] / det
    bw = np.stack([_dot(u, w0), -_dot(v, w0)], -1)
    gi = lambda y: np.stack([vv * y[..., 0] + uv * y[..., 1], uv * y[..., 0] + uu * y[..., 1]], -1) / detc[..., None]
    zls = -gi(bw)
    wperp = w0 + zls[..., 0:1] * u - zls[..., 1:2] * v
    kap = np.stack([k1, k2], -1)
    gk = gi(kap)
    q = _dot(kap, gk)
    ok &= q < 1.0 - 1e-9
    lam = np.sqrt(_dot(wperp, wperp)) / np.sqrt(np.where(ok, 1.0 - q, 1.0))
    z = zls + gk * lam[..., None]
    ok &= (z[..., 0] >= 0) & (z[..., 0] <= 1) & (z[..., 1] >= 0) & (z[..., 1] <= 1)
    si = np.where(ok, z[..., 0], 0.0)
    ti = np.where(ok, z[..., 1], 0.0)
    best_s, best_t = cands[0]
    best_f = f(best_s, best_t)
    for s, t in cands[1:]:
        fv = f(s, t)
        better = fv < best_f
        best_s, best_t, best_f = (np.where(better, s, best_s), np.where(better, t, best_t),
                                  np.where(better, fv, best_f))
    fi = np.where(ok, f(si, ti), np.inf)
    better = fi < best_f
    s = np.where(better, si, best_s)
    t = np.where(better, ti, best_t)
    P1 = A + s[..., None] * u
    P2 = C + t[..., None] * v
    D = np.linalg.norm(P2 - P1, axis=-1) - (r1 + k1 * s) - (r2 + k2 * t)
    return D, s, t, P1, P2


def _point_capsule(P, C, v, r2, k2):
    """Signed distance of points P (N,3) to tapered capsules (C, v, r2, k2): (D, t, P2)."""
    t = _min_1d(P - C, v, k2)
    P2 = C + t[..., None] * v
    D = np.linalg.norm(P2 - P, axis=-1) - (r2 + k2 * t)
    return D, t, P2


# ----------------------------------------------------------------------------- model

def adjacent_cone_pairs(body: Body) -> list[tuple[int, int]]:
    """(parent cone, child cone) index pairs: each cone and the nearest cone up its chain."""
    seg_cones = {}
    for c, s in enumerate(body.seg):
        seg_cones.setdefault(int(s), []).append(c)
    pairs = []
    for c, s in enumerate(body.seg):
        # cones on the same segment are rigidly attached: never tested
        p = sk.PARENTS[int(s)]
        while p >= 0 and p not in seg_cones:
            p = sk.PARENTS[p]
        if p >= 0:
            for pc in seg_cones[p]:
                pairs.append((pc, c))
    return pairs


class CollisionModel:
    """Which cone pairs are tested, and the repulsion residual (see the module docstring).

    Parameters
    ----------
    body : core.body.Body (the pairs are chosen from its names / segments)
    adjacent_pairs : list of (i, j) cone indices (or names) treated with the mid-axis
        rule; default :func:`adjacent_cone_pairs` (a cone and its parent cone).
    exclude : iterable of (name, name) pairs never tested; default: every pair of
        :data:`TRUNK_CONES`.  Cones attached to the same segment are never tested.
    limit : L, metres: penetration where the penalty turns from quadratic to linear.
    weight : w, residual units per metre.
    """

    def __init__(self, body: Body, adjacent_pairs: Iterable[Sequence[int | str]] | None = None,
                 exclude: Iterable[Sequence[int | str]] | None = None, limit: float = 0.02,
                 weight: float = 1000.0) -> None:
        names = list(body.names)
        C = len(names)
        idx = lambda n: names.index(n) if isinstance(n, str) else int(n)
        if adjacent_pairs is None:
            adj = adjacent_cone_pairs(body)
        else:
            adj = [(idx(i), idx(j)) for i, j in adjacent_pairs]
        if exclude is None:
            trunk = [n for n in TRUNK_CONES if n in names]
            exclude = [(p, q) for ii, p in enumerate(trunk) for q in trunk[ii + 1:]]
        excl = {frozenset((idx(i), idx(j))) for i, j in exclude}
        adj = [(i, j) for i, j in adj if frozenset((i, j)) not in excl]
        adj_set = {frozenset(p) for p in adj}
        full = [(i, j) for i in range(C) for j in range(i + 1, C)
                if body.seg[i] != body.seg[j] and frozenset((i, j)) not in adj_set
                and frozenset((i, j)) not in excl]
        self.names = tuple(names)
        self.full_pairs = np.array(full, int).reshape(-1, 2)
        self.adjacent_pairs = np.array(adj, int).reshape(-1, 2)
        # directed mid-axis tests: (cone whose axis mid-point is used, other cone)
        self.mid_tests = np.concatenate([self.adjacent_pairs, self.adjacent_pairs[:, ::-1]], 0)
        self.limit = float(limit)
        self.weight = float(weight)
        self.slack = np.zeros(self.n_tests)

    # -------------------------------------------------------------- bookkeeping
    @property
    def n_tests(self) -> int:
        """P = number of full pairs + 2 x number of adjacent pairs (length of the residual)."""
        return len(self.full_pairs) + len(self.mid_tests)

    @property
    def test_names(self) -> list[str]:
        """(P,) labels "a|b" (full test) or "mid(a)>b" (mid-point of a against cone b)."""
        out = [f"{self.names[i]}|{self.names[j]}" for i, j in self.full_pairs]
        out += [f"mid({self.names[i]})>{self.names[j]}" for i, j in self.mid_tests]
        return out

    # -------------------------------------------------------------- geometry
    @staticmethod
    def capsules(kin: sk.Kinematics, body: Body) -> dict[str, Any]:
        """World tapered capsules of the cones and boxes that contain them.

        Capsule of a cone: axis from z = e0 to z = h - e1 of the cone's axis, with
        e0 = min(rho(0), 0.45 h), e1 = min(rho(h), 0.45 h) (rho(z) = rho0 (1 + k z),
        rho0 = (a + b) / 2): the spherical end caps then stop at the cone's flat end
        faces instead of reaching a radius past them (no false contact end to end,
        e.g. forearm above thigh).  Returns dict with A (C,3), u (C,3), r (C,) radius at
        A, kr (C,) radius change from A to A + u, and box (centers, axes, half) (C,...)
        containing the capsule (so the box gate never changes the result).
        """
        R, o = body.world_frames(kin)
        a, b, k, h = body.a, body.b, body.k, body.h
        rho0 = 0.5 * (a + b)
        rho = lambda z: rho0 * (1 + k * z)
        e0 = np.minimum(rho(0.0), 0.45 * h)
        e1 = np.minimum(rho(h), 0.45 * h)
        z0, z1 = e0, h - e1
        zax = R[:, :, 2]
        A = o + zax * z0[:, None]
        u = zax * (z1 - z0)[:, None]
        r0, r1 = rho(z0), rho(z1)
        top = np.abs(1 + k * h)
        rm = np.maximum(r0, r1)
        zlo = np.minimum.reduce([np.zeros_like(h), z0 - r0, z1 - r1])
        zhi = np.maximum.reduce([h, z0 + r0, z1 + r1])
        half = np.stack([np.maximum(a * np.maximum(1.0, top), rm),
                         np.maximum(b * np.maximum(1.0, top), rm), 0.5 * (zhi - zlo)], -1)
        centers = o + zax * (0.5 * (zlo + zhi))[:, None]
        return dict(A=A, u=u, r=r0, kr=r1 - r0, box=(centers, R, half), mid=o + zax * (0.5 * h)[:, None])

    def depths(self, kin: sk.Kinematics, body: Body,
               gate: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Signed distances of all tests.

        Returns ``(D (P,) metres, P1 (P,3), P2 (P,3), tested (P,) bool)``; tests not
        evaluated (bounding boxes apart, ``gate``) have D = +inf.  The first
        len(full_pairs) entries are the full tests, then the mid-axis tests.
        """
        cap = self.capsules(kin, body)
        o, u, r, kk = cap["A"], cap["u"], cap["r"], cap["kr"]
        nf = len(self.full_pairs)
        P = self.n_tests
        D = np.full(P, np.inf)
        P1 = np.zeros((P, 3))
        P2 = np.zeros((P, 3))
        tested = np.zeros(P, bool)
        if nf:
            i, j = self.full_pairs[:, 0], self.full_pairs[:, 1]
            if gate:
                c, ax, e = cap["box"]
                ov = obb_overlap(c[i], ax[i], e[i], c[j], ax[j], e[j])
            else:
                ov = np.ones(nf, bool)
            q = np.nonzero(ov)[0]
            if len(q):
                ii, jj = i[q], j[q]
                d, _, _, p1, p2 = capsule_distance(o[ii], u[ii], r[ii], kk[ii], o[jj], u[jj], r[jj], kk[jj])
                D[q], P1[q], P2[q] = d, p1, p2
                tested[q] = True
        if len(self.mid_tests):
            i, j = self.mid_tests[:, 0], self.mid_tests[:, 1]
            M = cap["mid"][i]
            d, _, p2 = _point_capsule(M, o[j], u[j], r[j], kk[j])
            D[nf:], P1[nf:], P2[nf:] = d, M, p2
            tested[nf:] = True
        return D, P1, P2, tested

    def _test_cones(self):
        return np.concatenate([self.full_pairs, self.mid_tests], 0) if self.n_tests else np.zeros((0, 2), int)

    def residuals(self, kin: sk.Kinematics, body: Body) -> tuple[np.ndarray, np.ndarray]:
        """Repulsion residuals and their Jacobian.

        kin : core.skeleton.Kinematics of the pose (forward_kinematics(skel, pose, x));
        body : the Body the model was built for (sizes may have changed since).
        Returns ``(r (P,), J (P, 44))``; J = dr/dx (x the pose displacement of
        forward_kinematics), zero in the 6 root columns.
        """
        D, P1, P2, tested = self.depths(kin, body)
        P = self.n_tests
        r = np.zeros(P)
        J = np.zeros((P, sk.N_DOF))
        pen = np.where(tested, -D - self.slack, 0.0)
        act = np.nonzero(pen > 0)[0]
        if not len(act):
            return r, J
        L, w = self.limit, self.weight
        p = pen[act]
        phi = np.where(p <= L, p * p / (2 * L), p - 0.5 * L)
        dphi = np.where(p <= L, p / L, 1.0)
        r[act] = w * phi
        pairs = self._test_cones()[act]
        segs = body.seg[pairs]                                   # (A, 2)
        d = P2[act] - P1[act]
        nrm = np.linalg.norm(d, axis=1)
        n = d / np.maximum(nrm, _EPS)[:, None]
        deg = nrm < 1e-12
        if deg.any():        # coincident points: push along any direction normal to cone 1's axis
            R, _ = body.world_frames(kin)
            n[deg] = R[pairs[deg, 0], :, 0]
        Jp = kin.point_jacobian(np.concatenate([P1[act], P2[act]]), np.concatenate([segs[:, 0], segs[:, 1]]))
        na = len(act)
        dD = np.einsum("ai,aid->ad", n, Jp[na:] - Jp[:na])       # n . (dP2 - dP1)
        J[act] = (-w * dphi)[:, None] * dD      # root columns vanish: n // P2 - P1
        return r, J

    def max_penetration(self, kin: sk.Kinematics, body: Body, non_adjacent_only: bool = True,
                        tolerated: bool = True) -> tuple[float, tuple[str, str] | None]:
        """Deepest interpenetration: ``(depth metres >= 0, names (i, j) or None)``.

        ``non_adjacent_only``: only the full (non-adjacent) tests; ``tolerated``:
        subtract the per-test slack of :meth:`tolerate_overlaps`.
        """
        D, _, _, tested = self.depths(kin, body)
        pen = np.where(tested, -D - (self.slack if tolerated else 0.0), -np.inf)
        if non_adjacent_only:
            pen = pen[:len(self.full_pairs)]
        if not len(pen) or not np.isfinite(pen).any() or pen.max() <= 0:
            return 0.0, None
        q = int(np.argmax(pen))
        i, j = self._test_cones()[q]
        return float(pen[q]), (self.names[i], self.names[j])

    def overlaps(self, kin: sk.Kinematics, body: Body, tolerated: bool = False) -> list[tuple[str, float]]:
        """List of (test name, penetration m) for every test with penetration > 0."""
        D, _, _, tested = self.depths(kin, body)
        pen = np.where(tested, -D - (self.slack if tolerated else 0.0), -np.inf)
        names = self.test_names
        return [(names[q], float(pen[q])) for q in np.nonzero(pen > 0)[0]]

    def tolerate_overlaps(self, kin: sk.Kinematics, body: Body, margin: float = 0.002) -> list[tuple[str, float]]:
        """Record the overlaps present in pose ``kin`` (e.g. the rest pose of a generic
        body) as per-test slack ``max(0, -D) + margin`` (only where -D > 0), so that they
        are not penalised.  Returns the list of (test name, slack m) set."""
        D, _, _, tested = self.depths(kin, body)
        pen = np.where(tested, -D, -np.inf)
        self.slack = np.where(pen > 0, pen + margin, 0.0)
        names = self.test_names
        return [(names[q], float(self.slack[q])) for q in np.nonzero(self.slack > 0)[0]]


def max_penetration(kin: sk.Kinematics, body: Body, non_adjacent_only: bool = True,
                    model: CollisionModel | None = None) -> tuple[float, tuple[str, str] | None]:
    """Module-level shortcut: ``CollisionModel(body).max_penetration(...)`` without slack.

    Returns ``(depth metres >= 0, (name, name) or None)``.
    """
    model = model or CollisionModel(body)
    return model.max_penetration(kin, body, non_adjacent_only=non_adjacent_only, tolerated=False)
