"""Chain, cones and rims: Jacobians against central finite differences, tangency, visibility."""
import numpy as np
import pytest

from markerless_mocap.core import body as bd
from markerless_mocap.core import rims as rm
from markerless_mocap.core import skeleton as sk


def random_pose(rng, scale=0.4):
    return sk.Pose(sk.expm_so3(rng.normal(size=3) * 0.5), np.array([0.1, 0.2, 0.9]),
                   rng.normal(size=sk.N_ANGLES) * scale)


def test_dof_count_and_layout():
    assert sk.N_DOF == 44
    assert len(sk.DOF_NAMES) == 44
    skel = sk.Skeleton.generic()
    kin = sk.forward_kinematics(skel, sk.Pose.rest())
    J = sk.joint_positions(skel, kin, ["l_hip", "r_hip", "l_shoulder", "r_shoulder", "skullbase"])
    # actor faces +y: left is -x
    assert J[0, 0] < 0 < J[1, 0] and J[2, 0] < 0 < J[3, 0]
    assert J[4, 2] > J[2, 2] > J[0, 2]
    # local z along every segment points to the child joint
    for i in range(1, sk.N_SEG):
        p = sk.PARENTS[i]
        if skel.seg_length[p] > 0 and abs(skel.offsets[i][0]) < 1e-9 and abs(skel.offsets[i][1]) < 1e-9:
            np.testing.assert_allclose(kin.R[p][:, 2], (kin.o[i] - kin.o[p]) / np.linalg.norm(kin.o[i] - kin.o[p]), atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_point_jacobian_vs_finite_differences(seed):
    rng = np.random.default_rng(seed)
    skel = sk.Skeleton.generic(1.6 + 0.3 * rng.random())
    pose = random_pose(rng)
    x = rng.normal(size=44) * 0.1
    local = rng.normal(size=(sk.N_SEG, 3)) * 0.1

    def pts(xx):
        k = sk.forward_kinematics(skel, pose, xx)
        return k.o + np.einsum("sij,sj->si", k.R, local)

    kin = sk.forward_kinematics(skel, pose, x)
    J = kin.point_jacobian(pts(x), np.arange(sk.N_SEG))
    eps = 1e-6
    Jn = np.stack([(pts(x + eps * e) - pts(x - eps * e)) / (2 * eps) for e in np.eye(44)], -1)
    np.testing.assert_allclose(J, Jn, atol=1e-7)


def test_segment_twists_give_point_velocities():
    rng = np.random.default_rng(3)
    skel = sk.Skeleton.generic()
    pose = random_pose(rng)
    kin = sk.forward_kinematics(skel, pose)
    seg = np.arange(sk.N_SEG)
    P = kin.o + rng.normal(size=(sk.N_SEG, 3)) * 0.05
    T = kin.segment_twists(seg)
    vel = np.cross(T[:, :3, :].transpose(0, 2, 1), P[:, None, :]).transpose(0, 2, 1) + T[:, 3:, :]
    np.testing.assert_allclose(vel, kin.point_jacobian(P, seg), atol=1e-12)


def _cone_setup(seed):
    rng = np.random.default_rng(seed)
    skel = sk.Skeleton.generic()
    body = bd.make_body(skel, 24)
    pose = random_pose(rng, 0.3)
    C = np.array([3.0, -2.5, 1.6]) + rng.normal(size=3) * 0.2
    return skel, body, pose, C


def _rims_at(skel, body, pose, C, x, n=5):
    kin = sk.forward_kinematics(skel, pose, x)
    R, o = body.world_frames(kin)
    return kin, rm.compute_rims(R, o, body.a, body.b, body.k, body.h, C, n=n), R, o


@pytest.mark.parametrize("seed", [0, 1])
def test_rims_are_tangent(seed):
    skel, body, pose, C = _cone_setup(seed)
    _, r, R, o = _rims_at(skel, body, pose, C, np.zeros(44))
    assert r.valid.all()
    # the viewing ray is tangent: (P - C) . n = 0 with n the world normal at the sample
    ct, st = np.cos(r.theta), np.sin(r.theta)
    n_l = np.stack([body.b[:, None] * ct, body.a[:, None] * st,
                    np.broadcast_to((-body.a * body.b * body.k)[:, None], ct.shape)], -1)
    n_w = np.einsum("cij,ckj->cki", R, n_l)
    dots = np.einsum("ckni,cki->ckn", r.P - C, n_w)
    scale = np.linalg.norm(r.P - C, axis=-1) * np.linalg.norm(n_w, axis=-1)[..., None]
    assert np.abs(dots / scale).max() < 1e-10


def test_rims_of_several_cameras_at_once_equal_one_camera_at_a_time():
    skel, body, pose, C = _cone_setup(2)
    rng = np.random.default_rng(3)
    centres = np.stack([C, -C + rng.normal(size=3), np.array([0.3, 4.0, 2.5]), np.array([0.0, 0.0, 1.0])])
    kin = sk.forward_kinematics(skel, pose)
    R, o = body.world_frames(kin)
    both = rm.compute_rims(R, o, body.a, body.b, body.k, body.h, centres, n=5)
    assert both.P.shape == (4, len(body), 2, 5, 3)
    assert not both.valid[3].all()          # a centre inside the trunk's cones sees no rim of them
    for v, c in enumerate(centres):
        one = rm.compute_rims(R, o, body.a, body.b, body.k, body.h, c, n=5)
        got = rm.rims_of(both, v)
        np.testing.assert_array_equal(got.valid, one.valid)
        for f in ("P", "theta", "z", "dtheta", "Xtheta_w"):
            np.testing.assert_allclose(getattr(got, f), getattr(one, f), rtol=0, atol=1e-12, err_msg=f)
    # occlusion with one centre per point: the same answers as one call per centre
    P = both.P[:3].reshape(3, -1, 3)
    own = np.repeat(np.arange(len(body)), 2 * 5)
    sep = [rm.segment_occluded(c, P[v], R, o, body.a, body.b, body.k, body.h, own=own)
           for v, c in enumerate(centres[:3])]
    joint = rm.segment_occluded(np.repeat(centres[:3], P.shape[1], axis=0), P.reshape(-1, 3), R, o,
                                body.a, body.b, body.k, body.h, own=np.tile(own, 3))
    np.testing.assert_array_equal(joint, np.concatenate(sep))
    assert 0 < joint.sum() < len(joint)


@pytest.mark.parametrize("sliding", [True, False])
def test_rim_point_jacobian_vs_finite_differences(sliding):
    skel, body, pose, C = _cone_setup(4)
    x = np.zeros(44)
    kin, r, _, _ = _rims_at(skel, body, pose, C, x)
    J = rm.rim_point_jacobian(r, kin.segment_twists(body.seg), sliding=sliding)
    eps = 1e-6
    cols = []
    for e in np.eye(44):
        Pp = _rims_at(skel, body, pose, C, x + eps * e)[1].P
        Pm = _rims_at(skel, body, pose, C, x - eps * e)[1].P
        cols.append((Pp - Pm) / (2 * eps))
    Jn = np.stack(cols, -1)
    ok = r.valid                       # only existing rims have a derivative
    J, Jn = J[ok], Jn[ok]
    if sliding:
        np.testing.assert_allclose(J, Jn, atol=1e-6)
    else:
        # rigid term only: the sliding part (B) is what is missing, and it is not negligible
        assert np.abs(J - Jn).max() > 1e-3
        Jfull = rm.rim_point_jacobian(r, kin.segment_twists(body.seg), sliding=True)[ok]
        np.testing.assert_allclose(Jfull - J, Jn - J, atol=1e-6)


def test_visibility_matches_brute_force_ray_marching():
    skel, body, pose, C = _cone_setup(5)
    kin, r, R, o = _rims_at(skel, body, pose, C, np.zeros(44), n=6)
    Cn = len(body)
    P = r.P.reshape(-1, 3)
    own = np.repeat(np.arange(Cn), 2 * 6)
    vis_hidden = rm.segment_occluded(C, P, R, o, body.a, body.b, body.k, body.h, own=own)
    # brute force: march along each ray and test inside-ness of every other cone
    s = np.linspace(1e-4, 1 - 1e-6, 20000)
    brute = np.zeros(len(P), bool)
    for c in range(Cn):
        Q = C[None, None] + s[None, :, None] * (P - C)[:, None, :]          # (M, S, 3)
        ql = (Q - o[c]) @ R[c]
        w = 1 + body.k[c] * ql[..., 2]
        inside = ((ql[..., 2] >= 0) & (ql[..., 2] <= body.h[c]) & (w > 0)
                  & ((ql[..., 0] / (body.a[c] * w)) ** 2 + (ql[..., 1] / (body.b[c] * w)) ** 2 <= 1))
        brute |= inside.any(axis=1) & (own != c)
    assert 0 < vis_hidden.sum() < len(P)
    # a march can miss grazing hits thinner than its step: allow at most one
    assert (vis_hidden != brute).sum() <= 1


def test_body_models():
    skel = sk.Skeleton.generic()
    assert len(bd.make_body(skel, 17)) == 17
    assert len(bd.make_body(skel, 24)) == 24
    b = bd.make_body(skel, 17)
    b2 = bd.Body.from_dict(b.to_dict())
    np.testing.assert_allclose(b2.k, b.k)
    assert (b.h > 0).all() and (b.a > 0).all() and (b.taper > 0).all()


@pytest.mark.parametrize("height", (1.5, 1.75, 2.0))
def test_generic_skeleton_is_as_tall_as_asked(height):
    """Skeleton.generic(h) stands h tall (sole to crown), so that the automatic start's
    model is the visual hull's height; shoulder and hip heights follow the table."""
    skel = sk.Skeleton.generic(height)
    assert bd.stature(skel) == pytest.approx(height, abs=1e-9)
    rest = sk.forward_kinematics(skel, sk.Pose.rest(root_t=(0, 0, 0)))
    sole = rest.o[sk.SEG["l_foot"]][2] - skel.lengths["ankle_height"]
    z = {n: (sk.joint_positions(skel, rest, (n,))[0][2] - sole) / height for n in ("l_shoulder", "l_hip", "l_knee")}
    assert z["l_shoulder"] == pytest.approx(0.82, abs=0.005)
    assert z["l_hip"] == pytest.approx(0.534, abs=0.005)
    assert z["l_knee"] == pytest.approx(0.289, abs=0.005)
