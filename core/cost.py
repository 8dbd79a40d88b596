"""The symmetric chamfer cost and its analytic Jacobian (docs/method.md §6-7).

For a pose displacement ``x`` (44,) the residual vector stacks, over cameras c:

* model -> image: ``w_m * rho(D_c(u_i))`` for every *visible* rim sample i (eq 5.14), with
  D_c the chamfer map (distance to the nearest edge + distance to the silhouette
  boundary) read bilinearly; d u_i / dx = J_I (A + B) J_H (eq 4.42);
* image -> model (eq 5.18): for random subsets, re-drawn every LM iteration, of the
  silhouette-boundary points (and, optionally, of the image edge points), the distance
  to the nearest projected visible rim segment, truncated at a cap (a point that far from
  the model is clutter, not body);
* model samples more than ``outside_margin_px`` outside the silhouette (their distance to it);
* a weak prior ``w_p * (x - x_prior)`` on the joint angles (not on the root), a weak pull
  of the trunk, clavicles and twists toward upright, and hinge penalties outside generous
  anatomical bounds: DOFs the images do not constrain stay where they should;
* optionally the collision repulsion (core.collisions) and 3-D joint targets (the init
  joints on the first frame).

``rho`` is a Cauchy robust loss (``robust``).  Visibility is recomputed at every
evaluation but treated as constant for the derivative (it is piecewise constant).  Each
camera's terms are normalised by its sample count so that cameras weigh the same
whatever the actor's size in them.  Default weights were chosen by measurement on the
studio takes (see docs/benchmarks.md); the thesis leaves them open.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from . import rims as rm
from . import skeleton as sk
from .features import bilinear
from .lm import least_squares_lm

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .body import Body
    from .camera import Camera
    from .collisions import CollisionModel


@dataclass
class CostConfig:
    n_samples: int = 8            #: samples per rim
    n_image_points: int = 100     #: image edge points drawn per camera per iteration
    n_contour_points: int = 150   #: silhouette-boundary points drawn per camera per iteration
    w_model: float = 1.0
    w_image: float = 0.0          #: image edge points -> model (clothing texture edges mislead it: off by default)
    w_contour: float = 0.5        #: silhouette boundary points (reliable, far cap)
    image_cap: float = 15.0       #: px: edge points further than this from the model are ignored
    contour_cap: float = 120.0    #: px: same for silhouette-boundary points
    contour_robust_px: float = 25.0  #: Cauchy scale for silhouette-boundary distances (px)
    #: model samples clearly outside the silhouette: their distance to it.  Rescues a limb
    #: left hanging where the actor is not; costs a little where the silhouettes have holes
    #: (both measured: docs/benchmarks.md, "Figures formerly in code comments")
    w_outside: float = 0.5
    outside_robust_px: float = 30.0
    #: px: outside distances up to this are not penalised (a rim on the silhouette boundary
    #: is half outside it at the pixel level; only limbs clearly off the silhouette are pulled)
    outside_margin_px: float = 3.0
    image_segments: int = 3       #: straight pieces per projected rim for the image -> model distance
    w_prior: float = 2.0          #: per radian, on joint angles
    sliding: bool = True          #: use the sliding term B of the rim Jacobian
    w_bounds: float = 3.0         #: per radian outside SOFT_BOUNDS_DEG
    #: weak pull of these segments' angles toward the upright rest pose (per radian): the
    #: trunk leans little, clavicles and twists are weakly observed.  0 disables.
    rest_prior: dict[str, float] = field(default_factory=lambda: {
        "abdomen": 1.0, "thorax": 1.0, "l_clavicle": 1.0, "r_clavicle": 1.0,
        "l_upper_arm_twist": 0.3, "r_upper_arm_twist": 0.3, "l_thigh_twist": 0.3, "r_thigh_twist": 0.3})
    robust_px: float = 6.0        #: Cauchy scale of the distances (px); 0 = plain least squares
    #: weight of the model -> image samples of cones that rigid cones model poorly
    cone_weights: dict[str, float] = field(default_factory=lambda: {
        "l_hand": 0.3, "r_hand": 0.3, "l_foot": 0.4, "r_foot": 0.4, "head": 0.6,
        "l_fingers": 0.2, "r_fingers": 0.2})
    #: prior weight multipliers per segment (DOFs the images constrain weakly)
    prior_scale: dict[str, float] = field(default_factory=lambda: {
        "abdomen": 4.0, "l_clavicle": 8.0, "r_clavicle": 8.0, "l_hand": 3.0, "r_hand": 3.0,
        "l_foot": 3.0, "r_foot": 3.0, "l_upper_arm_twist": 2.0, "r_upper_arm_twist": 2.0,
        "l_thigh_twist": 2.0, "r_thigh_twist": 2.0, "neck": 2.0, "head": 1.5})


@dataclass
class CameraObs:
    """What the cost needs of one camera at one frame."""
    cam: Camera                   #: core.camera.Camera
    dmap: np.ndarray              #: (H, W) float32 chamfer map, px
    edge_points: np.ndarray       #: (M, 2) image edge points for the image -> model term
    sil: np.ndarray | None = None  #: (H, W) bool silhouette (reports, sizing)
    contour_points: np.ndarray | None = None  #: (K, 2) silhouette boundary points (image -> model term)
    outside_map: np.ndarray | None = None  #: (H, W) float32 distance to the silhouette (0 inside), px
    #: (n,) index in ``contour_points`` where each closed outline starts (None: one outline)
    contour_starts: np.ndarray | None = None


@dataclass
class Evaluation:
    r: np.ndarray
    J: np.ndarray | None = None
    n_visible: int = 0
    model_dist: list[np.ndarray] = field(default_factory=list)   #: per camera: D at visible samples (px)
    model_cone: list[np.ndarray] = field(default_factory=list)   #: per camera: cone index of each ``model_dist`` entry
    #: per camera: (uv (C,2,N,2), visible (C,2,N))
    projected: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    unexplained_m: float | None = None  #: set by core.tracker.Tracker.evaluate (FrameResult.unexplained_m)


@dataclass
class _CamGeometry:
    """One camera's part of :meth:`ChamferCost._geometry`: the rim samples (``rim``, world
    points ``P`` (C*2*n, 3), visibility ``vis``, indices ``idx`` of the visible ones, their
    pixels ``uv`` and ``uv_all`` (NaN where hidden)), which lie on the image (``inside``), the
    chamfer distance ``d`` and its image gradient ``g``, the cone of each, and the weighted
    robust residuals of the model -> image term (``r_model``, d r / d distance ``dr_model``) and
    of the outside-silhouette term (``r_outside``, ``dr_outside``, gradient ``g_outside``; None
    when off)."""
    rim: object
    P: np.ndarray
    vis: np.ndarray
    idx: np.ndarray
    uv: np.ndarray
    uv_all: np.ndarray
    inside: np.ndarray
    d: np.ndarray
    g: np.ndarray
    cone: np.ndarray
    r_model: np.ndarray
    dr_model: np.ndarray
    r_outside: np.ndarray = None
    dr_outside: np.ndarray = None
    g_outside: np.ndarray = None


def visible_rim_samples(R: np.ndarray, o: np.ndarray, body: Body, cam: Camera,
                        n: int) -> tuple[rm.Rims, np.ndarray, np.ndarray]:
    """Rim samples of every cone in ``cam`` and their visibility.

    R (C,3,3), o (C,3) cone frames in world.  Returns (Rims, P (C*2*n, 3) world points,
    vis (C*2*n,) bool: the rim exists, the point is in front of the camera and no other
    cone hides it).
    """
    return visible_rim_samples_all(R, o, body, [cam], n)[0]


def visible_rim_samples_all(R: np.ndarray, o: np.ndarray, body: Body, cams: Sequence[Camera],
                            n: int) -> list[tuple[rm.Rims, np.ndarray, np.ndarray]]:
    """:func:`visible_rim_samples` for several cameras at once (one rim and one occlusion
    computation for all of them): a list of (Rims, P, vis), one per camera of ``cams``."""
    if not len(cams):
        return []
    centres = np.array([c.center for c in cams], float).reshape(-1, 3)
    rims = rm.compute_rims(R, o, body.a, body.b, body.k, body.h, centres, n=n)
    C = len(body)
    own = np.repeat(np.arange(C), 2 * n)
    Ps, cands = [], []
    for v, cam in enumerate(cams):
        P = rims.P[v].reshape(-1, 3)
        valid = np.repeat(rims.valid[v].reshape(-1), n)
        Ps.append(P)
        cands.append(valid & (cam.to_camera(P)[:, 2] > 0.05))
    cand = np.concatenate(cands)
    hidden = np.zeros(len(cand), bool)
    if cand.any():
        Pall = np.concatenate(Ps)
        centre = np.repeat(centres, [len(P) for P in Ps], axis=0)
        hidden[cand] = rm.segment_occluded(centre[cand], Pall[cand], R, o, body.a, body.b, body.k, body.h,
                                           own=np.tile(own, len(cams))[cand])
    out, start = [], 0
    for v, P in enumerate(Ps):
        sl = slice(start, start + len(P))
        out.append((rm.rims_of(rims, v), P, cand[sl] & ~hidden[sl]))
        start += len(P)
    return out


#: soft anatomical bounds (degrees) on joint angles, generous: a hinge penalty outside.
#: Keeps unobservable DOFs (twists of near-round cones, hands, feet) from wandering into
#: flipped, equivalent configurations.  Signs follow core.skeleton (knee flexes with -x).
SOFT_BOUNDS_DEG = {
    "abdomen.x": (-40, 60), "thorax.y": (-40, 40), "thorax.z": (-45, 45),
    "neck.x": (-50, 50), "neck.y": (-50, 50), "head.x": (-60, 60), "head.y": (-50, 50), "head.z": (-90, 90),
    "l_clavicle.y": (-20, 45), "r_clavicle.y": (-20, 45),
    "l_upper_arm.x": (-90, 200), "r_upper_arm.x": (-90, 200),
    "l_upper_arm.y": (-190, 40), "r_upper_arm.y": (-40, 190),
    "l_upper_arm_twist.z": (-100, 100), "r_upper_arm_twist.z": (-100, 100),
    "l_forearm.x": (-5, 160), "r_forearm.x": (-5, 160), "l_forearm.z": (-120, 120), "r_forearm.z": (-120, 120),
    "l_hand.x": (-80, 90), "r_hand.x": (-80, 90), "l_hand.y": (-45, 45), "r_hand.y": (-45, 45),
    "l_thigh.x": (-45, 140), "r_thigh.x": (-45, 140), "l_thigh.y": (-70, 35), "r_thigh.y": (-35, 70),
    "l_thigh_twist.z": (-70, 70), "r_thigh_twist.z": (-70, 70),
    "l_shin.x": (-150, 5), "r_shin.x": (-150, 5), "l_shin.z": (-40, 40), "r_shin.z": (-40, 40),
    "l_foot.x": (-70, 40), "r_foot.x": (-70, 40), "l_foot.z": (-40, 40), "r_foot.z": (-40, 40),
}


def soft_bounds() -> tuple[np.ndarray, np.ndarray]:
    lo = np.full(sk.N_ANGLES, -np.inf)
    hi = np.full(sk.N_ANGLES, np.inf)
    for n, (a, b) in SOFT_BOUNDS_DEG.items():
        k = sk.DOF[n] - sk.N_ROOT
        lo[k], hi[k] = np.radians(a), np.radians(b)
    return lo, hi


def bounds_excess(angles: np.ndarray, lo: np.ndarray | None = None,
                  hi: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """How far (radians) each joint angle (N_ANGLES,) lies above / below its soft bounds:
    ``(over, under)``, both >= 0.  ``lo``, ``hi`` default to :func:`soft_bounds`."""
    if lo is None or hi is None:
        lo, hi = soft_bounds()
    return np.maximum(angles - hi, 0.0), np.maximum(lo - angles, 0.0)


def robust(d: ArrayLike, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Cauchy-robust residual of non-negative distances: r = s sqrt(log(1 + (d/s)^2)).

    Returns (r, dr/dd).  r ~ d for d << s; far outliers (clothing edges, clutter,
    poorly segmented hands) grow only logarithmically.  scale <= 0: r = d.
    """
    d = np.asarray(d, float)
    if scale <= 0:
        return d, np.ones_like(d)
    q = (d / scale) ** 2
    r = scale * np.sqrt(np.log1p(q))
    with np.errstate(invalid="ignore", divide="ignore"):
        dr = np.where(r > 1e-12, d / ((1 + q) * np.where(r > 1e-12, r, 1.0)), 1.0)
    return r, dr


class ChamferCost:
    """Residuals and Jacobian of the contour distance for one frame."""

    def __init__(self, skel: sk.Skeleton, body: Body, obs: Sequence[CameraObs], config: CostConfig | None = None,
                 prior: ArrayLike | None = None, prior_weight_mask: ArrayLike | None = None,
                 collisions: CollisionModel | None = None) -> None:
        self.skel, self.body, self.obs = skel, body, obs
        self.cfg = config or CostConfig()
        self.prior = np.zeros(sk.N_DOF) if prior is None else np.asarray(prior, float)
        pm = np.ones(sk.N_DOF) if prior_weight_mask is None else np.asarray(prior_weight_mask, float)
        pm[:sk.N_ROOT] = 0.0
        for k, (seg, _) in enumerate(sk.ANGLE_DOFS):
            pm[sk.N_ROOT + k] *= self.cfg.prior_scale.get(sk.SEGMENT_NAMES[seg], 1.0)
        self.cone_w = np.array([self.cfg.cone_weights.get(n, 1.0) for n in body.names])
        self.lo, self.hi = soft_bounds()
        self.rest_w = np.array([self.cfg.rest_prior.get(sk.SEGMENT_NAMES[seg], 0.0)
                                for seg, _ in sk.ANGLE_DOFS])
        self.joint_targets = None      #: optional (segments (J,), positions (J, 3)) 3-D joint term
        self.point_targets = None      #: optional (segments (T,), local points (T, 3), targets (T, 3), weights (T,))
        self.collisions = collisions   #: optional core.collisions.CollisionModel (repulsion term)
        self.prior_w = pm * self.cfg.w_prior
        self.subsets = None
        self._geo = None               #: (key, geometry) of the last evaluated (pose, x)
        #: per camera, the chamfer map's largest value: the distance of samples off the image
        self._dmap_max = [float(ob.dmap.max()) if ob.dmap.size else 0.0 for ob in obs]

    def set_joint_targets(self, joints: Mapping[str, ArrayLike], weight: float) -> None:
        """Pull joints (dict H-Anim name -> (3,) metres) toward given positions, ``weight`` per metre."""
        names = [n for n in joints if n in sk.JOINT_SEGMENT]
        self.joint_targets = (np.array([sk.JOINT_SEGMENT[n] for n in names]),
                              np.array([joints[n] for n in names], float), weight / np.sqrt(max(len(names), 1)))

    def set_point_targets(self, segs: ArrayLike, local: ArrayLike, targets: ArrayLike, weights: ArrayLike) -> None:
        """Pull points fixed in segments toward 3-D targets (the particle filters' coupling,
        docs/method.md §10): residual ``w_t (O_t - E_t)`` with O_t = segment origin + R local_t.

        segs (T,) segment indices, local (T, 3) m in the segment frames, targets (T, 3) m,
        weights (T,) per metre."""
        segs = np.asarray(segs, int).reshape(-1)
        if len(segs) == 0:
            self.point_targets = None
            return
        self.point_targets = (segs, np.asarray(local, float).reshape(-1, 3),
                              np.asarray(targets, float).reshape(-1, 3), np.asarray(weights, float).reshape(-1))

    def draw_subsets(self, rng: np.random.Generator) -> None:
        """Draw the random image-point subsets (re-drawn each LM iteration): per camera a
        list of (points (M, 2), weight, cap)."""
        cfg = self.cfg
        out = []
        for ob in self.obs:
            sets = []
            for pts, n, w, cap, rob in (
                    (ob.edge_points, cfg.n_image_points, cfg.w_image, cfg.image_cap, cfg.robust_px),
                    (ob.contour_points, cfg.n_contour_points, cfg.w_contour, cfg.contour_cap,
                     cfg.contour_robust_px)):
                if pts is None or w <= 0:
                    continue
                m = len(pts)
                k = min(n, m)
                if k:
                    sets.append((pts[rng.choice(m, k, replace=False)], w, cap, rob))
            out.append(sets)
        self.subsets = out

    def _geometry(self, pose, x):
        """What the residuals need that the image-point subsets do not change: the
        kinematics, per camera the visible rim samples, their pixels
        and the model -> image / outside-silhouette terms (:class:`_CamGeometry`), and the
        collision residuals with their Jacobian (None without collisions).  Kept for the last
        ``(pose, x)``: the LM's Jacobian evaluation at an accepted step's point (after its
        subsets are re-drawn) reuses the trial's."""
        x = np.asarray(x, float)
        body = self.body
        key = (pose.root_R.tobytes(), pose.root_t.tobytes(), pose.angles.tobytes(), x.tobytes(),
               body.a.tobytes(), body.b.tobytes(), body.k.tobytes(), body.h.tobytes())
        if self._geo is not None and self._geo[0] == key:
            return self._geo[1]
        cfg = self.cfg
        kin = sk.forward_kinematics(self.skel, pose, x)
        R, o = body.world_frames(kin)
        N = cfg.n_samples
        cams = []
        for ci, (ob, (rim, P, vis)) in enumerate(zip(self.obs, visible_rim_samples_all(
                R, o, body, [ob.cam for ob in self.obs], N))):
            cam = ob.cam
            idx = np.nonzero(vis)[0]
            uv = cam.project(P[idx])
            uv_all = np.full((len(P), 2), np.nan)
            uv_all[idx] = uv
            Hh, Ww = ob.dmap.shape
            inside = (uv[:, 0] >= 0) & (uv[:, 0] <= Ww - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= Hh - 1)
            d, g = bilinear(ob.dmap, uv)
            # outside the image: treat as a maximal distance with no gradient
            d = np.where(inside, d, self._dmap_max[ci])
            g[~inside] = 0.0
            cone = idx // (2 * N)
            wm = cfg.w_model / np.sqrt(max(len(idx), 1)) * self.cone_w[cone]
            rd, dr = robust(d, cfg.robust_px)
            cg = _CamGeometry(rim=rim, P=P, vis=vis, idx=idx, uv=uv, uv_all=uv_all, inside=inside, d=d,
                              g=g, cone=cone, r_model=wm * rd, dr_model=wm * dr)
            # model samples outside the silhouette are pulled back into it
            if ob.outside_map is not None and cfg.w_outside > 0 and len(idx):
                do, go = bilinear(ob.outside_map, uv)
                beyond = inside & (do > cfg.outside_margin_px)
                do = np.where(beyond, do - cfg.outside_margin_px, 0.0)
                go[~beyond] = 0.0
                wo = cfg.w_outside / np.sqrt(max(len(idx), 1)) * self.cone_w[cone]
                ro, dro = robust(do, cfg.outside_robust_px)
                cg.r_outside, cg.dr_outside, cg.g_outside = wo * ro, wo * dro, go
            cams.append(cg)
        coll = self.collisions.residuals(kin, body) if self.collisions is not None else None
        geo = (kin, cams, coll)
        self._geo = (key, geo)
        return geo

    def __call__(self, pose: sk.Pose, x: np.ndarray, jac: bool = True, keep_projection: bool = False) -> Evaluation:
        """The residuals ``ev.r`` (m,) at ``pose`` displaced by ``x`` (44,), and with ``jac``
        their Jacobian ``ev.J`` (m, 44); an :class:`Evaluation`."""
        cfg, body = self.cfg, self.body
        kin, cams, coll = self._geometry(pose, x)
        twists = kin.segment_twists(body.seg) if jac else None
        C = len(body)
        N = cfg.n_samples
        rs, Js = [], []
        ev = Evaluation(r=None)
        for ci, (ob, cg) in enumerate(zip(self.obs, cams)):
            idx, inside = cg.idx, cg.inside
            rs.append(cg.r_model)
            ev.model_dist.append(cg.d[inside])
            ev.model_cone.append(cg.cone[inside])
            ev.n_visible += int(inside.sum())
            duv = None
            if jac:
                _, Juv = ob.cam.project_jacobian(cg.P[idx])
                dP = rm.rim_point_jacobian(cg.rim, twists, sliding=cfg.sliding).reshape(-1, 3, sk.N_DOF)[idx]
                duv = Juv @ dP                                       # (n, 2, D)
                Js.append(cg.dr_model[:, None] * (cg.g[:, None, :] @ duv)[:, 0])
            if cg.r_outside is not None:
                rs.append(cg.r_outside)
                if jac:
                    Js.append(cg.dr_outside[:, None] * (cg.g_outside[:, None, :] @ duv)[:, 0])
            # image -> model
            if self.subsets is not None and len(idx) > 1:
                for Y, w, cap, rob in self.subsets[ci]:
                    r2, J2 = self._image_to_model(Y, w, cap, rob, cg.uv_all.reshape(C, 2, N, 2),
                                                  cg.vis.reshape(C, 2, N), idx, duv)
                    rs.append(r2)
                    if jac:
                        Js.append(J2)
            if keep_projection:
                ev.projected.append((cg.uv_all.reshape(C, 2, N, 2), cg.vis.reshape(C, 2, N)))
        # prior
        rp = self.prior_w * (x - self.prior)
        rs.append(rp)
        if jac:
            Js.append(np.diag(self.prior_w))
        if coll is not None:
            rc, Jc = coll
            rs.append(rc)
            if jac:
                Js.append(Jc)
        if self.joint_targets is not None:
            segs, T, wj = self.joint_targets
            Pj = kin.o[segs]
            rs.append(wj * (Pj - T).ravel())
            if jac:
                Js.append(wj * kin.point_jacobian(Pj, segs).reshape(-1, sk.N_DOF))
        if self.point_targets is not None:
            segs, loc, T, wt = self.point_targets
            O = kin.o[segs] + np.einsum("tij,tj->ti", kin.R[segs], loc)
            rs.append((wt[:, None] * (O - T)).ravel())
            if jac:
                Js.append((wt[:, None, None] * kin.point_jacobian(O, segs)).reshape(-1, sk.N_DOF))
        if self.rest_w.any():
            rs.append(self.rest_w * (pose.angles + x[sk.N_ROOT:]))
            if jac:
                Jr = np.zeros((sk.N_ANGLES, sk.N_DOF))
                Jr[np.arange(sk.N_ANGLES), sk.N_ROOT + np.arange(sk.N_ANGLES)] = self.rest_w
                Js.append(Jr)
        # soft anatomical bounds on the absolute angles
        if cfg.w_bounds > 0:
            over, under = bounds_excess(pose.angles + x[sk.N_ROOT:], self.lo, self.hi)
            rs.append(cfg.w_bounds * (over + under))
            if jac:
                Jb = np.zeros((sk.N_ANGLES, sk.N_DOF))
                k = np.arange(sk.N_ANGLES)
                Jb[k, sk.N_ROOT + k] = cfg.w_bounds * ((over > 0).astype(float) - (under > 0))
                Js.append(Jb)
        ev.r = np.concatenate(rs)
        if jac:
            ev.J = np.concatenate(Js, axis=0)
        return ev

    def _image_to_model(self, Y, weight, cap, rob, uv, vis, idx, duv):
        """Distances from image points Y (M, 2) to the visible projected rim polylines."""
        cfg = self.cfg
        N = uv.shape[2]
        st = max(1, int(np.ceil((N - 1) / cfg.image_segments)))
        knots = np.arange(0, N, st)
        if knots[-1] != N - 1:
            knots = np.append(knots, N - 1)
        k0s, k1s = knots[:-1], knots[1:]
        seg_ok = vis[:, :, k0s] & vis[:, :, k1s]                     # (C, 2, nseg)
        ci, ri, kk = np.nonzero(seg_ok)
        if len(ci) == 0:
            return np.zeros(0), np.zeros((0, sk.N_DOF))
        si, si1 = k0s[kk], k1s[kk]
        q0 = uv[ci, ri, si]
        e = uv[ci, ri, si1] - q0                                     # (S, 2)
        ex, ey = e[:, 0], e[:, 1]
        ee = np.maximum(ex * ex + ey * ey, 1e-12)
        wx = Y[:, 0:1] - q0[:, 0]                                    # (M, S): Y - q0
        wy = Y[:, 1:2] - q0[:, 1]
        we = wx * ex + wy * ey
        s = np.clip(we / ee, 0.0, 1.0)                               # (M, S)
        dist2 = wx * wx + wy * wy - 2 * s * we + s * s * ee
        best = np.argmin(dist2, axis=1)
        m_idx = np.arange(len(Y))
        sb = s[m_idx, best]
        diff = np.stack([wx[m_idx, best], wy[m_idx, best]], axis=1) - sb[:, None] * e[best]
        dist = np.sqrt(np.maximum(dist2[m_idx, best], 0.0))
        keep = dist < cap
        wi = weight / np.sqrt(max(len(Y), 1))
        rd, dr = robust(np.where(keep, dist, 0.0), rob)
        r = wi * rd
        if duv is None:
            return r, None
        # flat sample index -> row in duv
        base = (ci * 2 + ri) * N
        pos = np.full(uv.shape[0] * 2 * N, -1)
        pos[idx] = np.arange(len(idx))
        k0 = pos[base[best] + si[best]]
        k1 = pos[base[best] + si1[best]]
        # d dist / d q = -diff / dist at the closest point q = (1 - s) q0 + s q1
        g = (wi * dr / np.maximum(dist, 1e-9))[:, None] * -diff      # (M, 2)
        g0, g1 = (1 - sb)[:, None] * g, sb[:, None] * g
        J = (g0[:, 0:1] * duv[k0, 0] + g0[:, 1:2] * duv[k0, 1]
             + g1[:, 0:1] * duv[k1, 0] + g1[:, 1:2] * duv[k1, 1])
        J[~keep | (dist < 1e-9)] = 0.0
        return r, J


def levenberg_marquardt(cost: ChamferCost, pose: sk.Pose, free: np.ndarray, x0: ArrayLike | None = None,
                        max_iter: int = 20, rng: np.random.Generator | None = None, tol: float = 1e-4,
                        lam0: float = 1e-3, redraw: bool = True) -> tuple[np.ndarray, dict[str, Any]]:
    """Minimise ``|cost(pose, x).r|^2`` over the DOFs ``free`` (bool (44,)).

    LM with Marquardt's diagonal scaling (:func:`core.lm.least_squares_lm`) so that the
    image-point subsets can be re-drawn at every iteration as the thesis does (its
    ``on_iteration`` hook; ``redraw=False``: drawn once): a trial step is accepted by
    comparing costs on the *same* subsets.  Damping: ``lam0``, x4 after a rejected step,
    /3 (at least 1e-7) after an accepted one, 8 trials per iteration; stops when no trial
    lowers the cost, or when an accepted step lowers it by less than ``tol`` (relative)
    and moves no DOF by 1e-3 or more.  Returns (x (44,), info dict: iterations,
    evaluations, cost_history, lambda).
    """
    rng = rng or np.random.default_rng(0)
    x = np.zeros(sk.N_DOF) if x0 is None else np.asarray(x0, float).copy()
    fi = np.nonzero(free)[0]

    def full(z):                 # the free DOFs z (len(fi),) into the 44-vector
        xf = x.copy()
        xf[fi] = z
        return xf

    def fun(z, jac):
        ev = cost(pose, full(z), jac=jac)
        return ev.r, (ev.J[:, fi] if jac else None)

    def redraw_subsets(_z):
        if redraw or cost.subsets is None:
            cost.draw_subsets(rng)

    z, info = least_squares_lm(fun, x[fi], max_iter=max_iter, max_trials=8, lam0=lam0, lam_up=4.0,
                               lam_down=3.0, lam_min=1e-7, diag_floor=1e-9, ftol=tol, xtol=1e-3,
                               on_iteration=redraw_subsets)
    # "iterations" as before the shared solver: 1 for max_iter=0 too
    return full(z), {"iterations": max(info["iterations"], 1), "evaluations": info["evaluations"],
                     "cost_history": info["cost_history"], "lambda": info["lambda"]}
