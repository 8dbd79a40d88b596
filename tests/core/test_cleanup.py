import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from markerless_mocap.core import cleanup as C

TB_ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]


@pytest.mark.parametrize("order", TB_ORDERS + ["ZXZ", "YXY"])
def test_euler_matrix_convention_and_alternate_branch(order):
    rng = np.random.default_rng(0)
    e = rng.uniform(-3, 3, size=(20, 3))
    R = C.euler_to_matrix(e, order)
    # intrinsic, in the written order: R = R_o0 R_o1 R_o2 (scipy's upper-case convention)
    assert np.allclose(R, Rotation.from_euler(order, e).as_matrix(), atol=1e-12)
    assert np.allclose(C.euler_to_matrix(C._alternate(order, e), order), R, atol=1e-12)
    back = C.matrix_to_euler(R, order, continuous=False)
    assert np.allclose(C.euler_to_matrix(back, order), R, atol=1e-12)


def smooth_euler(F=120):
    t = np.linspace(0, 1, F)
    return np.stack([0.5 + 4.0 * t, 0.9 * np.sin(2 * np.pi * t), -1.0 + 6.0 * t ** 2], axis=1)


@pytest.mark.parametrize("order", ["XYZ", "ZXY"])
def test_unwrap_euler_removes_wraps_and_flips(order):
    rng = np.random.default_rng(1)
    clean = smooth_euler()
    bad = clean.copy()
    # wrap everything into (-pi, pi] as a naive converter would
    bad = (bad + np.pi) % (2 * np.pi) - np.pi
    # 180-degree branch flips on random frames, plus random 2 pi shifts
    flips = rng.choice(np.arange(1, len(bad)), size=30, replace=False)
    bad[flips] = C._alternate(order, bad[flips])
    bad += 2 * np.pi * rng.integers(-2, 3, size=bad.shape) * (rng.random(bad.shape) < 0.2)
    bad[0] = clean[0]
    assert np.abs(np.diff(bad, axis=0)).max() > 3  # really broken
    out = C.unwrap_euler(bad, order)
    assert np.allclose(C.euler_to_matrix(out, order), C.euler_to_matrix(bad, order), atol=1e-12)
    assert np.allclose(out, clean, atol=1e-9)
    assert np.abs(np.diff(out, axis=0)).max() < 0.2


def test_unwrap_euler_nan_frames():
    clean = smooth_euler(30)
    bad = clean + 2 * np.pi
    bad[0] = clean[0]
    bad[10] = np.nan
    out = C.unwrap_euler(bad)
    assert np.isnan(out[10]).all()
    ok = np.arange(30) != 10
    assert np.allclose(out[ok], clean[ok], atol=1e-9)


def test_matrix_to_euler_continuous_through_gimbal_lock():
    F = 41
    t = np.linspace(-1, 1, F)
    e = np.stack([0.8 * t, np.pi / 2 + 0.3 * t, 0.5 * t], axis=1)
    e[20, 1] = np.pi / 2  # exactly locked frame
    R = C.euler_to_matrix(e, "XYZ")
    out = C.matrix_to_euler(R, "XYZ")
    assert np.allclose(C.euler_to_matrix(out, "XYZ"), R, atol=1e-9)
    assert np.abs(np.diff(out, axis=0)).max() < 0.2


def test_repair_flips_spikes():
    F = 100
    t = np.linspace(0, 1, F)
    clean = np.stack([1.0 + 0.8 * np.sin(2 * np.pi * t), 0.6 * np.cos(3 * t) + 0.3, 2.0 * t + 0.5], axis=1)
    bad = clean.copy()
    bad[20, 0] += 2 * np.pi           # wrap spike
    bad[40, 1] += np.pi               # half-turn flip
    bad[60:62, 2] *= -1               # sign flip of the representation, 2 frames
    bad[80, 0] -= 2 * np.pi
    out, rep = C.repair_flips(bad)
    assert np.allclose(out, clean, atol=1e-12)
    expected = np.zeros_like(rep)
    expected[20, 0] = expected[40, 1] = expected[60, 2] = expected[61, 2] = expected[80, 0] = True
    assert (rep == expected).all()
    # a clean but fast curve is left alone
    fast = np.cumsum(np.full(50, 0.3))
    out2, rep2 = C.repair_flips(fast)
    assert not rep2.any() and np.array_equal(out2, fast)
    # a spike that is nothing equivalent is interpolated
    x = np.linspace(0, 1, 20)
    y = x.copy()
    y[7] = 2.9
    out3, rep3 = C.repair_flips(y)
    assert rep3[7] and abs(out3[7] - x[7]) < 1e-12


def test_repair_flips_limits():
    x = np.linspace(-0.5, 0.5, 30)
    y = x.copy()
    y[5] += 2 * np.pi   # out of limits, equivalent inside
    y[12] = 2.0         # isolated out-of-limit value, no equivalent near the line: interpolated
    out, rep = C.repair_flips(y[:, None], limits=[(-1.0, 1.0)], jump=10.0)
    assert np.allclose(out[:, 0], x, atol=1e-12)
    assert rep[5, 0] and rep[12, 0] and rep.sum() == 2


def rot_sequence(F=60, seed=0):
    rng = np.random.default_rng(seed)
    w = rng.normal(size=3)
    t = np.linspace(0, 1, F)[:, None]
    return Rotation.from_rotvec(w * t + 0.3 * np.sin(5 * t) * rng.normal(size=3)).as_matrix()


def test_continuous_rotations_spike_and_symmetry_flip():
    R = rot_sequence()
    bad = R.copy()
    half = Rotation.from_rotvec([0, 0, np.pi]).as_matrix()
    bad[15] = R[15] @ half
    out, rep = C.continuous_rotations(bad)
    assert rep[15] and rep.sum() == 1
    assert C._geodesic(out[15], R[15]) < 0.01  # slerp of neighbours ~ truth on a smooth motion
    assert np.allclose(out[np.arange(60) != 15], R[np.arange(60) != 15])
    # a persistent half-turn about the limb's own axis from frame 30 on
    bad2 = R.copy()
    bad2[30:] = R[30:] @ half
    out2, rep2 = C.continuous_rotations(bad2, symmetry_axis=[0, 0, 1])
    assert np.allclose(out2, R, atol=1e-12)
    assert rep2[30:].all() and not rep2[:30].any()
    # clean input untouched
    out3, rep3 = C.continuous_rotations(R)
    assert not rep3.any() and np.allclose(out3, R)


def test_continuous_quaternions():
    q = Rotation.from_matrix(rot_sequence()).as_quat()
    bad = q * np.where(np.random.default_rng(2).random(len(q)) < 0.4, -1, 1)[:, None]
    out = C.continuous_quaternions(bad)
    assert np.all(np.sum(out[1:] * out[:-1], axis=1) > 0)
    assert np.allclose(np.abs(np.sum(out * q, axis=1)), 1)


def test_butterworth_reduces_jitter_without_lag():
    fps = 100.0
    t = np.arange(400) / fps
    clean = np.sin(2 * np.pi * 1.0 * t) + 0.5 * np.sin(2 * np.pi * 0.4 * t + 1)
    rng = np.random.default_rng(3)
    noisy = clean + rng.normal(scale=0.05, size=t.shape)
    out = C.butterworth_zero_phase(noisy, fps, cutoff_hz=6.0)
    rms_in = np.sqrt(np.mean((noisy - clean) ** 2))
    rms_out = np.sqrt(np.mean((out - clean) ** 2))
    assert rms_out < 0.5 * rms_in
    a, b = out - out.mean(), clean - clean.mean()
    xc = np.correlate(a, b, mode="full")
    assert np.argmax(xc) - (len(t) - 1) == 0
    # same on a multi-column array with a gap and a short clip
    X = np.stack([noisy, -noisy], axis=1)[:, None, :].repeat(2, axis=1)  # (F, 2, 2)
    X[100:110, 0, 1] = np.nan
    Y = C.butterworth_zero_phase(X, fps, 6.0)
    assert Y.shape == X.shape
    assert np.isnan(Y[100:110, 0, 1]).all() and np.isfinite(Y[:100]).all()
    assert np.sqrt(np.nanmean((Y[:, 0, 1] + clean) ** 2)) < 0.5 * rms_in
    short = C.butterworth_zero_phase(noisy[:8], fps, 6.0)
    assert short.shape == (8,) and np.isfinite(short).all()
    with pytest.raises(ValueError):
        C.butterworth_zero_phase(noisy, fps, 60.0)


@pytest.mark.parametrize("method", ["linear", "cubic"])
def test_reduce_keys(method):
    t = np.arange(600) / 60.0
    x = np.sin(t) + 0.3 * np.cos(2.3 * t)
    tol = 1e-3
    keys = C.reduce_keys(t, x, tol, method=method)
    assert keys[0] == 0 and keys[-1] == len(t) - 1 and np.all(np.diff(keys) > 0)
    err = np.abs(C.interpolate_keys(t, x, keys, method) - x).max()
    assert err <= tol
    assert len(keys) < 0.5 * len(t)
    # vector version: channels share keys, per-channel tolerance
    X = np.stack([x, 10 * np.cos(t), np.zeros_like(t)], axis=1)
    tols = np.array([1e-3, 1e-2, 1e-3])
    kv = C.reduce_keys(t, X, tols, method=method)
    errv = np.abs(C.interpolate_keys(t, X, kv, method) - X).max(axis=0)
    assert np.all(errv <= tols) and len(kv) < 0.5 * len(t)
    # a constant curve needs two keys; noise keeps more keys but stays in tolerance
    assert len(C.reduce_keys(t, np.full_like(t, 2.0), tol, method=method)) == 2
    noise = np.random.default_rng(4).normal(size=t.shape)
    kn = C.reduce_keys(t, noise, 0.1, method=method)
    assert np.abs(C.interpolate_keys(t, noise, kn, method) - noise).max() <= 0.1


def test_cubic_interpolation_slopes_match_finite_differences():
    rng = np.random.default_rng(5)
    tk = np.cumsum(rng.uniform(0.5, 2.0, size=8))
    yk = rng.normal(size=(8, 2))
    m = C.hermite_slopes(tk, yk)
    h = 1e-6
    # evaluate the key curve around inner keys: derivative there must be the slope
    keys = np.arange(8)
    for i in range(1, 7):
        tt = np.array([*tk, tk[i] - h, tk[i] + h])
        order = np.argsort(tt, kind="stable")
        yy = np.zeros((len(tt), 2))
        yy[:8] = yk
        ts = tt[order]
        ys = yy[order]
        kidx = np.flatnonzero(np.isin(order, keys))
        val = C.interpolate_keys(ts, ys, kidx, "cubic")
        lo, hi = val[np.flatnonzero(order == 8)[0]], val[np.flatnonzero(order == 9)[0]]
        assert np.allclose((hi - lo) / (2 * h), m[i], atol=1e-5)
    # clamped at local extrema, passes through the keys
    ext = (np.diff(yk[:, 0])[:-1] * np.diff(yk[:, 0])[1:]) <= 0
    assert np.all(m[1:-1, 0][ext] == 0)


def gait(fps=50.0, steps=3):
    """A foot stepping along X: stance (on the floor, 1 cm/s slide + jitter), swing (lifted, moving)."""
    rng = np.random.default_rng(6)
    stance, swing = 30, 20
    pos, truth = [], []
    x = 0.0
    for s in range(steps):
        for k in range(stance):
            pos.append([x + 0.01 * k / fps, 0.1, 0.05 + rng.normal(scale=0.001)])
            truth.append(True)
        x += 0.01 * stance / fps
        for k in range(1, swing + 1):
            u = k / (swing + 1)
            pos.append([x + 0.6 * (u - np.sin(2 * np.pi * u) / (2 * np.pi)), 0.1,
                        0.05 + 0.15 * np.sin(np.pi * u)])
            truth.append(False)
        x += 0.6
    return np.array(pos), np.array(truth), fps


def test_foot_contacts_and_lock():
    P, truth, fps = gait()
    c = C.foot_contacts(P, fps, height_thresh=0.08, speed_thresh=0.2, min_frames=5)
    assert (c == truth).mean() > 0.9
    assert not (c & ~truth).any() or (c & ~truth).sum() <= 4
    T = C.lock_feet(P, c, blend_frames=4)
    speed = np.linalg.norm(np.diff(T, axis=0), axis=1) * fps
    inner = c[1:] & c[:-1]
    assert speed[inner].max() < 1e-12           # no sliding while planted
    # continuity: no step of the target is bigger than the original's largest step + the blend share
    step_in = np.linalg.norm(np.diff(P, axis=0), axis=1).max()
    assert np.linalg.norm(np.diff(T, axis=0), axis=1).max() < 1.3 * step_in
    # far from contacts the target is the original
    far = np.ones(len(P), bool)
    for s in np.flatnonzero(c):
        far[max(0, s - 5):s + 6] = False
    assert np.allclose(T[far], P[far])
    # the isolated short contacts are dropped
    c2 = C.foot_contacts(P, fps, 0.08, 0.2, min_frames=100)
    assert not c2.any()


def test_two_bone_ik():
    rng = np.random.default_rng(7)
    N = 50
    hip = rng.normal(size=(N, 3))
    knee = hip + rng.normal(size=(N, 3)) * 0.4
    ankle = knee + rng.normal(size=(N, 3)) * 0.4
    l1 = np.linalg.norm(knee - hip, axis=1)
    l2 = np.linalg.norm(ankle - knee, axis=1)
    d = np.abs(l1 - l2) + (l1 + l2 - np.abs(l1 - l2)) * rng.uniform(0.1, 0.9, N)
    dirs = rng.normal(size=(N, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    target = hip + dirs * d[:, None]
    pole = hip + rng.normal(size=(N, 3))
    k2, a2 = C.two_bone_ik(hip, knee, ankle, target, pole)
    assert np.allclose(a2, target, atol=1e-9)
    assert np.allclose(np.linalg.norm(k2 - hip, axis=1), l1, atol=1e-9)
    assert np.allclose(np.linalg.norm(a2 - k2, axis=1), l2, atol=1e-9)
    nrm = np.cross(target - hip, pole - hip)
    assert np.abs(np.sum((k2 - hip) * nrm, axis=1)).max() < 1e-9 * np.linalg.norm(nrm, axis=1).max() + 1e-9
    u = (target - hip) / d[:, None]
    side_pole = (pole - hip) - np.sum((pole - hip) * u, axis=1, keepdims=True) * u
    side_knee = (k2 - hip) - np.sum((k2 - hip) * u, axis=1, keepdims=True) * u
    assert np.all(np.sum(side_pole * side_knee, axis=1) > 0)
    # unreachable: leg straight towards the target, lengths kept
    far = hip + dirs * (l1 + l2 + 1.0)[:, None]
    k3, a3 = C.two_bone_ik(hip, knee, ankle, far)
    assert np.allclose(np.linalg.norm(a3 - hip, axis=1), l1 + l2, atol=1e-6)
    assert np.allclose(np.linalg.norm(k3 - hip, axis=1), l1, atol=1e-9)
    assert np.allclose((a3 - hip) / (l1 + l2)[:, None], dirs, atol=1e-6)


def test_joint_limit_violations():
    ang = {"l_knee": np.array([0, 10, 150, np.nan, -5.0]), "r_knee": np.array([0, 200, 0, 0, 0.0]),
           "neck": np.zeros(5)}
    lim = {"l_knee": (0, 140), "r_knee": (0, 140), "spine": (-10, 10)}
    v = C.joint_limit_violations(ang, lim)
    assert v == [(1, "r_knee", 200.0, 0.0, 140.0), (2, "l_knee", 150.0, 0.0, 140.0), (4, "l_knee", -5.0, 0.0, 140.0)]
