"""Retarget the tracked motion onto another armature through a bone map (bpy side).

World-space rotation transfer.  For every mapped pair (source bone s, target bone t), with
world (not armature) rotations, ``S(f)`` the source bone's pose, ``S0`` its rest, ``T0`` the
target's rest:

    C   = the shortest rotation taking the target's rest bone direction (its Y axis) onto the
          source's rest bone direction (in world);  it puts the target into the source's rest
          pose (T-pose / A-pose / hanging arms differences), keeping the target's roll;
    T(f) = S(f) S0^T  C  T0.

So bone rolls and rest poses of the two rigs never enter the result, only the source's world
motion.  Target bones left out of the map keep their rest pose relative to their parent.
Root motion: the target's mapped root bone (the one mapped from ``HumanoidRoot``) gets
``head(f) = head_rest + k (source_head(f) - source_head_rest)`` with ``k = scale *
target leg length / source leg length`` (hip-knee-ankle, measured on the rests); with
``root_motion=False`` it stays at its rest position (rotation still transferred).

The target pose is computed in numpy down the target's hierarchy (``pose = parent_pose @
rest_rel @ basis``; bones are assumed to inherit rotation and location, the default) and
baked into a **new** action on the target (bulk ``foreach_set``), in each bone's own rotation
mode (quaternion or any Euler order; sign / branch continuity kept).  The source is sampled
through Blender's evaluation (``frame_set``), so constraints and drivers on it are honoured.
"""
import numpy as np

from ..core import cleanup as cu
from ..core import retarget_maps as rm
from ..core.errors import MocapInputError
from . import anim_export as ax

MAP_CHOICES = ("auto", "rigify", "mixamo", "hanim")


def _unit_rot(M):
    R = np.asarray(M, float)[:3, :3]
    return R / np.linalg.norm(R, axis=0)


def _swing(a, b):
    """Shortest rotation (3, 3) taking unit vector a onto unit vector b."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -1 + 1e-9:                       # opposite: half turn about any perpendicular
        p = np.cross(a, [1.0, 0, 0])
        if np.linalg.norm(p) < 1e-6:
            p = np.cross(a, [0, 1.0, 0])
        p /= np.linalg.norm(p)
        return 2 * np.outer(p, p) - np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def bone_map(source, target, kind="auto"):
    """``{source bone: target bone}`` for ``kind`` in :data:`MAP_CHOICES` (names present in both)."""
    tb = [b.name for b in target.data.bones]
    if kind == "auto":
        depth = {}
        for b in target.data.bones:
            d, p = 0, b.parent
            while p is not None:
                d, p = d + 1, p.parent
            depth[b.name] = d
        m = rm.auto_map(tb, depth)
    elif kind in rm.MAPS:
        m = rm.resolve_map(rm.MAPS[kind], tb)
    else:
        raise MocapInputError(f"bone map must be one of {', '.join(MAP_CHOICES)}, got {kind!r}")
    m = {s: t for s, t in m.items() if s in source.data.bones}
    if "HumanoidRoot" not in m or len(m) < 6:
        raise MocapInputError(f"bone map {kind!r}: only {len(m)} bone(s) of {target.name!r} matched "
                              f"({', '.join(f'{s}->{t}' for s, t in m.items()) or 'none'}); "
                              f"the hips and the limbs are needed (try another map)")
    return m


def _leg_length(obj, names):
    """Sum of world distances between consecutive bone heads (rest)."""
    M = np.array(obj.matrix_world)
    pts = [M[:3, :3] @ np.array(obj.data.bones[n].head_local) + M[:3, 3] for n in names]
    return float(sum(np.linalg.norm(b - a) for a, b in zip(pts, pts[1:])))


def _sample_source(scene, source, names, frames):
    """World rotations (F, n, 3, 3) and heads (F, n, 3) of source pose bones per frame."""
    Mw = np.array(source.matrix_world)
    Rw = _unit_rot(Mw)
    F = len(frames)
    R = np.zeros((F, len(names), 3, 3))
    H = np.zeros((F, len(names), 3))
    keep = scene.frame_current
    try:
        for f, fr in enumerate(frames):
            scene.frame_set(int(fr))
            for j, n in enumerate(names):
                M = np.array(source.pose.bones[n].matrix)
                R[f, j] = Rw @ _unit_rot(M)
                H[f, j] = Mw[:3, :3] @ M[:3, 3] + Mw[:3, 3]
    finally:
        scene.frame_set(keep)
    return R, H


def _euler_from(R, mode):
    """Blender Euler of rotation matrices (F, 3, 3) in ``mode`` ('XYZ': R = Rz Ry Rx), continuous."""
    order = mode[::-1]                                   # core order: R = R_o0 R_o1 R_o2
    e = cu.matrix_to_euler(R, order, continuous=True)   # angles for axes order[0], order[1], order[2]
    out = np.zeros_like(e)
    for k, a in enumerate(order):
        out[:, "XYZ".index(a)] = e[:, k]
    return out


def _quat_from(R):
    from scipy.spatial.transform import Rotation
    q = Rotation.from_matrix(R).as_quat()                # x y z w
    return cu.continuous_quaternions(q[:, [3, 0, 1, 2]])


def retarget(scene, source, target, kind="auto", mapping=None, frames=None, scale=1.0, root_motion=True,
             action_name=None):
    """Bake the source armature's motion onto ``target`` in a new action.

    source: an armature with an action (normally the tracked body); target: an armature;
    kind / mapping: bone map (``mapping`` overrides ``kind``); frames: scene frames (default:
    the source action's range); scale: multiplies the leg-length ratio for root motion.
    Returns ``(action, info dict)``.
    """
    if target.type != "ARMATURE" or source.type != "ARMATURE":
        raise MocapInputError(f"retarget: {source.name!r} and {target.name!r} must both be armatures")
    sact = source.animation_data.action if source.animation_data else None
    if sact is None:
        raise MocapInputError(f"retarget: source {source.name!r} has no action")
    m = dict(mapping) if mapping else bone_map(source, target, kind)
    if frames is None:
        frames = ax.action_frames(sact)
    frames = np.asarray(frames)
    F = len(frames)
    src_names = list(m)
    Sw = _unit_rot(np.array(source.matrix_world))
    Tmw = np.array(target.matrix_world)
    Tw = _unit_rot(Tmw)
    tb = target.data.bones
    # rests (world rotations)
    S0 = np.array([Sw @ _unit_rot(source.data.bones[n].matrix_local) for n in src_names])
    T0 = np.array([Tw @ _unit_rot(tb[m[n]].matrix_local) for n in src_names])
    C = np.array([_swing(T0[j][:, 1], S0[j][:, 1]) for j in range(len(src_names))])
    Rs, Hs = _sample_source(scene, source, src_names, frames)
    target_world = {m[n]: Rs[:, j] @ np.swapaxes(S0[j], -1, -2)[None] @ (C[j] @ T0[j])[None]
                    for j, n in enumerate(src_names)}
    # root translation
    root_t = m["HumanoidRoot"]
    legs_s = [n for n in ("l_hip", "l_knee", "l_ankle") if n in source.data.bones]
    tgt_leg = [m.get(n) for n in ("l_hip_twist", "l_knee", "l_ankle")]
    k = scale
    if len(legs_s) == 3 and all(tgt_leg):
        ls, lt = _leg_length(source, legs_s), _leg_length(target, tgt_leg)
        if ls > 1e-6 and lt > 1e-6:
            k = scale * lt / ls
    j0 = src_names.index("HumanoidRoot")
    Ms = np.array(source.matrix_world)
    src_rest_head = Ms[:3, :3] @ np.array(source.data.bones["HumanoidRoot"].head_local) + Ms[:3, 3]
    tgt_rest_head = Tmw[:3, :3] @ np.array(tb[root_t].head_local) + Tmw[:3, 3]
    if root_motion:
        head_world = tgt_rest_head[None] + k * (Hs[:, j0] - src_rest_head[None])
    else:
        head_world = np.tile(tgt_rest_head, (F, 1))
    Tinv = np.linalg.inv(Tmw)
    head_arm = (Tinv[:3, :3] @ head_world.T).T + Tinv[:3, 3]
    # walk the target hierarchy (armature space)
    pose = {}
    basis = {}
    for b in _hierarchy(target):
        rest = np.array(b.matrix_local)
        if b.parent is None:
            par = np.tile(np.eye(4), (F, 1, 1))
            rel = rest
        else:
            par = pose[b.parent.name]
            rel = np.linalg.inv(np.array(b.parent.matrix_local)) @ rest
        nominal = par @ rel[None]                          # pose with an identity basis
        Bm = np.tile(np.eye(4), (F, 1, 1))
        if b.name in target_world:
            A = np.swapaxes(Tw, 0, 1)[None] @ target_world[b.name]     # desired armature-space rotation
            Bm[:, :3, :3] = np.swapaxes(nominal[:, :3, :3], -1, -2) @ A
            # keep the bone's rest scale out of the rotation (nominal rotation is orthonormal)
            if b.name == root_t:
                D = np.tile(np.eye(4), (F, 1, 1))
                D[:, :3, :3] = A
                D[:, :3, 3] = head_arm
                Bm = np.linalg.inv(nominal) @ D
            basis[b.name] = Bm
        pose[b.name] = nominal @ Bm
    act, bag = ax.new_action(target, action_name or f"{target.name} retarget")
    t = frames.astype(float)
    for name, Bm in basis.items():
        pb = target.pose.bones[name]
        R = Bm[:, :3, :3]
        R = R / np.linalg.norm(R, axis=1, keepdims=True)
        path = f'pose.bones["{name}"]'
        if pb.rotation_mode == "QUATERNION":
            q = _quat_from(R)
            for i in range(4):
                ax.write_curve(bag, path + ".rotation_quaternion", i, t, q[:, i], group=name)
        else:
            if pb.rotation_mode == "AXIS_ANGLE":
                pb.rotation_mode = "XYZ"
            e = _euler_from(R, pb.rotation_mode)
            for i in range(3):
                ax.write_curve(bag, path + ".rotation_euler", i, t, e[:, i], group=name)
        if name == root_t:
            for i in range(3):
                ax.write_curve(bag, path + ".location", i, t, Bm[:, i, 3], group=name)
    info = {"map": m, "frames": F, "root_scale": k, "action": act.name}
    act["mocap_retarget_source"] = source.name
    return act, info


def _hierarchy(obj):
    """Bones parents first."""
    out, stack = [], [b for b in obj.data.bones if b.parent is None]
    while stack:
        b = stack.pop(0)
        out.append(b)
        stack = list(b.children) + stack
    return out


def load_target(path, name=None):
    """Bring the target armature of ``path`` (.blend: appended; .fbx: Blender's importer) into
    the current scene; returns the armature object (``name`` or the one with most bones)."""
    import os

    import bpy
    if not os.path.isfile(path):
        raise MocapInputError(f"target rig {path}: no such file")
    ext = os.path.splitext(path)[1].lower()
    before = set(bpy.data.objects)
    if ext == ".blend":
        with bpy.data.libraries.load(path, link=False) as (src, dst):
            dst.objects = list(src.objects)
        new = [o for o in dst.objects if o is not None]
        for o in new:
            if o.name not in bpy.context.scene.collection.all_objects:
                bpy.context.scene.collection.objects.link(o)
    elif ext == ".fbx":
        res = bpy.ops.import_scene.fbx(filepath=path)
        if "FINISHED" not in res:
            raise MocapInputError(f"target rig {path}: the FBX importer failed")
        new = [o for o in bpy.data.objects if o not in before]
    else:
        raise MocapInputError(f"target rig {path}: expected a .blend or .fbx file")
    arms = [o for o in new if o.type == "ARMATURE" and not o.get("mocap_body")]
    if name:
        arms = [o for o in arms if o.name == name]
    if not arms:
        raise MocapInputError(f"target rig {path}: no armature{' named ' + repr(name) if name else ''} in it")
    return max(arms, key=lambda o: len(o.data.bones))
