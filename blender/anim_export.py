"""Read the tracked armature's keyed poses back, and export them (BVH, FBX, TRC) (bpy side).

Reading.  The armature's F-curves map one to one onto the chain's DOFs (see
``blender.armature``: bone Euler mode 'YZX', ``rotation_euler = (a, c, -b)`` for the chain
rotation ``Rx(a) Ry(b) Rz(c)``; the root bone's location is in its rest frame, relative to
its rest head).  :func:`read_poses` evaluates the action's F-curves (whatever their key
density or interpolation) at every frame and rebuilds ``core.skeleton.Pose`` objects;
:func:`skeleton_from_armature` rebuilds the chain geometry from the bones' rest matrices, so
nothing but the .blend is needed.  The armature object's own transform (rotation +
translation; scale must be 1) is folded into the root, so poses are in Blender's world.

Exports.  All writes are atomic (``core.fileio``).  Frame rate = the scene's
(``fps / fps_base``); range = the action's frame range unless given.
"""
import os

import bpy
import numpy as np

from ..core import skeleton as sk
from ..core.bvh import write_bvh
from ..core.errors import MocapInputError
from ..core.fileio import atomic_path
from ..core.joints import TRC_JOINTS
from ..core.pipeline import bvh_arrays
from ..core.trc import write_trc
from . import armature as barm
from .armature import CONFIDENCE_PROP, confidence_path, joint_bone, key_body, key_confidence  # noqa: F401
from .export import export_fbx
from .fcurves import (action_fcurves, action_frames, ensure_fcurves, evaluate, fcurve_table,  # noqa: F401
                      new_action, write_curve)

# The F-curve helpers (blender.fcurves) and the armature's keying (blender.armature) were
# defined here first: they are imported above so ``anim_export.key_body``,
# ``anim_export.write_curve`` ... keep working for every caller.


# ------------------------------------------------------------------------------------ the tracked armature
def scene_fps(scene):
    return scene.render.fps / scene.render.fps_base


def is_mocap_body(obj):
    return obj is not None and obj.type == "ARMATURE" and all(n in obj.data.bones for n in barm.BONE_NAMES)


def find_body(context_or_scene):
    """The tracked armature: ``scene.mocap.body_object``, else the active object if it is one,
    else the first object flagged ``mocap_body``.  None if there is none."""
    scene = getattr(context_or_scene, "scene", context_or_scene)
    m = getattr(scene, "mocap", None)
    if m is not None and is_mocap_body(getattr(m, "body_object", None)):
        return m.body_object
    act = getattr(context_or_scene, "active_object", None)
    if is_mocap_body(act):
        return act
    for o in scene.objects:
        if o.get("mocap_body") and is_mocap_body(o):
            return o
    return None


def require_body(obj, what="this"):
    if not is_mocap_body(obj):
        raise MocapInputError(f"{what}: object {getattr(obj, 'name', obj)!r} is not a tracked mocap armature "
                              f"(bones {', '.join(barm.BONE_NAMES[:3])}, ...)")
    ad = obj.animation_data
    if ad is None or ad.action is None:
        raise MocapInputError(f"{what}: armature {obj.name!r} has no action (track the take first)")
    return ad.action


# ------------------------------------------------------------------------------------ skeleton
def _object_rigid(obj):
    M = np.array(obj.matrix_world)
    R = M[:3, :3]
    s = np.linalg.norm(R, axis=0)
    if np.abs(s - 1).max() > 1e-5:
        raise MocapInputError(f"armature {obj.name!r} has scale {s.round(4).tolist()}: apply the scale "
                              f"(Ctrl+A > Scale) before exporting the H-Anim motion")
    return R, M[:3, 3]


def skeleton_from_armature(obj):
    """``core.skeleton.Skeleton`` of a mocap armature, from its bones' rest matrices.

    Chain rest frame of segment i: ``W_i = R_bone @ P_BONE.T`` (armature space); origins
    relative to the root bone's head.  ``lengths`` is empty apart from what the bones give.
    End sites sit at the tails of the distal bones (head, hands, feet).
    """
    bones = obj.data.bones
    W = np.zeros((sk.N_SEG, 3, 3))
    O = np.zeros((sk.N_SEG, 3))
    for i, n in enumerate(barm.BONE_NAMES):
        M = np.array(bones[n].matrix_local)
        W[i] = M[:3, :3] @ barm.P_BONE.T
        O[i] = M[:3, 3]
    h0 = O[0].copy()
    O = O - h0
    offsets = np.zeros((sk.N_SEG, 3))
    R0 = np.tile(np.eye(3), (sk.N_SEG, 1, 1))
    for i in range(sk.N_SEG):
        p = sk.PARENTS[i]
        if p < 0:
            R0[i] = W[i]
            continue
        offsets[i] = W[p].T @ (O[i] - O[p])
        R0[i] = W[p].T @ W[i]
    seg_len = np.array([bones[n].length for n in barm.BONE_NAMES])
    ends = {sk.SEG[s]: np.array([0.0, 0.0, seg_len[sk.SEG[s]]]) for s in sk.END_SITES}
    skel = sk.Skeleton({"rest_root_height": float(h0[2])}, offsets, R0, seg_len, O, W, ends)
    skel.rest_head = h0          # armature-space head of the root bone in the rest pose
    return skel


def poses_from_channels(skel, chan, F, world=None):
    """Poses from per-frame channel values.

    chan(bone, prop, index) -> (F,) values (``prop`` "rotation_euler" / "location"; a channel
    that is not keyed returns zeros); world: optional (R (3,3), t (3,)) rigid transform of the
    armature object folded into the root.  Returns a list of F Pose.
    """
    from ..core.cleanup import axis_rotation
    angles = np.zeros((F, sk.N_ANGLES))
    k = 0
    for i in range(1, sk.N_SEG):
        for ax in sk.SEGMENTS[i][2]:
            v = chan(barm.BONE_NAMES[i], "rotation_euler", barm.EUL_COL[ax])
            angles[:, k] = -v if ax == "y" else v
            k += 1
    root = barm.BONE_NAMES[0]
    eul = np.stack([chan(root, "rotation_euler", j) for j in range(3)], 1)
    loc = np.stack([chan(root, "location", j) for j in range(3)], 1)
    # Blender 'YZX': R = Rx(x) Rz(z) Ry(y)
    Rb = axis_rotation("X", eul[:, 0]) @ axis_rotation("Z", eul[:, 2]) @ axis_rotation("Y", eul[:, 1])
    P = barm.P_BONE
    Ro, to = world if world is not None else (np.eye(3), np.zeros(3))
    poses = []
    for f in range(F):
        R = P @ Rb[f] @ P.T                       # the root bone's rest rotation is P_BONE
        t = P @ loc[f] + skel.rest_head
        poses.append(sk.Pose(Ro @ R, Ro @ t + to, angles[f].copy()))
    return poses


def pose_channel_values(poses, skel):
    """Inverse of :func:`poses_from_channels` (armature space): ``{(bone, prop, index): (F,)}``
    for every keyed channel of a mocap armature (root Euler made continuous)."""
    from ..core.cleanup import matrix_to_euler
    P = barm.P_BONE
    F = len(poses)
    A = np.array([p.angles for p in poses]).reshape(F, sk.N_ANGLES)
    out = {}
    k = 0
    for i in range(1, sk.N_SEG):
        for ax in sk.SEGMENTS[i][2]:
            out[(barm.BONE_NAMES[i], "rotation_euler", barm.EUL_COL[ax])] = -A[:, k] if ax == "y" else A[:, k]
            k += 1
    root = barm.BONE_NAMES[0]
    Rb = np.array([P.T @ p.root_R @ P for p in poses])
    e = matrix_to_euler(Rb, "XZY")                  # R = Rx Rz Ry: Blender 'YZX' (x, y, z) = (e0, e2, e1)
    loc = np.array([P.T @ (p.root_t - skel.rest_head) for p in poses])
    for i, col in enumerate((0, 2, 1)):
        out[(root, "rotation_euler", i)] = e[:, col]
        out[(root, "location", i)] = loc[:, i]
    return out


def read_poses(obj, frames=None, action=None, world=True):
    """Poses keyed on a mocap armature.

    frames: scene frames (default: the action's frame range); world: fold the object's
    transform in (else armature space).  Returns (frames (F,) int, list of Pose, Skeleton).
    Channels a joint does not have are not read (zero by construction of the armature).
    """
    act = action or require_body(obj, "read poses")
    if frames is None:
        frames = action_frames(act)
    frames = np.asarray(frames)
    skel = skeleton_from_armature(obj)
    table = fcurve_table(act, obj)
    F = len(frames)

    def chan(bone, prop, idx):
        fc = table.get((f'pose.bones["{bone}"].{prop}', idx))
        return np.zeros(F) if fc is None else evaluate(fc, frames)

    poses = poses_from_channels(skel, chan, F, _object_rigid(obj) if world else None)
    return frames, poses, skel


def joint_world_positions(skel, poses, names=TRC_JOINTS):
    """(F, J, 3) world joint centres of ``poses``."""
    return np.array([sk.joint_positions(skel, sk.forward_kinematics(skel, p), names) for p in poses])


# ------------------------------------------------------------------------------------ exports
def export_bvh_hanim(obj, path, frames=None, scale=100.0, order="XYZ"):
    """H-Anim BVH of the armature's keyed poses (``core.pipeline.bvh_arrays``): rest = all
    angles zero, joint frames pure translations of the world frame, Z up (the calibration
    world).  scale 100 writes centimetres.  Returns the writer's summary (+ first_frame)."""
    frames, poses, skel = read_poses(obj, frames)
    if len(poses) == 0:
        raise MocapInputError(f"BVH {path}: no frame to export from {obj.name!r}")
    bs, root, local = bvh_arrays(skel, poses)
    out = write_bvh(os.path.abspath(path), bs, root, local, fps=scene_fps(bpy.context.scene),
                    order=order, scale=scale)
    out["first_frame"] = int(frames[0])
    return out


def export_bvh_armature(obj, path, frame_start=None, frame_end=None, global_scale=1.0):
    """The armature's own hierarchy through Blender's BVH exporter (``export_anim.bvh``)."""
    import addon_utils
    addon_utils.enable("io_anim_bvh", default_set=True)
    scene = bpy.context.scene
    act = obj.animation_data.action if obj.animation_data else None
    if frame_start is None:
        frame_start, frame_end = (action_frames(act)[[0, -1]] if act else (scene.frame_start, scene.frame_end))
    _select_only(obj)
    path = os.path.abspath(path)
    with atomic_path(path) as tmp:
        res = bpy.ops.export_anim.bvh(filepath=tmp, check_existing=False, frame_start=int(frame_start),
                                      frame_end=int(frame_end), global_scale=global_scale,
                                      rotate_mode="NATIVE", root_transform_only=False)
        if "FINISHED" not in res:
            raise RuntimeError(f"BVH export of {obj.name} to {path} failed")
    return {"path": path, "frames": int(frame_end) - int(frame_start) + 1, "first_frame": int(frame_start)}


def export_fbx_motion(obj, path, preset="unity"):
    """FBX for game engines (``blender.export.export_fbx``, axis / unit presets), the scene's
    frame range set to the action's range while writing (restored after)."""
    scene = bpy.context.scene
    act = obj.animation_data.action if obj.animation_data else None
    old = scene.frame_start, scene.frame_end
    try:
        if act is not None:
            fr = action_frames(act)
            scene.frame_start, scene.frame_end = int(fr[0]), int(fr[-1])
        return export_fbx(path, obj, preset)
    finally:
        scene.frame_start, scene.frame_end = old


def export_trc(obj, path, frames=None):
    """TRC (OpenSim / Pose2Sim) of the joint centres ``core.joints.TRC_JOINTS``, metres, world
    frame; the first TRC frame number is the first scene frame exported."""
    frames, poses, skel = read_poses(obj, frames)
    J = joint_world_positions(skel, poses)
    write_trc(os.path.abspath(path), TRC_JOINTS, J, fps=scene_fps(bpy.context.scene),
              first_frame=int(frames[0]))
    return {"path": os.path.abspath(path), "frames": len(frames), "first_frame": int(frames[0]),
            "joints": len(TRC_JOINTS)}


def _select_only(obj):
    vl = bpy.context.view_layer
    for o in vl.objects:
        o.select_set(False)
    obj.select_set(True)
    vl.objects.active = obj


def export_motion(obj, bvh=None, fbx=None, trc=None, preset="unity", bvh_hierarchy="hanim", bvh_scale=100.0):
    """Write any of the three formats; returns ``{format: summary}``."""
    out = {}
    if bvh:
        if bvh_hierarchy == "hanim":
            out["bvh"] = export_bvh_hanim(obj, bvh, scale=bvh_scale)
        elif bvh_hierarchy == "armature":
            out["bvh"] = export_bvh_armature(obj, bvh, global_scale=bvh_scale or 1.0)
        else:
            raise MocapInputError(f"BVH hierarchy must be 'hanim' or 'armature', got {bvh_hierarchy!r}")
    if fbx:
        out["fbx"] = {"path": export_fbx_motion(obj, fbx, preset)}
    if trc:
        out["trc"] = export_trc(obj, trc)
    return out


__all__ = ["action_fcurves", "fcurve_table", "action_frames", "evaluate", "scene_fps", "find_body",
           "skeleton_from_armature", "read_poses", "joint_world_positions", "export_bvh_hanim",
           "export_bvh_armature", "export_fbx_motion", "export_trc", "export_motion"]
