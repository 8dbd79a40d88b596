import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from markerless_mocap.core import bvh
from markerless_mocap.core.cleanup import matrix_to_euler
from markerless_mocap.core.errors import MocapInputError


def random_chain(rng, J=7, F=12, spin=False):
    """A random kinematic chain with its own (non-identity) joint frames.

    Returns names, parents, world X (F,J,3), W (F,J,3,3), rest X0 (J,3), W0 (J,3,3),
    end sites {leaf: (local offset in joint frame (3,))}.
    """
    parents = [-1] + [int(rng.integers(0, j)) for j in range(1, J)]
    names = [f"j{j}_{'abc'[j % 3]}" for j in range(J)]
    local_off = rng.normal(scale=0.3, size=(J, 3))

    def pose(root_pos, Ml):
        W = np.empty((J, 3, 3))
        X = np.empty((J, 3))
        for j in range(J):
            p = parents[j]
            if p < 0:
                W[j], X[j] = Ml[j], root_pos
            else:
                W[j] = W[p] @ Ml[j]
                X[j] = X[p] + W[p] @ local_off[j]
        return X, W

    X0, W0 = pose(rng.normal(size=3), Rotation.random(J, random_state=rng.integers(1 << 30)).as_matrix())
    base = rng.normal(size=(J, 3))
    vel = rng.normal(scale=0.3, size=(J, 3))
    X = np.empty((F, J, 3))
    W = np.empty((F, J, 3, 3))
    for f in range(F):
        rv = base + vel * f
        if spin:
            rv[0] = np.array([0.3, -0.2, 1.0]) * (0.7 * f)  # root turns several times
        Ml = Rotation.from_rotvec(rv).as_matrix()
        X[f], W[f] = pose(np.array([0.1 * f, 2.0, 1.0]) + rng.normal(scale=0.01, size=3), Ml)
    leaves = [j for j in range(J) if j not in parents]
    ends = {j: rng.normal(scale=0.1, size=3) for j in leaves[:2]}
    return names, np.array(parents), X, W, X0, W0, ends


def chain_to_bvh(rng, **kw):
    names, parents, X, W, X0, W0, ends_local = random_chain(rng, **kw)
    end_rest = {j: X0[j] + W0[j] @ e for j, e in ends_local.items()}
    skel, root, L = bvh.hanim_from_world(names, parents, X, W, X0, W0, end_sites=end_rest)
    end_world = {j: X[:, j] + W[:, j] @ e for j, e in ends_local.items()}
    return skel, root, L, X, end_world


def by_name(skel_a, arr_a, skel_b):
    """Reorder axis 1 of arr_a (joints of skel_a) into the joint order of skel_b."""
    idx = [skel_a.names.index(n) for n in skel_b.names]
    return arr_a[:, idx]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hanim_conversion_exact(seed):
    rng = np.random.default_rng(seed)
    skel, root, L, X, end_world = chain_to_bvh(rng, J=9, F=10)
    assert np.allclose(skel.offsets[skel.root], 0)
    Xf, G = bvh.forward_kinematics(skel, root, L)
    assert np.abs(Xf - X).max() < 1e-9
    ends = bvh.end_site_positions(skel, Xf, G)
    assert set(ends) == set(end_world)
    for j in ends:
        assert np.abs(ends[j] - end_world[j]).max() < 1e-9
    # local rotations are rotations
    assert np.abs(L @ np.swapaxes(L, -1, -2) - np.eye(3)).max() < 1e-12
    # the rest configuration itself converts to all-identity local rotations
    names, parents, X, W, X0, W0, _ = random_chain(np.random.default_rng(seed), J=9, F=2)
    _, r0, L0 = bvh.hanim_from_world(names, parents, X0[None], W0[None], X0, W0)
    assert np.abs(L0 - np.eye(3)).max() < 1e-12
    assert np.allclose(r0[0], X0[0])


def test_hanim_rejects_end_site_on_inner_joint():
    rng = np.random.default_rng(3)
    names, parents, X, W, X0, W0, _ = random_chain(rng, J=4, F=2)
    inner = int(parents[-1])
    with pytest.raises(ValueError):
        bvh.hanim_from_world(names, parents, X, W, X0, W0, end_sites={inner: np.zeros(3)})


@pytest.mark.parametrize("seed,order", [(0, "XYZ"), (1, "ZXY"), (2, "YZX")])
def test_round_trip_fk(tmp_path, seed, order):
    rng = np.random.default_rng(seed)
    skel, root, L, X, end_world = chain_to_bvh(rng, J=8, F=15, spin=True)
    p = tmp_path / "take.bvh"
    info = bvh.write_bvh(p, skel, root, L, fps=30, order=order, scale=100.0)
    assert info["scale"] == 100.0 and info["frames"] == 15
    s2, r2, L2, fps = bvh.read_bvh(p, scale=100.0)
    assert fps == pytest.approx(30, rel=1e-6)
    assert sorted(s2.names) == sorted(skel.names)
    X2, G2 = bvh.forward_kinematics(s2, r2, L2)
    assert np.abs(X2 - by_name(skel, X, s2)).max() < 1e-6
    for j, e in end_world.items():
        j2 = s2.names.index(skel.names[j])
        assert np.abs(bvh.end_site_positions(s2, X2, G2)[j2] - e).max() < 1e-6
    # the written rotation order is the channel order
    rot = f"{order[0]}rotation {order[1]}rotation {order[2]}rotation"
    assert rot in p.read_text()
    assert s2.channels[s2.root] == bvh.POS_CHANNELS + tuple(f"{c}rotation" for c in order)
    # reading in file units: centimetres
    s3, r3, _, _ = bvh.read_bvh(p)
    assert np.allclose(s3.offsets, s2.offsets * 100, atol=1e-6)
    assert np.allclose(r3, r2 * 100, atol=1e-6)


def motion_values(path):
    lines = open(path).read().split("MOTION")[1].strip().splitlines()
    return np.array([[float(v) for v in ln.split()] for ln in lines[2:]])


def test_euler_continuity_in_file(tmp_path):
    rng = np.random.default_rng(5)
    skel, root, L, X, _ = chain_to_bvh(rng, J=5, F=40, spin=True)
    p = tmp_path / "spin.bvh"
    bvh.write_bvh(p, skel, root, L, fps=25)
    M = motion_values(p)
    rot_cols = M[:, 3:]
    # per-frame motion is at most ~0.7 rad: no 360 / 180 jumps in the written angles
    assert np.abs(np.diff(rot_cols, axis=0)).max() < 120.0
    # and the root really spins: angles leave (-180, 180]
    assert np.abs(rot_cols).max() > 180.0


def test_pypi_bvh_parses_our_file(tmp_path):
    from bvh import Bvh

    rng = np.random.default_rng(7)
    skel, root, L, X, _ = chain_to_bvh(rng, J=6, F=9)
    p = tmp_path / "a.bvh"
    bvh.write_bvh(p, skel, root, L, fps=24, order="ZXY", scale=100.0)
    mocap = Bvh(p.read_text())
    assert mocap.nframes == 9
    assert mocap.frame_time == pytest.approx(1 / 24, rel=1e-6)
    assert sorted(mocap.get_joints_names()) == sorted(skel.names)
    rot = ["Zrotation", "Xrotation", "Yrotation"]
    for j, name in enumerate(skel.names):
        chans = mocap.joint_channels(name)
        assert len(chans) == (6 if skel.parents[j] < 0 else 3)
        vals = np.array(mocap.frames_joint_channels(name, rot), float)
        ours = np.degrees(matrix_to_euler(L[:, j], "ZXY"))
        assert np.abs(vals - ours).max() < 1e-5
        off = np.array(mocap.joint_offset(name), float)
        assert np.allclose(off, skel.offsets[j] * 100, atol=1e-5)
    pos = np.array(mocap.frames_joint_channels(skel.names[0], list(bvh.POS_CHANNELS)), float)
    assert np.abs(pos - root * 100).max() < 1e-5


def test_read_other_channel_orders(tmp_path):
    text = textwrap.dedent("""\
        HIERARCHY
        ROOT Hips
        {
          OFFSET 0 0 0
          CHANNELS 6 Zposition Xposition Yposition Zrotation Xrotation Yrotation
          JOINT Leg
          {
            OFFSET 0 -10 0
            CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
            End Site
            {
              OFFSET 0 -5 0
            }
          }
        }
        MOTION
        Frames: 2
        Frame Time: 0.0333333
        3 1 2 90 0 0 0 -10 0 0 0 0
        3 1 2 0 90 0 0 -10 0 0 0 90
        """)
    p = tmp_path / "o.bvh"
    p.write_text(text)
    skel, root, R, fps = bvh.read_bvh(p)
    assert fps == pytest.approx(30, rel=1e-4)
    assert np.allclose(root, [[1, 2, 3], [1, 2, 3]])
    assert np.allclose(skel.offsets[1], [0, -10, 0])  # constant position channels -> offset
    assert np.allclose(R[0, 0], Rotation.from_euler("z", 90, degrees=True).as_matrix())
    assert np.allclose(R[1, 0], Rotation.from_euler("x", 90, degrees=True).as_matrix())
    X, G = bvh.forward_kinematics(skel, root, R)
    # frame 0: root turned 90 deg about Z: the leg (0,-10,0) points to +X
    assert np.allclose(X[0, 1], [11, 2, 3])
    # frame 1: root 90 about X: (0,-10,0) -> (0,0,-10); end site: leg Z 90 then root X 90
    assert np.allclose(X[1, 1], [1, 2, -7])
    end = bvh.end_site_positions(skel, X, G)[1]
    assert np.allclose(end[1], X[1, 1] + G[1, 1] @ [0, -5, 0])
    assert np.allclose(end[1], [6, 2, -7])


def test_bad_files_raise(tmp_path):
    p = tmp_path / "bad.bvh"
    p.write_text("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation Zrotation\n}\n"
                 "MOTION\nFrames: 2\nFrame Time: 0.04\n1 2 3\n")
    with pytest.raises(MocapInputError, match="bad.bvh"):
        bvh.read_bvh(p)
    p.write_text("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation Wrotation\n}\n")
    with pytest.raises(MocapInputError, match="bad.bvh"):
        bvh.read_bvh(p)
    with pytest.raises(MocapInputError, match="missing.bvh"):
        bvh.read_bvh(tmp_path / "missing.bvh")


def test_write_rejects_nan_and_keeps_old_file(tmp_path):
    rng = np.random.default_rng(9)
    skel, root, L, X, _ = chain_to_bvh(rng, J=3, F=4)
    p = tmp_path / "n.bvh"
    bvh.write_bvh(p, skel, root, L, fps=30)
    before = p.read_text()
    L = L.copy()
    L[2, 1] = np.nan
    with pytest.raises(MocapInputError, match="frame"):
        bvh.write_bvh(p, skel, root, L, fps=30)
    assert p.read_text() == before
    assert [f for f in os.listdir(tmp_path)] == ["n.bvh"]


BLENDER_SCRIPT = r"""
import json, sys
import bpy, addon_utils
addon_utils.enable("io_anim_bvh", default_set=True)
path, frames = sys.argv[1], json.loads(sys.argv[2])
bpy.ops.wm.read_factory_settings(use_empty=True)
addon_utils.enable("io_anim_bvh", default_set=True)
bpy.ops.import_anim.bvh(filepath=path, target='ARMATURE', global_scale=0.01, frame_start=1,
                        use_fps_scale=False, update_scene_fps=False, update_scene_duration=True,
                        rotate_mode='NATIVE', axis_forward='Y', axis_up='Z')
ob = [o for o in bpy.context.scene.objects if o.type == 'ARMATURE'][0]
out = {}
for f in frames:
    bpy.context.scene.frame_set(1 + f)
    out[f] = {pb.name: list(ob.matrix_world @ pb.head) for pb in ob.pose.bones}
print("RESULT" + json.dumps(out))
"""


def test_blender_importer_matches_fk(tmp_path):
    pytest.importorskip("bpy")
    rng = np.random.default_rng(11)
    skel, root, L, X, _ = chain_to_bvh(rng, J=7, F=8, spin=True)
    p = tmp_path / "blender.bvh"
    bvh.write_bvh(p, skel, root, L, fps=30, order="XYZ", scale=100.0)
    s2, r2, L2, _ = bvh.read_bvh(p, scale=100.0)
    X2, _ = bvh.forward_kinematics(s2, r2, L2)
    frames = [0, 3, 7]
    script = tmp_path / "imp.py"
    script.write_text(BLENDER_SCRIPT)
    res = subprocess.run([sys.executable, str(script), str(p), json.dumps(frames)],
                         capture_output=True, text=True, timeout=120)
    line = [ln for ln in res.stdout.splitlines() if ln.startswith("RESULT")]
    assert line, res.stdout[-2000:] + res.stderr[-2000:]
    got = json.loads(line[0][6:])
    for f in frames:
        heads = got[str(f)]
        assert set(heads) == set(s2.names)
        for j, n in enumerate(s2.names):
            err = np.linalg.norm(np.array(heads[n]) - X2[f, j])
            assert err < 5e-4, (f, n, err)


def test_write_keeps_file_channel_orders(tmp_path):
    rng = np.random.default_rng(13)
    skel, root, L, X, _ = chain_to_bvh(rng, J=4, F=5)
    orders = ["ZXY", "YZX", "XZY", "ZYX"]
    skel.channels = [(bvh.POS_CHANNELS if skel.parents[j] < 0 else ()) + tuple(f"{c}rotation" for c in orders[j])
                     for j in range(4)]
    p = tmp_path / "k.bvh"
    bvh.write_bvh(p, skel, root, L, fps=30, order=None)
    s2, r2, L2, _ = bvh.read_bvh(p)
    for j, n in enumerate(skel.names):
        assert s2.channels[s2.names.index(n)] == skel.channels[j]
    X2, _ = bvh.forward_kinematics(s2, r2, L2)
    assert np.abs(X2 - by_name(skel, X, s2)).max() < 1e-6
