"""The chamfer cost: model->image and image->model Jacobians against central finite differences,
and the LM's recovery of a perturbed pose on synthetic distance maps."""
import numpy as np
import pytest

from markerless_mocap.core import body as bd
from markerless_mocap.core import skeleton as sk
from markerless_mocap.core.camera import Camera
from markerless_mocap.core.cost import CameraObs, ChamferCost, CostConfig, levenberg_marquardt


def ring_cameras(n=4, size=(320, 240), radius=4.5, target=(0, 0, 1.0)):
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + 0.3
        eye = np.array([radius * np.cos(a), radius * np.sin(a), 1.8])
        cams.append(Camera.look_at(f"cam{i + 1:02d}", eye, target, size, fx=300.0,
                                   dist=[0.02, -0.01, 0.001, -0.001, 0.0]))
    return cams


def smooth_map(rng, size):
    w, h = size
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    m = np.zeros((h, w))
    for _ in range(6):
        cx, cy, s = rng.uniform(0, w), rng.uniform(0, h), rng.uniform(20, 60)
        m += rng.uniform(2, 10) * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * s * s))
    return m.astype(np.float64)


@pytest.mark.parametrize("term", ["model", "image"])
def test_cost_jacobian_vs_finite_differences(term):
    rng = np.random.default_rng(7)
    skel = sk.Skeleton.generic()
    body = bd.make_body(skel, 17)
    cams = ring_cameras()
    pose = sk.Pose.rest(root_t=(0, 0, 0.93), yaw=0.4)
    pose.angles[:] = rng.normal(size=sk.N_ANGLES) * 0.15
    obs = []
    for c in cams:
        pts = np.stack([rng.uniform(40, 280, 300), rng.uniform(20, 220, 300)], 1)
        obs.append(CameraObs(c, smooth_map(rng, c.size), pts, None, pts[::2] + 3.0,
                             smooth_map(rng, c.size) if term == "model" else None))
    cfg = CostConfig(w_model=1.0 if term == "model" else 0.0, w_image=1.0 if term == "image" else 0.0,
                     w_contour=1.0 if term == "image" else 0.0, image_cap=1e9, contour_cap=1e9, w_prior=0.5,
                     w_outside=1.0 if term == "model" else 0.0)
    cost = ChamferCost(skel, body, obs, cfg)
    cost.draw_subsets(np.random.default_rng(1))
    x = rng.normal(size=44) * 0.01
    ev = cost(pose, x)
    eps = 1e-6
    Jn = np.stack([(cost(pose, x + eps * e, jac=False).r - cost(pose, x - eps * e, jac=False).r) / (2 * eps)
                   for e in np.eye(44)], 1)
    assert ev.J.shape == Jn.shape
    # bilinear maps are piecewise: a sample crossing a cell line, or an image point switching
    # its nearest segment, breaks differentiability; such rows are rare
    err = np.abs(ev.J - Jn).max(axis=1)
    scale = np.abs(Jn).max() + 1e-12
    bad = err > 1e-4 * scale + 1e-6
    assert bad.mean() < 0.02, (bad.sum(), len(bad))
    assert np.abs(ev.J).max() > 0


def test_lm_recovers_perturbed_pose_on_synthetic_maps():
    """Chamfer maps made from the true pose's own projected rims: LM from a pose 10 deg per
    joint / 5 cm off converges back (a check of the optimiser and Jacobian, not of the images)."""
    import cv2
    rng = np.random.default_rng(3)
    skel = sk.Skeleton.generic()
    body = bd.make_body(skel, 17)
    cams = ring_cameras(4, size=(400, 300))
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
                ok = vis[ci, r]
                p = uv[ci, r][ok]
                if len(p) > 1:
                    cv2.polylines(img, [np.round(p).astype(np.int32)], False, 0, 1)
        d = cv2.distanceTransform(img, cv2.DIST_L2, 5).astype(np.float64)
        pts = np.stack(np.nonzero(img == 0)[::-1], 1).astype(float)
        obs.append(CameraObs(c, np.minimum(d, 40.0), pts))
    start = truth.copy()
    start.angles += np.deg2rad(10) * rng.choice([-1, 1], size=sk.N_ANGLES)
    start.root_t = start.root_t + np.array([0.05, -0.03, 0.02])
    err0 = np.linalg.norm(sk.joint_positions(skel, sk.forward_kinematics(skel, start), list(sk.JOINT_SEGMENT)) -
                          sk.joint_positions(skel, sk.forward_kinematics(skel, truth), list(sk.JOINT_SEGMENT)), axis=1)
    cost = ChamferCost(skel, body, obs, CostConfig(w_prior=0.05))
    x, info = levenberg_marquardt(cost, start, np.ones(44, bool), max_iter=40, rng=rng)
    fit = start.apply(x)
    err = np.linalg.norm(sk.joint_positions(skel, sk.forward_kinematics(skel, fit), list(sk.JOINT_SEGMENT)) -
                         sk.joint_positions(skel, sk.forward_kinematics(skel, truth), list(sk.JOINT_SEGMENT)), axis=1)
    assert err.mean() < 0.35 * err0.mean()
    assert np.median(err) < 0.02, err


def test_point_targets_jacobian_vs_finite_differences():
    """The particle filters' coupling term w (O_t - E_t), O_t a point fixed in a segment."""
    rng = np.random.default_rng(11)
    skel = sk.Skeleton.generic()
    body = bd.make_body(skel, 17)
    pose = sk.Pose.rest(root_t=(0, 0, 0.93), yaw=0.4)
    pose.angles[:] = rng.normal(size=sk.N_ANGLES) * 0.2
    cost = ChamferCost(skel, body, [], CostConfig(w_prior=0.0, w_bounds=0.0, rest_prior={}))
    segs = [sk.SEG[n] for n in ("l_hand", "r_foot", "head")]
    cost.set_point_targets(segs, rng.normal(size=(3, 3)) * 0.05, rng.normal(size=(3, 3)),
                           [10.0, 20.0, 30.0])
    x = rng.normal(size=44) * 0.01
    ev = cost(pose, x)
    n0 = sk.N_DOF                       # the (zero-weight) prior rows come first
    assert ev.r.shape == (n0 + 9,)
    eps = 1e-6
    Jn = np.stack([(cost(pose, x + eps * e, jac=False).r - cost(pose, x - eps * e, jac=False).r) / (2 * eps)
                   for e in np.eye(44)], 1)
    assert np.abs(ev.J - Jn).max() < 1e-6 * np.abs(Jn).max()
    # the hand's target moves only the chain down to the hand
    J = ev.J[n0:]
    assert np.all(J[:3, sk.DOF["r_shin.x"]] == 0) and np.abs(J[:3, sk.DOF["l_forearm.x"]]).max() > 0
    cost.set_point_targets([], np.zeros((0, 3)), np.zeros((0, 3)), [])
    assert cost(pose, x).r.shape == (n0,)


def test_outside_term_ignores_the_boundary_margin():
    """Rim samples less than outside_margin_px off the silhouette cost nothing (a rim on the
    boundary is half outside at the pixel level); samples further out are pulled in."""
    skel = sk.Skeleton.generic()
    body = bd.make_body(skel, 17)
    cams = ring_cameras(2)
    pose = sk.Pose.rest(root_t=(0, 0, 0.93))

    def outside_rows(level):
        obs = [CameraObs(c, np.zeros((c.size[1], c.size[0])), np.zeros((0, 2)), None, None,
                         np.full((c.size[1], c.size[0]), level)) for c in cams]
        cfg = CostConfig(w_model=0.0, w_contour=0.0, w_prior=0.0, w_bounds=0.0, rest_prior={}, w_outside=1.0)
        return ChamferCost(skel, body, obs, cfg)(pose, np.zeros(44)).r
    assert np.abs(outside_rows(2.0)).max() == 0.0
    assert np.abs(outside_rows(10.0)).max() > 0.0


def test_geometry_kept_between_a_trial_and_the_next_iteration_changes_nothing():
    """The LM evaluates a trial without Jacobian, then (subsets re-drawn) the same point with
    it: the second call reuses the first's rims and visibility, and must give what a fresh
    cost gives; another point or another body is recomputed."""
    rng = np.random.default_rng(11)
    skel = sk.Skeleton.generic()
    body = bd.make_body(skel, 17)
    cams = ring_cameras()
    pose = sk.Pose.rest(root_t=(0, 0, 0.93), yaw=-0.2)
    pose.angles[:] = rng.normal(size=sk.N_ANGLES) * 0.15
    obs = []
    for c in cams:
        pts = np.stack([rng.uniform(40, 280, 300), rng.uniform(20, 220, 300)], 1)
        obs.append(CameraObs(c, smooth_map(rng, c.size), pts, None, pts[::2] + 3.0, smooth_map(rng, c.size)))
    cfg = CostConfig(w_image=1.0)
    x = rng.normal(size=44) * 0.01
    kept = ChamferCost(skel, body, obs, cfg)
    kept.draw_subsets(np.random.default_rng(1))
    kept(pose, x, jac=False)
    kept.draw_subsets(np.random.default_rng(2))
    ev = kept(pose, x)
    fresh = ChamferCost(skel, body, obs, cfg)
    fresh.draw_subsets(np.random.default_rng(2))
    ev0 = fresh(pose, x)
    np.testing.assert_allclose(ev.r, ev0.r, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ev.J, ev0.J, rtol=0, atol=1e-9)
    assert ev.n_visible == ev0.n_visible > 0
    # a moved point, a changed body: recomputed
    x2 = x.copy()
    x2[sk.N_ROOT + 5] += 0.2
    r2 = kept(pose, x2, jac=False).r
    np.testing.assert_allclose(r2, fresh(pose, x2, jac=False).r, rtol=0, atol=1e-12)
    body.a[5] *= 1.3
    r3 = kept(pose, x2, jac=False).r
    np.testing.assert_allclose(r3, fresh(pose, x2, jac=False).r, rtol=0, atol=1e-12)
    assert r3.shape != r2.shape or np.abs(r3 - r2).max() > 1e-6
