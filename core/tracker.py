"""Per-frame tracking: prediction, hierarchical fit, loss of track (docs/method.md §7-8; thesis §5.3-5.5).

* :func:`fit_skeleton_to_joints`, :func:`fit_pose_to_joints` (the chain sized and posed
  from 3-D joint centres) live in ``core.joint_fit``, imported here as before.
* :class:`Tracker` fits each frame to the images: from the prediction, LM over all
  DOF; the first frame is fitted hierarchically (root only, then trunk and limb roots,
  then everything, thesis fig 5.29-5.30).
* Confidence: every FrameResult carries a per-joint confidence in [0, 1] from the same
  evaluation as the loss-of-track figures (``core.confidence``).
* Loss of track: a frame is *lost* when the whole model is off the images (the median
  model-to-image distance of the visible contour samples exceeds ``lost_residual_px``,
  the fraction of visible samples within ``near_px`` of an image contour falls below
  ``lost_fraction``, or the silhouettes' outline near the model below ``lost_coverage``),
  or when one limb is lost (``lost_outline``, ``lost_limb_ratio``; docs/method.md §7.2).
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial import cKDTree

from . import body as bd
from . import skeleton as sk
from .confidence import frame_confidence, weakest_limb
from .cost import ChamferCost, CostConfig, levenberg_marquardt, soft_bounds
from .hierarchy import ALL, HIERARCHY
from .joint_fit import (MEASURED_LENGTHS, fit_pose_to_joints, fit_skeleton_to_joints,  # noqa: F401
                        length_mismatch, root_from_joints)
from .orientation import reinitialise
from .sizing import silhouette_width_sizing

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .cost import CameraObs, Evaluation


def contour_coverage(obs: Sequence[CameraObs], ev: Evaluation, tol_px: float) -> float:
    """Fraction of silhouette-boundary points within ``tol_px`` of a visible projected rim
    sample, over all cameras (the part of the actor's outline the model explains).  A limb
    the model has lost leaves its outline unexplained even when the remaining contours fit."""
    return outline_check(obs, ev, tol_px)[0]


def _longest_unexplained(hit, points, starts):
    """Length (px, along the outline) of the longest run of False in ``hit`` (bool (K,))
    over ``points`` ((K, 2), in order along closed outlines that begin at ``starts``),
    counted round each outline; outlines without a single True (a blob the model does not
    touch at all: not the actor's outline) are left out."""
    best = 0.0
    bounds = list(starts) + [len(hit)]
    for a, b in zip(bounds[:-1], bounds[1:]):
        h = hit[a:b]
        if len(h) < 2 or h.all() or not h.any():
            continue
        r = -int(np.argmax(h))                      # start on an explained point: runs do not wrap
        h, P = np.roll(h, r), np.roll(points[a:b], r, axis=0)
        gap = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)   # each point to the next
        run = np.cumsum(np.where(h, 0.0, gap))
        first = np.flatnonzero(~h & h[np.arange(len(h)) - 1])     # h[0] is True: first >= 1
        last = np.flatnonzero(~h & np.r_[h[1:], True])
        best = max(best, float((run[last] - run[first - 1]).max()))
    return best


def outline_check(obs: Sequence[CameraObs], ev: Evaluation, tol_px: float) -> tuple[float, list[float]]:
    """How much of the silhouettes' outline the model at ``ev`` explains.

    Returns ``(coverage, runs)``: ``coverage`` is :func:`contour_coverage`, the fraction of
    silhouette-boundary points (about 400 per camera) within ``tol_px`` of a visible rim
    sample; ``runs`` (one per camera, px; 0 without a silhouette) the longest unbroken
    stretch of one outline that no visible rim sample comes within ``tol_px`` of (see
    :func:`_longest_unexplained`).  Rigid cones miss a real body's outline in short
    stretches everywhere (the top of the head, the feet, the shoulders' slope); a limb the
    model has lost leaves a long one, as long as the limb, in every camera that sees it
    (docs/method.md §7.2)."""
    hit = tot = 0
    runs = []
    for ob, (uv, vis) in zip(obs, ev.projected):
        Y = ob.contour_points
        if Y is None or len(Y) == 0:
            runs.append(0.0)
            continue
        step = max(1, len(Y) // 400)
        Y = Y[::step]
        pair = vis[:, :, :-1] & vis[:, :, 1:]
        a, b = uv[:, :, :-1][pair], uv[:, :, 1:][pair]
        t = np.linspace(0, 1, 5)[:, None, None]
        Q = np.concatenate([uv[vis], (a[None] * (1 - t) + b[None] * t).reshape(-1, 2)])
        tot += len(Y)
        if len(Q) == 0:
            runs.append(0.0)
            continue
        d, _ = cKDTree(Q).query(Y, distance_upper_bound=tol_px)
        h = np.isfinite(d)
        hit += int(h.sum())
        st = np.zeros(1, int) if ob.contour_starts is None else -(-np.asarray(ob.contour_starts) // step)
        runs.append(_longest_unexplained(h, Y, np.unique(np.clip(st, 0, len(h)))))
    return (hit / tot if tot else 1.0), runs


@dataclass
class TrackerConfig:
    cost: CostConfig = field(default_factory=CostConfig)
    max_iter: int = 12
    init_iter: int = 10
    #: prediction = last pose + damping * last velocity; 0 (constant position) tracked the
    #: studio takes best: the velocity of a noisy fit overshoots
    prediction_damping: float = 0.0
    lost_residual_px: float = 6.0
    near_px: float = 3.0
    #: a gross test, like ``lost_coverage``: a model shifted 5 cm or turned 20 degrees off
    #: the actor leaves at most a quarter of its samples near a contour, while good frames
    #: keep 54-73% on renders and 36-47% on real footage (docs/benchmarks.md, 2026-12-19)
    lost_fraction: float = 0.3
    w_init_joints: float = 300.0    #: per metre, 3-D init-joint term on the first frame
    #: a frame is lost when less than this fraction of the silhouettes' outline is near a
    #: visible model contour (:func:`contour_coverage`): the whole model off the images
    lost_coverage: float = 0.65
    #: ... or when a limb is lost: in at least two cameras, an unbroken stretch of the
    #: outline longer than this fraction of the actor's stature is unexplained
    #: (:func:`outline_check`; 0.3 m for a 1.75 m actor, longer than a forearm, 0.146 of
    #: the stature; the cones' misfit of a real body, at the head, feet and shoulders,
    #: leaves shorter stretches) ...
    lost_outline: float = 0.17
    #: ... while one limb's image support is below this fraction of the other limbs'
    #: (``core.confidence.weakest_limb``; a shadow or a passer-by joined to the silhouette
    #: leaves outline unexplained too, but every limb of the model supported).  How both
    #: were chosen: docs/benchmarks.md, 2026-12-19
    lost_limb_ratio: float = 0.6
    #: ... or while the model's rims are poorly supported as a whole (near fraction under
    #: this): a model fitted onto the silhouettes turned the wrong way explains much of
    #: them with every limb alike (the gross tests above do not see it; 0.4 was the near
    #: fraction's own threshold before, which flags good frames of real footage alone)
    lost_outline_near: float = 0.4
    #: multiplies ``near_px``, ``lost_residual_px`` (and the automatic start's refusal
    #: threshold): they were set where the actor is 230-410 px tall; None = 1 (the pipeline
    #: entry points set it from the cameras for larger actors, core.pipeline.pixel_scale)
    pixel_scale: float | None = None
    seed: int = 0
    collisions: bool = True         #: repulsion between cones in the fit (thesis ch. 7)
    oriented_edges: bool = False    #: refine each frame on model-based oriented edges (slower)
    recover: bool = True            #: hierarchical re-fit of frames flagged lost
    size_from_silhouettes: bool = True   #: scale cone girths to the silhouettes on the first frame
    particle_filters: bool = False  #: hands / feet / head colour particle filters pull the fit (thesis ch. 8)
    pf_weight: float = 15.0         #: per metre, coupling of a confident filter estimate
    fps: float = 30.0               #: frame rate of the take (the filters' time step)
    #: mirror hypotheses tried after every frame's fit: each DOF negated (when the mirror
    #: lies within its soft bounds and the angle is at least ``flip_min_deg``), refitted,
    #: kept when it explains the images better (coverage + near fraction).  The forward /
    #: backward swing of an arm projects alike in cameras in front of and behind the
    #: actor, and an elbow bent backwards follows a forearm bent forwards in side views:
    #: both are local minima the fit does not leave (what this gains on the tall walker:
    #: docs/benchmarks.md, "Figures formerly in code comments").  Empty: off.
    limb_flips: tuple[str, ...] = ("l_upper_arm.x", "r_upper_arm.x", "l_forearm.x", "r_forearm.x")
    flip_min_deg: float = 2.0
    flip_iter: int = 8              #: LM iterations of each mirror hypothesis' refit
    #: folded-arm hypotheses: a DOF of ``relax_dofs`` whose mirror lies outside its soft
    #: bounds (an elbow bends one way only) is tried nearly straight instead, at a quarter
    #: of its angle, when it is bent by more than ``relax_min_deg`` (degrees; 0: never): a
    #: forearm lost from the silhouettes folds into the trunk, where they cannot tell
    #: (what this gains on the short-sleeved actor: docs/benchmarks.md).  Empty: off.
    relax_dofs: tuple[str, ...] = ("l_upper_arm.x", "r_upper_arm.x", "l_forearm.x", "r_forearm.x")
    relax_min_deg: float = 30.0
    #: frames in a row still lost after the hierarchical recovery before the tracker
    #: re-initialises (core.orientation.reinitialise: root re-found from the visual hull, yaw
    #: searched around the last good heading, from the last good angles and the generic
    #: A-pose); 0 disables
    reinit_after: int = 3

    @property
    def px(self) -> float:
        """``pixel_scale`` with None read as 1: what the pixel tolerances are multiplied by."""
        return self.pixel_scale or 1.0


def config_from_switches(collisions: bool = True, oriented_edges: bool = False, particle_filters: bool = False,
                         sizing: bool = True, mirror_hypotheses: bool = True, straighten: bool = True,
                         reinit: bool = True, **kw: Any) -> TrackerConfig:
    """TrackerConfig from the user-facing on / off switches (the Track panel's and the
    command line's): ``mirror_hypotheses``, ``straighten`` and ``reinit`` switch the
    default ``limb_flips`` / ``relax_dofs`` / ``reinit_after`` on or off; ``kw`` go to
    TrackerConfig as they are."""
    d = TrackerConfig()
    return TrackerConfig(collisions=collisions, oriented_edges=oriented_edges,
                         particle_filters=particle_filters, size_from_silhouettes=sizing,
                         limb_flips=d.limb_flips if mirror_hypotheses else (),
                         relax_dofs=d.relax_dofs if straighten else (),
                         reinit_after=d.reinit_after if reinit else 0, **kw)


def _loss_score(r):
    """Lower is better: unexplained silhouette outline (x 20) + median residual (px)."""
    return (1 - r.coverage) * 20 + r.residual_px + (0 if np.isfinite(r.residual_px) else 1e9)


@dataclass
class FrameResult:
    pose: sk.Pose
    residual_px: float            #: median model -> image distance of visible samples
    near_fraction: float          #: fraction of visible samples within near_px of a contour
    lost: bool
    iterations: int
    seconds: float = 0.0
    coverage: float = 1.0         #: fraction of silhouette-boundary points near a visible model contour
    #: the second longest, over the cameras, of each camera's longest unexplained stretch of
    #: silhouette outline (:func:`outline_check`), metres at the actor's distance
    unexplained_m: float = 0.0
    lost_limb: str | None = None  #: the limb (core.confidence.LIMB_JOINTS) found lost, if the outline test said so
    penetration_m: float = 0.0    #: deepest interpenetration between non-adjacent cones
    recovered: bool = False       #: this frame was re-fitted after being flagged lost
    coupled: tuple[str, ...] = ()  #: targets of the particle filters that pulled this frame's fit
    flipped: tuple[str, ...] = ()  #: mirror hypotheses (TrackerConfig.limb_flips) kept this frame
    straightened: tuple[str, ...] = ()  #: folded-arm hypotheses (TrackerConfig.relax_dofs) kept this frame
    reinitialised: bool = False   #: re-initialised from the visual hull after a run of lost frames
    #: (15,) per ``core.joints.TRC_JOINTS`` joint, in [0, 1]: how well the images support
    #: the segments meeting there (``core.confidence.frame_confidence``); None if not evaluated
    joint_confidence: np.ndarray | None = None
    cone_confidence: np.ndarray | None = None  #: (C,) per cone of the body, the same support


class Tracker:
    """Frame-by-frame tracker.  ``track(obs)`` consumes one frame's CameraObs list."""

    def __init__(self, skel: sk.Skeleton, body: bd.Body, config: TrackerConfig | None = None) -> None:
        self.skel, self.body = skel, body
        self.cfg = config or TrackerConfig()
        self.rng = np.random.default_rng(self.cfg.seed)
        self.history = []        # absolute pose vectors of the last frames
        self.last_good = None    # last pose not flagged lost
        self.collisions = None
        self.limbs = None        # core.limb_filters.LimbFilters once started (particle_filters)
        self.coupling = None     # this frame's filter targets used in the fit
        self.lost_run = 0        # frames in a row flagged lost (after recovery)
        self.stature = bd.stature(skel)
        self._new_collisions()

    def predict(self) -> sk.Pose:
        h = self.history
        if not h:
            raise RuntimeError("tracker not initialised")
        cur = h[-1]
        if len(h) < 2:
            return cur.copy()
        prev = h[-2]
        d = self.cfg.prediction_damping
        dR = cur.root_R @ prev.root_R.T
        R = sk.expm_so3(d * sk.logm_so3(dR)) @ cur.root_R
        return sk.Pose(R, cur.root_t + d * (cur.root_t - prev.root_t),
                       cur.angles + d * (cur.angles - prev.angles))

    def evaluate(self, obs: Sequence[CameraObs], pose: sk.Pose) -> tuple[float, float, float, Evaluation]:
        """(median model->image distance px, fraction of visible samples near a contour,
        fraction of silhouette-boundary points near a visible model contour, Evaluation).
        ``Evaluation.unexplained_m`` is set: :attr:`FrameResult.unexplained_m`."""
        cost = ChamferCost(self.skel, self.body, obs, self.cfg.cost)
        ev = cost(pose, np.zeros(sk.N_DOF), jac=False, keep_projection=True)
        ev.unexplained_m = float("inf")
        d = np.concatenate(ev.model_dist) if ev.model_dist else np.zeros(0)
        if len(d) == 0:
            return float("inf"), 0.0, 0.0, ev
        near = self.cfg.near_px * self.cfg.px
        cov, runs = outline_check(obs, ev, 2 * near)
        metres = []
        for ob, run in zip(obs, runs):
            depth = (ob.cam.R @ pose.root_t + ob.cam.t)[2]
            if depth > 0:
                metres.append(run * depth / ob.cam.K[0, 0])
        ev.unexplained_m = sorted(metres)[-2] if len(metres) >= 2 else 0.0
        return float(np.median(d)), float(np.mean(d < near)), cov, ev

    def fit(self, obs: Sequence[CameraObs], pose: sk.Pose, free: np.ndarray = ALL, iters: int | None = None,
            prior_pose: sk.Pose | None = None, joints: Mapping[str, ArrayLike] | None = None,
            points: tuple[ArrayLike, ArrayLike, ArrayLike, ArrayLike] | None = None,
            ) -> tuple[sk.Pose, dict[str, Any]]:
        """LM fit of ``pose`` to one frame over the DOFs ``free``; returns (pose, info).

        ``joints`` (dict name -> (3,)) adds a 3-D joint term (the init joints on the first
        frame); ``points`` (segments, local points, targets, weights) the particle filters'
        coupling (``ChamferCost.set_point_targets``)."""
        base = pose
        prior = np.zeros(sk.N_DOF)
        if prior_pose is not None:
            prior[6:] = prior_pose.angles - base.angles
        cost = ChamferCost(self.skel, self.body, obs, self.cfg.cost, prior=prior,
                           collisions=self.collisions)
        if joints is not None:
            cost.set_joint_targets(joints, self.cfg.w_init_joints)
        if points is not None:
            cost.set_point_targets(*points)
        x, info = levenberg_marquardt(cost, base, free, max_iter=iters or self.cfg.max_iter,
                                      rng=self.rng)
        return base.apply(x), info

    def initialise(self, obs: Sequence[CameraObs], pose: sk.Pose, joints: Mapping[str, ArrayLike] | None = None,
                   images: Sequence[np.ndarray] | None = None,
                   progress: Callable[[float, str], object] | None = None) -> FrameResult:
        """Hierarchical fit on the first frame, starting from ``pose`` (thesis fig 5.29-5.30):
        root only, then trunk and limb roots, then the rest.  ``joints`` (the init joints, if
        the user gave them) stay in the fit as a 3-D term, so the first pose honours them.

        With ``size_from_silhouettes`` the cone girths are then scaled to the silhouettes
        (``core.sizing.silhouette_width_sizing``) and the frame refitted, twice; the sized
        body is ``self.body`` from then on (frozen for the take).

        With ``particle_filters`` and the frame's ``images`` the hand, foot and head filters
        learn their appearance on the fitted pose and start there.

        ``progress``: optional callable(fraction in [0, 1], message), called before each
        level of each pass; it may raise to stop the fit there (a job's cancel).  It changes
        nothing in the fit."""
        sizing = self.cfg.size_from_silhouettes and any(ob.sil is not None for ob in obs)
        passes = 3 if sizing else 1
        n = len(HIERARCHY)

        def stage(p):        # pass p's step(level) callback for _initialise, or None
            if progress is None:
                return None
            return lambda level: progress((p * n + level) / (passes * n),
                                          f"fit level {level + 1}/{n}" + (f", sizing pass {p}" if p else ""))
        res = self._initialise(obs, pose, joints, step=stage(0))
        if sizing:
            for p in range(1, passes):
                body, _ = silhouette_width_sizing(self.skel, self.body, [(res.pose, obs)])
                self.set_body(body)
                res = self._initialise(obs, res.pose, joints, step=stage(p))
        if self.cfg.particle_filters and images is not None:
            from .limb_filters import LimbFilters
            ev = self.evaluate(obs, res.pose)[3]
            self.limbs = LimbFilters(self.skel, self.body, [ob.cam for ob in obs], fps=self.cfg.fps,
                                     weight=self.cfg.pf_weight, seed=self.cfg.seed)
            self.limbs.start(images, res.pose, projected=ev.projected, sils=[ob.sil for ob in obs])
        return res

    def set_body(self, body: bd.Body) -> None:
        """Replace the cones (e.g. after sizing); the collision model follows."""
        self.body = body
        self._new_collisions()

    def _new_collisions(self):
        """The collision model of ``self.body`` (if configured), with the overlaps the body
        has in the rest pose tolerated (:meth:`tolerate_rest_overlaps`): every tracker of a
        take (command line, Blender, automatic start) pushes apart the same pairs."""
        self.collisions = None
        if self.cfg.collisions:
            from .collisions import CollisionModel
            self.collisions = CollisionModel(self.body)
            self.tolerate_rest_overlaps(sk.Pose(np.eye(3), np.zeros(3), np.zeros(sk.N_ANGLES)))

    def _initialise(self, obs, pose, joints=None, step=None):
        its = 0
        for level, free in enumerate(HIERARCHY):
            if step is not None:
                step(level)
            pose, info = self.fit(obs, pose, free=free, iters=self.cfg.init_iter, prior_pose=pose,
                                  joints=joints)
            its += info["iterations"]
        self.history = [pose]
        res = self._result(obs, pose, its)
        self.last_good = pose
        return res

    def tolerate_rest_overlaps(self, pose: sk.Pose) -> None:
        """Record the overlaps the sized body has in ``pose`` (e.g. hands inside the thighs of a
        generic body in the rest pose) as tolerated, so they are not pushed apart."""
        if self.collisions is not None:
            self.collisions.tolerate_overlaps(sk.forward_kinematics(self.skel, pose), self.body)

    def refine_oriented(self, obs: Sequence[CameraObs], pose: sk.Pose, images: Sequence[np.ndarray],
                        iters: int = 4) -> tuple[sk.Pose, dict[str, Any]]:
        """Model-based oriented edges (thesis §5.1.2.3): from the pose found with silhouettes
        and standard edges, filter each camera's image along every projected visible rim with
        the anisotropic Gaussian-derivative kernel, rebuild the chamfer maps from those edges
        (+ silhouette boundary) and refit.  Local by construction, so it only refines."""
        from .features import chamfer_map, oriented_edges
        cost = ChamferCost(self.skel, self.body, obs, self.cfg.cost)
        ev = cost(pose, np.zeros(sk.N_DOF), jac=False, keep_projection=True)
        new = []
        for ob, img, (uv, vis) in zip(obs, images, ev.projected):
            segs = []
            for c in range(uv.shape[0]):
                for r in range(2):
                    k = np.nonzero(vis[c, r])[0]
                    if len(k) >= 2:
                        segs.append([uv[c, r, k[0]], uv[c, r, k[-1]]])
            if not segs or ob.sil is None:
                new.append(ob)
                continue
            edges = oriented_edges(img, np.array(segs))
            new.append(type(ob)(ob.cam, chamfer_map(edges, ob.sil), np.stack(np.nonzero(edges)[::-1], 1).astype(float),
                                ob.sil, ob.contour_points, ob.outside_map, ob.contour_starts))
        return self.fit(new, pose, iters=iters, prior_pose=pose, points=self.coupling)

    def track(self, obs: Sequence[CameraObs], images: Sequence[np.ndarray] | None = None) -> FrameResult:
        pred = self.predict()
        self.coupling = None
        if self.limbs is not None and images is not None:
            self.coupling = self.limbs.step(images, pred, sils=[ob.sil for ob in obs])
        pose, info = self.fit(obs, pred, prior_pose=pred, points=self.coupling)
        if self.cfg.oriented_edges and images is not None:
            pose, info2 = self.refine_oriented(obs, pose, images)
            info = {**info, "iterations": info["iterations"] + info2["iterations"]}
        res = self._result(obs, pose, info["iterations"])
        if self.cfg.limb_flips or (self.cfg.relax_dofs and self.cfg.relax_min_deg):
            res = self.try_flips(obs, res, pred)
        if res.lost and self.cfg.recover:
            res = self.recover(obs, res)
        self.lost_run = self.lost_run + 1 if res.lost else 0
        if res.lost and self.cfg.reinit_after and self.lost_run >= self.cfg.reinit_after:
            res = self.reinitialise(obs, res)
        if self.coupling is not None:
            res.coupled = tuple(t for t, (_, used) in self.limbs.last.items() if used)
        if not res.lost:
            self.last_good = res.pose
        self.history = (self.history + [res.pose])[-3:]
        return res

    def try_flips(self, obs: Sequence[CameraObs], res: FrameResult, pred: sk.Pose) -> FrameResult:
        """Mirror and folded-arm hypotheses: for each DOF of ``TrackerConfig.limb_flips``
        and ``relax_dofs`` in turn, negate it in the current best pose (``limb_flips``,
        when the mirror lies within the soft bounds) or, when the mirror lies outside them
        and the DOF is bent past ``relax_min_deg``, set it to a quarter of its angle
        (``relax_dofs``); refit every DOF from there, and keep the result when its score
        (coverage + near fraction) beats the current one.  ``res.flipped`` lists the
        DOFs whose mirror was kept, ``res.straightened`` those kept nearly straight."""
        lo, hi = soft_bounds()
        best, s0 = res, res.coverage + res.near_fraction
        kept = {"mirror": [], "relax": []}
        names = list(dict.fromkeys(tuple(self.cfg.limb_flips) + tuple(self.cfg.relax_dofs)))
        for name in names:
            k = sk.DOF[name] - sk.N_ROOT
            a = best.pose.angles[k]
            if abs(a) < np.radians(self.cfg.flip_min_deg):
                continue
            if lo[k] <= -a <= hi[k]:
                if name not in self.cfg.limb_flips:
                    continue
                b, kind = -a, "mirror"
            elif (name in self.cfg.relax_dofs and self.cfg.relax_min_deg
                  and abs(a) > np.radians(self.cfg.relax_min_deg)):
                b, kind = 0.25 * a, "relax"   # no mirror within the bounds (an elbow folded far)
            else:
                continue
            start = best.pose.copy()
            start.angles[k] = b
            pose, info = self.fit(obs, start, iters=self.cfg.flip_iter, prior_pose=pred,
                                  points=self.coupling)
            alt = self._result(obs, pose, best.iterations + info["iterations"])
            sa = alt.coverage + alt.near_fraction
            if sa > s0:
                best, s0 = alt, sa
                kept[kind].append(name)
            else:
                best.iterations = alt.iterations
        best.flipped, best.straightened = tuple(kept["mirror"]), tuple(kept["relax"])
        return best

    def recover(self, obs: Sequence[CameraObs], res: FrameResult) -> FrameResult:
        """A frame flagged lost: re-fit hierarchically (root first, then down the chain) from
        the last pose that was not lost, and keep whichever explains the images better
        (score: unexplained silhouette outline + residual).  ``res.recovered`` tells."""
        start = self.last_good if self.last_good is not None else self.history[-1]
        pose = start
        its = res.iterations
        for free in HIERARCHY:
            pose, info = self.fit(obs, pose, free=free, iters=self.cfg.init_iter, prior_pose=pose,
                                  points=self.coupling)
            its += info["iterations"]
        alt = self._result(obs, pose, its)

        if _loss_score(alt) < _loss_score(res):
            alt.recovered = True
            return alt
        res.iterations = its
        return res

    def reinitialise(self, obs: Sequence[CameraObs], res: FrameResult) -> FrameResult:
        """A run of ``reinit_after`` lost frames: re-initialise with the automatic start's
        machinery (core.orientation.reinitialise) and keep the result when it is not flagged
        lost and explains the images better (the recovery's score).  ``res.reinitialised``
        tells; the run of lost frames restarts either way, so a take that cannot be
        re-found is retried every ``reinit_after`` frames, not every frame."""
        history = list(self.history)
        start = self.last_good if self.last_good is not None else history[-1]
        pose = reinitialise(self, obs, start)
        alt = self._result(obs, pose, res.iterations)
        self.history, self.lost_run = history, 0
        if not alt.lost and _loss_score(alt) < _loss_score(res):
            alt.reinitialised = True
            return alt
        return res

    def _result(self, obs, pose, its):
        med, frac, cov, ev = self.evaluate(obs, pose)
        # from the same evaluation, cheap enough for every call (its cost: docs/benchmarks.md)
        joint_conf, cone_conf = frame_confidence(ev, self.body, self.cfg.near_px * self.cfg.px)
        depth = 0.0
        if self.collisions is not None:
            depth, _ = self.collisions.max_penetration(sk.forward_kinematics(self.skel, pose), self.body,
                                                       tolerated=False)
        limb, ratio = weakest_limb(joint_conf)
        limb_lost = (ev.unexplained_m > self.cfg.lost_outline * self.stature
                     and (ratio < self.cfg.lost_limb_ratio or frac < self.cfg.lost_outline_near))
        lost = ((not np.isfinite(med)) or med > self.cfg.lost_residual_px * self.cfg.px
                or frac < self.cfg.lost_fraction
                or cov < self.cfg.lost_coverage
                or limb_lost)
        return FrameResult(pose, med, frac, bool(lost), its, coverage=cov, unexplained_m=ev.unexplained_m,
                           lost_limb=limb if limb_lost else None, penetration_m=float(depth),
                           joint_confidence=joint_conf, cone_confidence=cone_conf)
