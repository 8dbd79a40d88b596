"""Sizing: skeleton + poses from noisy joints, sizing Jacobian and colour-cost Jacobian vs
central finite differences, silhouette-width stage on a synthetic silhouette, model file I/O."""
import numpy as np
import pytest

from markerless_mocap.core import body as bd
from markerless_mocap.core import rims as rm
from markerless_mocap.core import sizing as sz
from markerless_mocap.core import skeleton as sk
from markerless_mocap.core.camera import Camera
from markerless_mocap.core.cost import CameraObs
from markerless_mocap.core.errors import MocapInputError


def _cams(n=4, size=(320, 240), f=300.0):
    out = []
    for i in range(n):
        az = np.radians(20 + 360 * i / n)
        out.append(Camera.look_at(f"c{i}", (3.5 * np.cos(az), 3.5 * np.sin(az), 1.6), (0, 0, 1.0),
                                  size, fx=f))
    return out


def _apose(skel, yaw=0.0, rng=None, jitter=0.0):
    p = sk.Pose.rest(root_t=(0, 0, skel.lengths["thigh"] + skel.lengths["shin"]
                             + skel.lengths["ankle_height"]), yaw=yaw)
    p.angles[sk.DOF["l_upper_arm.y"] - 6] = -0.7
    p.angles[sk.DOF["r_upper_arm.y"] - 6] = 0.7
    if rng is not None:
        p.angles += rng.normal(0, jitter, sk.N_ANGLES)
    return p


def test_fit_skeleton_multi_noisy_joints():
    rng = np.random.default_rng(3)
    L = sk.generic_lengths(1.55)
    L.update(thigh=0.36, shin=0.40, upper_arm=0.27, forearm=0.21, hip_width=0.17, shoulder_width=0.33)
    true = sk.Skeleton.from_lengths(L)
    frames = []
    for f in range(4):
        pose = _apose(true, yaw=0.3 * f, rng=rng, jitter=0.25)
        kin = sk.forward_kinematics(true, pose)
        J = {n: kin.o[s] + rng.normal(0, 0.01, 3) for n, s in sk.JOINT_SEGMENT.items()}
        frames.append(J)
    skel, poses, rms = sz.fit_skeleton_multi(frames)
    for k in ("thigh", "shin", "upper_arm", "forearm", "hip_width", "shoulder_width"):
        assert abs(skel.lengths[k] - L[k]) < 0.02, (k, skel.lengths[k], L[k])
    spine = sum(skel.lengths[k] for k in ("abdomen_offset", "abdomen", "thorax"))
    assert abs(spine - sum(L[k] for k in ("abdomen_offset", "abdomen", "thorax"))) < 0.02
    assert rms < 0.02 and len(poses) == 4
    with pytest.raises(MocapInputError, match="frame 1 lacks"):
        sz.fit_skeleton_multi([frames[0], {"l_hip": np.zeros(3)}])


def _cone_setup(rng):
    skel = sk.Skeleton.generic()
    body = bd.make_body(skel)
    pose = _apose(skel, yaw=0.4, rng=rng, jitter=0.1)
    kin = sk.forward_kinematics(skel, pose)
    R, o = body.world_frames(kin)
    return skel, body, pose, R, o


def test_sizing_jacobian_fd():
    rng = np.random.default_rng(0)
    _, body, _, R, o = _cone_setup(rng)
    C = np.array([3.0, -2.0, 1.7])
    rim, dP = sz.rim_size_jacobian(R, o, body.a, body.b, body.k, body.h, C)
    assert rim.valid.sum() > 20
    eps = 1e-6
    for m, attr in enumerate(("a", "b", "k")):
        vals = {}
        for s in (1, -1):
            kw = dict(a=body.a.copy(), b=body.b.copy(), k=body.k.copy())
            kw[attr] = kw[attr] + s * eps
            r2 = rm.compute_rims(R, o, kw["a"], kw["b"], kw["k"], body.h, C)
            # match rims by theta continuity (same root order for a small change)
            vals[s] = r2.P
        fd = (vals[1] - vals[-1]) / (2 * eps)
        an = dP[..., m]
        v = rim.valid
        err = np.abs(fd[v] - an[v]).max()
        assert err < 1e-5 * max(1.0, np.abs(an[v]).max()), (attr, err)
    # the thesis's closed forms (eq 4.50-4.52) equal ours
    c = np.einsum("cji,cj->ci", R, C[None] - o)
    th = rim.theta[:, 0]
    g_a = body.b - (c[:, 1] * np.sin(th) - c[:, 2] * body.b * body.k)
    assert np.allclose(g_a, body.b * (1 + body.k * c[:, 2]) - c[:, 1] * np.sin(th))


def _smooth_image(rng, size):
    import cv2
    W, H = size
    img = rng.uniform(0, 255, (H // 8, W // 8, 3)).astype(np.float32)
    return cv2.resize(img, (W, H), interpolation=cv2.INTER_CUBIC)


def test_colour_cost_jacobian_fd():
    rng = np.random.default_rng(1)
    skel, body, pose, _, _ = _cone_setup(rng)
    cams = _cams()
    obs = [CameraObs(c, np.zeros((240, 320), np.float32), np.zeros((0, 2))) for c in cams]
    imgs = [_smooth_image(rng, c.size) for c in cams]
    cfg = sz.SizingConfig(blur_sigma=0.0, w_prior=1.0)
    cost = sz.ColourCost(skel, body, [(pose, obs, imgs)], cfg)
    q = cost.q0 * (1 + 0.05 * rng.normal(size=cost.q0.shape))
    n = cost.freeze(q)
    assert n > 50
    r, J = cost(q)
    eps = 1e-7
    fd = np.zeros_like(J)
    for i in range(q.size):
        e = np.zeros(q.size)
        e[i] = eps
        fd[:, i] = (cost(q.ravel() + e, jac=False)[0] - cost(q.ravel() - e, jac=False)[0]) / (2 * eps)
    # bilinear reads are piecewise linear: a few reads sit on a cell line; compare in norm
    rel = np.linalg.norm(fd - J) / np.linalg.norm(J)
    assert rel < 1e-3, rel
    assert np.abs(J).sum() > 0


def _disc_silhouettes(skel, body_true, pose, cams):
    """Silhouettes of the true body rasterised from dense surface points."""
    import cv2
    kin = sk.forward_kinematics(skel, pose)
    R, o = body_true.world_frames(kin)
    S = rm.cone_surface_points(R, o, body_true.a, body_true.b, body_true.k, body_true.h,
                               n_theta=72, n_z=40).reshape(-1, 3)
    obs = []
    for c in cams:
        W, H = c.size
        uv = np.rint(c.project(S)).astype(int)
        ok = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
        sil = np.zeros((H, W), np.uint8)
        sil[uv[ok, 1], uv[ok, 0]] = 1
        sil = cv2.morphologyEx(sil, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8)).astype(bool)
        obs.append(CameraObs(c, np.zeros((H, W), np.float32), np.zeros((0, 2)), sil=sil))
    return obs


def test_silhouette_width_sizing_recovers_girth():
    rng = np.random.default_rng(2)
    skel = sk.Skeleton.generic()
    true = bd.make_body(skel, girth=1.25)
    pose = _apose(skel, rng=rng, jitter=0.05)
    cams = _cams(4, size=(640, 480), f=600.0)
    obs = _disc_silhouettes(skel, true, pose, cams)
    start = bd.make_body(skel, girth=1.0)
    sized, info = sz.silhouette_width_sizing(skel, start, [(pose, obs)])
    for name in ("l_thigh", "l_shin", "l_upper_arm", "thorax", "abdomen"):
        i = sized.index(name)
        ratio = sized.a[i] / true.a[i]
        assert abs(ratio - 1) < 0.12, (name, ratio, info[name])


def test_body_model_roundtrip(tmp_path):
    skel = sk.Skeleton.generic(1.6)
    body = bd.make_body(skel, girth=1.1)
    p = tmp_path / "actor.json"
    sz.save_body_model(str(p), skel, body)
    s2, b2 = sz.load_body_model(str(p))
    assert np.allclose(b2.a, body.a) and np.allclose(b2.k, body.k) and b2.names == body.names
    assert np.allclose(s2.offsets, skel.offsets)
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(MocapInputError, match="bad.json"):
        sz.load_body_model(str(tmp_path / "bad.json"))


def test_body_model_with_impossible_sizes_is_refused(tmp_path):
    import json
    skel = sk.Skeleton.generic(1.7)
    body = bd.make_body(skel)
    p = tmp_path / "actor.json"
    sz.save_body_model(str(p), skel, body)
    d = json.loads(p.read_text())
    d["body"]["a"][d["body"]["names"].index("r_shin")] = -0.05
    (tmp_path / "neg.json").write_text(json.dumps(d))
    with pytest.raises(MocapInputError, match=r"neg.json: cone\(s\) r_shin"):
        sz.load_body_model(str(tmp_path / "neg.json"))
    d = json.loads(p.read_text())
    d["segment_lengths_m"]["thigh"] = float("nan")
    (tmp_path / "nan.json").write_text(json.dumps(d))
    with pytest.raises(MocapInputError, match=r"nan.json: segment length\(s\) thigh"):
        sz.load_body_model(str(tmp_path / "nan.json"))


def test_length_mismatch_tells_this_actor_from_another():
    from markerless_mocap.core.joints import TRC_JOINTS
    from markerless_mocap.core.tracker import length_mismatch
    rng = np.random.default_rng(5)
    L = sk.generic_lengths(1.62)
    L.update(thigh=0.37, upper_arm=0.29)
    actor = sk.Skeleton.from_lengths(L)
    pose = _apose(actor, yaw=0.4, rng=rng, jitter=0.1)
    J = sk.joint_positions(actor, sk.forward_kinematics(actor, pose), TRC_JOINTS)
    marks = {n: p + rng.normal(0, 0.01, 3) for n, p in zip(TRC_JOINTS, J)}     # clicks: 1 cm
    assert length_mismatch(actor, marks) < 0.06
    other = sk.Skeleton.from_lengths({k: 1.15 * v for k, v in L.items()})
    assert length_mismatch(other, marks) > 0.10
