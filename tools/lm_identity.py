#!/usr/bin/env python3
"""Every Levenberg-Marquardt fit of the package on fixed seeded inputs, its outputs saved
or compared to the last bit (issue 19: one LM solver, ``core/lm.py``; a refactor must not
change a single result).

    python tools/lm_identity.py save OUT.npz       # run every fit, save its outputs
    python tools/lm_identity.py compare OUT.npz    # run again, np.array_equal per output

The inputs are the tests' own (tests/core/test_cost.py, test_sizing.py, test_triangulate.py:
their scene builders, cameras, seeds) plus a few variants of each fit's options, so that
every branch of every loop runs: the tracker's LM (``core.cost.levenberg_marquardt``: all
DOFs and a mask, redraw on / off, ``x0``, ``tol``, ``lam0``, ``max_iter`` 0 / 1), the pose
fit to 3-D joints (``core.joint_fit.fit_pose_to_joints``), the joint-based sizing
(``core.sizing.fit_skeleton_multi``), the colour sizing (``core.sizing.colour_sizing``),
the lengths from images (``core.autoinit.refine_lengths``) and the triangulation's
refinement (``core.triangulate.refine_point``).  Outputs are arrays (the info dicts'
numbers too); ``compare`` exits 1 naming every output that differs, with its largest
relative difference.
"""
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))
import _pkgalias  # noqa: E402

_pkgalias.install()

from markerless_mocap.core import autoinit as ai  # noqa: E402
from markerless_mocap.core import body as bd  # noqa: E402
from markerless_mocap.core import sizing as sz  # noqa: E402
from markerless_mocap.core import skeleton as sk  # noqa: E402
from markerless_mocap.core.cost import CameraObs, ChamferCost, CostConfig, levenberg_marquardt  # noqa: E402
from markerless_mocap.core.joint_fit import fit_pose_to_joints  # noqa: E402
from markerless_mocap.core.tracker import Tracker, TrackerConfig  # noqa: E402
from markerless_mocap.core.triangulate import refine_point, triangulate_joints  # noqa: E402

import test_cost as tc  # noqa: E402
import test_sizing as ts  # noqa: E402
import test_triangulate as tt  # noqa: E402


def _info(prefix, info, out):
    for k, v in info.items():
        out[f"{prefix}.info.{k}"] = np.asarray(v, float)


def _pose(prefix, pose, out):
    out[prefix + ".R"], out[prefix + ".t"], out[prefix + ".angles"] = pose.root_R, pose.root_t, pose.angles


def _skel(prefix, skel, out):
    names = sorted(skel.lengths)
    out[prefix + ".lengths"] = np.array([skel.lengths[n] for n in names])
    out[prefix + ".offsets"] = np.asarray(skel.offsets)


def _body(prefix, body, out):
    for a in ("a", "b", "k", "h"):
        out[f"{prefix}.{a}"] = np.asarray(getattr(body, a))


# ------------------------------------------------------------------ the tracker's LM
def _synthetic_scene(rng):
    """tests/core/test_cost.py::test_lm_recovers_perturbed_pose_on_synthetic_maps's scene: chamfer
    maps drawn from the true pose's own projected rims, a start 10 deg / 5 cm off."""
    import cv2
    skel = sk.Skeleton.generic()
    body = bd.make_body(skel, 17)
    cams = tc.ring_cameras(4, size=(400, 300))
    truth = sk.Pose.rest(root_t=(0.1, -0.1, 0.93), yaw=0.3)
    truth.angles[sk.DOF["l_upper_arm.y"] - 6] = -0.6
    truth.angles[sk.DOF["r_upper_arm.y"] - 6] = 0.6
    truth.angles[sk.DOF["l_forearm.x"] - 6] = 0.5
    truth.angles[sk.DOF["r_thigh.x"] - 6] = 0.3
    truth.angles[sk.DOF["r_shin.x"] - 6] = -0.5
    cost_t = ChamferCost(skel, body, [CameraObs(c, np.zeros((c.size[1], c.size[0])), np.zeros((0, 2)))
                                      for c in cams], CostConfig())
    ev = cost_t(truth, np.zeros(44), jac=False, keep_projection=True)
    obs = []
    for c, (uv, vis) in zip(cams, ev.projected):
        img = np.full((c.size[1], c.size[0]), 255, np.uint8)
        for ci in range(uv.shape[0]):
            for r in range(2):
                p = uv[ci, r][vis[ci, r]]
                if len(p) > 1:
                    cv2.polylines(img, [np.round(p).astype(np.int32)], False, 0, 1)
        d = cv2.distanceTransform(img, cv2.DIST_L2, 5).astype(np.float64)
        pts = np.stack(np.nonzero(img == 0)[::-1], 1).astype(float)
        obs.append(CameraObs(c, np.minimum(d, 40.0), pts))
    start = truth.copy()
    start.angles += np.deg2rad(10) * rng.choice([-1, 1], size=sk.N_ANGLES)
    start.root_t = start.root_t + np.array([0.05, -0.03, 0.02])
    return skel, body, obs, truth, start


def _random_scene(term):
    """tests/core/test_cost.py::test_cost_jacobian_vs_finite_differences's scene: smooth random
    maps and points (an LM that rejects steps often)."""
    rng = np.random.default_rng(7)
    skel = sk.Skeleton.generic()
    body = bd.make_body(skel, 17)
    cams = tc.ring_cameras()
    pose = sk.Pose.rest(root_t=(0, 0, 0.93), yaw=0.4)
    pose.angles[:] = rng.normal(size=sk.N_ANGLES) * 0.15
    obs = []
    for c in cams:
        pts = np.stack([rng.uniform(40, 280, 300), rng.uniform(20, 220, 300)], 1)
        obs.append(CameraObs(c, tc.smooth_map(rng, c.size), pts, None, pts[::2] + 3.0,
                             tc.smooth_map(rng, c.size) if term == "model" else None))
    cfg = CostConfig(w_model=1.0 if term == "model" else 0.0, w_image=1.0 if term == "image" else 0.0,
                     w_contour=1.0 if term == "image" else 0.0, image_cap=1e9, contour_cap=1e9, w_prior=0.5,
                     w_outside=1.0 if term == "model" else 0.0)
    return skel, body, obs, pose, cfg


def fits_cost(out):
    rng = np.random.default_rng(3)
    skel, body, obs, truth, start = _synthetic_scene(rng)
    arms = np.zeros(44, bool)
    arms[:6] = True
    for n in ("l_upper_arm", "r_upper_arm", "l_forearm", "r_forearm"):
        arms[[sk.DOF[d] for d in sk.DOF if d.startswith(n + ".")]] = True
    x0 = np.zeros(44)
    x0[arms] = np.random.default_rng(9).normal(0, 0.02, arms.sum())
    runs = {
        "test": dict(free=np.ones(44, bool), max_iter=40, rng=rng),
        "mask_tol_lam0": dict(free=arms, max_iter=15, rng=np.random.default_rng(5), tol=1e-6, lam0=1e-2),
        "noredraw_x0": dict(free=arms, max_iter=10, rng=np.random.default_rng(6), x0=x0, redraw=False),
        "defaults": dict(free=np.ones(44, bool)),
        "one_iter": dict(free=np.ones(44, bool), max_iter=1, rng=np.random.default_rng(2)),
        "zero_iter": dict(free=np.ones(44, bool), max_iter=0, rng=np.random.default_rng(2)),
        "coarse_tol": dict(free=np.ones(44, bool), max_iter=30, rng=np.random.default_rng(4), tol=0.2),
    }
    # image edge points on (w_image, off by default): the subsets redrawn per iteration matter
    runs["edges_redraw"] = dict(free=np.ones(44, bool), max_iter=12, rng=np.random.default_rng(12),
                                cfg=CostConfig(w_prior=0.05, w_image=0.5, n_image_points=60))
    runs["edges_noredraw"] = dict(free=arms, max_iter=12, rng=np.random.default_rng(12), redraw=False,
                                  cfg=CostConfig(w_prior=0.05, w_image=0.5, n_image_points=60))
    for name, kw in runs.items():
        cost = ChamferCost(skel, body, obs, kw.pop("cfg", CostConfig(w_prior=0.05)))
        free = kw.pop("free")
        x, info = levenberg_marquardt(cost, start, free, **kw)
        out[f"cost.{name}.x"] = x
        _info(f"cost.{name}", info, out)
    for term in ("model", "image"):
        skel, body, obs, pose, cfg = _random_scene(term)
        cost = ChamferCost(skel, body, obs, cfg)
        x, info = levenberg_marquardt(cost, pose, np.ones(44, bool), max_iter=12,
                                      rng=np.random.default_rng(1))
        out[f"cost.random_{term}.x"] = x
        _info(f"cost.random_{term}", info, out)
    # the tracker's own call (Tracker.fit): its rng, its defaults
    tr = Tracker(skel, body)
    _, _, obs, truth, start = _synthetic_scene(np.random.default_rng(3))
    pose, info = tr.fit(obs, start, prior_pose=start)
    _pose("cost.tracker_fit", pose, out)
    _info("cost.tracker_fit", info, out)


# ------------------------------------------------------------------ joints
def _joint_frames(n=4, seed=3):
    """tests/core/test_sizing.py::test_fit_skeleton_multi_noisy_joints's joints."""
    rng = np.random.default_rng(seed)
    L = sk.generic_lengths(1.55)
    L.update(thigh=0.36, shin=0.40, upper_arm=0.27, forearm=0.21, hip_width=0.17, shoulder_width=0.33)
    true = sk.Skeleton.from_lengths(L)
    frames = []
    for f in range(n):
        pose = ts._apose(true, yaw=0.3 * f, rng=rng, jitter=0.25)
        kin = sk.forward_kinematics(true, pose)
        frames.append({nm: kin.o[s] + rng.normal(0, 0.01, 3) for nm, s in sk.JOINT_SEGMENT.items()})
    return true, frames


def fits_joints(out):
    true, frames = _joint_frames()
    gen = sk.Skeleton.generic()
    for f, J in enumerate(frames):
        for sname, skel in (("true", true), ("generic", gen)):
            pose, rms = fit_pose_to_joints(skel, J)
            _pose(f"joints.{sname}.{f}", pose, out)
            out[f"joints.{sname}.{f}.rms"] = np.array(rms)
    pose0 = ts._apose(true, yaw=0.5)
    pose, rms = fit_pose_to_joints(true, frames[1], pose0=pose0, iters=5, prior=1e-2)
    _pose("joints.pose0_iters5", pose, out)
    out["joints.pose0_iters5.rms"] = np.array(rms)

    skel, poses, rms = sz.fit_skeleton_multi(frames)
    _skel("multi.test", skel, out)
    for f, p in enumerate(poses):
        _pose(f"multi.test.{f}", p, out)
    out["multi.test.rms"] = np.array(rms)
    skel, poses, rms = sz.fit_skeleton_multi(frames[:2], skel0=gen, iters=3, prior_angles=1e-2,
                                             prior_lengths=1e-1)
    _skel("multi.variant", skel, out)
    for f, p in enumerate(poses):
        _pose(f"multi.variant.{f}", p, out)
    out["multi.variant.rms"] = np.array(rms)
    # a start far off (0.3 and 5 times the lengths) on noisy joints: infeasible (negative
    # length) and rejected steps
    rng = np.random.default_rng(0)
    for scale in (0.3, 5.0):
        s0 = sk.Skeleton.from_lengths({k: scale * v for k, v in true.lengths.items()})
        noisy = [{n: p + rng.normal(0, 0.1, 3) for n, p in J.items()} for J in frames[:2]]
        skel, poses, rms = sz.fit_skeleton_multi(noisy, skel0=s0, iters=8)
        _skel(f"multi.scale{scale}", skel, out)
        for f, p in enumerate(poses):
            _pose(f"multi.scale{scale}.{f}", p, out)
        out[f"multi.scale{scale}.rms"] = np.array(rms)


# ------------------------------------------------------------------ triangulation
def fits_triangulate(out):
    import dataclasses
    cams = tt._rig()
    rng = np.random.default_rng(1)
    pts = {f"j{i}": rng.uniform([-0.5, -0.5, 0.2], [0.5, 0.5, 1.8]) for i in range(40)}
    marks = tt._marks(cams, pts, rng, sigma=1.0)
    res, rms = triangulate_joints(cams, marks, return_rms=True)
    out["tri.noise.X"] = np.array([res[j] for j in pts])
    out["tri.noise.rms"] = np.array([rms[j] for j in pts])
    dcams = tt._rig(dist=np.array([-0.25, 0.08, 0.001, -0.001, 0.0]))
    fcams = [dataclasses.replace(c, dist=np.array([0.12, -0.03, 0.008, -0.001]), fisheye=True,
                                 K=c.K * [[0.5], [0.5], [1.0]] + [[0, 0, 200.0], [0, 0, 150.0], [0, 0, 0]])
             for c in tt._rig()]
    for name, cs, seed in (("dist", dcams, 0), ("fisheye", fcams, 1)):
        rng = np.random.default_rng(seed)
        pts = {f"j{i}": rng.uniform([-0.5, -0.5, 0.2], [0.5, 0.5, 1.8]) for i in range(10)}
        res, rms = triangulate_joints(cs, tt._marks(cs, pts, np.random.default_rng(seed + 10), sigma=0.5),
                                      return_rms=True)
        out[f"tri.{name}.X"] = np.array([res[j] for j in pts])
        out[f"tri.{name}.rms"] = np.array([rms[j] for j in pts])
    # refine_point from far starts, few iterations, 2 views (the damping's reject path)
    rng = np.random.default_rng(4)
    for i in range(6):
        X = rng.uniform([-0.5, -0.5, 0.2], [0.5, 0.5, 1.8])
        uv = np.array([c.project(X[None])[0] for c in dcams]) + rng.normal(0, 2.0, (4, 2))
        start = X + rng.normal(0, 0.3, 3)
        for iters in (3, 15):
            Xr, r = refine_point(dcams, uv, start, iters=iters)
            out[f"tri.refine{i}.{iters}.X"], out[f"tri.refine{i}.{iters}.r"] = Xr, r
        Xr, r = refine_point(dcams[:2], uv[:2], start + 1.0)
        out[f"tri.refine{i}.two.X"], out[f"tri.refine{i}.two.r"] = Xr, r


# ------------------------------------------------------------------ sizing from images
def fits_colour(out):
    rng = np.random.default_rng(1)
    skel, body, pose, _, _ = ts._cone_setup(rng)
    cams = ts._cams()
    obs = [CameraObs(c, np.zeros((240, 320), np.float32), np.zeros((0, 2))) for c in cams]
    imgs = [ts._smooth_image(rng, c.size) for c in cams]
    for name, cfg in (("test_cfg", sz.SizingConfig(blur_sigma=0.0, w_prior=1.0)),
                      ("default_cfg", sz.SizingConfig()),
                      ("weak_prior", sz.SizingConfig(w_prior=0.1, iters=12)),
                      # until no step lowers the cost (rejected steps, the stop)
                      ("converged", sz.SizingConfig(w_prior=0.01, iters=40)),
                      # the actor out of every view: no samples, the stop before the first step
                      ("no_samples", sz.SizingConfig())):
        p = pose
        if name == "no_samples":
            p = pose.copy()
            p.root_t = p.root_t + np.array([0.0, 0.0, 50.0])
        sized, info = sz.colour_sizing(skel, body, [(p, obs, imgs)], cfg)
        _body(f"colour.{name}", sized, out)
        _info(f"colour.{name}", info, out)


def fits_lengths(out):
    rng = np.random.default_rng(3)
    skel, body, obs, truth, start = _synthetic_scene(rng)
    _, _, obs2, truth2, start2 = _synthetic_scene(np.random.default_rng(8))
    for name, (obs_frames, poses, kw) in {
            "one": ([obs], [start], dict(iters=3)),
            "two": ([obs, obs2], [start, start2], dict(iters=2, prior=0.1, rng=np.random.default_rng(2))),
            "params": ([obs], [truth], dict(iters=4, params=("thigh", "shin"))),
            "edges": ([obs], [start], dict(iters=3, rng=np.random.default_rng(13))),
            # empty chamfer maps: zero cost at the start, every step rejected, the stop
            "zero_maps": ([[CameraObs(ob.cam, np.zeros_like(ob.dmap), np.zeros((0, 2))) for ob in obs]],
                          [truth], dict(iters=5)),
    }.items():
        tall = sk.Skeleton.from_lengths({k: 1.05 * v for k, v in skel.lengths.items()})
        cfg = TrackerConfig()
        if name == "edges":          # image edge points on: the hook's subset redraw matters
            cfg.cost = CostConfig(w_image=0.5, n_image_points=60)
        tr = Tracker(tall, bd.make_body(tall, 17), cfg)
        s, b, ps = ai.refine_lengths(tr, obs_frames, poses, **kw)
        _skel(f"lengths.{name}", s, out)
        _body(f"lengths.{name}", b, out)
        for f, p in enumerate(ps):
            _pose(f"lengths.{name}.{f}", p, out)


FITS = (fits_cost, fits_joints, fits_triangulate, fits_colour, fits_lengths)


def run():
    out = {}
    for f in FITS:
        f(out)
    return out


def main(argv):
    if len(argv) != 2 or argv[0] not in ("save", "compare"):
        print(__doc__)
        return 2
    out = run()
    if argv[0] == "save":
        np.savez(argv[1], **out)
        print(f"saved {len(out)} outputs to {argv[1]}")
        return 0
    ref = np.load(argv[1])
    bad = []
    missing = sorted(set(ref.files) ^ set(out))
    for k in sorted(set(ref.files) & set(out)):
        a, b = ref[k], out[k]
        if a.shape != b.shape or not np.array_equal(a, b):
            rel = (np.max(np.abs(a - b) / np.maximum(np.abs(a), 1e-300)) if a.shape == b.shape else np.inf)
            bad.append(f"{k}: max relative difference {rel:.3g}")
    for line in bad:
        print("DIFFERS", line)
    for k in missing:
        print("MISSING", k)
    print(f"{len(out)} outputs, {len(bad)} differ, {len(missing)} missing on one side")
    return 1 if bad or missing else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
