"""Keyframe cleanup of the tracked armature (blender.clean) and the joint-limit table (core.joint_limits)."""
import numpy as np
import pytest

from markerless_mocap.core import joint_limits as jl
from markerless_mocap.core import skeleton as sk

SKEL = sk.Skeleton.generic(1.75)


def _moved(dof, deg, seg, end=None):
    p = sk.Pose.rest()
    p.angles[sk.DOF[dof] - sk.N_ROOT] = np.radians(deg)
    k, k0 = sk.forward_kinematics(SKEL, p), sk.forward_kinematics(SKEL, sk.Pose.rest())
    i = sk.SEG[seg]
    if end is None:
        return k.o[i] - k0.o[i]
    return (k.R[i] @ end) - (k0.R[i] @ end)


def test_limit_signs_follow_the_anatomy():
    # + abduction moves the hand away from the body on both sides (x = actor's right)
    for s, sx in (("r", 1), ("l", -1)):
        lim = jl.LIMIT[f"{s}_shoulder_abduction"]
        (dof, c), = lim.terms
        assert np.sign(_moved(dof, 30 * c, f"{s}_hand")[0]) == sx
        lim = jl.LIMIT[f"{s}_hip_abduction"]
        (dof, c), = lim.terms
        assert np.sign(_moved(dof, 30 * c, f"{s}_foot")[0]) == sx
        # + flexion: forward (y); knee flexion: foot goes backwards
        assert _moved(f"{s}_upper_arm.x", 30, f"{s}_hand")[1] > 0.1
        assert _moved(f"{s}_thigh.x", 30, f"{s}_foot")[1] > 0.1
        (dof, c), = jl.LIMIT[f"{s}_knee_flexion"].terms
        assert _moved(dof, 30 * c, f"{s}_foot")[1] < -0.1
        # + lateral rotation turns the front of the arm outwards
        (dof, c), = jl.LIMIT[f"{s}_shoulder_rotation"].terms
        front = _moved(dof, 30 * c, f"{s}_upper_arm_twist", end=np.array([0, -1.0, 0]))
        assert np.sign(front[0]) == sx
        # + dorsiflexion lifts the toes
        toe = SKEL.end_offsets[sk.SEG[f"{s}_foot"]]
        assert _moved(f"{s}_foot.x", 20, f"{s}_foot", end=toe)[2] > 0.01
    # neck flexion bends the head forward, rotation + turns the face to the left
    terms = dict(jl.LIMIT["neck_flexion"].terms)
    assert _moved("neck.x", 30 * terms["neck.x"], "head")[1] > 0.02
    p = sk.Pose.rest()
    p.angles[sk.DOF["head.z"] - sk.N_ROOT] = np.radians(30)
    assert sk.forward_kinematics(SKEL, p).R[sk.SEG["head"]][0, 1] < -0.3   # face (y) towards -x


def test_limit_check_reports_frames():
    A = np.zeros((5, sk.N_ANGLES))
    A[2, sk.DOF["l_shin.x"] - sk.N_ROOT] = np.radians(20)      # knee hyperextension (flexes with -x)
    A[4, sk.DOF["r_forearm.x"] - sk.N_ROOT] = np.radians(170)  # beyond 159 deg elbow flexion
    v = jl.check(A)
    assert [(f, n) for f, n, *_ in v] == [(2, "l_knee_flexion"), (4, "r_elbow_flexion")]
    assert jl.check(A, margin_deg=25) == []
    assert "l_knee_flexion" in jl.summarise(v)


def test_leg_jacobian_matches_finite_differences():
    from markerless_mocap.blender.clean import LEG_DOFS  # noqa: F401  (bpy import)
    rng = np.random.default_rng(3)
    p = sk.Pose.rest()
    p.angles = rng.normal(0, 0.3, sk.N_ANGLES)
    seg = sk.SEG["l_foot"]
    e = SKEL.end_offsets[seg]

    def toe(q):
        k = sk.forward_kinematics(SKEL, q)
        return k.o[seg] + k.R[seg] @ e
    kin = sk.forward_kinematics(SKEL, p)
    J = kin.point_jacobian(toe(p)[None], [seg])[0]
    for i in LEG_DOFS["l"]:
        h = 1e-6
        a, b = p.copy(), p.copy()
        a.angles[i] += h
        b.angles[i] -= h
        fd = (toe(a) - toe(b)) / (2 * h)
        assert np.abs(fd - J[:, sk.N_ROOT + i]).max() < 1e-6


# ----------------------------------------------------------------------------------- bpy side
def _scene():
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.render.fps = 30
    return bpy.context.scene


def _armature(scene, poses, start=1):
    from markerless_mocap.blender import anim_export as ax
    from markerless_mocap.blender import armature as barm
    from markerless_mocap.core import body as bd
    obj = barm.build_armature(scene, SKEL, bd.make_body(SKEL, 17))
    ax.key_body(obj, SKEL, poses, np.arange(start, start + len(poses)))
    return obj


def _smooth_poses(F, rng, fps=30.0):
    t = np.arange(F) / fps
    amp = rng.uniform(0.05, 0.35, sk.N_ANGLES)
    fr = rng.uniform(0.3, 1.0, sk.N_ANGLES)
    ph = rng.uniform(0, 2 * np.pi, sk.N_ANGLES)
    base = np.zeros(sk.N_ANGLES)
    for n, v in (("l_forearm.x", 0.6), ("r_forearm.x", 0.6), ("l_shin.x", -0.4), ("r_shin.x", -0.4)):
        base[sk.DOF[n] - sk.N_ROOT] = v
    poses = []
    for f in range(F):
        p = sk.Pose.rest(root_t=(0.3 * t[f], 0.1 * np.sin(t[f]), 0.93), yaw=3.0 + 0.4 * t[f])  # yaw near pi
        p.angles = base + amp * np.sin(2 * np.pi * fr * t[f] + ph)
        poses.append(p)
    return poses


def _values(obj, action):
    from markerless_mocap.blender import anim_export as ax
    fr = ax.action_frames(action)
    return {k: ax.evaluate(fc, fr) for k, fc in ax.fcurve_table(action, obj).items()}


def test_clean_repairs_flips_filters_and_reduces_keys_non_destructively():
    from markerless_mocap.blender import anim_export as ax
    from markerless_mocap.blender import clean as bc
    scene = _scene()
    rng = np.random.default_rng(5)
    F = 60
    truth = _smooth_poses(F, rng)
    obj = _armature(scene, truth)
    clean_vals = _values(obj, obj.animation_data.action)
    # a noisy, flipped track: jitter 0.4 deg, half-turn flips on single channels, a root branch flip
    noisy = [p.copy() for p in truth]
    for p in noisy:
        p.angles = p.angles + rng.normal(0, np.radians(0.4), sk.N_ANGLES)
    flips = [(10, "r_forearm.x"), (25, "l_shin.x"), (26, "l_shin.x"), (40, "head.z"), (33, "l_upper_arm_twist.z")]
    for f, n in flips:
        noisy[f].angles[sk.DOF[n] - sk.N_ROOT] += np.pi
    bpy = pytest.importorskip("bpy")
    bpy.data.objects.remove(obj)
    obj = _armature(scene, noisy)
    raw = obj.animation_data.action
    root = 'pose.bones["HumanoidRoot"].rotation_euler'
    fcs = ax.fcurve_table(raw, obj)
    # root Euler on the other branch (same rotation) on frame 20: (x + pi, pi - y, z + pi) in R = Rx Rz Ry
    for i, fn in ((0, lambda v: v + np.pi), (2, lambda v: np.pi - v), (1, lambda v: v + np.pi)):
        kp = fcs[(root, i)].keyframe_points[20]
        kp.co[1] = fn(kp.co[1])
    fcs[(root, 0)].update()
    raw_before = _values(obj, raw)
    raw_name = raw.name
    keys_raw = sum(len(fc.keyframe_points) for fc in ax.action_fcurves(raw, obj))

    rep = bc.clean_action(obj, bc.CleanOptions(cutoff_trunk=5, cutoff_arms=5, cutoff_legs=5, cutoff_head=5,
                                               tolerance_deg=0.5, tolerance_mm=1.0))
    new = obj.animation_data.action
    assert new.name == rep.action and new.name != raw_name
    assert rep.flips_repaired >= len(flips)
    # raw action untouched, kept with a fake user
    assert raw_name in bpy.data.actions and bpy.data.actions[raw_name].use_fake_user
    after = _values(obj, bpy.data.actions[raw_name])
    assert all(np.array_equal(after[k], raw_before[k]) for k in raw_before)
    got = _values(obj, new)
    assert set(got) == set(clean_vals)
    # flip-free and within tolerance of the clean curve
    worst = 0.0
    for k, v in got.items():
        assert np.abs(np.diff(v)).max() < np.radians(10), k
        worst = max(worst, np.abs(v - clean_vals[k]).max() * (1000 if "location" in k[0] else np.degrees(1)))
    assert worst < 2.0, worst          # degrees (or mm for the root location)
    assert rep.keys_after < 0.6 * keys_raw, (rep.keys_after, keys_raw)
    assert rep.keys_after == sum(len(fc.keyframe_points) for fc in ax.action_fcurves(new, obj))
    assert new["mocap_clean_source"] == raw_name
    # the limit report sees the flipped elbow / knee frames of the raw track
    frames_bad = {(f, n) for f, n, *_ in rep.violations_raw}
    assert (11, "r_elbow_flexion") in frames_bad and (26, "l_knee_flexion") in frames_bad
    assert rep.violations == []


def test_key_reduction_keeps_the_curve_within_tolerance():
    from markerless_mocap.blender import clean as bc
    scene = _scene()
    rng = np.random.default_rng(8)
    obj = _armature(scene, _smooth_poses(45, rng))
    raw = obj.animation_data.action
    dense = _values(obj, raw)
    rep = bc.clean_action(obj, bc.CleanOptions(unwrap=True, repair_flips=False, cutoff_trunk=0, cutoff_arms=0,
                                               cutoff_legs=0, cutoff_head=0, tolerance_deg=1.0, tolerance_mm=2.0))
    got = _values(obj, obj.animation_data.action)
    for k, v in got.items():
        tol = 2e-3 if "location" in k[0] else np.radians(1.0)
        assert np.abs(v - dense[k]).max() <= tol * 1.001 + 1e-6, k
    assert rep.keys_after < rep.keys_before / 2


def test_foot_lock_removes_sliding():
    from markerless_mocap.blender import anim_export as ax
    from markerless_mocap.blender import clean as bc
    scene = _scene()
    F = 40
    poses = []
    for f in range(F):
        # the pelvis drifts 6 cm forward while the legs keep their angles: both planted feet slide
        p = sk.Pose.rest(root_t=(0, 0.0015 * f, 0.93))
        u = np.clip((f - 24) / 8, 0, 1)          # from frame 24 the right foot is lifted
        lift = np.sin(np.pi * u)
        p.angles[sk.DOF["r_thigh.x"] - sk.N_ROOT] = 0.6 * lift
        p.angles[sk.DOF["r_shin.x"] - sk.N_ROOT] = -1.0 * lift
        poses.append(p)
    obj = _armature(scene, poses)
    rep = bc.clean_action(obj, bc.CleanOptions(lock_feet=True, cutoff_trunk=0, cutoff_arms=0, cutoff_legs=0,
                                               cutoff_head=0, tolerance_deg=0.05, tolerance_mm=0.1))
    assert rep.contact_frames["l"] == 40 and 20 <= rep.contact_frames["r"] <= 36
    assert rep.slide_before_mm > 40
    assert rep.slide_after_mm < 3.0, rep.slide_after_mm
    # measured on the new action through Blender's own evaluation: the left ankle holds still
    _, new_poses, skel = ax.read_poses(obj)
    J = ax.joint_world_positions(skel, new_poses, ("l_ankle", "sacroiliac"))
    assert np.ptp(J[:, 0], axis=0).max() < 3e-3
    assert np.ptp(J[:, 1, 1]) > 0.05            # the body still moves
    scene.frame_set(20)
    head = np.array(obj.matrix_world @ obj.pose.bones["l_ankle"].head)
    assert np.linalg.norm(head - J[19, 0]) < 1e-4
