"""Particle filters for hands / feet / head: crossing look-alike targets, ESS and
resampling, the colour likelihood on a synthetic 2-camera scene, the two-mode split,
and the coupling residual's Jacobian against central finite differences."""
import cv2
import numpy as np
import pytest

from markerless_mocap.core import particles as pt
from markerless_mocap.core import skeleton as sk
from markerless_mocap.core.camera import Camera
from markerless_mocap.core.errors import FootageError


def feet_trajectory(sep=0.08, step=0.6, swing=12, stance=6, fps=30.0):
    """Two feet (identical) taking turns to swing past each other 8 cm apart (peak 2.4 m/s)."""
    L = np.array([-sep / 2, 0.0, 0.05])
    R = np.array([sep / 2, -step / 2, 0.05])
    tl, tr, stance_end = [], [], []
    mover = "R"
    for _ in range(3):
        for _ in range(stance):
            tl.append(L.copy())
            tr.append(R.copy())
        stance_end.append(len(tl) - 1)
        start = (R if mover == "R" else L).copy()
        for f in range(1, swing + 1):
            a = f / swing
            p = start + [0, step * (0.5 - 0.5 * np.cos(np.pi * a)), 0.05 * np.sin(np.pi * a)]
            if mover == "R":
                R = p
            else:
                L = p
            tl.append(L.copy())
            tr.append(R.copy())
        mover = "L" if mover == "R" else "R"
    return np.array(tl), np.array(tr), 1.0 / fps, stance_end


def blobs(truths, size=0.05, sigma=0.03):
    def f(X):
        out = np.full(len(X), 1e-12)
        for p in truths:
            out += (np.exp(-((X[:, :3] - p) ** 2).sum(1) / (2 * sigma ** 2))
                    * np.exp(-(X[:, 3] - size) ** 2 / (2 * 0.01 ** 2)))
        return out
    return f


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_crossing_feet_are_kept_apart(seed):
    TL, TR, dt, stance_end = feet_trajectory()
    mt = pt.MultiTargetTracker(targets=("l_foot", "r_foot"), n=200, rng=np.random.default_rng(seed))
    mt.init("l_foot", TL[0], 0.05)
    mt.init("r_foot", TR[0], 0.05)
    err = []
    for i in range(1, len(TL)):
        f = blobs([TL[i], TR[i]])          # identical appearance: both filters see both feet
        est = mt.step(dt, {"l_foot": f, "r_foot": f})
        err.append((np.linalg.norm(est["l_foot"][:3] - TL[i]), np.linalg.norm(est["r_foot"][:3] - TR[i])))
    err = np.array(err)
    assert err.mean() < 0.02
    assert err.max() < 0.06                # < 1 frame of lag at the 2.4 m/s swing peak
    # no swap / merge: at the end of every stance phase and at the end, both are on their foot
    for i in stance_end[1:] + [len(TL) - 1]:
        assert err[i - 1].max() < 0.03
    assert any(e[2] == "split" for e in mt.events)   # the crossings were seen as bimodal


def test_ess_and_systematic_resampling():
    rng = np.random.default_rng(2)
    pf = pt.ParticleFilter3D(200, rng=rng).init([0, 0, 1], 0.05, spread=0.05)
    pf.update(lambda X: np.ones(len(X)))
    assert pf.ess == pytest.approx(200) and not pf.resampled
    # mildly informative: ESS above N/2, no resampling, weights kept
    pf.update(lambda X: 1.0 + 0.2 * (X[:, 0] > 0))
    assert pf.ess > 100 and not pf.resampled and np.ptp(pf.w) > 0
    ess_expected = 1.0 / np.sum(pf.w ** 2)
    assert pf.ess == pytest.approx(ess_expected)
    # sharp: ESS below N/2 -> resampled, uniform weights, particles concentrate
    X_before = pf.X.copy()
    lik = lambda X: np.exp(-((X[:, :3] - [0.03, 0, 1]) ** 2).sum(1) / (2 * 0.01 ** 2))
    w_post = pf.w * lik(X_before)
    w_post /= w_post.sum()
    est = pf.update(lik)
    assert pf.ess < 100 and pf.resampled and np.allclose(pf.w, 1 / 200)
    assert np.allclose(est, w_post @ X_before)
    # systematic resampling: each particle copied floor or ceil of N w times
    w = rng.dirichlet(np.ones(50))
    idx = pt.systematic_resample(w, rng)
    counts = np.bincount(idx, minlength=50)
    assert np.all(np.abs(counts - 50 * w) < 1.0 + 1e-9)
    # all-zero likelihood: flagged lost, weights uniform
    pf.update(lambda X: np.zeros(len(X)))
    assert pf.lost and np.allclose(pf.w, 1 / 200)
    with pytest.raises(ValueError):
        pf.update(lambda X: -np.ones(len(X)))


def test_constant_velocity_filter_follows_a_moving_target():
    rng = np.random.default_rng(4)
    pf = pt.ParticleFilter3D(200, motion="switching", rng=rng).init([0, 0, 1], 0.05, spread=0.01)
    dt, v = 1 / 30, np.array([1.0, 0.5, 0.0])
    errs = []
    for i in range(1, 40):
        p = np.array([0, 0, 1.0]) + v * i * dt
        pf.predict(dt)
        est = pf.update(blobs([p]))
        errs.append(np.linalg.norm(est[:3] - p))
    assert np.mean(errs[-20:]) < 0.02
    assert (pf.mode == pt.CV).mean() > 0.5          # the cloud switched to constant velocity
    assert np.linalg.norm(pf.velocity - v) < 0.5


def scene(size=(320, 240)):
    cams = [Camera.look_at("camA", [2.0, -1.5, 1.4], [0, 0, 1.0], size, fx=300.0),
            Camera.look_at("camB", [-1.8, -1.8, 1.2], [0, 0, 1.0], size, fx=300.0)]
    P, radius = np.array([0.05, 0.02, 1.02]), 0.05
    rng = np.random.default_rng(5)
    imgs, masks = [], []
    for c in cams:
        w, h = c.size
        img = np.empty((h, w, 3), np.uint8)
        img[:] = (60, 140, 60)                                   # greenish background (BGR)
        img = cv2.add(img, rng.integers(0, 30, img.shape).astype(np.uint8))
        uv = c.project(P[None])[0]
        rpx = c.K[0, 0] * radius / c.to_camera(P[None])[0, 2]
        mask = np.zeros((h, w), np.uint8)
        cv2.circle(mask, (int(round(uv[0])), int(round(uv[1]))), int(round(rpx)), 255, -1)
        img[mask > 0] = (90, 130, 210)                           # skin-like
        imgs.append(img)
        masks.append(mask)
    return cams, imgs, masks, P, radius


def test_colour_likelihood_peaks_at_the_blob():
    cams, imgs, masks, P, radius = scene()
    hists = [pt.learn_histogram(i, m, bins=(16, 16)) for i, m in zip(imgs, masks)]
    assert all(h.shape == (16, 16) and h.max() <= 1.0 for h in hists)
    hsv = [cv2.cvtColor(i, cv2.COLOR_BGR2HSV) for i in imgs]
    rng = np.random.default_rng(6)
    S = np.concatenate([P + rng.uniform(-0.15, 0.15, (3000, 3)), np.full((3000, 1), radius)], 1)
    S = np.vstack([S, np.r_[P, radius]])
    L = pt.colour_likelihood(cams, hsv, hists, S)
    best = S[np.argmax(L), :3]
    assert np.linalg.norm(best - P) < 0.015
    # precomputed integrals give the same numbers
    ints = pt.backprojection_integrals(hsv, hists)
    assert np.allclose(pt.colour_likelihood(cams, None, None, S, integrals=ints), L)
    # a filter with that likelihood converges to the blob
    pf = pt.ParticleFilter3D(200, motion="constant_position", rng=rng, pos_sigma=0.05)
    pf.init(P + [0.04, -0.03, 0.03], 0.04, spread=0.04)
    for _ in range(15):
        pf.predict(1 / 30)
        est = pf.update(lambda X: pt.colour_likelihood(cams, None, None, X, integrals=ints))
    assert np.linalg.norm(est[:3] - P) < 0.02
    # behind the camera / outside: floor only
    far = np.array([[0, 0, -50.0, 0.05]])
    assert pt.colour_likelihood(cams, None, None, far, integrals=ints)[0] == pytest.approx(1e-6)
    with pytest.raises(FootageError, match="camA"):
        pt.learn_histogram(imgs[0], np.zeros_like(masks[0]), name="camA")


def test_split_if_bimodal():
    rng = np.random.default_rng(7)
    pf = pt.ParticleFilter3D(200, rng=rng).init([0, 0, 0], 0.05, spread=0.01)
    pf.X[:120, :3] = rng.normal(size=(120, 3)) * 0.01 + [0.0, 0.0, 0.0]
    pf.X[120:, :3] = rng.normal(size=(80, 3)) * 0.01 + [0.12, 0.05, 0.0]
    protos = pt.split_if_bimodal(pf, 0.06)
    assert protos is not None and [p.n for p in protos] == [100, 100]
    ms = sorted([p.X[:, :3].mean(0) for p in protos], key=lambda m: m[0])
    assert np.linalg.norm(ms[0]) < 0.01 and np.linalg.norm(ms[1] - [0.12, 0.05, 0]) < 0.01
    assert pt.split_if_bimodal(pf, 0.2) is None                  # not far enough apart
    pf.X[:, :3] = rng.normal(size=(200, 3)) * 0.02
    assert pt.split_if_bimodal(pf, 0.06) is None                 # unimodal


def test_tracker_drops_a_proto_on_another_target():
    rng = np.random.default_rng(8)
    a, b = np.array([0.0, 0, 0.05]), np.array([0.15, 0, 0.05])
    mt = pt.MultiTargetTracker(targets=("l_foot", "r_foot"), n=200, rng=rng)
    mt.init("r_foot", b, 0.05, spread=0.01)
    pf = mt.init("l_foot", a, 0.05, spread=0.01)
    pf.X[100:, :3] = b + rng.normal(size=(100, 3)) * 0.01     # half the l_foot cloud on r_foot
    f = blobs([a, b])
    for _ in range(3):
        est = mt.step(1 / 30, {"l_foot": f, "r_foot": f})
    assert (1, "l_foot", "split") in mt.events
    assert any(e[1] == "l_foot" and e[2] == "drop-duplicate" for e in mt.events)
    assert len(mt.protos["l_foot"]) == 1 and mt.protos["l_foot"][0].n == 200
    assert np.linalg.norm(est["l_foot"][:3] - a) < 0.02 and np.linalg.norm(est["r_foot"][:3] - b) < 0.02


def test_coupling_residual_jacobian_vs_fd():
    skel = sk.Skeleton.generic()
    rng = np.random.default_rng(9)
    pose = sk.Pose.rest(yaw=0.3)
    pose.angles[:] = rng.normal(size=sk.N_ANGLES) * 0.3
    seg = sk.SEG["l_hand"]
    local = skel.end_offsets[seg] * 0.5
    E = np.array([0.1, 0.2, 1.0, 0.05])
    x0 = rng.normal(size=sk.N_DOF) * 0.05
    r, J = pt.coupling_residual(sk.forward_kinematics(skel, pose, x0), "l_hand", local, E, 4.0)
    O = sk.forward_kinematics(skel, pose, x0)
    assert np.allclose(r, 2.0 * (O.o[seg] + O.R[seg] @ local - E[:3]))
    eps = 1e-6
    Jfd = np.zeros_like(J)
    for j in range(sk.N_DOF):
        d = np.zeros(sk.N_DOF)
        d[j] = eps
        rp, _ = pt.coupling_residual(sk.forward_kinematics(skel, pose, x0 + d), seg, local, E, 4.0)
        rm, _ = pt.coupling_residual(sk.forward_kinematics(skel, pose, x0 - d), seg, local, E, 4.0)
        Jfd[:, j] = (rp - rm) / (2 * eps)
    assert np.abs(J - Jfd).max() < 1e-7
    assert np.allclose(J[:, :3], 2.0 * np.eye(3))
    # DOFs of the other arm do not move the left hand
    assert np.all(J[:, sk.DOF["r_forearm.x"]] == 0)


def test_five_targets_track_independent_blobs():
    rng = np.random.default_rng(10)
    start = {"l_hand": [-0.3, 0, 0.9], "r_hand": [0.3, 0, 0.9], "l_foot": [-0.1, 0, 0.05],
             "r_foot": [0.1, 0, 0.05], "head": [0, 0, 1.65]}
    mt = pt.MultiTargetTracker(n=200, rng=rng)
    assert mt.targets == pt.TARGETS
    for t, p in start.items():
        mt.init(t, p, 0.05)
    vel = {t: rng.normal(size=3) * 0.5 for t in start}
    for i in range(1, 20):
        truth = {t: np.asarray(start[t]) + vel[t] * i / 30 for t in start}
        est = mt.step(1 / 30, {t: blobs([truth[t]]) for t in start})
    for t in start:
        assert np.linalg.norm(est[t][:3] - truth[t]) < 0.03
        assert len(mt.protos[t]) == 1
