"""The cone model as a Blender armature, and bulk keying of tracked poses (bpy side).

Bones follow the kinematic chain one to one (``core.skeleton.SEGMENTS``), named with
H-Anim joint names (``l_shoulder`` is the upper-arm bone, rotating at the shoulder);
the twist frames of the gimbal split are visible bones named ``<joint>_twist``.

Axes.  A chain frame has z along the segment; a Blender bone has Y along the bone.
Bone axes are (X_b, Y_b, Z_b) = (x, z, -y) of the chain frame, so a chain joint
rotation ``Rx(a) Ry(b) Rz(c)`` is the bone's Euler rotation in mode ``'YZX'`` with
``rotation_euler = (a, c, -b)``: every DOF is exactly one F-curve channel, and the
channels a joint does not have stay at zero.  The root uses the same mode plus a
location.

Cones: one mesh object per primitive, parented to its bone (``BONE`` parenting), with
the cone's sizes stored as custom properties on the bone (``mocap_a`` ...), so they
survive save / load and can be edited in the panel.

Keying writes whole F-curves at once (``keyframe_points.add`` + ``foreach_set``),
never one ``keyframe_insert`` per channel per frame (``blender.fcurves``).  Works with the
legacy ``action.fcurves`` (4.2, 4.3) and with layered actions / channel bags (4.4+, 5.x).
The tracked joints' confidence is keyed the same way (:func:`key_confidence`).
"""
import math

import bpy
import numpy as np
from mathutils import Matrix

from ..core import skeleton as sk
from ..core.joints import TRC_JOINTS
from .fcurves import ensure_fcurves, new_action, write_curve

ARMATURE_NAME = "Mocap Body"
#: chain frame -> bone axes (columns: bone X, Y, Z expressed in chain-frame coordinates)
P_BONE = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
#: chain rotation axis -> index of the bone's ``rotation_euler`` channel ((a, c, -b), mode 'YZX')
EUL_COL = {"x": 0, "y": 2, "z": 1}


def bone_name(i):
    name, _, _, joint = sk.SEGMENTS[i]
    if joint is None:                       # twist frame of the gimbal split
        return sk.SEGMENTS[sk.PARENTS[i]][3] + "_twist"
    return "HumanoidRoot" if i == 0 else joint


BONE_NAMES = tuple(bone_name(i) for i in range(sk.N_SEG))


def _mat4(R, t):
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = t
    return Matrix(M.tolist())


def rest_root_height(skel):
    return skel.lengths["thigh"] + skel.lengths["shin"] + skel.lengths["ankle_height"]


def build_armature(scene, skel, body, name=ARMATURE_NAME, replace=False, collection=None):
    """Create the armature (and cone meshes) for ``skel`` / ``body``; returns the object.

    An existing object called ``name`` is never overwritten unless ``replace``; a new
    unique name is used instead.
    """
    if name in bpy.data.objects and not replace:
        base, k = name, 1
        while f"{base}.{k:03d}" in bpy.data.objects:
            k += 1
        name = f"{base}.{k:03d}"
    elif name in bpy.data.objects and replace:
        remove_armature(bpy.data.objects[name])
    arm = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, arm)
    coll = collection or scene.collection
    coll.objects.link(obj)
    h0 = rest_root_height(skel)
    view_layer = bpy.context.view_layer
    prev_active = view_layer.objects.active
    view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    ebs = []
    for i in range(sk.N_SEG):
        eb = arm.edit_bones.new(BONE_NAMES[i])
        length = max(skel.seg_length[i], 0.04)
        W = skel.rest_W[i]
        o = skel.rest_origins[i] + np.array([0, 0, h0])
        Rb = W @ P_BONE
        eb.head = o.tolist()
        eb.tail = (o + Rb[:, 1] * length).tolist()
        eb.matrix = _mat4(Rb, o)
        eb.length = length
        if sk.PARENTS[i] >= 0:
            eb.parent = ebs[sk.PARENTS[i]]
        eb.use_connect = False
        ebs.append(eb)
    bpy.ops.object.mode_set(mode="OBJECT")
    view_layer.objects.active = prev_active
    for pb in obj.pose.bones:
        pb.rotation_mode = "YZX"
    obj["mocap_body"] = True
    store_body(obj, body)
    build_cones(obj, skel, body)
    return obj


def store_body(obj, body):
    """Cone sizes as custom properties on the bones (survive save / load)."""
    for c, nm in enumerate(body.names):
        b = obj.data.bones[BONE_NAMES[body.seg[c]]]
        props = dict(b.get("mocap_cones", {}))
        props[nm] = {"a": float(body.a[c]), "b": float(body.b[c]), "taper": float(body.taper[c]),
                     "h": float(body.h[c]), "offset": [float(v) for v in body.offset[c]]}
        b["mocap_cones"] = props


def cone_mesh(name, a, b, taper, h, n=24):
    me = bpy.data.meshes.new(name)
    th = np.linspace(0, 2 * math.pi, n, endpoint=False)
    bot = np.stack([a * np.cos(th), b * np.sin(th), np.zeros(n)], 1)
    top = np.stack([a * taper * np.cos(th), b * taper * np.sin(th), np.full(n, h)], 1)
    verts = np.concatenate([bot, top]).tolist()
    faces = [(k, (k + 1) % n, n + (k + 1) % n, n + k) for k in range(n)]
    faces += [tuple(range(n - 1, -1, -1)), tuple(range(n, 2 * n))]
    me.from_pydata(verts, [], faces)
    me.update()
    return me


def build_cones(obj, skel, body):
    """One mesh per cone, parented to its bone, placed in the bone's frame."""
    coll = obj.users_collection[0]
    for c, nm in enumerate(body.names):
        si = int(body.seg[c])
        me = cone_mesh(f"{obj.name}.{nm}", float(body.a[c]), float(body.b[c]),
                       float(body.taper[c]), float(body.h[c]))
        co = bpy.data.objects.new(f"{obj.name}.{nm}", me)
        coll.objects.link(co)
        co.parent = obj
        co.parent_type = "BONE"
        co.parent_bone = BONE_NAMES[si]
        # BONE parenting places the child at the bone's tail; express the cone frame
        # (chain frame of the segment, offset) in the bone's tail frame.
        length = obj.data.bones[BONE_NAMES[si]].length
        to_chain = np.eye(4)
        to_chain[:3, :3] = P_BONE.T
        to_chain[:3, 3] = P_BONE.T @ (np.asarray(body.offset[c]) - np.array([0, 0, length]))
        co.matrix_parent_inverse = Matrix.Identity(4)
        co.matrix_basis = Matrix(to_chain.tolist())
        co.display_type = "WIRE"
        co.hide_render = True
        co["mocap_cone"] = nm


def remove_armature(obj):
    for ch in list(obj.children):
        me = ch.data
        bpy.data.objects.remove(ch)
        if me is not None and me.users == 0:
            bpy.data.meshes.remove(me)
    arm = obj.data
    bpy.data.objects.remove(obj)
    if arm.users == 0:
        bpy.data.armatures.remove(arm)


def pose_channels(skel, poses):
    """Per-bone Euler channels for a list of Pose.

    Returns dict bone name -> (F, 3) Euler 'YZX' values, and the root location (F, 3)
    in the root bone's rest frame.  Root Euler angles are made continuous.
    """
    F = len(poses)
    eul = {n: np.zeros((F, 3)) for n in BONE_NAMES}
    loc = np.zeros((F, 3))
    h0 = rest_root_height(skel)
    prev = None
    for f, p in enumerate(poses):
        k = 0
        for i in range(1, sk.N_SEG):
            for ax in sk.SEGMENTS[i][2]:
                a = p.angles[k]
                col = {"x": 0, "y": 2, "z": 1}[ax]
                eul[BONE_NAMES[i]][f, col] = -a if ax == "y" else a
                k += 1
        Rb = P_BONE.T @ p.root_R @ P_BONE
        loc[f] = P_BONE.T @ (p.root_t - np.array([0, 0, h0]))
        e = _euler_yzx(Rb, prev)
        eul[BONE_NAMES[0]][f] = e
        prev = e
    return eul, loc


def _euler_yzx(M, prev=None):
    """Blender 'YZX' Euler (x, y, z) of M = Rx(x) Rz(z) Ry(y), closest to ``prev``."""
    # M = Rx Rz Ry:  M[1,0]... use the standard decomposition
    z = math.asin(max(-1.0, min(1.0, -M[0, 1])))
    x = math.atan2(M[2, 1], M[1, 1])
    y = math.atan2(M[0, 2], M[0, 0])
    cands = [np.array([x, y, z]), np.array([x + math.pi, y + math.pi, math.pi - z])]
    if prev is None:
        return cands[0]
    best = None
    for c in cands:
        c = c + 2 * math.pi * np.round((prev - c) / (2 * math.pi))
        if best is None or np.abs(c - prev).sum() < np.abs(best - prev).sum():
            best = c
    return best


def key_body(obj, skel, poses, scene_frames, action_name=None):
    """Key Pose objects on a mocap armature in a new action (the channels of
    :func:`pose_channels`, bulk ``foreach_set``).  Returns the action."""
    act, fcs = new_action(obj, action_name or f"{obj.name} track")
    sf = np.asarray(scene_frames, float)
    eul, loc = pose_channels(skel, poses)
    root = BONE_NAMES[0]
    for i in range(3):
        write_curve(fcs, f'pose.bones["{root}"].location', i, sf, loc[:, i], root)
    for k, n in enumerate(BONE_NAMES):
        cols = [0, 1, 2] if k == 0 else sorted(EUL_COL[a] for a in sk.SEGMENTS[k][2])
        for i in cols:
            write_curve(fcs, f'pose.bones["{n}"].rotation_euler', i, sf, eul[n][:, i], n)
    return act


#: custom property keyed on every pose bone a TRC joint drives: the joint's confidence
#: (``core.confidence``), one key per tracked frame, an F-curve in the Graph Editor
CONFIDENCE_PROP = "mocap_confidence"


def joint_bone(name):
    """The bone a ``TRC_JOINTS`` joint drives: the one rotating at it, named after it
    (see :func:`bone_name`: ``l_elbow`` is the forearm bone), ``HumanoidRoot`` for the
    sacroiliac."""
    return BONE_NAMES[sk.JOINT_SEGMENT[name]]


def confidence_path(name):
    """F-curve data path of joint ``name``'s confidence (:data:`CONFIDENCE_PROP`)."""
    return f'pose.bones["{joint_bone(name)}"]["{CONFIDENCE_PROP}"]'


def key_confidence(obj, action, scene_frames, conf, names=TRC_JOINTS):
    """Key the per-joint confidence ``conf`` (F, J), of joints ``names``, on scene frames
    ``scene_frames`` (F,) as the custom property :data:`CONFIDENCE_PROP` of each joint's
    bone (:func:`joint_bone`), in ``action`` (assigned to ``obj``); bulk writes like
    :func:`key_body`, the curves in the bone's group.  Frames without a value (NaN) get
    no key.  Returns the F-curves written."""
    sf = np.asarray(scene_frames, float)
    C = np.asarray(conf, float).reshape(len(sf), len(names))
    bag = ensure_fcurves(action, obj)
    out = []
    for j, n in enumerate(names):
        ok = np.isfinite(C[:, j])
        if not ok.any():
            continue
        bone = joint_bone(n)
        pb = obj.pose.bones[bone]
        pb[CONFIDENCE_PROP] = float(C[ok, j][0])
        pb.id_properties_ui(CONFIDENCE_PROP).update(
            min=0.0, max=1.0, soft_min=0.0, soft_max=1.0,
            description=f"how well the images supported the segments meeting at {n} (0-1)")
        out.append(write_curve(bag, confidence_path(n), 0, sf[ok], C[ok, j], bone))
    return out


def key_poses(obj, skel, frames, poses, residuals=None, action_name=None, scene_frames=None,
              confidence=None):
    """Key the armature on scene frames ``scene_frames`` (default: ``frames``) in a new action
    (the previous action is kept, never overwritten).

    ``residuals`` (F,) are keyed on the custom property ``mocap_residual`` of the object so
    they can be plotted in the Graph Editor; ``confidence`` (F, 15), the per-joint confidence
    of ``core.joints.TRC_JOINTS``, on the custom property ``mocap_confidence`` of the bone
    each joint drives (:func:`key_confidence`).  Bulk F-curve writes
    (``blender.fcurves``, legacy and layered actions).  Returns the action.
    """
    sf = np.asarray(scene_frames if scene_frames is not None else frames, dtype=float)
    act = key_body(obj, skel, poses, sf, action_name=action_name)
    if residuals is not None:
        obj["mocap_residual"] = float(residuals[0])
        write_curve(ensure_fcurves(act, obj), '["mocap_residual"]', 0, sf,
                    np.asarray(residuals, float), "Mocap")
    if confidence is not None and len(confidence):
        key_confidence(obj, act, sf, confidence)
    return act
