"""Read the body model back from an armature built by :mod:`blender.armature` (bpy side).

What is stored where (all survive save / load):

==========================  =================================================================
``obj["mocap_lengths"]``    the skeleton's proportions (``Skeleton.lengths``, metres)
``obj["mocap_model"]``      17 or 24 (primitives)
``obj["mocap_cone_names"]`` cone names in the body's order (``Body.names``)
``bone["mocap_cones"]``     ``{cone name: {"a", "b", "taper", "h", "offset"}}`` written by
                            ``armature.store_body`` (metres); editing these and running
                            ``mocap.update_cones`` rebuilds the meshes
``obj["mocap_init_*"]``     written by ``mocap.initialise``: frame, pose vector (44,), residual
``obj["mocap_init_joints"]`` the joints (JSON, metres) the pose was initialised from (a joints
                            file, joint markers, the detector), absent for a posed armature:
                            Track fits its first pose to them, as the command line does
``obj["mocap_keep_sizes"]`` the cones are this actor's (loaded model, asset): not re-sized
==========================  =================================================================

Pose read-back (:func:`read_pose`) is the exact inverse of ``armature.pose_channels``:
a chain angle about x / y / z is the bone's Euler 'YZX' channel 0 / -2 / 1; the root
orientation and location come from the root pose bone's ``matrix_basis``
(``root_R = P Rb P^T``, ``root_t = P loc + (0, 0, h0)``, ``P = armature.P_BONE``).
The armature object is assumed to sit at the world origin (identity transform), as
``build_armature`` leaves it; :func:`check_object_transform` says so otherwise.
"""
import bpy
import numpy as np

from ..core import body as bd
from ..core import skeleton as sk
from ..core.errors import MocapInputError
from . import armature

#: custom property of a body armature whose cones are this actor's (a loaded body model or an
#: asset): Track and Automatic Start use them as they are, without sizing them again
KEEP_SIZES = "mocap_keep_sizes"

AXIS_COL = {"x": 0, "y": 2, "z": 1}      #: chain axis -> bone Euler 'YZX' channel
AXIS_SIGN = {"x": 1.0, "y": -1.0, "z": 1.0}


def store_model(obj, skel, body, model):
    """Store what :func:`read_model` needs besides the cones (call right after
    ``armature.build_armature``)."""
    obj["mocap_lengths"] = {k: float(v) for k, v in skel.lengths.items()}
    obj["mocap_model"] = int(model)
    obj["mocap_cone_names"] = list(body.names)


INIT_JOINTS = "mocap_init_joints"


def store_init_joints(obj, joints):
    """Keep the joints (dict name -> (3,) m) the body was initialised from on ``obj``
    (:data:`INIT_JOINTS`, JSON at full precision); None removes them (a pose set by hand)."""
    import json
    if joints is None:
        if INIT_JOINTS in obj:
            del obj[INIT_JOINTS]
        return
    obj[INIT_JOINTS] = json.dumps({str(n): [float(x) for x in np.asarray(v, float)] for n, v in joints.items()})


def read_init_joints(obj):
    """The joints of :func:`store_init_joints` (dict name -> (3,) array), or None."""
    import json
    text = obj.get(INIT_JOINTS) if obj is not None else None
    if not text:
        return None
    return {n: np.asarray(v, float) for n, v in json.loads(str(text)).items()}


def is_body(obj):
    return obj is not None and obj.type == 'ARMATURE' and "mocap_lengths" in obj


def read_skeleton(obj):
    """:class:`core.skeleton.Skeleton` of a body armature."""
    if not is_body(obj):
        raise MocapInputError(f"object {getattr(obj, 'name', obj)!r} is not a mocap body armature "
                              "(build it with Build Body)")
    return sk.Skeleton.from_lengths({k: float(v) for k, v in obj["mocap_lengths"].items()})


def read_body(obj):
    """:class:`core.body.Body` from the cone sizes stored on the bones (edited values)."""
    names = [str(n) for n in obj.get("mocap_cone_names", [])]
    if not names:
        raise MocapInputError(f"armature {obj.name!r} has no cone list (mocap_cone_names)")
    found = {}
    for bi, bname in enumerate(armature.BONE_NAMES):
        bone = obj.data.bones.get(bname)
        if bone is None:
            raise MocapInputError(f"armature {obj.name!r} lacks the bone {bname!r}")
        cones = bone.get("mocap_cones")
        if cones is None:
            continue
        for nm in cones.keys():
            c = cones[nm]
            found[nm] = (bi, c)
    missing = [n for n in names if n not in found]
    if missing:
        raise MocapInputError(f"armature {obj.name!r}: no stored sizes for cone(s) {', '.join(missing)}")
    seg, off, a, b, k, h = [], [], [], [], [], []
    for nm in names:
        bi, c = found[nm]
        hh = float(c["h"])
        aa, bb, taper = float(c["a"]), float(c["b"]), float(c["taper"])
        if not (aa > 0 and bb > 0 and hh > 0 and taper > 0):
            raise MocapInputError(f"armature {obj.name!r}: cone {nm!r} needs a, b, h, taper > 0 "
                                  f"(got a={aa}, b={bb}, h={hh}, taper={taper})")
        seg.append(bi)
        off.append([float(v) for v in c["offset"]])
        a.append(aa)
        b.append(bb)
        h.append(hh)
        k.append((taper - 1.0) / hh)
    return bd.Body(tuple(names), np.array(seg, int), np.array(off, float), np.array(a),
                   np.array(b), np.array(k), np.array(h))


def read_model(obj):
    """``(Skeleton, Body, model)`` of a body armature."""
    return read_skeleton(obj), read_body(obj), int(obj.get("mocap_model", len(obj["mocap_cone_names"])))


def update_cone_meshes(obj):
    """Rebuild the cone meshes of ``obj`` from the sizes stored on its bones.  Returns the
    number of cones."""
    skel, body, _ = read_model(obj)
    for ch in list(obj.children):
        if "mocap_cone" in ch:
            me = ch.data
            bpy.data.objects.remove(ch)
            if me is not None and me.users == 0:
                bpy.data.meshes.remove(me)
    armature.build_cones(obj, skel, body)
    return len(body)


def check_object_transform(obj, tol=1e-6):
    """Raise MocapInputError unless the armature object has the identity transform."""
    M = np.array(obj.matrix_world, float)
    if np.abs(M - np.eye(4)).max() > tol:
        raise MocapInputError(f"armature {obj.name!r} has been moved / rotated / scaled as an object: "
                              "pose it in Pose Mode instead (or apply the transform)")


def channels_to_pose(skel, eul, loc):
    """Inverse of ``armature.pose_channels`` for one frame.

    ``eul`` dict bone name -> (3,) Euler 'YZX' values (radians), ``loc`` (3,) root location
    in the root bone's rest frame (metres).  Returns a :class:`core.skeleton.Pose`.
    """
    P = armature.P_BONE
    angles = np.zeros(sk.N_ANGLES)
    k = 0
    for i in range(1, sk.N_SEG):
        e = eul[armature.BONE_NAMES[i]]
        for ax in sk.SEGMENTS[i][2]:
            angles[k] = AXIS_SIGN[ax] * float(e[AXIS_COL[ax]])
            k += 1
    x, y, z = (float(v) for v in eul[armature.BONE_NAMES[0]])
    Rb = sk.rot_axis(0, x) @ sk.rot_axis(2, z) @ sk.rot_axis(1, y)      # 'YZX': X Z Y
    root_R = P @ Rb @ P.T
    root_t = P @ np.asarray(loc, float) + np.array([0, 0, armature.rest_root_height(skel)])
    return sk.Pose(root_R, root_t, angles)


def read_pose(obj, skel):
    """The armature's current pose (pose-bone channels as they are now, i.e. on the current
    frame once the animation is evaluated, or as the artist posed them) -> Pose.

    The root uses the root pose bone's ``matrix_basis`` (any rotation mode); other bones'
    Euler 'YZX' channels (a bone in another rotation mode is converted)."""
    check_object_transform(obj)
    eul = {}
    for n in armature.BONE_NAMES:
        pb = obj.pose.bones[n]
        if pb.rotation_mode == 'YZX':
            eul[n] = np.array(pb.rotation_euler, float)
        else:
            eul[n] = np.array(pb.matrix_basis.to_euler('YZX'), float)
    root = obj.pose.bones[armature.BONE_NAMES[0]]
    Mb = np.array(root.matrix_basis, float)
    pose = channels_to_pose(skel, eul, Mb[:3, 3])
    pose.root_R = armature.P_BONE @ Mb[:3, :3] @ armature.P_BONE.T
    # matrix_basis may carry a scale: keep the rotation only
    U, _, Vt = np.linalg.svd(pose.root_R)
    pose.root_R = U @ Vt
    return pose


def apply_pose(obj, skel, pose):
    """Set the pose-bone channels of ``obj`` to ``pose`` (no keyframes)."""
    eul, loc = armature.pose_channels(skel, [pose])
    for n in armature.BONE_NAMES:
        pb = obj.pose.bones[n]
        pb.rotation_mode = 'YZX'
        pb.rotation_euler = [float(v) for v in eul[n][0]]
        pb.rotation_quaternion = (1.0, 0.0, 0.0, 0.0)
        pb.location = (0.0, 0.0, 0.0)
        pb.scale = (1.0, 1.0, 1.0)
    obj.pose.bones[armature.BONE_NAMES[0]].location = [float(v) for v in loc[0]]


def key_current_pose(obj, frame):
    """Insert keys of every DOF channel of ``obj``'s current pose on ``frame`` (into its
    current action, created if needed; the action gets a fake user so it is never lost
    when another action is assigned).  Returns the action."""
    root = armature.BONE_NAMES[0]
    for i, n in enumerate(armature.BONE_NAMES):
        pb = obj.pose.bones[n]
        if n == root:
            for idx in range(3):
                pb.keyframe_insert("location", index=idx, frame=frame, group=n)
            chans = (0, 1, 2)
        else:
            chans = sorted({AXIS_COL[a] for a in sk.SEGMENTS[i][2]})
        for idx in chans:
            pb.keyframe_insert("rotation_euler", index=idx, frame=frame, group=n)
    act = obj.animation_data.action if obj.animation_data else None
    if act is not None:
        act.use_fake_user = True
    return act
