"""Automatic initialisation of a take: find, orient, pose and size the actor from the
silhouettes of the first frame, with no manual marks (thesis §5.4-5.5, method.md §8).

1. **Visual hull** (:func:`visual_hull`): a voxel grid over the volume seen by >= 3
   cameras (2 when only 2 have a silhouette), carved by the silhouettes (coarse 8 cm grid on dilated silhouettes, then
   a 3 cm grid around what survived; largest connected component).  Gives the floor
   (lowest voxel), the stature (hull height) and the root position (centroid of the
   voxels at hip height).  World is Z up (the calibration convention).
2. **Orientation search**: a generic model (core.skeleton.Skeleton.generic scaled to
   the hull height, core.body.make_body) in an A-pose (arms 40 deg out, legs 3.5 deg
   apart) is placed at the root estimate for ``n_yaws`` yaws; each is fitted with the
   root, then the first level of the hierarchy free (core.tracker.HIERARCHY); the best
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
:func:`reinitialise` recovers a lost track with the same machinery.
"""
import dataclasses
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from . import body as bd
from . import skeleton as sk
from .cost import ChamferCost, bounds_excess
from .errors import MocapInputError
from .sizing import LENGTH_PARAMS, lengths_from_params, params_from_lengths, size_body
from .tracker import ALL, HIERARCHY, LEVEL1, ROOT_ONLY, Tracker, TrackerConfig

#: A-pose joint angles (radians) of the generic start
A_POSE = {"l_upper_arm.y": -0.7, "r_upper_arm.y": 0.7, "l_thigh.y": -0.06, "r_thigh.y": 0.06,
          "l_forearm.x": 0.1, "r_forearm.x": 0.1}

MIN_COVERAGE = 0.55          #: refuse below this fraction of the outline explained
MAX_RESIDUAL_PX = 8.0        #: refuse above this median model -> image distance


# ============================================================================ visual hull

def _carve(cameras, sils, pts, min_views=2, misses=1):
    """Keep points (P, 3) seen by >= ``min_views`` cameras and inside the silhouette of
    all of them but at most ``misses`` (silhouettes lose dark hair, shoes and hands in
    some views; a strict intersection would carve them away).  ``misses`` only applies
    to points seen by >= 3 cameras.  Returns (P,) bool."""
    inside = np.zeros(len(pts), int)
    views = np.zeros(len(pts), int)
    for cam, sil in zip(cameras, sils):
        if sil is None:
            continue
        H, W = sil.shape
        front = cam.to_camera(pts)[:, 2] > 0.1
        uv = np.full((len(pts), 2), -1.0)
        uv[front] = cam.project(pts[front])
        u, v = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
        inimg = front & (u >= 0) & (u < W) & (v >= 0) & (v < H)
        views += inimg
        ok = np.zeros(len(pts), bool)
        ok[inimg] = sil[v[inimg], u[inimg]]
        inside += ok
    allowed = np.where(views >= 3, misses, 0)
    return (views >= min_views) & (inside >= views - allowed)


def hull_floor(z, voxel, share=0.1, feet=0.25):
    """Height (m) of the bottom face of the lowest voxel layer that holds at least ``share``
    of the largest layer within ``feet`` metres of the bottom (the feet's cross-section).

    z : (P,) voxel-centre heights on a grid of step ``voxel``.  A few stray voxels under
    the feet -- a contact shadow carved consistently in three views -- are not the floor;
    taking the lowest voxel put it 7 cm low on a studio take."""
    z = np.asarray(z, float)
    levels, counts = np.unique(np.round((z - z.min()) / voxel).astype(int), return_counts=True)
    low = levels <= int(round(feet / voxel))          # levels count up from 0 at the bottom
    first = levels[np.nonzero(counts >= share * counts[low].max())[0][0]]
    return float(z.min() + first * voxel - voxel / 2)


def visual_hull(cameras, sils, coarse=0.08, fine=0.03, z_range=None, floor_z=None):
    """Coarse visual hull of the actor.

    cameras : list of Camera; sils : list of (H, W) bool silhouettes (None = no view).
    z_range : (zmin, zmax) metres; default (-0.3, highest camera + 0.5).
    floor_z : the floor's height if known.  Default (open choice): z = 0 when the hull's
        lowest voxel layer holding a tenth of the feet's cross-section lies within
        [-0.05, 0.25] m (calibration boards put the world origin on the floor; the shoes
        are often missing from silhouettes), else that layer.
    Returns dict with ``points`` (P, 3) fine voxel centres, ``voxel`` (m), ``floor``,
    ``top``, ``height`` (m), ``centroid`` (3,), ``root_xy`` (2,), ``axes`` (2, 2)
    horizontal principal directions (major first).  Raises MocapInputError when fewer
    than 2 cameras have a silhouette or nothing survives the carving.
    """
    import cv2
    from scipy import ndimage
    have = [c.name for c, s in zip(cameras, sils) if s is not None and s.any()]
    if len(have) < 2:
        raise MocapInputError(f"automatic initialisation: the actor's silhouette is found in "
                              f"{len(have)} camera(s) ({', '.join(have) or 'none'}); need at least 2")
    sils = [s if (s is not None and s.any()) else None for s in sils]
    C = np.array([c.center for c in cameras])
    lo, hi = C[:, :2].min(0), C[:, :2].max(0)
    if z_range is None:
        z_range = (-0.3, float(C[:, 2].max()) + 0.5)

    def grid(lo3, hi3, step):
        axes = [np.arange(lo3[i] + step / 2, hi3[i], step) for i in range(3)]
        g = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
        return g, axes

    dil = lambda s, r: None if s is None else cv2.dilate(s.astype(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8)).astype(bool)  # noqa: E731
    g, _ = grid(np.r_[lo, z_range[0]], np.r_[hi, z_range[1]], coarse)
    # seen by >= 3 cameras when there are: two facing cameras alone leave long phantoms
    mv = min(3, len(have))
    k = _carve(cameras, [dil(s, 6) for s in sils], g.reshape(-1, 3), min_views=mv).reshape(g.shape[:3])
    lab, n = ndimage.label(k)
    if n == 0:
        raise MocapInputError("automatic initialisation: the silhouettes do not intersect in 3-D "
                              "(visual hull empty): check the calibration and the background plates")
    sizes = ndimage.sum(k, lab, index=np.arange(1, n + 1))
    sel = g[lab == (1 + int(np.argmax(sizes)))]
    lo3, hi3 = sel.min(0) - coarse, sel.max(0) + coarse
    g, axes = grid(lo3, hi3, fine)
    shape = g.shape[:3]
    k = _carve(cameras, [dil(s, 1) for s in sils], g.reshape(-1, 3), min_views=mv).reshape(shape)
    lab, n = ndimage.label(k)
    if n == 0:
        raise MocapInputError("automatic initialisation: the visual hull is empty at 3 cm resolution")
    sizes = ndimage.sum(k, lab, index=np.arange(1, n + 1))
    big = lab == (1 + int(np.argmax(sizes)))
    P = g[big]
    floor, top = hull_floor(P[:, 2], fine), float(P[:, 2].max() + fine / 2)
    if floor_z is not None:
        floor = float(floor_z)
    elif -0.05 <= floor <= 0.25:
        floor = 0.0          # shoes are often lost in the silhouettes: the world floor z = 0
    height = top - floor
    band = np.abs(P[:, 2] - (floor + 0.52 * height)) < 0.1 * height
    root_xy = (P[band] if band.sum() > 5 else P)[:, :2].mean(0)
    Q = P[:, :2] - P[:, :2].mean(0)
    w, V = np.linalg.eigh(Q.T @ Q / max(len(Q), 1))
    return {"points": P, "voxel": fine, "floor": floor, "top": top, "height": height,
            "centroid": P.mean(0), "root_xy": root_xy, "axes": V[:, ::-1].T,
            "n_voxels": int(len(P))}


# ============================================================================ model and poses

def a_pose(skel, root_xy, floor, yaw):
    """Generic A-pose standing on ``floor`` at ``root_xy``, facing ``yaw`` (0 = +y)."""
    L = skel.lengths
    z = floor + L["thigh"] + L["shin"] + L["ankle_height"]
    p = sk.Pose.rest(root_t=(root_xy[0], root_xy[1], z), yaw=yaw)
    for n, v in A_POSE.items():
        p.angles[sk.DOF[n] - sk.N_ROOT] = v
    return p


def heading(pose):
    """Yaw (radians, 0 = facing +y, counter-clockwise about z) of a pose's pelvis."""
    f = pose.root_R[:, 1]
    return float(np.arctan2(-f[0], f[1]))


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def joint_limit_excess(pose):
    """Sum over the joint angles of how far (radians) they lie outside the soft anatomical
    bounds (``core.cost.SOFT_BOUNDS_DEG``); 0 for an anatomically plausible pose."""
    over, under = bounds_excess(pose.angles)
    return float(np.sum(over + under))


def score_fit(tracker, obs, pose):
    """(score, median residual px, near fraction, coverage): score = coverage + near fraction."""
    med, frac, cov, _ = tracker.evaluate(obs, pose)
    return cov + frac, med, frac, cov


def _hier_fit(tracker, obs, pose, levels, iters):
    for free in levels:
        pose, _ = tracker.fit(obs, pose, free=free, iters=iters, prior_pose=pose)
    return pose


def orientation_search(tracker, obs, root_xy, floor, yaws, keep=2, iters=6, start_angles=None,
                       progress=None):
    """Fit the model at each yaw (root, then first hierarchy level), then the ``keep``
    best through the whole hierarchy.  Returns list of (score, med, frac, cov, yaw, pose),
    best first (the first ``keep`` entries are the fully fitted ones).  ``progress``:
    optional callable(fraction in [0, 1], message) before each fit (it may raise to stop
    the search there)."""
    progress = progress or (lambda f, m: None)
    n_fits = max(1, len(yaws) + min(keep, len(yaws)))
    cand = []
    for i, yaw in enumerate(yaws):
        progress(i / n_fits, f"facing {np.degrees(yaw):.0f} deg")
        p = a_pose(tracker.skel, root_xy, floor, yaw)
        if start_angles is not None:
            p.angles = np.array(start_angles, float)
        p = _hier_fit(tracker, obs, p, (ROOT_ONLY, LEVEL1), iters)
        cand.append(score_fit(tracker, obs, p) + (float(yaw), p))
    cand.sort(key=lambda c: -c[0])
    full = []
    for i, c in enumerate(cand[:keep]):
        progress((len(yaws) + i) / n_fits, f"full fit facing {np.degrees(c[4]):.0f} deg")
        p = _hier_fit(tracker, obs, c[-1], HIERARCHY[1:], iters)
        full.append(score_fit(tracker, obs, p) + (c[4], p))
    full.sort(key=lambda c: -c[0])
    return full + cand[keep:]


# ============================================================================ lengths from images

def rebody(skel, body):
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


def refine_lengths(tracker, obs_frames, poses, iters=4, params=IMAGE_LENGTHS, rng=None, prior=0.3):
    """Chamfer fit of segment lengths jointly with the poses of one or more frames.

    tracker : Tracker whose skeleton / body are refined (replaced on return);
    obs_frames : list of per-frame CameraObs lists; poses : their poses.
    Residuals: the tracker's chamfer cost of every frame (random image-point subsets
    fixed within an iteration), laid out per rim-sample slot (:func:`_fixed_layout`) so
    that different skeletons can be differenced, plus a prior of weight ``prior`` per
    centimetre tying each length to its start (lengths the images do not constrain stay
    put).  Length columns by central differences (+-2 mm: skeleton and cone layout
    rebuilt, visibility recomputed), pose columns analytic; LM, length steps clipped to
    3 cm.  Returns (skel, body, poses).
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

    xs = [np.zeros(D) for _ in range(F)]
    lam = 1e-2
    for _ in range(iters):
        _, _, cs = costs(p)
        subsets = []
        for c in cs:
            c.draw_subsets(rng)
            subsets.append(c.subsets)
        r, Js = resid(p, xs, subsets, jac=True)
        if r is None:
            break
        n = len(r)
        J = np.zeros((n, P + F * D))
        row = 0
        for f, Jf in enumerate(Js):
            J[row:row + len(Jf), P + f * D:P + (f + 1) * D] = Jf
            row += len(Jf)
        J[row:, :P] = prior * 100 * np.eye(P)
        for i, pi in enumerate(sel):
            e = np.zeros(len(p))
            e[pi] = 2e-3
            rp, _ = resid(p + e, xs, subsets)
            rm_, _ = resid(p - e, xs, subsets)
            if rp is not None and rm_ is not None and len(rp) == n and len(rm_) == n:
                J[:row, i] = (rp - rm_)[:row] / 4e-3
        A = J.T @ J
        g = J.T @ r
        dA = np.maximum(np.diag(A), 1e-9 * max(np.diag(A).max(), 1e-12))
        f0 = float(r @ r)
        ok = False
        for _ in range(5):
            step = np.linalg.solve(A + lam * np.diag(dA), -g)
            pt = p.copy()
            pt[sel] += np.clip(step[:P], -0.03, 0.03)
            xt = [x + step[P + f * D:P + (f + 1) * D] for f, x in enumerate(xs)]
            rt, _ = resid(pt, xt, subsets)
            if rt is not None and rt @ rt < f0:
                p, xs = pt, xt
                lam = max(lam / 3, 1e-6)
                ok = True
                break
            lam *= 4
        if not ok:
            break
    s, b, _ = costs(p)
    poses = [pose.apply(x) for pose, x in zip(poses, xs)]
    tracker.skel, tracker.body = s, b
    return s, b, poses


# ============================================================================ legs from the floor

def legs_to_floor(tracker, obs, pose, floor, iters=3, tol=0.005, max_change=0.25):
    """Leg length from floor contact, for a start where the actor stands on both feet.

    The fitted pelvis is placed by the trunk's contours; the hip joints then hang at a
    height the images do fix, whereas the knee and the hip joint's height are barely
    observable on straight legs (chamfer scans on the 2.0 m walker were flat within
    +-6 cm).  Standing, the soles touch the floor: each ankle joint is ``ankle_height``
    above it.  The mean height error of the two ankles is taken off thigh and shin in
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


def auto_initialise(cameras, obs, model=17, images=None, config=None, n_yaws=8, keep=2,
                    size=True, lengths=False, floor_contact=True, actor_model=None, progress=None):
    """Find, orient, pose and size the actor from one frame.

    cameras : list of Camera; obs : list of CameraObs of the same frame (with ``sil``);
    images : optional list of (H, W, 3) BGR frames (the colour sizing stage needs them).
    lengths : also refine segment lengths from the images (:func:`refine_lengths`).  Off
        by default: on studio takes it traded thigh against shin by +-4 cm (knee position
        barely observable from contours of straight legs), whereas the hull-scaled generic
        proportions stayed within 3 cm.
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


def describe_start(rep):
    """One line saying how an automatic start went and how far to trust it, for the
    operator's report and the command line.  ``rep`` is :func:`auto_initialise`'s report
    (or ``report["auto_init"]`` of :func:`auto_track_frames`, with its facing check).
    Returns (text, confident)."""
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


def reinitialise(tracker, obs, last_good_pose, yaw_offsets_deg=(0, 45, -45, 90, -90, 180), keep=2,
                 try_generic=True):
    """Recover a lost track: root re-found from the visual hull (else the last good
    root), yaw searched around the last good heading, joint angles started from the last
    good pose and (``try_generic``) from the generic A-pose, hierarchical fit.  Returns the best Pose
    (the tracker's sizes are kept; its history is reset to that pose)."""
    try:
        hull = visual_hull([ob.cam for ob in obs], [ob.sil for ob in obs])
        root_xy = hull["root_xy"]
    except MocapInputError:
        root_xy = last_good_pose.root_t[:2]
    yaw0 = heading(last_good_pose)
    yaws = yaw0 + np.radians(np.asarray(yaw_offsets_deg, float))
    floor = last_good_pose.root_t[2] - (tracker.skel.lengths["thigh"] + tracker.skel.lengths["shin"]
                                        + tracker.skel.lengths["ankle_height"])
    best = None
    for start in (last_good_pose.angles, None) if try_generic else (last_good_pose.angles,):
        res = orientation_search(tracker, obs, root_xy, floor, yaws, keep=keep,
                                 iters=tracker.cfg.init_iter, start_angles=start)
        if best is None or res[0][0] > best[0]:
            best = res[0]
    tracker.history = [best[-1]]
    return best[-1]


def refine_model(tracker, obs_frames, poses, images=None, length_iters=6, prior=0.3, lengths=True):
    """Refine segment lengths and cone sizes over several tracked frames (where limbs bend,
    joint positions become observable), alternating with pose fits (thesis §5.5.4).

    obs_frames : list of per-frame CameraObs lists; poses : their tracked poses;
    images : optional list of per-frame image lists (colour stage); prior : length prior
    per centimetre (see :func:`refine_lengths`); lengths : refine lengths at all (else
    only the cones; :func:`auto_track_frames` passes False).  Measured on studio takes: with a weak
    prior (0.05) the chamfer trades thigh against shin and upper arm against forearm
    (knee / elbow positions are poorly observed by contours when the limbs are nearly
    straight) and the lengths got worse; the default 0.3 keeps them near the hull-scaled
    generic proportions.  Updates the tracker's skeleton and body; returns the refitted
    poses.
    """
    if lengths:
        _, _, poses = refine_lengths(tracker, obs_frames, poses, iters=length_iters, prior=prior)
    frames = [(p, ob, ims if ims is not None else [None] * len(ob))
              for p, ob, ims in zip(poses, obs_frames, images or [None] * len(poses))]
    _, poses, _ = size_body(tracker, frames, rounds=1, colour=images is not None)
    return poses


def auto_track_frames(cameras, sources, frames, plates=None, model=17, config=None, report=None,
                      refine_frames=16, keep_frames=4, refine_lengths=False, length_prior=0.3,
                      work_actor_px=None, actor_model=None, model_prior=True, segmenter="auto",
                      refine_rig="off"):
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
    """
    from .pipeline import (NO_PLATE_HINT, WORK_ACTOR_PX, _closing, background_models, learnt_from_take, observe,
                           segmenter_on, track_frames, with_pixel_scale, working_rig)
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
    with ThreadPoolExecutor(max_workers=min(2, len(cameras))) as pool, _closing(detectors):
        def load(fi):
            images = [s.read(fi) for s in sources]
            return images, observe(images, cameras, bgs, pool, detectors=detectors)

        t0 = time.perf_counter()
        images, obs = load(frames[0])
        try:
            skel, body, pose0, rep = auto_initialise(cameras, obs, model=model, images=images, config=cfg,
                                                     actor_model=actor_model)
        except MocapInputError as e:
            hint = f"; {NO_PLATE_HINT}" if learnt_from_take(plates) else ""
            raise MocapInputError(f"frame {frames[0]}: {e}{hint}") from e
        alt = rep.pop("alternative", None)
        K = min(refine_frames, len(frames))
        starts = [pose0] + ([alt] if (alt is not None and K >= 3) else [])
        trackers = []
        for p in starts:
            t = Tracker(skel, body.copy(), cfg)
            t.history = [p]
            trackers.append(t)
        if K >= 3:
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
            rep["facing_check"] = {"mean_scores": means, "chosen": "best" if h == 0 else "alternative",
                                   "frames": K}
            if h == 1:
                rep["yaw_deg"] = float(np.degrees(heading(alt)))
            tracker = trackers[h]
            if actor_model is None:
                poses = refine_model(tracker, kept_obs, kept_pose[h], kept_img, lengths=refine_lengths,
                                     prior=length_prior)
                pose0 = poses[0]
                rep["refined_over_frames"] = [int(frames[i]) for i in sel]
            else:
                pose0 = kept_pose[h][0]
            del kept_obs, kept_img
        else:
            tracker = trackers[0]
        skel, body = tracker.skel, tracker.body
        if report is not None:
            report["auto_init"] = rep
        rep["seconds_with_refinement"] = time.perf_counter() - t0
    # track the take from its first frame with the refined, frozen model (the first frame
    # is re-fitted hierarchically from the auto-initialised pose); cameras, footage and
    # backgrounds are already at the working resolution: scaling them again would round
    # a camera's size by a pixel away from its background model
    init_seconds = rep["seconds_with_refinement"]
    for n, (state, fi, res, J) in enumerate(track_frames(cameras, sources, frames, plates=plates, model=model,
                                                         config=cfg, skel=skel, body=body, pose0=pose0,
                                                         bgs=bgs, work_actor_px=0, model_prior=model_prior,
                                                         segmenter=segmenter, refine_rig=refine_rig)):
        if n == 0:      # the first frame carries the initialisation's cost
            res.seconds += init_seconds
            state.seconds[0] = res.seconds
        yield state, fi, res, J
