"""The rehearsal studio: calibration == Blender cameras, GT inside the silhouettes, reproducibility.

Tiny takes (2 cameras, 160x120, 3 frames, 1 sample) so the whole file stays well under a minute.
"""
import argparse
import json
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
cv2 = pytest.importorskip("cv2")

from markerless_mocap.core.calib_io import load_calibration  # noqa: E402
from markerless_mocap.core.errors import MocapInputError  # noqa: E402
from markerless_mocap.core.joints import TRC_JOINTS  # noqa: E402
from markerless_mocap.core.trc import read_trc  # noqa: E402
from markerless_mocap.studio import actor as A  # noqa: E402
from markerless_mocap.studio import motions as M  # noqa: E402
from markerless_mocap.studio import take as T  # noqa: E402

TINY = dict(n_cameras=2, resolution=(160, 120), frames=3, fps=30, samples=1)


def _frames(path):
    cap = cv2.VideoCapture(path)
    out = []
    while True:
        ok, im = cap.read()
        if not ok:
            break
        out.append(im)
    fps = cap.get(cv2.CAP_PROP_FPS)
    cap.release()
    return out, fps


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    """A tiny take whose Blender scene is kept for the camera comparison."""
    d = str(tmp_path_factory.mktemp("take_a"))
    s = T.make_take(d, motion="arms", seed=0, keep_scene=True, **TINY)
    scene = bpy.data.scenes["Studio Take"]
    yield d, s, scene
    T._remove_scene(scene)


def test_layout_and_metadata(take):
    d, s, _ = take
    for rel in ("calib.toml", "take.json", "gt/joints.trc", "gt/angles.json", "gt/init_joints.json",
                "videos/cam01.mp4", "videos/cam02.mp4", "plates/cam01.mp4", "plates/cam02.mp4"):
        assert os.path.isfile(os.path.join(d, rel)), rel
    with open(os.path.join(d, "take.json")) as f:
        meta = json.load(f)
    assert meta["cameras"] == ["cam01", "cam02"] and meta["frames"] == 3 and meta["resolution"] == [160, 120]
    assert meta["blender_version"] == bpy.app.version_string and meta["seconds"]["total"] > 0
    for c in meta["cameras"]:
        vid, fps = _frames(os.path.join(d, "videos", c + ".mp4"))
        plate, _ = _frames(os.path.join(d, "plates", c + ".mp4"))
        assert len(vid) == 3 and len(plate) == 5 and abs(fps - 30) < 1e-3
        assert vid[0].shape == (120, 160, 3)
    trc = read_trc(os.path.join(d, "gt", "joints.trc"))
    assert trc["names"] == list(TRC_JOINTS) and list(trc["frames"]) == [1, 2, 3]
    P = trc["positions"]
    n = {k: i for i, k in enumerate(TRC_JOINTS)}
    np.testing.assert_allclose(P[:, n["sacroiliac"]], 0.5 * (P[:, n["l_hip"]] + P[:, n["r_hip"]]), atol=2e-6)
    with open(os.path.join(d, "gt", "init_joints.json")) as f:
        init = json.load(f)
    assert init["frame"] == 0 and init["units"] == "m" and set(init["joints"]) == set(TRC_JOINTS)
    np.testing.assert_allclose([init["joints"][k] for k in TRC_JOINTS], P[0], atol=1e-5)
    with open(os.path.join(d, "gt", "angles.json")) as f:
        ang = json.load(f)
    assert all(len(v) == 3 and len(v[0]) == 3 for v in ang["bones"].values())
    assert len(ang["root"]["location"]) == 3
    # the actor's left is -X at rest (facing +Y), feet on the floor, stature ~ 1.75 m
    assert P[0, n["l_hip"], 0] < 0 < P[0, n["r_hip"], 0]
    assert 0.03 < P[0, n["l_ankle"], 2] < 0.12 and abs(meta["actor"]["stature"] - 1.75) < 0.02


def test_toml_matches_blender_cameras(take):
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector
    d, _, scene = take
    cams = load_calibration(os.path.join(d, "calib.toml"))
    objs = {o.data.get("mocap_name"): o for o in scene.objects if o.type == "CAMERA"}
    rng = np.random.RandomState(3)
    X = rng.uniform([-1, -1, 0], [1, 1, 2], (50, 3))
    for c in cams:
        assert not np.any(c.dist)
        uv, _ = cv2.projectPoints(X, c.rvec, c.t, c.K, c.dist)
        uv = uv.reshape(-1, 2)
        W, H = c.size
        ob = objs[c.name]
        scene.render.resolution_x, scene.render.resolution_y = W, H
        b = np.array([world_to_camera_view(scene, ob, Vector(p))[:2] for p in X])
        ub = np.c_[b[:, 0] * W - 0.5, (1 - b[:, 1]) * H - 0.5]
        assert np.abs(ub - uv).max() < 0.1, (c.name, np.abs(ub - uv).max())


def test_gt_joints_inside_silhouettes(take):
    """GT joints project inside the actor's exact silhouette (alpha of a render of the actor
    alone through the same Blender camera) in every view and frame; the plate is the same view
    without the actor (background matches away from the actor, differs on it)."""
    from markerless_mocap.studio.render import render_actor_mask
    d, _, scene = take
    cams = load_calibration(os.path.join(d, "calib.toml"))
    P = read_trc(os.path.join(d, "gt", "joints.trc"))["positions"]
    objs = {o.data.get("mocap_name"): o for o in scene.objects if o.type == "CAMERA"}
    actor = list(bpy.data.collections["Studio Actor"].all_objects)
    for ob in actor:
        ob.hide_render = False                   # make_take hid them for the plates
    for c in cams:
        vid, _ = _frames(os.path.join(d, "videos", c.name + ".mp4"))
        plate, _ = _frames(os.path.join(d, "plates", c.name + ".mp4"))
        bg = np.median(np.stack(plate).astype(np.float32), 0)
        masks, diffs = [], []
        for f, im in enumerate(vid):
            mask = render_actor_mask(scene, objs[c.name], f, actor)
            assert mask.shape == (c.size[1], c.size[0]) and 0.005 < mask.mean() < 0.3
            sil = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
            uv = c.project(P[f])
            iu, iv = np.round(uv).astype(int).T
            assert np.all((iu >= 0) & (iu < c.size[0]) & (iv >= 0) & (iv < c.size[1]))
            inside = sil[iv, iu]
            assert inside.all(), (c.name, f, [TRC_JOINTS[j] for j in np.flatnonzero(~inside)])
            # a point 1.5 m to the camera's right of the actor, at chest height, is outside
            far = c.project((np.r_[P[f, 0, :2], 1.5] + 1.5 * c.R[0])[None])[0]
            fu, fv = np.round(far).astype(int)
            assert not sil[min(max(fv, 0), c.size[1] - 1), min(max(fu, 0), c.size[0] - 1)]
            diff = np.abs(im.astype(np.float32) - bg).max(2)
            away = cv2.dilate(mask.astype(np.uint8), np.ones((25, 25), np.uint8)) == 0
            assert np.median(diff[away]) < 6 and diff[mask].mean() > 3 * np.median(diff[away]) + 10
            masks.append(mask)
            diffs.append(diff)
        # video frame i is motion frame i: each frame's change from the plate fits its own mask best
        for f, diff in enumerate(diffs):
            for g, m in enumerate(masks):
                mine, theirs = masks[f] & ~m, m & ~masks[f]
                if g != f and mine.sum() > 5 and theirs.sum() > 5:
                    assert diff[mine].mean() > diff[theirs].mean() + 10, (c.name, f, g)


def _tiny_cli_take(out, seed, rig=None):
    from markerless_mocap.headless import studio as H
    p = argparse.ArgumentParser()
    H.add_arguments(p)
    argv = ["--motion", "arms", "--cameras", "2", "--resolution", "160x120", "--frames", "3",
            "--seed", str(seed), "--samples", "1", "--out", out]
    args = p.parse_args(argv + (["--rig", rig] if rig else []))
    assert H.run(args) == 0


def test_same_seed_same_take_other_seed_other_texture(take, tmp_path):
    d, _, _ = take
    same, other = str(tmp_path / "same"), str(tmp_path / "other")
    # same seed, through the CLI, with the first take's calibration given as the rig
    _tiny_cli_take(same, 0, rig=os.path.join(d, "calib.toml"))
    for rel in ("gt/joints.trc", "gt/angles.json", "gt/init_joints.json"):
        with open(os.path.join(d, rel)) as f1, open(os.path.join(same, rel)) as f2:
            assert f1.read() == f2.read(), rel
    for c1, c2 in zip(load_calibration(os.path.join(d, "calib.toml")),
                      load_calibration(os.path.join(same, "calib.toml"))):
        assert c1.name == c2.name and c1.size == c2.size and c1.isclose(c2, atol=1e-9)
    with open(os.path.join(same, "take.json")) as f:
        assert json.load(f)["rig"].endswith("calib.toml")
    a, _ = _frames(os.path.join(d, "videos", "cam01.mp4"))
    b, _ = _frames(os.path.join(same, "videos", "cam01.mp4"))
    assert np.abs(np.stack(a).astype(float) - np.stack(b)).mean() < 1.5
    _tiny_cli_take(other, 1)
    with open(os.path.join(d, "take.json")) as f1, open(os.path.join(other, "take.json")) as f2:
        la, lb = json.load(f1)["actor"]["look"], json.load(f2)["actor"]["look"]
    assert la != lb
    c, _ = _frames(os.path.join(other, "videos", "cam01.mp4"))
    assert np.abs(np.stack(a).astype(float) - np.stack(c)).mean() > 5.0


@pytest.fixture()
def scene():
    sc = bpy.data.scenes.new("studio test")
    with T.scene_context(sc):
        yield sc
    T._remove_scene(sc)


def test_actor_rig_weights_and_proportions(scene):
    b = A.build_actor(A.ActorParams(height=1.9, leg_scale=1.1, seed=4))
    body, rig = b["meshes"][0], b["rig"]
    assert body.modifiers[-1].type == "ARMATURE" and body.parent == rig
    # automatic weights: one group per deforming bone, every vertex weighted
    assert len(body.vertex_groups) == len(A.BONE_PARENTS)
    assert b["weight_fallback_vertices"] == 0       # ARMATURE_AUTO (bone heat) worked headless
    w = np.zeros(len(body.data.vertices))
    for v in body.data.vertices:
        w[v.index] = sum(g.weight for g in v.groups)
    assert (w > 1e-6).all()
    assert b["stature"] > 1.9  # leg_scale > 1 makes the actor taller than ``height``
    J = A.joint_positions(rig)
    assert abs(J["l_hip"][2] - (0.045 * 1.9 + (0.51 - 0.045) * 1.9 * 1.1)) < 1e-4
    # bending the left elbow moves the skinned forearm vertices
    dg = bpy.context.evaluated_depsgraph_get()
    before = np.array([v.co for v in body.evaluated_get(dg).data.vertices])
    rig.pose.bones["forearm.L"].rotation_euler = (1.2, 0, 0)
    bpy.context.view_layer.update()
    dg = bpy.context.evaluated_depsgraph_get()
    after = np.array([v.co for v in body.evaluated_get(dg).data.vertices])
    moved = np.linalg.norm(after - before, axis=1) > 0.02
    assert 0.02 < moved.mean() < 0.3
    assert np.all(before[moved, 0] < -0.2)   # only the left (-X) arm moved


@pytest.mark.parametrize("motion", sorted(M.MOTIONS))
def test_motions_feet_on_floor_and_range(scene, motion):
    b = A.build_actor(A.ActorParams())
    rig = b["rig"]
    rest = A.joint_positions(rig)
    rest = np.array([rest[k] for k in TRC_JOINTS])
    M.keyframe_motion(rig, motion, 48, 30)
    J = []
    for f in range(48):
        scene.frame_set(f)
        jp = A.joint_positions(rig)
        J.append([jp[k] for k in TRC_JOINTS])
    J = np.array(J)
    n = {k: i for i, k in enumerate(TRC_JOINTS)}
    ank = J[:, [n["l_ankle"], n["r_ankle"]], 2]
    assert ank.min() > 0.03 and (ank.min(1) < 0.1).all()          # one foot near the floor always
    # bone lengths are preserved (rigid segments) and motion is smooth
    for a, c in (("l_hip", "l_knee"), ("r_knee", "r_ankle"), ("l_shoulder", "l_elbow"), ("r_elbow", "r_wrist")):
        L = np.linalg.norm(J[:, n[a]] - J[:, n[c]], axis=1)
        assert np.ptp(L) < 1e-4
    speed = np.linalg.norm(np.diff(J, axis=0), axis=2).max()
    accel = np.linalg.norm(np.diff(J, 2, axis=0), axis=2).max()
    # m / frame, m / frame^2 at 30 fps (the kick is fast: foot ~7.5 m/s, ~150 m/s^2)
    assert speed < 0.3 and accel < (0.2 if motion == "kick" else 0.12)
    np.testing.assert_allclose(J[0] - J[0, 0], rest - rest[0], atol=1e-5)   # starts from the A-pose
    assert np.abs(J[0, 0] - rest[0])[2] < 1e-5
    if motion == "walk":
        assert J[-1, n["sacroiliac"], 1] - J[0, n["sacroiliac"], 1] > 1.5
        # legs cross in a side view: the ankles swap their order along Y
        dy = J[:, n["l_ankle"], 1] - J[:, n["r_ankle"], 1]
        assert (np.diff(np.sign(dy[np.abs(dy) > 0.05])) != 0).sum() >= 2
    if motion == "kick":
        hipdir = J[-1, n["l_hip"]] - J[-1, n["r_hip"]]     # right -> left hip
        assert abs(np.degrees(np.arctan2(hipdir[1], hipdir[0])) - (-90)) < 15   # turned ~90 deg
        assert J[:, n["r_ankle"], 2].max() > 0.7                               # the kick is high
    if motion == "arms":
        assert J[:, n["l_wrist"], 2].max() > J[0, n["skullbase"], 2]          # arms raised above the head


def test_generated_rig_sees_the_whole_capture_volume():
    rng = np.random.RandomState(0)
    J = rng.uniform([-0.6, -1.0, 0.05], [0.6, 1.0, 1.8], (10, len(TRC_JOINTS), 3))
    pts = T.capture_points(J)
    for n in (4, 6):
        cams = T.generate_rig(n, (800, 600), pts, (0, 0, 1.2), seed=5)
        assert [c.name for c in cams] == [f"cam{i + 1:02d}" for i in range(n)]
        az = sorted(np.degrees(np.arctan2(c.center[1], c.center[0])) % 360 for c in cams)
        gaps = np.diff(az + [az[0] + 360])
        assert gaps.min() > 360 / n - 15                     # spread around the ring
        for c in cams:
            assert 1.5 <= c.center[2] <= 2.5 and 4.2 < np.linalg.norm(c.center[:2]) < 5.0
            uv = c.project(pts)
            assert c.in_front(pts).all()
            assert (uv.min(0) > [0, 0]).all() and (uv.max(0) < [799, 599]).all()
            # the margin is tight: some point reaches past 80 % of the half-size
            assert (np.abs(uv - [399.5, 299.5]) / [400, 300]).max() > 0.8
    # a ring under a low ceiling (bench --high-rig): the same framing, 20-30 degrees down
    for c in T.generate_rig(4, (800, 600), pts, (0, 0, 1.2), seed=5, radius=3.6, heights=(2.8, 3.4)):
        assert 2.8 <= c.center[2] <= 3.4 and 3.2 < np.linalg.norm(c.center[:2]) < 4.0
        assert 18 < np.degrees(np.arctan2(c.center[2] - 1.2, np.linalg.norm(c.center[:2]))) < 32
        uv = c.project(pts)
        assert (uv.min(0) > [0, 0]).all() and (uv.max(0) < [799, 599]).all()


def test_rehearse_operator_uses_the_scene_cameras(tmp_path):
    import dataclasses

    from markerless_mocap.blender.cameras import sync_rig
    from markerless_mocap.operators.studio import CLASSES
    ours = not hasattr(bpy.types, "MOCAP_OT_rehearse")
    if ours:
        for cls in CLASSES:
            bpy.utils.register_class(cls)
    user = bpy.data.scenes.new("user scene")
    try:
        J = np.random.RandomState(1).uniform([-0.8, -0.8, 0.1], [0.8, 0.8, 1.6], (2, len(TRC_JOINTS), 3))
        cams = [dataclasses.replace(c, name=n) for c, n in
                zip(T.generate_rig(2, (96, 72), T.capture_points(J), (0, 0, 1.1), seed=2), ("left", "right"))]
        sync_rig(user, cams)
        n_objects, n_scenes = len(bpy.data.objects), len(bpy.data.scenes)
        with bpy.context.temp_override(scene=user, view_layer=user.view_layers[0]):
            res = bpy.ops.mocap.rehearse(directory=str(tmp_path), motion="walk", frames=3, samples=1, seed=3)
        assert res == {"FINISHED"}
        got = load_calibration(str(tmp_path / "calib.toml"))
        assert [c.name for c in got] == ["cam01", "cam02"]
        for a, b in zip(cams, got):
            assert b.size == (96, 72) and np.allclose(a.K, b.K) and np.allclose(a.R, b.R) and np.allclose(a.t, b.t)
        with open(tmp_path / "take.json") as f:
            meta = json.load(f)
        assert meta["camera_sources"] == ["left", "right"] and meta["motion"] == "walk"
        assert len(_frames(str(tmp_path / "videos" / "cam02.mp4"))[0]) == 3
        assert len(bpy.data.objects) == n_objects and len(bpy.data.scenes) == n_scenes   # cleaned up
    finally:
        bpy.data.scenes.remove(user)
        if ours:
            for cls in reversed(CLASSES):
                bpy.utils.unregister_class(cls)


def test_rehearse_modal_renders_as_blocking_and_a_cancel_removes_what_it_wrote(tmp_path):
    """The modal path (a step job: one step per timer tick, ticked by hand; its steps are
    bpy, on the main thread): input is held between steps, ESC after the first camera's
    render removes the studio scene and the files written so far; run to the end it writes
    the take the blocking operator writes (the same calibration, ground truth and frames)."""
    import dataclasses

    from test_jobs import ESC, TIMER, Event, FakeContext, assert_ended, modal_operator, tick_until_done
    from markerless_mocap.blender.cameras import sync_rig
    from markerless_mocap.operators.studio import CLASSES, MOCAP_OT_rehearse
    ours = not hasattr(bpy.types, "MOCAP_OT_rehearse")
    if ours:
        for cls in CLASSES:
            bpy.utils.register_class(cls)
    user = bpy.data.scenes.new("user scene")
    try:
        J = np.random.RandomState(1).uniform([-0.8, -0.8, 0.1], [0.8, 0.8, 1.6], (2, len(TRC_JOINTS), 3))
        cams = [dataclasses.replace(c, name=n) for c, n in
                zip(T.generate_rig(2, (96, 72), T.capture_points(J), (0, 0, 1.1), seed=2), ("left", "right"))]
        sync_rig(user, cams)
        n_objects, n_scenes = len(bpy.data.objects), len(bpy.data.scenes)
        props = dict(motion="walk", frames=3, samples=1, seed=3, fps=30.0, height=1.75, girth=1.0)
        # stopped after the first camera's render
        out = tmp_path / "cancelled"
        op, ctx = modal_operator(MOCAP_OT_rehearse, directory=str(out), **props), FakeContext(user)
        assert op.execute(ctx) == {'RUNNING_MODAL'}
        assert op.modal(ctx, Event('LEFTMOUSE', 'PRESS')) == {'RUNNING_MODAL'}      # held
        texts = []
        while not texts or texts[-1] != "rendering cam02":
            assert op.modal(ctx, TIMER) == {'RUNNING_MODAL'}
            texts.append(op._job.text)
        assert texts == ["building actor", "cameras and room", "rendering cam01", "rendering cam02"]
        assert (out / "videos" / "cam01.mp4").exists() and len(bpy.data.scenes) == n_scenes + 1
        assert op.modal(ctx, ESC) == {'RUNNING_MODAL'}
        assert tick_until_done(op, ctx) == {'CANCELLED'}
        assert_ended(ctx)
        assert not out.exists()                                   # calib, videos, folders: gone
        assert len(bpy.data.objects) == n_objects and len(bpy.data.scenes) == n_scenes
        # to the end, next to the blocking operator's take
        op, ctx = modal_operator(MOCAP_OT_rehearse, directory=str(tmp_path / "modal"), **props), FakeContext(user)
        assert op.execute(ctx) == {'RUNNING_MODAL'}
        assert tick_until_done(op, ctx) == {'FINISHED'}
        assert_ended(ctx)
        with bpy.context.temp_override(scene=user, view_layer=user.view_layers[0]):
            assert bpy.ops.mocap.rehearse(directory=str(tmp_path / "blocking"), **props) == {"FINISHED"}
        assert len(bpy.data.objects) == n_objects and len(bpy.data.scenes) == n_scenes
        a, b = tmp_path / "modal", tmp_path / "blocking"
        for f in ("calib.toml", "gt/joints.trc", "gt/angles.json", "gt/init_joints.json"):
            assert (a / f).read_bytes() == (b / f).read_bytes(), f
        for f in ("videos/cam01.mp4", "videos/cam02.mp4", "plates/cam01.mp4", "plates/cam02.mp4"):
            fa, fb = (np.array(_frames(str(d / f))[0], int) for d in (a, b))
            # the same renders; bpy 5.3's Cycles is not bit-reproducible from run to run (two
            # blocking runs of the same take differ on up to ~10% of a video's pixels, by up
            # to 12 levels, 0.15 on average), bpy 4.5's is
            assert fa.shape == fb.shape and len(fa) > 0, f
            assert np.abs(fa - fb).mean() < 1.0 and (fa != fb).mean() < 0.3, f
            if bpy.app.version < (5, 0, 0):
                assert np.array_equal(fa, fb), f
        ma, mb = (json.loads((d / "take.json").read_text()) for d in (a, b))
        for m in (ma, mb):
            m.pop("seconds"), m.pop("out_dir")
        assert ma == mb
    finally:
        bpy.data.scenes.remove(user)
        if ours:
            for cls in reversed(CLASSES):
                bpy.utils.unregister_class(cls)

def test_bad_input():
    with pytest.raises(MocapInputError):
        T.make_take("/nonexistent/x", motion="dance")
    with pytest.raises(MocapInputError):
        T.make_take("/nonexistent/x", frames=1)
    with pytest.raises(MocapInputError):
        A.ActorParams(height=5.0).validate()
