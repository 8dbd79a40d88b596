"""Per-frame tracking: prediction, hierarchical fit, loss of track (method.md §5.3-5.5, §7-8).

* :func:`fit_skeleton_to_joints` sizes the chain from 3-D joint centres (init file or
  triangulated markers): segment lengths from the joints, left/right averaged.
* :func:`fit_pose_to_joints` fits the 44 DOF to 3-D joints by LM on the joint
  positions (same chain Jacobian).
* :class:`Tracker` fits each frame to the images: from the prediction, LM over all
  DOF; the first frame is fitted hierarchically (root only, then trunk and limb roots,
  then everything, thesis fig 5.29-5.30).
* Confidence: every FrameResult carries a per-joint confidence in [0, 1] from the same
  evaluation as the loss-of-track figures (``core.confidence``).
* Loss of track: a frame is *lost* when the median model-to-image distance of the
  visible contour samples exceeds ``lost_residual_px`` or the fraction of visible
  samples within ``near_px`` of an image contour falls below ``lost_fraction``.
"""
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from . import skeleton as sk
from .confidence import frame_confidence
from .cost import ChamferCost, CostConfig, levenberg_marquardt, soft_bounds
from .joints import REQUIRED_INIT_JOINTS


def _mean_len(J, a, b):
    ds = [np.linalg.norm(np.asarray(J[x]) - np.asarray(J[y])) for x, y in zip(a, b)
          if x in J and y in J]
    return float(np.mean(ds)) if ds else None


def fit_skeleton_to_joints(joints, height=None):
    """Segment lengths from 3-D joint centres (dict name -> (3,), metres).

    Lengths that the joints do not determine (head, hands, feet) scale with the
    measured ones relative to the generic adult.  Returns a :class:`skeleton.Skeleton`.
    """
    missing = [n for n in REQUIRED_INIT_JOINTS if n not in joints]
    if missing:
        raise ValueError("init joints lack " + ", ".join(missing))
    g = sk.generic_lengths()
    L = {}
    L["thigh"] = _mean_len(joints, ["l_hip", "r_hip"], ["l_knee", "r_knee"])
    L["shin"] = _mean_len(joints, ["l_knee", "r_knee"], ["l_ankle", "r_ankle"])
    L["upper_arm"] = _mean_len(joints, ["l_shoulder", "r_shoulder"], ["l_elbow", "r_elbow"])
    L["forearm"] = _mean_len(joints, ["l_elbow", "r_elbow"], ["l_wrist", "r_wrist"])
    L["hip_width"] = _mean_len(joints, ["l_hip"], ["r_hip"])
    L["shoulder_width"] = _mean_len(joints, ["l_shoulder"], ["r_shoulder"])
    L = {k: v for k, v in L.items() if v is not None}
    hips = (np.asarray(joints["l_hip"]) + np.asarray(joints["r_hip"])) / 2
    shoulders = (np.asarray(joints["l_shoulder"]) + np.asarray(joints["r_shoulder"])) / 2
    up = shoulders - hips
    trunk_len = np.linalg.norm(up)
    up /= trunk_len
    if "vc7" in joints:
        vc7 = np.asarray(joints["vc7"])
        spine = float((vc7 - hips) @ up)
        L["clavicle_drop"] = max(0.0, spine - trunk_len)
    else:
        spine = trunk_len + g["clavicle_drop"] * trunk_len / (g["abdomen_offset"] + g["abdomen"] + g["thorax"] - g["clavicle_drop"])
        L["clavicle_drop"] = spine - trunk_len
    gs = g["abdomen_offset"] + g["abdomen"] + g["thorax"]
    for k in ("abdomen_offset", "abdomen", "thorax"):
        L[k] = g[k] * spine / gs
    if "vc7" in joints and "skullbase" in joints:
        L["neck"] = float(np.linalg.norm(np.asarray(joints["skullbase"]) - np.asarray(joints["vc7"])))
    # overall scale for what the joints do not measure
    ref = (g["thigh"] + g["shin"] + gs)
    s = (L.get("thigh", g["thigh"]) + L.get("shin", g["shin"]) + spine) / ref
    for k in ("head", "hand", "foot", "foot_drop", "ankle_height", "clavicle_inset", "neck"):
        L.setdefault(k, g[k] * s)
    return sk.Skeleton.from_lengths(L)


#: segments whose length a set of joint centres measures directly
MEASURED_LENGTHS = ("thigh", "shin", "upper_arm", "forearm", "hip_width", "shoulder_width")


def length_mismatch(skel, joints):
    """Median relative difference between ``skel``'s lengths and those the joint centres
    measure (:data:`MEASURED_LENGTHS`, of :func:`fit_skeleton_to_joints`): about 0.03 for
    joints marked on the actor the skeleton was sized on, 0.15 for another build."""
    fitted = fit_skeleton_to_joints(joints).lengths
    d = [abs(fitted[k] / skel.lengths[k] - 1.0) for k in MEASURED_LENGTHS if skel.lengths.get(k, 0) > 0]
    return float(np.median(d)) if d else 0.0


def root_from_joints(joints):
    """Root (R, t) from hips and shoulders: x to the actor's right, z up the trunk."""
    lh, rh = np.asarray(joints["l_hip"], float), np.asarray(joints["r_hip"], float)
    ls, rs = np.asarray(joints["l_shoulder"], float), np.asarray(joints["r_shoulder"], float)
    t = (lh + rh) / 2
    x = (rh - lh) + (rs - ls)
    z = (ls + rs) / 2 - t
    return sk.frame_from_zx(z, x), t


def fit_pose_to_joints(skel, joints, pose0=None, iters=30, prior=1e-3):
    """LM fit of the 44 DOF to 3-D joints (dict name -> (3,)).  Returns (Pose, rms metres)."""
    names = [n for n in joints if n in sk.JOINT_SEGMENT]
    target = np.array([joints[n] for n in names], float)
    segs = np.array([sk.JOINT_SEGMENT[n] for n in names])
    if pose0 is None:
        R, t = root_from_joints(joints)
        pose0 = sk.Pose(R, t, np.zeros(sk.N_ANGLES))
        # start the arms hanging half way out (A-pose) so the fit picks the right branch
    pose = pose0.copy()
    for _ in range(3):
        x = np.zeros(sk.N_DOF)
        lam = 1e-3
        for _ in range(iters):
            kin = sk.forward_kinematics(skel, pose, x)
            P = kin.o[segs]
            r = np.concatenate([(P - target).ravel(), prior * x[6:]])
            Jp = kin.point_jacobian(P, segs).reshape(-1, sk.N_DOF)
            J = np.vstack([Jp, np.hstack([np.zeros((sk.N_ANGLES, 6)), prior * np.eye(sk.N_ANGLES)])])
            A = J.T @ J
            step = np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-9), -J.T @ r)
            kin2 = sk.forward_kinematics(skel, pose, x + step)
            r2 = np.concatenate([(kin2.o[segs] - target).ravel(), prior * (x + step)[6:]])
            if r2 @ r2 < r @ r:
                x = x + step
                lam /= 3
            else:
                lam *= 5
            if np.abs(step).max() < 1e-7:
                break
        pose = pose.apply(x)
    kin = sk.forward_kinematics(skel, pose)
    rms = float(np.sqrt(np.mean(np.sum((kin.o[segs] - target) ** 2, axis=1))))
    return pose, rms


def contour_coverage(obs, ev, tol_px):
    """Fraction of silhouette-boundary points within ``tol_px`` of a visible projected rim
    sample, over all cameras (the part of the actor's outline the model explains).  A limb
    the model has lost leaves its outline unexplained even when the remaining contours fit."""
    hit = tot = 0
    for ob, (uv, vis) in zip(obs, ev.projected):
        Y = ob.contour_points
        if Y is None or len(Y) == 0:
            continue
        Y = Y[:: max(1, len(Y) // 400)]
        pair = vis[:, :, :-1] & vis[:, :, 1:]
        a, b = uv[:, :, :-1][pair], uv[:, :, 1:][pair]
        t = np.linspace(0, 1, 5)[:, None, None]
        Q = np.concatenate([uv[vis], (a[None] * (1 - t) + b[None] * t).reshape(-1, 2)])
        tot += len(Y)
        if len(Q) == 0:
            continue
        d, _ = cKDTree(Q).query(Y, distance_upper_bound=tol_px)
        hit += int(np.isfinite(d).sum())
    return hit / tot if tot else 1.0


# DOF groups for the hierarchical initialisation
def _dof_mask(segments):
    m = np.zeros(sk.N_DOF, bool)
    for k, (s, _) in enumerate(sk.ANGLE_DOFS):
        if sk.SEGMENT_NAMES[s] in segments:
            m[sk.N_ROOT + k] = True
    return m


ROOT_ONLY = np.r_[np.ones(6, bool), np.zeros(sk.N_ANGLES, bool)]
LEVEL1 = ROOT_ONLY | _dof_mask({"abdomen", "thorax", "l_thigh", "r_thigh", "l_upper_arm", "r_upper_arm",
                                 "l_clavicle", "r_clavicle", "neck"})
LEVEL2 = LEVEL1 | _dof_mask({"l_shin", "r_shin", "l_forearm", "r_forearm", "l_thigh_twist", "r_thigh_twist",
                              "l_upper_arm_twist", "r_upper_arm_twist", "head"})
ALL = np.ones(sk.N_DOF, bool)
HIERARCHY = (ROOT_ONLY, LEVEL1, LEVEL2, ALL)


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
    lost_fraction: float = 0.4
    w_init_joints: float = 300.0    #: per metre, 3-D init-joint term on the first frame
    lost_coverage: float = 0.8      #: min fraction of silhouette boundary explained by the model
    #: multiplies ``near_px``, ``lost_residual_px`` (and the automatic start's refusal
    #: threshold): they were set where the actor is 230-410 px tall; None = 1 (the pipeline
    #: entry points set it from the cameras for larger actors, core.pipeline.pixel_scale)
    pixel_scale: float = None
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
    #: both are local minima the fit does not leave (2.0 m walker from its joints:
    #: 50 -> 17 mm, wrists 150 -> 22 mm).  Empty: off.
    limb_flips: tuple = ("l_upper_arm.x", "r_upper_arm.x", "l_forearm.x", "r_forearm.x")
    flip_min_deg: float = 2.0
    flip_iter: int = 8              #: LM iterations of each mirror hypothesis' refit
    #: folded-arm hypotheses: a DOF of ``relax_dofs`` whose mirror lies outside its soft
    #: bounds (an elbow bends one way only) is tried nearly straight instead, at a quarter
    #: of its angle, when it is bent by more than ``relax_min_deg`` (degrees; 0: never): a
    #: forearm lost from the silhouettes folds into the trunk, where they cannot tell
    #: (short-sleeved actor from its joints: 32 -> 25 mm).  Empty: off.
    relax_dofs: tuple = ("l_upper_arm.x", "r_upper_arm.x", "l_forearm.x", "r_forearm.x")
    relax_min_deg: float = 30.0
    #: frames in a row still lost after the hierarchical recovery before the tracker
    #: re-initialises (core.autoinit.reinitialise: root re-found from the visual hull, yaw
    #: searched around the last good heading, from the last good angles and the generic
    #: A-pose); 0 disables
    reinit_after: int = 3

    @property
    def px(self):
        """``pixel_scale`` with None read as 1: what the pixel tolerances are multiplied by."""
        return self.pixel_scale or 1.0


def config_from_switches(collisions=True, oriented_edges=False, particle_filters=False, sizing=True,
                         mirror_hypotheses=True, straighten=True, reinit=True, **kw):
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
    penetration_m: float = 0.0    #: deepest interpenetration between non-adjacent cones
    recovered: bool = False       #: this frame was re-fitted after being flagged lost
    coupled: tuple = ()           #: targets of the particle filters that pulled this frame's fit
    flipped: tuple = ()           #: mirror hypotheses (TrackerConfig.limb_flips) kept this frame
    straightened: tuple = ()      #: folded-arm hypotheses (TrackerConfig.relax_dofs) kept this frame
    reinitialised: bool = False   #: re-initialised from the visual hull after a run of lost frames
    #: (15,) per ``core.joints.TRC_JOINTS`` joint, in [0, 1]: how well the images support
    #: the segments meeting there (``core.confidence.frame_confidence``); None if not evaluated
    joint_confidence: np.ndarray = None
    cone_confidence: np.ndarray = None   #: (C,) per cone of the body, the same support


class Tracker:
    """Frame-by-frame tracker.  ``track(obs)`` consumes one frame's CameraObs list."""

    def __init__(self, skel, body, config=None):
        self.skel, self.body = skel, body
        self.cfg = config or TrackerConfig()
        self.rng = np.random.default_rng(self.cfg.seed)
        self.history = []        # absolute pose vectors of the last frames
        self.last_good = None    # last pose not flagged lost
        self.collisions = None
        self.limbs = None        # core.limb_filters.LimbFilters once started (particle_filters)
        self.coupling = None     # this frame's filter targets used in the fit
        self.lost_run = 0        # frames in a row flagged lost (after recovery)
        self._new_collisions()

    def predict(self):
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

    def evaluate(self, obs, pose):
        """(median model->image distance px, fraction of visible samples near a contour,
        fraction of silhouette-boundary points near a visible model contour, Evaluation)."""
        cost = ChamferCost(self.skel, self.body, obs, self.cfg.cost)
        ev = cost(pose, np.zeros(sk.N_DOF), jac=False, keep_projection=True)
        d = np.concatenate(ev.model_dist) if ev.model_dist else np.zeros(0)
        if len(d) == 0:
            return float("inf"), 0.0, 0.0, ev
        near = self.cfg.near_px * self.cfg.px
        return (float(np.median(d)), float(np.mean(d < near)), contour_coverage(obs, ev, 2 * near), ev)

    def fit(self, obs, pose, free=ALL, iters=None, prior_pose=None, joints=None, points=None):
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

    def initialise(self, obs, pose, joints=None, images=None, progress=None):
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
            from .sizing import silhouette_width_sizing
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

    def set_body(self, body):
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

    def tolerate_rest_overlaps(self, pose):
        """Record the overlaps the sized body has in ``pose`` (e.g. hands inside the thighs of a
        generic body in the rest pose) as tolerated, so they are not pushed apart."""
        if self.collisions is not None:
            self.collisions.tolerate_overlaps(sk.forward_kinematics(self.skel, pose), self.body)

    def refine_oriented(self, obs, pose, images, iters=4):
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
                                ob.sil, ob.contour_points, ob.outside_map))
        return self.fit(new, pose, iters=iters, prior_pose=pose, points=self.coupling)

    def track(self, obs, images=None):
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

    def try_flips(self, obs, res, pred):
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

    def recover(self, obs, res):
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

    def reinitialise(self, obs, res):
        """A run of ``reinit_after`` lost frames: re-initialise with the automatic start's
        machinery (core.autoinit.reinitialise) and keep the result when it is not flagged
        lost and explains the images better (the recovery's score).  ``res.reinitialised``
        tells; the run of lost frames restarts either way, so a take that cannot be
        re-found is retried every ``reinit_after`` frames, not every frame."""
        from .autoinit import reinitialise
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
        # from the same evaluation: about 0.1 ms per call (4 cameras, 17 cones)
        joint_conf, cone_conf = frame_confidence(ev, self.body, self.cfg.near_px * self.cfg.px)
        depth = 0.0
        if self.collisions is not None:
            depth, _ = self.collisions.max_penetration(sk.forward_kinematics(self.skel, pose), self.body,
                                                       tolerated=False)
        lost = ((not np.isfinite(med)) or med > self.cfg.lost_residual_px * self.cfg.px
                or frac < self.cfg.lost_fraction
                or cov < self.cfg.lost_coverage)
        return FrameResult(pose, med, frac, bool(lost), its, coverage=cov, penetration_m=float(depth),
                           joint_confidence=joint_conf, cone_confidence=cone_conf)
