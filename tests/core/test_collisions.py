"""Collisions between cones: closest points and capsule distances against brute force,
the separating-axis test against an exact LP overlap test, the penalty's Jacobian
against central finite differences, the rest pose, and Gauss-Newton push-out."""
import numpy as np
import pytest
from scipy.optimize import linprog, minimize

from markerless_mocap.core import body as bd
from markerless_mocap.core import collisions as co
from markerless_mocap.core import skeleton as sk


@pytest.fixture(scope="module")
def model():
    skel = sk.Skeleton.generic()
    body = bd.make_body(skel, 17)
    return skel, body


def brute_min(fun, grid=121):
    """Minimum of fun(s, t) over [0,1]^2: grid, then a bounded local polish."""
    g = np.linspace(0, 1, grid)
    S, T = np.meshgrid(g, g, indexing="ij")
    F = fun(S.ravel(), T.ravel())
    k = int(np.argmin(F))
    res = minimize(lambda z: fun(np.array([z[0]]), np.array([z[1]]))[0], [S.ravel()[k], T.ravel()[k]],
                   bounds=[(0, 1), (0, 1)], method="L-BFGS-B", options={"ftol": 1e-15, "gtol": 1e-12})
    return min(float(res.fun), float(F[k]))


def segment_cases(rng, n=60):
    cases = []
    for _ in range(n):
        cases.append((rng.normal(size=3), rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)))
    A, u = rng.normal(size=3), rng.normal(size=3)
    cases.append((A, u, A + [0.3, 0.1, 0.2], 0.7 * u))               # parallel, overlapping
    cases.append((A, u, A + 2.5 * u + [0.1, 0, 0], -0.5 * u))          # parallel, disjoint
    cases.append((A, u, A + u + [0, 0, 0.1], 1.3 * u + [1e-9, 0, 0]))  # near parallel
    cases.append((np.zeros(3), np.array([1.0, 0, 0]), np.array([0.5, -0.5, 0]), np.array([0, 1.0, 0])))  # crossing
    cases.append((np.zeros(3), np.array([1.0, 0, 0]), np.array([1.5, 0.2, 0.3]), np.array([1, 1.0, 0])))  # endpoints
    cases.append((np.zeros(3), np.array([1.0, 0, 0]), np.array([-0.5, 0.5, 0.0]), np.array([0, -2.0, 0])))
    return cases


def test_closest_points_against_brute_force():
    rng = np.random.default_rng(1)
    for A, u, C, v in segment_cases(rng):
        s, t, P1, P2 = co.closest_points_segments(A, u, C, v)
        assert 0 <= s <= 1 and 0 <= t <= 1
        assert np.allclose(P1, A + s * u) and np.allclose(P2, C + t * v)
        d = np.linalg.norm(P2 - P1)
        fun = lambda S, T: np.linalg.norm(A + S[:, None] * u - C - T[:, None] * v, axis=1)
        db = brute_min(fun)
        assert d <= db + 1e-9
        assert d >= db - 1e-7
    # vectorised call agrees with the single calls
    cs = segment_cases(np.random.default_rng(1))
    arr = [np.array([c[i] for c in cs]) for i in range(4)]
    s, t, _, _ = co.closest_points_segments(*arr)
    for k, c in enumerate(cs):
        s1, t1, _, _ = co.closest_points_segments(*c)
        assert abs(s[k] - s1) < 1e-12 and abs(t[k] - t1) < 1e-12


def test_closest_points_thesis_formula_interior():
    # non-clamped case: the (corrected) closed form of docs/method.md §9
    A, u = np.array([0.0, 0, 0]), np.array([1.0, 0.2, 0])
    C, v = np.array([0.3, -0.4, 0.5]), np.array([0.1, 1.0, 0.1])
    w0 = C - A
    den = (u @ v) ** 2 - (u @ u) * (v @ v)
    s_ref = ((w0 @ v) * (u @ v) - (w0 @ u) * (v @ v)) / den
    t_ref = ((u @ u) * (w0 @ v) - (u @ v) * (w0 @ u)) / den
    assert 0 < s_ref < 1 and 0 < t_ref < 1
    s, t, P1, P2 = co.closest_points_segments(A, u, C, v)
    assert abs(s - s_ref) < 1e-12 and abs(t - t_ref) < 1e-12
    d = P2 - P1
    assert abs(d @ u) < 1e-12 and abs(d @ v) < 1e-12


def test_capsule_distance_against_brute_force():
    rng = np.random.default_rng(2)
    cases = segment_cases(rng, 50)
    for A, u, C, v in cases:
        r1, r2 = rng.uniform(0.05, 0.4, 2)
        k1 = rng.uniform(-0.5, 0.5) * min(r1, np.linalg.norm(u))
        k2 = rng.uniform(-0.5, 0.5) * min(r2, np.linalg.norm(v))
        D, s, t, P1, P2 = co.capsule_distance(A, u, r1, k1, C, v, r2, k2)
        fun = lambda S, T: (np.linalg.norm(A + S[:, None] * u - C - T[:, None] * v, axis=1)
                            - r1 - k1 * S - r2 - k2 * T)
        Db = brute_min(fun)
        assert D <= Db + 1e-9
        assert D >= Db - 1e-7
    # untapered: exactly the closest points of the axes
    for A, u, C, v in cases[:20]:
        D, s, t, P1, P2 = co.capsule_distance(A, u, 0.1, 0.0, C, v, 0.2, 0.0)
        _, _, Q1, Q2 = co.closest_points_segments(A, u, C, v)
        assert abs(D - (np.linalg.norm(Q2 - Q1) - 0.3)) < 1e-9


def random_rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def lp_overlap_margin(c1, A1, e1, c2, A2, e2):
    """Largest delta with a point inside both boxes shrunk by delta (exact: LP)."""
    # variables p (3), delta; maximise delta s.t. +-A^T (p - c) + delta <= e
    rows, rhs = [], []
    for c, A, e in ((c1, A1, e1), (c2, A2, e2)):
        for sgn in (1, -1):
            rows.append(np.hstack([sgn * A.T, np.ones((3, 1))]))
            rhs.append(e + sgn * A.T @ c)
    res = linprog([0, 0, 0, -1], A_ub=np.vstack(rows), b_ub=np.concatenate(rhs),
                  bounds=[(None, None)] * 3 + [(None, 10)], method="highs")
    return res.x[3]


def test_obb_overlap_against_exact_lp_and_sampling():
    rng = np.random.default_rng(3)
    n = 400
    c1 = rng.normal(size=(n, 3)) * 0.2
    c2 = rng.normal(size=(n, 3)) * 0.2 + rng.normal(size=(n, 3)) * 0.6
    A1 = np.array([random_rotation(rng) for _ in range(n)])
    A2 = np.array([random_rotation(rng) for _ in range(n)])
    # some near-aligned boxes (parallel edges: degenerate cross axes)
    A2[:40] = A1[:40]
    e1 = rng.uniform(0.05, 0.5, (n, 3))
    e2 = rng.uniform(0.05, 0.5, (n, 3))
    got = co.obb_overlap(c1, A1, e1, c2, A2, e2)
    n_over = n_sep = 0
    for k in range(n):
        m = lp_overlap_margin(c1[k], A1[k], e1[k], c2[k], A2[k], e2[k])
        if abs(m) < 1e-6:
            continue
        assert got[k] == (m > 0), k
        n_over += m > 0
        n_sep += m < 0
    assert n_over > 50 and n_sep > 50
    # sampling: a sampled point of box 1 inside box 2 implies overlap
    for k in range(60):
        P = c1[k] + (rng.uniform(-1, 1, (3000, 3)) * e1[k]) @ A1[k].T
        inside = np.all(np.abs((P - c2[k]) @ A2[k]) <= e2[k], axis=1)
        if inside.any():
            assert got[k]


def test_cone_boxes_contain_the_cones(model):
    skel, body = model
    pose = sk.Pose.rest()
    pose.angles[:] = np.random.default_rng(4).normal(size=sk.N_ANGLES) * 0.3
    kin = sk.forward_kinematics(skel, pose)
    R, o = body.world_frames(kin)
    c, ax, e = co.cone_boxes(R, o, body.a, body.b, body.k, body.h)
    th = np.linspace(0, 2 * np.pi, 24)
    for i in range(len(body)):
        for z in np.linspace(0, body.h[i], 5):
            f = 1 + body.k[i] * z
            X = np.stack([body.a[i] * f * np.cos(th), body.b[i] * f * np.sin(th), np.full_like(th, z)], 1)
            W = o[i] + X @ R[i].T
            assert np.all(np.abs((W - c[i]) @ ax[i]) <= e[i] + 1e-12)


def posed(skel, **angles):
    pose = sk.Pose.rest(root_t=(0.2, -0.1, 0.93), yaw=0.7)
    for name, v in angles.items():
        pose.angles[sk.DOF[name.replace("__", ".")] - sk.N_ROOT] = v
    return pose


def test_rest_pose_overlaps_and_tolerance(model):
    skel, body = model
    cm = co.CollisionModel(body)
    kin = sk.forward_kinematics(skel, posed(skel))
    found = dict(cm.overlaps(kin, body))
    # the only built-in overlaps of the generic body: hands hanging into the thighs
    assert set(found) == {"l_hand|l_thigh", "r_hand|r_thigh"}
    assert all(0.005 < d < 0.03 for d in found.values())
    r, J = cm.residuals(kin, body)
    assert np.count_nonzero(r) == 2
    cm.tolerate_overlaps(kin, body)
    r, J = cm.residuals(kin, body)
    assert np.all(r == 0) and np.all(J == 0)
    assert cm.max_penetration(kin, body) == (0.0, None)
    depth, names = co.max_penetration(kin, body)
    assert names in (("l_hand", "l_thigh"), ("r_hand", "r_thigh")) and depth == pytest.approx(found["l_hand|l_thigh"])


def test_box_gate_never_changes_the_result(model):
    skel, body = model
    cm = co.CollisionModel(body)
    rng = np.random.default_rng(5)
    for _ in range(20):
        pose = posed(skel)
        pose.angles[:] = rng.normal(size=sk.N_ANGLES) * 0.6
        kin = sk.forward_kinematics(skel, pose)
        D, _, _, tested = cm.depths(kin, body, gate=True)
        D0, _, _, _ = cm.depths(kin, body, gate=False)
        assert np.all(D0[~tested] > 0)
        assert np.allclose(D[tested], D0[tested])


def fd_jacobian(fun, x, eps=1e-6):
    cols = []
    for j in range(len(x)):
        dx = np.zeros_like(x)
        dx[j] = eps
        cols.append((fun(x + dx) - fun(x - dx)) / (2 * eps))
    return np.stack(cols, 1)


@pytest.mark.parametrize("angles", [
    {"l_upper_arm__y": 0.15},                                   # arm pushed into the torso
    {"l_upper_arm__y": 0.32, "l_forearm__x": 0.2},              # deeper: linear regime, hands cross
    {"r_forearm__x": 1.6, "r_upper_arm_twist__z": -1.0, "l_thigh__x": 0.4},   # forearm across the belly
])
def test_penalty_jacobian_vs_finite_differences(model, angles):
    skel, body = model
    cm = co.CollisionModel(body)
    pose = posed(skel, **angles)
    rng = np.random.default_rng(6)
    x0 = rng.normal(size=sk.N_DOF) * 0.01
    r, J = cm.residuals(sk.forward_kinematics(skel, pose, x0), body)
    assert np.count_nonzero(r) >= 2
    assert np.any(r > cm.weight * cm.limit / 2) or angles.get("l_upper_arm__y", 0) < 0.3
    Jfd = fd_jacobian(lambda x: cm.residuals(sk.forward_kinematics(skel, pose, x), body)[0], x0)
    assert np.abs(J[:, :sk.N_ROOT]).max() < 1e-9          # analytically zero
    assert np.abs(Jfd[:, :sk.N_ROOT]).max() < 1e-5
    scale = np.abs(Jfd).max()
    assert np.abs(J - Jfd).max() < 1e-5 * scale + 1e-7


def test_gauss_newton_pushes_the_arm_out(model):
    skel, body = model
    cm = co.CollisionModel(body)
    cm.tolerate_overlaps(sk.forward_kinematics(skel, posed(skel)), body)
    pose = posed(skel, l_upper_arm__y=0.3)
    x = np.zeros(sk.N_DOF)
    free = np.array([n.startswith(("l_clavicle", "l_upper_arm", "l_forearm", "l_hand")) for n in sk.DOF_NAMES])
    depth0, names0 = cm.max_penetration(sk.forward_kinematics(skel, pose, x), body)
    assert depth0 > 0.05
    costs = []
    for _ in range(25):          # Gauss-Newton on the left arm, steps limited to 0.1 rad
        r, J = cm.residuals(sk.forward_kinematics(skel, pose, x), body)
        costs.append(r @ r)
        if not r.any():
            break
        step = np.linalg.lstsq(J[:, free], -r, rcond=None)[0]
        x[free] += step * min(1.0, 0.1 / np.abs(step).max())
    assert np.all(np.diff(costs) < 0)
    kin = sk.forward_kinematics(skel, pose, x)
    depth, _ = cm.max_penetration(kin, body, non_adjacent_only=False)
    assert depth < 1e-3
    # pushed out: the forearm that pierced the trunk now lies further from the trunk's axis
    # (which way the arm leaves -- abduction, or flexion for a longer arm -- is the solver's)
    def off_axis(k):
        w = sk.joint_positions(skel, k, ("l_elbow", "l_wrist")).mean(0)
        d = pose.root_R.T @ (w - pose.root_t)
        return float(np.hypot(d[0], d[1]))
    assert off_axis(kin) > off_axis(sk.forward_kinematics(skel, pose)) + 0.03


def test_every_tracker_tolerates_the_rest_overlaps(model):
    """A Tracker pushes apart the same pairs however it was built (command line, Blender's
    track job, the automatic start) and after its cones are re-sized: the rest pose's
    overlaps (the generic hands in the thighs) are tolerated from the start."""
    from markerless_mocap.core.tracker import Tracker, TrackerConfig
    skel, body = model
    kin = sk.forward_kinematics(skel, posed(skel))
    t = Tracker(skel, body)
    assert not t.collisions.residuals(kin, body)[0].any()
    assert t.collisions.max_penetration(kin, body) == (0.0, None)
    fat = body.copy()
    fat.a = fat.a * 1.3
    fat.b = fat.b * 1.3
    t.set_body(fat)
    assert not t.collisions.residuals(kin, fat)[0].any()
    assert co.CollisionModel(fat).residuals(kin, fat)[0].any()          # untolerated, they would push
    assert Tracker(skel, body, TrackerConfig(collisions=False)).collisions is None
