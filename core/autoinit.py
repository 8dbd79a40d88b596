"""Automatic initialisation of a take: find, orient, pose and size the actor from the
silhouettes of the first frame, with no manual marks (thesis §5.4-5.5, docs/method.md §8.4).

1. **Visual hull** (``core.visual_hull``): a voxel grid over the volume seen by >= 3
   cameras (2 when only 2 have a silhouette), carved by the silhouettes (coarse 8 cm grid on dilated silhouettes, then
   a 3 cm grid around what survived; largest connected component).  Gives the floor
   (``hull_floor``), the stature (hull height) and the root position (centroid of the
   voxels at hip height).  World is Z up (the calibration convention).
2. **Orientation search** (``core.orientation``): a generic model (core.skeleton.Skeleton.generic scaled to
   the hull height, core.body.make_body) in an A-pose (arms 40 deg out, legs 3.5 deg
   apart) is placed at the root estimate for ``n_yaws`` yaws; each is fitted with the
   root, then the first level of the hierarchy free (core.hierarchy.HIERARCHY); the best
   ``keep`` are fitted through the whole hierarchy and the best score wins.  Score =
   fraction of the silhouette outline explained by the model (coverage) + fraction of
   visible model samples near an image contour.
3. **Sizing**: optionally segment lengths by a chamfer fit of the length parameters
   jointly with the pose (:func:`refine_lengths`, off), the cones (core.sizing.size_body:
   silhouette widths then colour variance, alternated with pose fits), leg length from
   floor contact (:func:`legs_to_floor`: the soles of a standing actor touch the
   floor), then a final full refit.
4. **Report**: score margin best vs second-best orientation, residual, coverage,
   hull height.  Refuses (MocapInputError) when fewer than 2 cameras have a
   silhouette, the hull is empty, or the best fit is poor.

:func:`auto_track_frames` is :func:`core.pipeline.track_frames` with this
initialisation instead of joint centres (same yield contract).
``core.orientation.reinitialise`` recovers a lost track with the same machinery (the visual
hull and the orientation search; ``Tracker.reinitialise`` calls it).
"""
from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING, Any

import numpy as np

from . import body as bd
from . import skeleton as sk
from .cost import ChamferCost, bounds_excess
from .errors import MocapInputError
from .hierarchy import ALL, HIERARCHY
from .lm import least_squares_lm
from .orientation import _hier_fit, heading, orientation_search, score_fit
from .floor_shadows import floor_shadow_test
from .pipeline import (NO_PLATE_HINT, WORK_ACTOR_PX, _closing, background_models, frame_cues, learnt_from_take,
                       observe, segmenter_on, shadow_floor, track_frames, with_pixel_scale, working_rig)
from .sizing import LENGTH_PARAMS, lengths_from_params, params_from_lengths, size_body
from .tracker import Tracker, TrackerConfig
from .visual_hull import visual_hull

if TYPE_CHECKING:
    from .camera import Camera
    from .cost import CameraObs
    from .pipeline import TakeResult
    from .tracker import FrameResult
    from .video import AnySource

MIN_COVERAGE = 0.55          #: refuse below this fraction of the outline explained
MAX_RESIDUAL_PX = 8.0        #: refuse above this median model -> image distance


# ============================================================================ model and poses

def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def joint_limit_excess(pose: sk.Pose) -> float:
    """Sum over the joint angles of how far (radians) they lie outside the soft anatomical
    bounds (``core.cost.SOFT_BOUNDS_DEG``); 0 for an anatomically plausible pose."""
    over, under = bounds_excess(pose.angles)
    return float(np.sum(over + under))


# ============================================================================ lengths from images

def rebody(skel: sk.Skeleton, body: bd.Body) -> bd.Body:
    """The cones of ``body`` (a, b, taper, offsets in x/y) on the segments of ``skel``:
    heights and base positions follow the new segment lengths (core.body.make_body's
    layout)."""
    model = 24 if len(body) > 17 else 17
    nb = bd.make_body(skel, model)
    taper = body.taper
    nb.a, nb.b = body.a.copy(), body.b.copy()
    nb.k = (taper - 1) / nb.h
    return nb


def _fixed_layout(cost, ev, M):
    """Scatter the rows ``M`` ((n,) or (n, D)) of a ChamferCost evaluation (made with
    ``keep_projection=True``) into a fixed layout: one row per rim sample slot (zero where
    the sample is not visible), the image -> model rows and the prior as they are.  So
    that residual vectors of different skeletons (different visibility) can be
    differenced (the trailing prior / collision / bound rows are compared as they are:
    callers check the lengths match).  Returns None when the layout cannot be recovered."""
    cfg = cost.cfg
    out, pos = [], 0
    for ci, (ob, (uv, vis)) in enumerate(zip(cost.obs, ev.projected)):
        v = vis.ravel()
        n = int(v.sum())
        blocks = 1 + int(ob.outside_map is not None and cfg.w_outside > 0 and n > 0)
        for _ in range(blocks):
            full = np.zeros((v.size,) + M.shape[1:])
            full[v] = M[pos:pos + n]
            pos += n
            out.append(full)
        if blocks == 1:
            out.append(np.zeros((v.size,) + M.shape[1:]))
        if cost.subsets is not None:
            for Y, *_ in cost.subsets[ci]:
                m = len(Y)
                full = np.zeros((m,) + M.shape[1:])
                if n > 1:
                    full[:] = M[pos:pos + m]
                    pos += m
                out.append(full)
    if pos > len(M):
        return None
    out.append(M[pos:])          # prior, collision, bound terms: same length for the same pose DOFs
    return np.concatenate(out)


#: length parameters refined from the images (the others follow)
IMAGE_LENGTHS = ("thigh", "shin", "upper_arm", "forearm", "spine", "shoulder_width", "hip_width")


def refine_lengths(tracker: Tracker, obs_frames: Sequence[Sequence[CameraObs]], poses: Sequence[sk.Pose],
                   iters: int = 4, params: Iterable[str] = IMAGE_LENGTHS, rng: np.random.Generator | None = None,
                   prior: float = 0.3) -> tuple[sk.Skeleton, bd.Body, list[sk.Pose]]:
    """Chamfer fit of segment lengths jointly with the poses of one or more frames.

    tracker : Tracker whose skeleton / body are refined (replaced on return);
    obs_frames : list of per-frame CameraObs lists; poses : their poses.
    Residuals: the tracker's chamfer cost of every frame (random image-point subsets
    fixed within an iteration), laid out per rim-sample slot (:func:`_fixed_layout`) so
    that different skeletons can be differenced, plus a prior of weight ``prior`` per
    centimetre tying each length to its start (lengths the images do not constrain stay
    put).  Length columns by central differences (+-2 mm: skeleton and cone layout
    rebuilt, visibility recomputed), pose columns analytic; LM
    (:func:`core.lm.least_squares_lm`: the subsets redrawn as ``on_iteration``), length
    steps clipped to 3 cm, 5 trials per iteration, damping 1e-2, /3 (at least 1e-6) after
    an accepted step, x4 after a rejected one, diagonal floored at 1e-9 of its largest
    entry; stops when no trial lowers the cost.  Returns (skel, body, poses).
    """
    rng = rng or np.random.default_rng(0)
    skel, body = tracker.skel, tracker.body
    base = dict(skel.lengths)
    p = params_from_lengths(base)
    p0 = p.copy()
    sel = np.array([LENGTH_PARAMS.index(n) for n in params])
    cfg = tracker.cfg.cost
    F, D, P = len(obs_frames), sk.N_DOF, len(sel)

    def costs(pv):
        s = sk.Skeleton.from_lengths(lengths_from_params(pv, base))
        b = rebody(s, body)
        return s, b, [ChamferCost(s, b, ob, cfg) for ob in obs_frames]

    def resid(pv, xs, subsets, jac=False):
        s, b, cs = costs(pv)
        rs, Js = [], []
        for c, sub, pose, x in zip(cs, subsets, poses, xs):
            c.subsets = sub
            ev = c(pose, x, jac=jac, keep_projection=True)
            r = _fixed_layout(c, ev, ev.r)
            if r is None:
                return None, None
            rs.append(r)
            Js.append(_fixed_layout(c, ev, ev.J) if jac else None)
        rs.append(prior * 100 * (pv[sel] - p0[sel]))
        return np.concatenate(rs), Js

    def embed(z):                # [the lengths sel (P), x_1 (D), ..., x_F (D)] -> (p, [x_f])
        pv = p.copy()
        pv[sel] = z[:P]
        return pv, [z[P + f * D:P + (f + 1) * D] for f in range(F)]

    subsets = []

    def redraw(z):               # one subset draw per frame and iteration, at the current lengths
        _, _, cs = costs(embed(z)[0])
        subsets[:] = []
        for c in cs:
            c.draw_subsets(rng)
            subsets.append(c.subsets)

    def fun(z, jac):
        pv, xs = embed(z)
        r, Js = resid(pv, xs, subsets, jac=jac)
        if r is None or not jac:
            return r, None
        n = len(r)
        J = np.zeros((n, P + F * D))
        row = 0
        for f, Jf in enumerate(Js):
            J[row:row + len(Jf), P + f * D:P + (f + 1) * D] = Jf
            row += len(Jf)
        J[row:, :P] = prior * 100 * np.eye(P)
        for i, pi in enumerate(sel):
            e = np.zeros(len(pv))
            e[pi] = 2e-3
            rp, _ = resid(pv + e, xs, subsets)
            rm_, _ = resid(pv - e, xs, subsets)
            if rp is not None and rm_ is not None and len(rp) == n and len(rm_) == n:
                J[:row, i] = (rp - rm_)[:row] / 4e-3
        return r, J

    def propose(z, step):        # length steps clipped to 3 cm
        return np.concatenate([z[:P] + np.clip(step[:P], -0.03, 0.03), z[P:] + step[P:]])

    z0 = np.concatenate([p[sel]] + [np.zeros(D)] * F)
    z, _ = least_squares_lm(fun, z0, max_iter=iters, max_trials=5, lam0=1e-2, lam_up=4, lam_down=3,
                            lam_min=1e-6, diag_floor=1e-9, propose=propose, on_iteration=redraw)
    pf, xs = embed(z)
    s, b, _ = costs(pf)
    poses = [pose.apply(x) for pose, x in zip(poses, xs)]
    tracker.skel, tracker.body = s, b
    return s, b, poses


# ============================================================================ legs from the floor

def legs_to_floor(tracker: Tracker, obs: Sequence[CameraObs], pose: sk.Pose, floor: float, iters: int = 3,
                  tol: float = 0.005, max_change: float = 0.25) -> tuple[sk.Pose, float]:
    """Leg length from floor contact, for a start where the actor stands on both feet.

    The fitted pelvis is placed by the trunk's contours; the hip joints then hang at a
    height the images do fix, whereas the knee and the hip joint's height are barely
    observable on straight legs (chamfer scans of the hip's height are flat, see
    docs/benchmarks.md).  Standing, the soles touch the floor: each ankle joint is
    ``ankle_height`` above it.  The mean height error of the two ankles is taken off thigh and shin in
    proportion, the model refitted, ``iters`` times or until the change is below ``tol``
    (m); the total change is clipped to ``max_change`` of the leg.  Updates the tracker's
    skeleton and body; returns (pose, total change in metres)."""
    total = 0.0
    for _ in range(iters):
        skel = tracker.skel
        L = dict(skel.lengths)
        J = sk.joint_positions(skel, sk.forward_kinematics(skel, pose), ("l_ankle", "r_ankle"))
        delta = float(np.mean(J[:, 2]) - floor - L["ankle_height"])      # > 0: feet above the floor
        leg = L["thigh"] + L["shin"]
        delta = float(np.clip(delta, -max_change * leg - total, max_change * leg - total))
        if abs(delta) < tol:
            break
        for k in ("thigh", "shin"):
            L[k] *= (leg + delta) / leg
        total += delta
        tracker.skel = sk.Skeleton.from_lengths(L)
        tracker.set_body(rebody(tracker.skel, tracker.body))
        pose = _hier_fit(tracker, obs, pose, (ALL,), tracker.cfg.init_iter)
    return pose, total


# ============================================================================ the entry points

#: refuse a given body model whose stature differs from the visual hull's by more than this
#: fraction (a 1.75 m model on a 1.55 m actor is 13% off): most likely another actor's model
MAX_MODEL_HEIGHT_MISMATCH = 0.10


def auto_initialise(cameras: Sequence[Camera], obs: Sequence[CameraObs], model: int = 17,
                    images: Sequence[np.ndarray] | None = None, config: TrackerConfig | None = None,
                    n_yaws: int = 8, keep: int = 2, size: bool = True, lengths: bool = False,
                    floor_contact: bool = True, actor_model: tuple[sk.Skeleton, bd.Body] | None = None,
                    progress: Callable[[float, str], object] | None = None,
                    ) -> tuple[sk.Skeleton, bd.Body, sk.Pose, dict[str, Any]]:
    """Find, orient, pose and size the actor from one frame.

    cameras : list of Camera; obs : list of CameraObs of the same frame (with ``sil``);
    images : optional list of (H, W, 3) BGR frames (the colour sizing stage needs them).
    lengths : also refine segment lengths from the images (:func:`refine_lengths`).  Off
        by default: on studio takes it traded thigh against shin (knee position barely
        observable from contours of straight legs) and did worse than the hull-scaled
        generic proportions (docs/benchmarks.md).
    actor_model : optional ``(Skeleton, Body)`` of this actor, sized before (a body model
        file, :func:`core.sizing.load_body_model`): it is found, oriented and posed as it
        is -- no cone sizing, no length change (``size``, ``lengths``, ``floor_contact``
        and ``model`` are ignored).  Refused (MocapInputError) when its stature and the
        visual hull's height differ by more than ``MAX_MODEL_HEIGHT_MISMATCH``.
    Returns (skel, body, pose, report dict); ``report["alternative"]`` holds the best
    pose facing a clearly different way (refitted with the sized model), or None -- a
    Pose, pop it before serialising the report.  Raises MocapInputError when it cannot
    start (see the module docstring).
    progress : optional callable(fraction in [0, 1], message), called between the stages
        (hull, each fit of the orientation search, sizing, floor contact, final fits); it
        may raise to stop there (a job's cancel).  It changes nothing in the result.
    """
    t0 = time.perf_counter()
    progress = progress or (lambda f, m: None)
    cfg = config or TrackerConfig()
    progress(0.0, "visual hull")
    hull = visual_hull(cameras, [ob.sil for ob in obs])
    if hull["height"] < 0.8 or hull["height"] > 2.6:
        raise MocapInputError(f"automatic initialisation: the visual hull is {hull['height']:.2f} m tall "
                              f"(expected a standing actor, 0.8-2.6 m): check silhouettes and calibration")
    if actor_model is not None:
        skel, body = actor_model
        body = body.copy()
        model_h = bd.stature(skel)
        mismatch = hull["height"] / model_h - 1.0
        if abs(mismatch) > MAX_MODEL_HEIGHT_MISMATCH:
            raise MocapInputError(f"automatic initialisation: the body model is {model_h:.2f} m tall, the actor "
                                  f"in the images {hull['height']:.2f} m ({100 * mismatch:+.0f}%): is it this "
                                  f"actor's model?  Start without it to size a new one")
        size = lengths = floor_contact = False
    else:
        skel = sk.Skeleton.generic(hull["height"])
        body = bd.make_body(skel, model)
    tracker = Tracker(skel, body, cfg)
    yaws = np.arange(n_yaws) * (2 * np.pi / n_yaws)
    res = orientation_search(tracker, obs, hull["root_xy"], hull["floor"], yaws, keep=keep,
                             iters=cfg.init_iter, progress=lambda f, m: progress(0.05 + 0.65 * f, m))
    best = res[0]
    pose = best[-1]
    report = {"hull_height_m": hull["height"], "hull_floor_m": hull["floor"],
              "hull_voxels": hull["n_voxels"], "root_xy": [float(v) for v in hull["root_xy"]],
              "yaw_deg": float(np.degrees(best[4])),
              "body_model": "given" if actor_model is not None else "sized",
              "orientation_scores": [{"yaw_deg": float(np.degrees(c[4])), "score": float(c[0]),
                                      "residual_px": float(c[1]), "coverage": float(c[3])} for c in res]}
    # margin against the best fit facing a clearly different way (> 60 deg): neighbouring
    # start yaws converge to the same basin and say nothing about the ambiguity
    h0 = heading(pose)
    other = [c for c in res[1:] if abs(_wrap(heading(c[-1]) - h0)) > np.radians(60)]
    if actor_model is not None:
        report["model_height_m"] = bd.stature(skel)
    report["score_margin"] = float(best[0] - other[0][0]) if other else None
    report["runner_up_yaw_deg"] = float(np.degrees(heading(other[0][-1]))) if other else None
    if size:
        progress(0.7, "sizing the cones")
        frames = [(pose, obs, images if images is not None else [None] * len(obs))]
        body, poses, info = size_body(tracker, frames, rounds=1, colour=images is not None)
        pose = poses[0]
        report["sizing"] = {"silhouette_scales": {k: float(v[0]) for k, v in info["silhouette_scales"].items()}}
    if lengths:
        progress(0.75, "segment lengths")
        skel, body, poses = refine_lengths(tracker, [obs], [pose])
        pose = poses[0]
        if size:
            frames = [(pose, obs, images if images is not None else [None] * len(obs))]
            body, poses, _ = size_body(tracker, frames, rounds=1, colour=images is not None)
            pose = poses[0]
    if floor_contact:
        progress(0.8, "legs to the floor")
        pose, dleg = legs_to_floor(tracker, obs, pose, hull["floor"])
        report["leg_length_change_m"] = dleg
    progress(0.85, "final fit")
    pose = _hier_fit(tracker, obs, pose, (ALL,), cfg.init_iter)
    if other:
        progress(0.92, "the other facing")
    report["alternative"] = (_hier_fit(tracker, obs, other[0][-1], HIERARCHY[2:], cfg.init_iter)
                             if other else None)
    sc, med, frac, cov = score_fit(tracker, obs, pose)
    report.update(score=float(sc), residual_px=float(med), near_fraction=float(frac), coverage=float(cov),
                  segment_lengths_m={k: float(v) for k, v in tracker.skel.lengths.items()},
                  seconds=time.perf_counter() - t0)
    ps = cfg.px
    report["confident"] = bool(cov >= 0.8 and med <= cfg.lost_residual_px * ps
                               and (report["score_margin"] or 0) > 0.05)
    if cov < MIN_COVERAGE or med > MAX_RESIDUAL_PX * ps:
        raise MocapInputError(f"automatic initialisation failed: best fit explains {100 * cov:.0f}% of the "
                              f"actor's outline with a median residual of {med:.1f} px (need >= "
                              f"{100 * MIN_COVERAGE:.0f}% and <= {MAX_RESIDUAL_PX * ps:.0f} px); start the take "
                              f"in an A-pose in view of the cameras or give --init-joints")
    return tracker.skel, tracker.body, pose, report


def describe_start(rep: Mapping[str, Any]) -> tuple[str, bool]:
    """One line saying how an automatic start went and how far to trust it, for the
    operator's report and the command line.  ``rep`` is :func:`auto_initialise`'s report
    (or ``report["auto_init"]`` of :func:`auto_track_frames`, with its facing check).
    Returns (text, confident)."""
    if rep.get("start") == "detector":
        from .detector import describe_start as describe_detector
        text = ("started from the person detector's joints (the silhouettes gave no start: "
                f"{rep['silhouette_start_refused']}); " + "; ".join(describe_detector(rep["detector"]))
                + "; segment lengths from its joints (not measured: give a body model); check the first pose")
        return text, bool(rep["confident"])
    text = (f"{rep['hull_height_m']:.2f} m tall, facing {rep['yaw_deg']:.0f} deg, "
            f"{100 * rep['coverage']:.0f}% of the outline explained, residual {rep['residual_px']:.1f} px")
    fc = rep.get("facing_check")
    if fc:
        text += (f"; facing check over {fc['frames']} frames kept the "
                 + ("best start" if fc["chosen"] == "best" else "start facing the other way"))
    if rep.get("body_model") == "given":
        text += "; body model given (lengths and cones as sized)"
    else:
        text += ("; segment lengths from the anthropometric table scaled to the stature, legs from floor "
                 "contact (not measured: give a body model for measured lengths)")
    confident = bool(rep["confident"])
    if not confident:
        text += " -- not confident" + (
            f": the model facing {rep['runner_up_yaw_deg']:.0f} deg scored within {rep['score_margin']:.2f}"
            if rep.get("score_margin") is not None else "") + "; check the first pose"
    return text, confident


def refine_model(tracker: Tracker, obs_frames: Sequence[Sequence[CameraObs]], poses: Sequence[sk.Pose],
                 images: Sequence[Sequence[np.ndarray] | None] | None = None, length_iters: int = 6,
                 prior: float = 0.3, lengths: bool = True) -> list[sk.Pose]:
    """Refine segment lengths and cone sizes over several tracked frames (where limbs bend,
    joint positions become observable), alternating with pose fits (thesis §5.5.4).

    obs_frames : list of per-frame CameraObs lists; poses : their tracked poses;
    images : optional list of per-frame image lists (colour stage); prior : length prior
    per centimetre (see :func:`refine_lengths`); lengths : refine lengths at all (else
    only the cones; :func:`auto_track_frames` passes False).  With a weak prior the chamfer
    trades thigh against shin and upper arm against forearm (knee / elbow positions are
    poorly observed by contours when the limbs are nearly straight); the default 0.3 keeps
    the lengths near the hull-scaled generic proportions (measured: docs/benchmarks.md).
    Updates the tracker's skeleton and body; returns the refitted poses.
    """
    if lengths:
        _, _, poses = refine_lengths(tracker, obs_frames, poses, iters=length_iters, prior=prior)
    frames = [(p, ob, ims if ims is not None else [None] * len(ob))
              for p, ob, ims in zip(poses, obs_frames, images or [None] * len(poses))]
    _, poses, _ = size_body(tracker, frames, rounds=1, colour=images is not None)
    return poses


def _facing_check(skel, body, pose0, rep, cfg, frames, obs, images, load, K, keep_frames, refine, lengths,
                  length_prior):
    """The front / back check of :func:`auto_track_frames`: the first ``K`` frames tracked in
    lockstep from the start ``pose0`` and from its alternative facing (``rep["alternative"]``,
    popped), the better kept (``rep["facing_check"]``), its cones refined over
    ``keep_frames`` of them when ``refine`` (:func:`refine_model`).  ``obs``, ``images``:
    the first frame's; ``load(frame) -> (images, obs)``.  Returns (skel, body, pose0)."""
    alt = rep.pop("alternative", None)
    starts = [pose0] + ([alt] if (alt is not None and K >= 3) else [])
    trackers = []
    for p in starts:
        t = Tracker(skel, body.copy(), cfg)
        t.history = [p]
        trackers.append(t)
    if K < 3:
        return trackers[0].skel, trackers[0].body, pose0
    # track the first K frames from each facing hypothesis in lockstep: a flipped model
    # must bend joints backwards to follow asymmetric motion and falls behind
    sel = sorted(set(np.linspace(0, K - 1, min(keep_frames, K)).round().astype(int).tolist()))
    kept_obs, kept_img = [obs], [images]
    kept_pose = [[p] for p in starts]
    scores = [[score_fit(t, obs, p)[0]] for t, p in zip(trackers, starts)]
    for n in range(1, K):
        ims, ob = load(frames[n])
        for h, t in enumerate(trackers):
            res = t.track(ob, ims)
            # a model facing the wrong way follows the silhouettes only by bending
            # joints past their limits: that costs it (radians beyond the soft bounds)
            scores[h].append(res.coverage + res.near_fraction - joint_limit_excess(res.pose))
            if n in sel:
                kept_pose[h].append(res.pose)
        if n in sel:
            kept_obs.append(ob)
            kept_img.append(ims)
    means = [float(np.mean(sc)) for sc in scores]
    h = int(np.argmax(means))
    rep["facing_check"] = {"mean_scores": means, "chosen": "best" if h == 0 else "alternative", "frames": K}
    if h == 1:
        rep["yaw_deg"] = float(np.degrees(heading(alt)))
    tracker = trackers[h]
    if refine:
        pose0 = refine_model(tracker, kept_obs, kept_pose[h], kept_img, lengths=lengths, prior=length_prior)[0]
        rep["refined_over_frames"] = [int(frames[i]) for i in sel]
    else:
        pose0 = kept_pose[h][0]
    return tracker.skel, tracker.body, pose0


def _detector_start(cameras, images, frame, refused):
    """The start of :func:`auto_track_frames` when the silhouettes gave none (``refused``:
    why): the detector's joints on ``frame``'s ``images`` -> (joints, report); raises
    MocapInputError with both reasons when the detector cannot run or finds no one."""
    from . import detector
    if not detector.available():
        raise MocapInputError(f"{refused} (the person detector, which starts from any standing pose, "
                              f"cannot run here: {detector.unavailable_reason()})")
    try:
        joints, det = detector.detect_start(cameras, images, frame)
    except MocapInputError as e:
        raise MocapInputError(f"{refused}; the person detector gave no start either: {e}") from e
    return joints, {"start": "detector", "silhouette_start_refused": refused, "detector": det,
                    "confident": False}


def auto_track_frames(cameras: Sequence[Camera], sources: Sequence[AnySource], frames: Iterable[int],
                      plates: Sequence[AnySource | None] | None = None, model: int = 17,
                      config: TrackerConfig | None = None, report: dict[str, Any] | None = None,
                      refine_frames: int = 16, keep_frames: int = 4, refine_lengths: bool = False,
                      length_prior: float = 0.3, work_actor_px: float | None = None,
                      actor_model: tuple[sk.Skeleton, bd.Body] | None = None, model_prior: bool = True,
                      segmenter: str | bool | None = "auto", refine_rig: str = "off",
                      detector_start: bool = True, floor_shadows: bool = True,
                      ) -> Iterator[tuple[TakeResult, int, FrameResult, np.ndarray]]:
    """:func:`core.pipeline.track_frames` with :func:`auto_initialise` on the first frame.

    The first ``refine_frames`` frames are tracked once with the single-frame model, from
    the best start and from the best start facing a clearly different way (front / back
    are nearly indistinguishable in an A-pose when the shoes are lost from the
    silhouettes); the hypothesis with the better mean score (coverage + near fraction,
    minus the radians its joints spend beyond their soft bounds: a backwards model
    follows the motion only by bending them the wrong way) over those frames is kept (``report["auto_init"]["facing_check"]``), its cones are
    refined over ``keep_frames`` of them (:func:`refine_model`, lengths kept), then the
    take is tracked from its first frame with the refined, frozen model.  Yields ``(state, frame_index, FrameResult, joints (15, 3))``
    as track_frames does; ``report`` (a dict, if given) receives the initialisation
    report under ``"auto_init"``.  ``work_actor_px``: as track_frames' (None: its default).
    ``actor_model``: ``(Skeleton, Body)`` sized on an earlier take of this actor (a body
    model file): found, oriented and posed as it is, never re-sized (the facing check
    still runs; :func:`auto_initialise`).  ``segmenter``: as :func:`core.pipeline.track_loop`'s,
    for the start (the first ``refine_frames`` frames' silhouettes) and for the take.
    ``refine_rig``: the rig checked (and refined) on the start's pose before the take is
    tracked (``core.pipeline.check_rig``; the start itself was found on the rig as given).
    ``detector_start``: when the silhouettes alone give no start (the actor is not in an A-
    or T-pose, or not clearly seen) and the person detector can run, the start is the
    detector's joints on the first frame, triangulated (``core.detector.detect_start``, as
    ``--init detect``), the take then tracked from them; ``report["auto_init"]`` then says
    ``"start": "detector"`` and why the silhouettes' start was refused.  False (or no
    detector): refused with the silhouettes' reason.  ``floor_shadows``: as
    ``core.pipeline.track_loop``'s, for the start's silhouettes (the floor from the cameras
    alone: ``core.pipeline.shadow_floor``; a pixel whose floor point no other camera sees
    is the actor's: ``core.floor_shadows``) and for the take.
    """
    work_actor_px = WORK_ACTOR_PX if work_actor_px is None else work_actor_px
    cameras, sources, plates, _ = working_rig(cameras, sources, plates, work_actor_px)
    cfg = with_pixel_scale(config, cameras)
    if actor_model is not None:        # the model is this actor's already: the cones stay as sized
        cfg = dataclasses.replace(cfg, size_from_silhouettes=False)
    frames = list(frames)
    if not frames:
        raise MocapInputError("automatic initialisation: empty frame range")
    bgs = background_models(plates, sources, range(frames[0], frames[-1] + 1))
    detectors = None
    if segmenter_on(segmenter, plates):
        # without plates the start is found on the segmenter's masks, as the take is tracked
        from .detector import PersonDetector
        detectors = [PersonDetector(video=False) for _ in cameras]
    floor_z = shadow_floor(cameras, None, bgs)[0] if floor_shadows else None
    with ThreadPoolExecutor(max_workers=min(2, len(cameras))) as pool, _closing(detectors):
        def load(fi):
            images = [s.read(fi) for s in sources]
            cues = frame_cues(images, bgs, prior=False, detectors=detectors)
            if floor_z is not None:     # no model yet: a floor point no other camera sees is the actor's
                cues, _ = floor_shadow_test(cues, cameras, floor_z, unseen_is_actor=True)
            return images, observe(images, cameras, bgs, pool, detectors=detectors, cues=cues)

        t0 = time.perf_counter()
        images, obs = load(frames[0])
        start_joints = pose0 = None
        skel, body = actor_model if actor_model is not None else (None, None)
        try:
            skel, body, pose0, rep = auto_initialise(cameras, obs, model=model, images=images, config=cfg,
                                                     actor_model=actor_model)
        except MocapInputError as e:
            hint = f"; {NO_PLATE_HINT}" if learnt_from_take(plates) else ""
            refused = f"frame {frames[0]}: {e}{hint}"
            if not detector_start:
                raise MocapInputError(refused) from e
            start_joints, rep = _detector_start(cameras, images, frames[0], refused)
        if start_joints is None:
            skel, body, pose0 = _facing_check(skel, body, pose0, rep, cfg, frames, obs, images, load,
                                              min(refine_frames, len(frames)), keep_frames,
                                              refine=actor_model is None, lengths=refine_lengths,
                                              length_prior=length_prior)
        if report is not None:
            report["auto_init"] = rep
        rep["seconds_with_refinement"] = time.perf_counter() - t0
    # track the take from its first frame: from the start's pose with the refined, frozen
    # model (the first frame is re-fitted hierarchically from it), or from the detector's
    # joints (fitted to them, sized from them); cameras, footage and backgrounds are already
    # at the working resolution: scaling them again would round a camera's size by a pixel
    # away from its background model
    init_seconds = rep["seconds_with_refinement"]
    tracked = track_frames(cameras, sources, frames, start_joints, plates=plates, model=model, config=cfg,
                           skel=skel, body=body, pose0=pose0, bgs=bgs, work_actor_px=0, model_prior=model_prior,
                           segmenter=segmenter, refine_rig=refine_rig, floor_shadows=floor_shadows)
    for n, (state, fi, res, J) in enumerate(tracked):
        if n == 0:      # the first frame carries the initialisation's cost
            res.seconds += init_seconds
            state.seconds[0] = res.seconds
        yield state, fi, res, J
