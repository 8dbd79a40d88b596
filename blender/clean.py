"""Keyframe cleanup of the tracked armature, non-destructive (bpy side; maths in core.cleanup).

:func:`clean_action` reads the armature's action at every frame of its range, and writes the
result to a **new** action (``"<action> clean"``, assigned to the armature); the raw action
is never modified and keeps a fake user, so switching back is one click in the Action editor.

Steps, in order (each optional):

1. Flip repair: isolated runs (1-3 frames) jumping by more than 90 degrees and back are
   replaced (``core.cleanup.repair_flips``: 2 pi / pi / sign candidates, else the line between
   the neighbours).  Done first: a spike left in place would fool step 2 into a lasting 2 pi offset.
2. Euler unwrapping: bones with three keyed rotation channels (root, head) take, per frame,
   the equivalent Euler triplet closest to the previous frame (``core.cleanup.unwrap_euler``,
   Blender 'YZX' = core order "XZY"), which removes lasting branch changes; channels of bones
   with fewer DOFs are unwrapped by 2 pi (threshold 1.5 pi: lasting wraps only).
3. Joint-limit report (``core.joint_limits``, NASA table): frames breaking a limit, in the
   raw track (where the tracker went wrong) and in the result, are listed in the report (counts
   and a summary on the new action as custom properties); nothing is clamped.
4. Zero-phase Butterworth low-pass per body part (trunk = root + abdomen + thorax,
   head = neck + head, arms = clavicles to hands, legs = hips to feet); cutoff in Hz,
   0 = that part is not filtered.
5. Foot lock: contacts detected on the ankle and toe-tip world trajectories
   (``foot_contacts``: lower than ``contact_height`` above that point's lowest height in the
   take, slower than ``contact_speed``); targets held by ``lock_feet``; the 7 leg DOFs re-fit to
   the targets by damped Gauss-Newton on the chain's point Jacobian (ankle and toe tip, with a
   small pull to the original angles).  Done in armature space, Z up, floor = lowest point.
6. Key reduction: per F-curve, the fewest keys (``reduce_keys``, linear interpolation, keys
   written LINEAR) so the curve stays within ``tolerance_deg`` (rotations) / ``tolerance_mm``
   (root location) of the cleaned per-frame values.
"""
from dataclasses import dataclass, field

import numpy as np

from ..core import cleanup as cu
from ..core import joint_limits as jl
from ..core import skeleton as sk
from ..core.errors import MocapInputError
from . import anim_export as ax
from . import armature as barm

PARTS = {
    "trunk": ("HumanoidRoot", "vl5", "vt10"),
    "head": ("vc7", "skullbase"),
    "arms": tuple(f"{s}_{j}" for s in "lr" for j in ("sternoclavicular", "shoulder", "shoulder_twist", "elbow", "wrist")),
    "legs": tuple(f"{s}_{j}" for s in "lr" for j in ("hip", "hip_twist", "knee", "ankle")),
}
PART_OF = {b: p for p, bs in PARTS.items() for b in bs}
LEG_DOFS = {s: [sk.DOF[f"{s}_{n}"] - sk.N_ROOT for n in ("thigh.x", "thigh.y", "thigh_twist.z", "shin.x",
                                                        "shin.z", "foot.x", "foot.z")] for s in "lr"}


@dataclass
class CleanOptions:
    """Settings of :func:`clean_action` (cutoffs in Hz, 0 = off; tolerances 0 = keep every frame)."""
    unwrap: bool = True
    repair_flips: bool = True
    cutoff_trunk: float = 6.0
    cutoff_head: float = 6.0
    cutoff_arms: float = 6.0
    cutoff_legs: float = 6.0
    filter_order: int = 4
    lock_feet: bool = False
    contact_height: float = 0.05        #: metres above the lowest height of the point in the take
    contact_speed: float = 0.4          #: m/s
    contact_min_frames: int = 3
    blend_frames: int = 4
    reduce_keys: bool = True
    tolerance_deg: float = 0.5
    tolerance_mm: float = 1.0
    limit_margin_deg: float = 0.0
    suffix: str = " clean"


@dataclass
class CleanReport:
    action: str = ""
    source_action: str = ""
    frames: int = 0
    flips_repaired: int = 0
    violations_raw: list = field(default_factory=list)   #: (scene frame, limit, deg, lo, hi) before cleaning
    violations: list = field(default_factory=list)       #: the same after cleaning
    limits_text: str = ""
    contact_frames: dict = field(default_factory=dict)
    slide_before_mm: float = 0.0
    slide_after_mm: float = 0.0
    keys_before: int = 0
    keys_after: int = 0

    def text(self):
        s = (f"{self.action!r} from {self.source_action!r}: {self.frames} frames, {self.flips_repaired} "
             f"flipped value(s) repaired, keys {self.keys_before} -> {self.keys_after}; {self.limits_text}")
        if self.contact_frames:
            s += ("; planted frames " + ", ".join(f"{k} {v}" for k, v in self.contact_frames.items())
                  + f", foot slide {self.slide_before_mm:.1f} -> {self.slide_after_mm:.1f} mm")
        return s


def _parse_path(path):
    if path.startswith('pose.bones["'):
        b, _, prop = path[len('pose.bones["'):].partition('"].')
        return b, prop
    return None, path


def _slide_mm(P, contacts):
    """Largest distance (mm) of a point from its position at the start of each planted run."""
    worst = 0.0
    for s, e in cu._runs(contacts):
        d = np.linalg.norm(P[s:e] - P[s], axis=1)
        worst = max(worst, float(d.max()))
    return 1000.0 * worst


def _foot_points(skel, poses, side):
    kins = [sk.forward_kinematics(skel, p) for p in poses]
    seg = sk.SEG[f"{side}_foot"]
    ankle = np.array([k.o[seg] for k in kins])
    toe = np.array([k.o[seg] + k.R[seg] @ skel.end_offsets[seg] for k in kins])
    return ankle, toe


def refit_leg(skel, pose, side, ankle_target, toe_target, toe_weight=0.5, prior=1e-3, iters=12):
    """Re-fit one leg's 7 DOFs so the ankle and toe tip reach their targets (metres, world).

    Damped Gauss-Newton: residual ``[ankle - target; w (toe - target); sqrt(prior) (q - q0)]``
    with the analytic point Jacobian (``Kinematics.point_jacobian``).  Returns a new Pose.
    """
    idx = LEG_DOFS[side]
    seg = sk.SEG[f"{side}_foot"]
    p = pose.copy()
    q0 = pose.angles[idx].copy()
    sp = np.sqrt(prior)
    for _ in range(iters):
        kin = sk.forward_kinematics(skel, p)
        a = kin.o[seg]
        t = a + kin.R[seg] @ skel.end_offsets[seg]
        Jp = kin.point_jacobian(np.stack([a, t]), [seg, seg])[:, :, [sk.N_ROOT + i for i in idx]]
        r = np.concatenate([a - ankle_target, toe_weight * (t - toe_target), sp * (p.angles[idx] - q0)])
        J = np.concatenate([Jp[0], toe_weight * Jp[1], sp * np.eye(len(idx))])
        step = np.linalg.solve(J.T @ J + 1e-9 * np.eye(len(idx)), -J.T @ r)
        p.angles[idx] += step
        if np.abs(step).max() < 1e-9:
            break
    return p


def lock_foot_poses(skel, poses, fps, opts):
    """Foot lock on a list of armature-space Pose; returns (new poses, contacts {side: (F,)},
    slide before mm, slide after mm)."""
    new = [p.copy() for p in poses]
    contacts, before, after = {}, 0.0, 0.0
    for side in "lr":
        ankle, toe = _foot_points(skel, poses, side)
        ca = cu.foot_contacts(ankle, fps, opts.contact_height, opts.contact_speed, opts.contact_min_frames,
                              floor=float(np.nanmin(ankle[:, 2])))
        ct = cu.foot_contacts(toe, fps, opts.contact_height, opts.contact_speed, opts.contact_min_frames,
                              floor=float(np.nanmin(toe[:, 2])))
        contacts[side] = ca | ct
        if not contacts[side].any():
            continue
        at = cu.lock_feet(ankle, ca, opts.blend_frames)
        tt = cu.lock_feet(toe, ct, opts.blend_frames)
        dt = tt - toe
        moved_toe = np.linalg.norm(dt, axis=1) > 1e-9
        toe_target = np.where(moved_toe[:, None], tt, toe + (at - ankle))
        todo = np.flatnonzero((np.linalg.norm(at - ankle, axis=1) > 1e-9) | moved_toe)
        for f in todo:
            q = new[f]
            q.angles = refit_leg(skel, q, side, at[f], toe_target[f]).angles
        before = max(before, _slide_mm(ankle, ca), _slide_mm(toe, ct))
        a2, t2 = _foot_points(skel, new, side)
        after = max(after, _slide_mm(a2, ca), _slide_mm(t2, ct))
    return new, contacts, before, after


def clean_action(obj, opts=None, fps=None):
    """Clean ``obj``'s current action into a new action; returns a :class:`CleanReport`.

    obj: a mocap armature (``blender.armature``) with an action.  fps: frames per second
    (default: the scene's).  Raises MocapInputError on a missing action or a cutoff not
    below fps / 2.
    """
    import bpy
    opts = opts or CleanOptions()
    act = ax.require_body(obj, "clean")
    fps = fps or ax.scene_fps(bpy.context.scene)
    for part in PARTS:
        c = getattr(opts, f"cutoff_{part}")
        if c and not 0 < c < fps / 2:
            raise MocapInputError(f"clean {obj.name!r}: {part} cutoff {c} Hz must be below half the frame "
                                  f"rate ({fps / 2:g} Hz)")
    frames = ax.action_frames(act)
    F = len(frames)
    if F < 2:
        raise MocapInputError(f"clean {obj.name!r}: action {act.name!r} has {F} frame(s)")
    curves = ax.action_fcurves(act, obj)
    rep = CleanReport(source_action=act.name, frames=F, keys_before=sum(len(fc.keyframe_points) for fc in curves))
    data = {}          # (bone, prop, index) -> (F,), pose channels
    other = []         # other curves, copied as they are: (data_path, index, group, values)
    for fc in curves:
        b, prop = _parse_path(fc.data_path)
        vals = ax.evaluate(fc, frames)
        if b is not None and prop in ("rotation_euler", "location"):
            data[(b, prop, fc.array_index)] = vals
        else:
            other.append((fc.data_path, fc.array_index, fc.group.name if fc.group else None, vals))

    skel = ax.skeleton_from_armature(obj)

    def chan(bone, prop, idx):
        return data.get((bone, prop, idx), np.zeros(F))

    # 0. joint limits of the raw track (where the tracker went wrong)
    viol = jl.check(ax.poses_from_channels(skel, chan, F), opts.limit_margin_deg)
    rep.violations_raw = [(int(frames[f]), n, v, lo, hi) for f, n, v, lo, hi in viol]

    # 1-2. flips and unwrapping, per bone
    bones = sorted({k[0] for k in data if k[1] == "rotation_euler"}, key=lambda n: barm.BONE_NAMES.index(n)
                   if n in barm.BONE_NAMES else 999)
    for b in bones:
        keys = [(b, "rotation_euler", i) for i in range(3) if (b, "rotation_euler", i) in data]
        X = np.stack([data[k] for k in keys], 1)
        if opts.repair_flips:
            X, fixed = cu.repair_flips(X, jump=np.pi / 2, max_run=3)
            rep.flips_repaired += int(fixed.sum())
        if opts.unwrap and len(keys) == 3:
            # Blender 'YZX': R = Rx(x) Rz(z) Ry(y) = core "XZY" with angles (x, z, y)
            X = cu.unwrap_euler(X[:, [0, 2, 1]], "XZY")[:, [0, 2, 1]]
        elif opts.unwrap:
            X = np.unwrap(X, axis=0, discont=1.5 * np.pi)
        for j, k in enumerate(keys):
            data[k] = X[:, j]

    # 4. low-pass per part
    for k in list(data):
        c = getattr(opts, f"cutoff_{PART_OF.get(k[0], 'trunk')}")
        if c:
            data[k] = cu.butterworth_zero_phase(data[k], fps, c, order=opts.filter_order)

    # 5. foot lock
    if opts.lock_feet:
        poses = ax.poses_from_channels(skel, chan, F)
        poses, contacts, rep.slide_before_mm, rep.slide_after_mm = lock_foot_poses(skel, poses, fps, opts)
        rep.contact_frames = {s: int(c.sum()) for s, c in contacts.items()}
        back = ax.pose_channel_values(poses, skel)
        for (b, prop, i), v in back.items():
            if PART_OF.get(b) == "legs" and (b, prop, i) in data:
                data[(b, prop, i)] = v

    # 3. joint limits of the result
    viol = jl.check(ax.poses_from_channels(skel, chan, F), opts.limit_margin_deg)
    rep.violations = [(int(frames[f]), n, v, lo, hi) for f, n, v, lo, hi in viol]
    rep.limits_text = (f"raw track: {jl.summarise(rep.violations_raw)}; "
                       f"cleaned: {jl.summarise(rep.violations)}")

    # 6. write the new action with reduced keys
    new_act, bag = ax.new_action(obj, act.name + opts.suffix)
    nkeys = 0
    t = frames.astype(float)
    for (b, prop, i), v in sorted(data.items(), key=lambda kv: (barm.BONE_NAMES.index(kv[0][0])
                                                                if kv[0][0] in barm.BONE_NAMES else 999, kv[0][1:])):
        tol = np.radians(opts.tolerance_deg) if prop != "location" else opts.tolerance_mm / 1000.0
        keep = cu.reduce_keys(t, v, tol) if (opts.reduce_keys and tol > 0) else np.arange(F)
        ax.write_curve(bag, f'pose.bones["{b}"].{prop}', i, t[keep], v[keep], group=b)
        nkeys += len(keep)
    for path, i, grp, v in other:
        ax.write_curve(bag, path, i, t, v, group=grp)
        nkeys += F
    rep.keys_after = nkeys
    rep.action = new_act.name
    new_act["mocap_clean_source"] = act.name
    new_act["mocap_flips_repaired"] = rep.flips_repaired
    new_act["mocap_limit_violations_raw"] = len(rep.violations_raw)
    new_act["mocap_limit_violations"] = len(rep.violations)
    new_act["mocap_limit_report"] = rep.limits_text
    act.use_fake_user = True
    return rep
