"""Retargeting the tracked motion onto Rigify-like and Mixamo-like rigs (blender.retarget, core.retarget_maps)."""
import numpy as np
import pytest

from markerless_mocap.core import retarget_maps as rm
from markerless_mocap.core import skeleton as sk

SKEL = sk.Skeleton.generic(1.75)


def test_name_normalisation_and_auto_map():
    assert rm.normalise_name("mixamorig:LeftForeArm")[:2] == ("forearm", "L")
    assert rm.normalise_name("DEF-upper_arm.R.001") == ("upperarm", "R", 1)
    assert rm.normalise_name("l_thigh")[:2] == ("thigh", "L")
    assert rm.normalise_name("Calf_R")[:2] == ("shin", "R")
    assert rm.normalise_name("RightUpLeg")[:2] == ("thigh", "R")
    assert rm.normalise_name("lowerarm_l")[:2] == ("forearm", "L")
    assert rm.normalise_name("Spine2") == ("spine", "", 2)
    names = ["Hips", "Spine", "Spine1", "Spine2", "Neck", "Head", "LeftShoulder", "LeftArm", "LeftForeArm",
             "LeftHand", "RightShoulder", "RightArm", "RightForeArm", "RightHand", "LeftUpLeg", "LeftLeg",
             "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot", "LeftHandIndex1"]
    m = rm.auto_map(names)
    assert m["HumanoidRoot"] == "Hips" and m["vt10"] == "Spine1" and m["l_shoulder_twist"] == "LeftArm"
    assert m["r_knee"] == "RightLeg" and m["l_sternoclavicular"] == "LeftShoulder"
    assert len(m) == 19
    # B-bone segments lose to their base bone; rigify names resolve through the explicit map
    m2 = rm.auto_map(["pelvis", "thigh.L", "thigh.L.001", "shin.L", "upper_arm.L", "upper_arm.L.001"])
    assert m2["l_hip_twist"] == "thigh.L" and m2["l_shoulder_twist"] == "upper_arm.L"
    assert rm.resolve_map(rm.RIGIFY, ["ORG-hand.L", "DEF-hand.L"])["l_wrist"] == "DEF-hand.L"


# ----------------------------------------------------------------------------------- bpy side
def _rig_points(scale, rng):
    """Joint positions (world, Z up) of a T-pose rig with ``scale`` x our proportions +- 3 %."""
    L = {k: v * scale * rng.uniform(0.97, 1.03) for k, v in SKEL.lengths.items()}
    s = sk.Skeleton.from_lengths(L)
    h0 = L["thigh"] + L["shin"] + L["ankle_height"]
    P = {n: s.rest_origins[i] + [0, 0, h0] for i, n in enumerate(sk.SEGMENT_NAMES)}
    ends = sk.end_positions(s, sk.forward_kinematics(s, sk.Pose(np.eye(3), np.array([0, 0, h0]),
                                                                 np.zeros(sk.N_ANGLES))))
    for side, sx in (("l", -1.0), ("r", 1.0)):       # T-pose: arms horizontal, sideways
        sh = P[f"{side}_upper_arm"]
        P[f"{side}_forearm"] = sh + [sx * L["upper_arm"], 0, 0]
        P[f"{side}_hand"] = P[f"{side}_forearm"] + [sx * L["forearm"], 0, 0]
        ends[f"{side}_hand_tip"] = P[f"{side}_hand"] + [sx * L["hand"], 0, 0]
    return P, ends


def _build_rig(scene, name, bones, to_local=lambda p: p, obj_matrix=None, rng=None, mode="QUATERNION"):
    import bpy
    from mathutils import Matrix
    arm = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, arm)
    scene.collection.objects.link(obj)
    if obj_matrix is not None:
        obj.matrix_world = Matrix(obj_matrix.tolist())
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    ebs = {}
    for bname, parent, head, tail in bones:
        eb = arm.edit_bones.new(bname)
        eb.head = to_local(np.asarray(head, float)).tolist()
        eb.tail = to_local(np.asarray(tail, float)).tolist()
        eb.roll = float(rng.uniform(-np.pi, np.pi))
        if parent:
            eb.parent = ebs[parent]
        ebs[bname] = eb
    bpy.ops.object.mode_set(mode="OBJECT")
    for pb in obj.pose.bones:
        pb.rotation_mode = mode
    return obj


def _bone_list(P, ends, names):
    """(name, parent, head, tail) in our joint layout; ``names`` maps our parts onto the rig's names."""
    up = np.array([0, 0, 1.0])
    mid = (P["thorax"] + P["neck"]) / 2
    out = [(names["hips"], None, P["pelvis"], P["abdomen"]),
           (names["spine"], names["hips"], P["abdomen"], P["thorax"]),
           (names["chest"], names["spine"], P["thorax"], mid),
           (names["chest2"], names["chest"], mid, P["neck"]),
           (names["neck"], names["chest2"], P["neck"], P["head"]),
           (names["head"], names["neck"], P["head"], ends["skull_tip"])]
    for s in "lr":
        S = names["side"][s]
        out += [(names["clavicle"].format(S=S), names["chest2"], P[f"{s}_clavicle"], P[f"{s}_upper_arm"]),
                (names["upperarm"].format(S=S), names["clavicle"].format(S=S), P[f"{s}_upper_arm"], P[f"{s}_forearm"]),
                (names["forearm"].format(S=S), names["upperarm"].format(S=S), P[f"{s}_forearm"], P[f"{s}_hand"]),
                (names["hand"].format(S=S), names["forearm"].format(S=S), P[f"{s}_hand"], ends[f"{s}_hand_tip"]),
                (names["thigh"].format(S=S), names["hips"], P[f"{s}_thigh"], P[f"{s}_shin"]),
                (names["shin"].format(S=S), names["thigh"].format(S=S), P[f"{s}_shin"], P[f"{s}_foot"]),
                (names["foot"].format(S=S), names["shin"].format(S=S), P[f"{s}_foot"], ends[f"{s}_toetip"]),
                (names["toe"].format(S=S), names["foot"].format(S=S), ends[f"{s}_toetip"],
                 ends[f"{s}_toetip"] + 0.05 * np.array([0, 1.0, 0]))]
    del up
    return out


RIGIFY_NAMES = dict(hips="DEF-spine", spine="DEF-spine.001", chest="DEF-spine.002", chest2="DEF-spine.003",
                    neck="DEF-spine.004", head="DEF-spine.006", clavicle="DEF-shoulder.{S}",
                    upperarm="DEF-upper_arm.{S}", forearm="DEF-forearm.{S}", hand="DEF-hand.{S}",
                    thigh="DEF-thigh.{S}", shin="DEF-shin.{S}", foot="DEF-foot.{S}", toe="DEF-toe.{S}",
                    side={"l": "L", "r": "R"})
MIXAMO_NAMES = dict(hips="mixamorig:Hips", spine="mixamorig:Spine", chest="mixamorig:Spine1",
                    chest2="mixamorig:Spine2", neck="mixamorig:Neck", head="mixamorig:Head",
                    clavicle="mixamorig:{S}Shoulder", upperarm="mixamorig:{S}Arm", forearm="mixamorig:{S}ForeArm",
                    hand="mixamorig:{S}Hand", thigh="mixamorig:{S}UpLeg", shin="mixamorig:{S}Leg",
                    foot="mixamorig:{S}Foot", toe="mixamorig:{S}ToeBase", side={"l": "Left", "r": "Right"})


def _motion(F, rng):
    t = np.arange(F) / 30.0
    amp = rng.uniform(0.1, 0.5, sk.N_ANGLES)
    fr = rng.uniform(0.3, 1.0, sk.N_ANGLES)
    ph = rng.uniform(0, 2 * np.pi, sk.N_ANGLES)
    base = np.zeros(sk.N_ANGLES)
    for n, v in (("l_forearm.x", 0.8), ("r_forearm.x", 0.8), ("l_shin.x", -0.5), ("r_shin.x", -0.5)):
        base[sk.DOF[n] - sk.N_ROOT] = v
    out = []
    for f in range(F):
        p = sk.Pose.rest(root_t=(0.4 * t[f], 0.2 * t[f], 0.93 + 0.03 * np.sin(4 * t[f])), yaw=0.5 * t[f])
        p.angles = base + amp * np.sin(2 * np.pi * fr * t[f] + ph)
        out.append(p)
    return out


def _heads(scene, obj, names, frames):
    out = np.zeros((len(frames), len(names), 3))
    for f, fr in enumerate(frames):
        scene.frame_set(int(fr))
        for j, n in enumerate(names):
            out[f, j] = np.array(obj.matrix_world @ obj.pose.bones[n].head)
    return out


@pytest.mark.parametrize("kind", ["rigify", "mixamo", "mixamo-auto", "mixamo-evaluated"])
def test_retarget_keeps_wrist_and_ankle_trajectories(kind):
    """Rigify-named (DEF- bones, no constraints) and Mixamo-named rigs of other proportions,
    rolls and rest poses; by explicit map, by name (auto), and through the evaluated solver
    (the one constraint-driven rigs need), which must agree with the plain one."""
    bpy = pytest.importorskip("bpy")
    from markerless_mocap.blender import anim_export as ax
    from markerless_mocap.blender import armature as barm
    from markerless_mocap.blender import retarget as rt
    from markerless_mocap.core import body as bd
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    rng = np.random.default_rng(21)
    F = 24
    src = barm.build_armature(scene, SKEL, bd.make_body(SKEL, 17))
    ax.key_body(src, SKEL, _motion(F, rng), np.arange(1, F + 1))
    scale = 1.1 if kind == "rigify" else 0.9
    P, ends = _rig_points(scale, rng)
    if kind == "rigify":
        tgt = _build_rig(scene, "RigifyLike", _bone_list(P, ends, RIGIFY_NAMES), rng=rng, mode="XYZ")
        names = RIGIFY_NAMES
    else:
        # Mixamo FBX as Blender imports it: Y-up centimetre bones under an object rotated +90 deg
        # about X and scaled 0.01
        M = np.diag([0.01, 0.01, 0.01, 1.0])
        M[:3, :3] = 0.01 * np.array([[1, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
        tgt = _build_rig(scene, "MixamoLike", _bone_list(P, ends, MIXAMO_NAMES), obj_matrix=M, rng=rng,
                         to_local=lambda p: 100.0 * np.array([p[0], p[2], -p[1]]))
        names = MIXAMO_NAMES
    solver = "evaluated" if kind.endswith("evaluated") else "auto"
    act, info = rt.retarget(scene, src, tgt, kind="auto" if kind.endswith("auto") else kind.split("-")[0],
                            solver=solver)
    assert tgt.animation_data.action == act and info["frames"] == F
    assert info["solver"] == ("evaluated" if solver == "evaluated" else "fast") and info["residual"] < 1e-4
    k = info["root_scale"]
    assert abs(k - scale) < 0.05 * scale
    pairs = [("l_wrist", names["hand"].format(S=names["side"]["l"])),
             ("r_wrist", names["hand"].format(S=names["side"]["r"])),
             ("l_ankle", names["foot"].format(S=names["side"]["l"])),
             ("r_ankle", names["foot"].format(S=names["side"]["r"])),
             ("HumanoidRoot", names["hips"])]
    frames = np.arange(1, F + 1)
    S = _heads(scene, src, [a for a, _ in pairs], frames)
    T = _heads(scene, tgt, [b for _, b in pairs], frames)
    err = np.linalg.norm(T - k * S, axis=2)
    print(f"retarget {kind}: worst wrist/ankle/root error {1000 * err.max():.1f} mm")
    assert err.max() < 0.03, (kind, err.max(axis=0))
    # the motion is real: wrists travel far more than the error
    assert np.ptp(S[:, 0], axis=0).max() > 0.3
    # the source action is untouched and still the source's
    assert src.animation_data.action.name.endswith("track")


def test_retarget_rejects_an_unrelated_rig():
    bpy = pytest.importorskip("bpy")
    from markerless_mocap.blender import anim_export as ax
    from markerless_mocap.blender import armature as barm
    from markerless_mocap.blender import retarget as rt
    from markerless_mocap.core import body as bd
    from markerless_mocap.core.errors import MocapInputError
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    src = barm.build_armature(scene, SKEL, bd.make_body(SKEL, 17))
    ax.key_body(src, SKEL, [sk.Pose.rest()] * 3, [1, 2, 3])
    rng = np.random.default_rng(0)
    tgt = _build_rig(scene, "Crane", [("Boom", None, (0, 0, 0), (0, 0, 1)), ("Jib", "Boom", (0, 0, 1), (1, 0, 1))],
                     rng=rng)
    with pytest.raises(MocapInputError, match="matched"):
        rt.retarget(scene, src, tgt, kind="auto")


# ------------------------------------------------------------------------- generated Rigify rig
def _rigify_rig():
    """Blender's bundled Rigify: the human metarig, generated.  Returns (metarig, rig).
    Call :func:`_rigify_off` afterwards: bpy as a module deadlocks at exit while classes stay
    registered, and generating registers the rig's own UI classes (``rig_ui.py``), which
    disabling Rigify leaves behind."""
    import addon_utils
    import bpy
    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    meta = bpy.context.active_object
    assert bpy.ops.pose.rigify_generate() == {'FINISHED'}
    rig = [o for o in bpy.context.scene.objects if o.type == "ARMATURE" and "torso" in o.data.bones][0]
    return meta, rig


def _rigify_off():
    import addon_utils
    import bpy
    ids = {str(a.get("rig_id")) for a in bpy.data.armatures if a.get("rig_id")}
    for n in dir(bpy.types):
        if any(n.endswith("_" + i) for i in ids):
            cls = getattr(bpy.types, n)
            if getattr(cls, "is_registered", False):
                bpy.utils.unregister_class(cls)
    addon_utils.disable("rigify", default_set=True)
    # bpy 4.5's exit deadlock (~GlobalState() waits on its own sound thread) also comes when the
    # bpy module outlives interpreter teardown: typing's caches, filled by Rigify's annotations,
    # keep classes of bpy-importing modules (and so bpy) alive.  Measured: generating a rig
    # after importing markerless_mocap.blender hangs at exit unless these caches are cleared.
    import typing
    for clear in getattr(typing, "_cleanups", ()):
        clear()


def _world_bone(obj, name):
    pb = obj.pose.bones[name]
    M = obj.matrix_world @ pb.matrix
    return (np.array(obj.matrix_world @ pb.head), np.array(obj.matrix_world @ pb.tail),
            np.array(M.to_3x3().normalized()))


#: (source bone, deform bone whose direction must follow it, ORG- bone that must move rigidly with it)
RIGIFY_PAIRS = [(f"{s}_{src}", f"DEF-{dst}.{S}", f"ORG-{dst}.{S}")
                for s, S in (("l", "L"), ("r", "R"))
                for src, dst in (("hip_twist", "thigh"), ("knee", "shin"), ("ankle", "foot"),
                                 ("shoulder_twist", "upper_arm"), ("elbow", "forearm"), ("wrist", "hand"))]
RIGIFY_PAIRS += [("HumanoidRoot", "DEF-spine", "ORG-spine"), ("vl5", "DEF-spine.001", "ORG-spine.001"),
                 ("vt10", "DEF-spine.002", "ORG-spine.002"), ("skullbase", "DEF-spine.006", "ORG-spine.006")]


def test_generated_rigify_rig_follows_on_playback():
    """Keys on a generated Rigify rig go to its FK / torso controls, the limbs are switched to
    FK, and on playback (``frame_set``) the DEF bones point where the source bones point, move
    rigidly with them (limb ORG bones: constant rotation relative to the source bone), and the
    pelvis follows the root motion scaled by the leg-length ratio.  (Rigify's spine DEF bones
    stretch between tweak bones, so their twist is the rig's own blend, not checked.)"""
    bpy = pytest.importorskip("bpy")

    from markerless_mocap.blender import anim_export as ax
    from markerless_mocap.blender import armature as barm
    from markerless_mocap.blender import retarget as rt
    from markerless_mocap.core import body as bd
    bpy.ops.wm.read_factory_settings(use_empty=True)
    try:
        scene = bpy.context.scene
        meta, rig = _rigify_rig()
        F = 12
        src = barm.build_armature(scene, SKEL, bd.make_body(SKEL, 17))
        ax.key_body(src, SKEL, _motion(F, np.random.default_rng(5)), np.arange(1, F + 1))
        rows = rt.bone_map(src, rig, "rigify")
        assert rt.bone_map(src, rig, "auto") == rows          # a generated rig is recognised as such
        assert ("HumanoidRoot", "torso", "ORG-spine") in rows and ("l_elbow", "forearm_fk.L", "ORG-forearm.L") in rows
        assert not [t for _, t, _ in rows if t.startswith(("DEF-", "ORG-", "MCH-"))]
        act, info = rt.retarget(scene, src, rig, kind="rigify")
        assert info["solver"] == "evaluated" and info["residual"] < 1e-4, info["residual"]
        assert rig.animation_data.action == act and not meta.animation_data
        assert sorted(b for b, _, _ in info["switches"]) == ["thigh_parent.L", "thigh_parent.R",
                                                             "upper_arm_parent.L", "upper_arm_parent.R"]
        table = ax.fcurve_table(act, rig)
        keyed = {p.split('"')[1] for p, _ in table}
        assert not [b for b in keyed if b.startswith(("DEF-", "ORG-", "MCH-"))]
        assert table[('pose.bones["upper_arm_parent.L"]["IK_FK"]', 0)].evaluate(1.0) == 1.0
        k = info["root_scale"]
        src_rest = np.array(src.matrix_world @ src.data.bones["HumanoidRoot"].head_local)
        pelvis_rest = np.array(rig.matrix_world @ rig.data.bones["DEF-spine"].head_local)
        dirs, rel, pelvis, heads = [], [], [], []
        for f in range(1, F + 1):
            scene.frame_set(f)
            d, r, h = [], [], []
            for s, def_bone, org in RIGIFY_PAIRS:
                sh, st, sR = _world_bone(src, s)
                dh, dt, _ = _world_bone(rig, def_bone)
                _, _, oR = _world_bone(rig, org)
                u, v = (st - sh) / np.linalg.norm(st - sh), (dt - dh) / np.linalg.norm(dt - dh)
                d.append(np.degrees(np.arccos(np.clip(u @ v, -1, 1))))
                r.append(sR.T @ oR)
                h.append(dh)
            dirs.append(d)
            rel.append(r)
            heads.append(h)
            want = pelvis_rest + k * (_world_bone(src, "HumanoidRoot")[0] - src_rest)
            pelvis.append(np.linalg.norm(_world_bone(rig, "DEF-spine")[0] - want))
        dirs, rel, heads = np.array(dirs), np.array(rel), np.array(heads)
        limbs = slice(0, 12)
        twist = np.degrees(np.arccos(np.clip((np.einsum("fjab,jab->fj", rel[:, limbs], rel[0, limbs]) - 1) / 2,
                                             -1, 1)))
        moved = np.linalg.norm(heads - heads[0], axis=2).max(0)
        print(f"rigify playback: worst DEF direction {dirs.max():.3f} deg, ORG twist drift {twist.max():.3f} deg, "
              f"pelvis {1000 * max(pelvis):.2f} mm; DEF heads moved {moved.min():.3f}-{moved.max():.3f} m")
        assert dirs.max() < 0.5, dict(zip([p[1] for p in RIGIFY_PAIRS], dirs.max(0).round(2)))
        assert twist.max() < 0.5, dict(zip([p[2] for p in RIGIFY_PAIRS[limbs]], twist.max(0).round(2)))
        assert max(pelvis) < 0.002
        # the rig really moves: every checked DEF bone travels, the hands and feet by decimetres
        assert moved.min() > 0.05 and moved.max() > 0.3, dict(zip([p[1] for p in RIGIFY_PAIRS], moved.round(3)))
    finally:
        _rigify_off()
