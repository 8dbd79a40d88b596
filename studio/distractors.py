"""People walking in the background of a take (bpy): capsule figures that are not the actor.

Each figure (torso, head, two arms, two legs: capsules and a sphere, clothed in seeded
colours) paces along a straight path of 1.8-3.2 m outside the capture area, at 0.8-1.0 m/s on
average: it speeds up and slows down along the path and turns round at its ends, legs and arms
swinging with the distance walked (a compass gait: straight legs, the pelvis lowered so the
feet stay on the floor).  Paths are planned like the room's clutter: never between a camera and
the capture volume (``room._occludes`` at every point of the path, so the actor is never hidden
from any camera), clear of the clutter and of each other, and inside the view of as many
cameras as possible (at least one, over the whole path).  They are built after the ground truth
is taken and move no bone of the actor.
"""
import numpy as np

import bpy

from ..core.errors import MocapInputError
from .actor import _SHIRT, _SKIN_TONES, _TROUSERS, _fabric_material, _plain_material
from .room import ROOM_HALF, _occludes

MAX_FIGURES = 6
PLATE_OFFSET_S = -4.0   # the plates' time from the take's start, seconds (figures in both)
_STEP = 0.25            # m between the path points checked


def _seen(cam, feet, height):
    """(P,) bool: ``cam`` sees the whole figure standing at each of ``feet`` (P, 2), feet to
    head, +-0.3 m around its axis."""
    offs = np.array([[dx, dy, z] for z in (0.0, height) for dx, dy in
                     ((0.3, 0.0), (-0.3, 0.0), (0.0, 0.3), (0.0, -0.3))])
    X = (np.c_[feet, np.zeros(len(feet))][:, None, :] + offs[None]).reshape(-1, 3)
    W, H = cam.size
    ok = cam.in_front(X)
    uv = cam.project(X)
    ok &= (uv[:, 0] > 1) & (uv[:, 1] > 1) & (uv[:, 0] < W - 2) & (uv[:, 1] < H - 2)
    return ok.reshape(len(feet), -1).all(1)


def plan_paths(n, cams, capture_radius, capture_center, clutter=(), seed=0, avoid=(), tries=600):
    """Plan ``n`` figures' paths.  cams: core Camera list; clutter: room items ({"at": (x, y)});
    avoid: points (2,) of paths planned before (kept 0.8 m away).  Returns a list of dicts
    (start, end, length, height, speed, phase, cameras: the fewest cameras that see the figure
    anywhere on its path)."""
    if not 0 <= int(n) <= MAX_FIGURES:
        raise MocapInputError(f"studio: distractors must be 0..{MAX_FIGURES}, got {n}")
    rng = np.random.RandomState(int(seed))
    cc = np.asarray(capture_center, float)
    centers = [np.asarray(c.center, float) for c in cams]
    things = [np.asarray(it["at"], float)[:2] for it in clutter]
    taken = [np.asarray(p, float)[:2] for p in avoid]
    lim = ROOM_HALF - 0.5
    out = []
    for k in range(int(n)):
        best, best_score = None, -1
        want = min(2, len(cams))
        for _ in range(tries):
            height = rng.uniform(1.6, 1.9)
            r = rng.uniform(capture_radius + 1.2, ROOM_HALF - 0.5)
            a = rng.uniform(0, 2 * np.pi)
            th = rng.uniform(0, np.pi)
            L = rng.uniform(1.8, 3.2)
            c = cc[:2] + r * np.array([np.cos(a), np.sin(a)])
            d = np.array([np.cos(th), np.sin(th)])
            pts = c + np.linspace(-L / 2, L / 2, int(np.ceil(L / _STEP)) + 1)[:, None] * d
            if np.abs(pts).max() > lim:
                continue
            if np.linalg.norm(pts - cc[:2], axis=1).min() < capture_radius + 1.0:
                continue
            if any(np.linalg.norm(pts - q, axis=1).min() < 0.8 for q in things + taken):
                continue
            # the fewest cameras that see it along its path; planned only if better than the best yet
            score = int(np.min(np.sum([_seen(cam, pts, height) for cam in cams], axis=0)))
            if score <= best_score:
                continue
            if any(_occludes(np.r_[p, z * height], 0.35, centers, capture_radius, cc)
                   for p in pts for z in (0.3, 0.65, 0.95)):
                continue
            best, best_score = (c, d, L, height, pts), score
            if score >= want:
                break
        if best is None or best_score < 1:
            raise MocapInputError(f"studio: found no path for distractor {k + 1} outside the capture area, "
                                  f"clear of the cameras' view of the actor and inside a camera's view")
        c, d, L, height, pts = best
        taken += list(pts)
        out.append({"start": c - L / 2 * d, "end": c + L / 2 * d, "length": float(L), "height": float(height),
                    "speed": float(rng.uniform(0.8, 1.0)), "phase": float(rng.uniform(0, 2 * np.pi)),
                    "cameras": int(best_score), "look_seed": int(rng.randint(1 << 30))})
    return out


def pose_at(path, times):
    """The figure's pose at ``times`` (s, (T,)): foot point (T, 2), yaw (T,) (rad, the figure
    faces its local +Y), pelvis drop (T,) (m) and leg swing angle (T,) (rad, left leg forward
    when positive).  ``path``: a plan_paths dict, or a take.json "distractors" record."""
    t = np.asarray(times, float)
    a = np.asarray(path.get("start", path.get("path_start")), float)
    b = np.asarray(path.get("end", path.get("path_end")), float)
    L, v, h = path["length"], path.get("speed", path.get("mean_speed")), path["height"]
    d = (b - a) / L

    def s_of(u):
        return 0.5 * L * (1 - np.cos(u))            # u: 0 -> pi walks a -> b, pi -> 2 pi walks back
    u = path["phase"] + np.pi * v * t / L
    pos = a + s_of(u)[:, None] * d
    # distance walked since u = 0: L per half-cycle plus the part of the current one
    k = np.floor(u / np.pi)
    frac = np.abs(s_of(u) - s_of(k * np.pi))
    walked = k * L + frac
    stride = 0.8 * h                                # one gait cycle (two steps)
    speed = np.abs(0.5 * L * np.sin(u) * np.pi * v / L)
    amp = np.radians(24.0) * np.clip(speed / 0.8, 0.0, 1.0)
    swing = amp * np.sin(2 * np.pi * walked / stride)
    # facing the way it walks, turning round where it stands still at the path's ends
    back = 0.5 - 0.5 * np.tanh(np.sin(u) / 0.2)
    yaw = np.arctan2(d[1], d[0]) - np.pi / 2 + np.pi * back
    drop = 0.52 * h * (1 - np.cos(swing))
    return pos, yaw, drop, swing


def _capsule(name, radius, z_top, z_bottom, mat, coll, squash=1.0):
    """A capsule along local Z from ``z_bottom`` to ``z_top`` (axis end points), radius
    ``radius`` (depth ``squash`` x radius)."""
    import bmesh
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=14, v_segments=8, radius=radius)
    for v in bm.verts:
        v.co.y *= squash
        v.co.z += z_top if v.co.z >= 0 else z_bottom
    me = bpy.data.meshes.new(name)
    bm.to_mesh(me)
    bm.free()
    me.materials.append(mat)
    me.polygons.foreach_set("use_smooth", [True] * len(me.polygons))
    ob = bpy.data.objects.new(name, me)
    coll.objects.link(ob)
    return ob


def build_figure(path, index, coll):
    """The figure of ``path`` (a plan_paths dict) in ``coll``: returns (root empty, parts, look)."""
    rng = np.random.RandomState(path["look_seed"])
    h = path["height"]
    s = h / 1.75
    shirt = np.clip(np.array(_SHIRT[rng.randint(len(_SHIRT))]) * rng.uniform(0.7, 1.1), 0, 1)
    trousers = np.clip(np.array(_TROUSERS[rng.randint(len(_TROUSERS))]) * rng.uniform(0.8, 1.2), 0, 1)
    skin = np.array(_SKIN_TONES[rng.randint(len(_SKIN_TONES))]) * rng.uniform(0.6, 1.05)
    m_shirt = _fabric_material(f"studio_walker{index}_shirt", shirt, rng, scale=float(rng.uniform(40, 90)))
    m_trousers = _fabric_material(f"studio_walker{index}_trousers", trousers, rng, scale=80.0)
    m_skin = _plain_material(f"studio_walker{index}_skin", tuple(np.clip(skin, 0, 1)), 0.55)
    root = bpy.data.objects.new(f"studio_walker{index}", None)
    coll.objects.link(root)
    hip, sh = 0.52 * h, 0.80 * h
    parts = {}

    def child(ob, at):
        ob.parent = root
        ob.location = at
        ob.rotation_mode = "XYZ"
        return ob
    parts["torso"] = child(_capsule(f"studio_walker{index}_torso", 0.16 * s, sh - hip - 0.1 * s, 0.08 * s,
                                    m_shirt, coll, squash=0.65), (0, 0, hip))
    parts["head"] = child(_capsule(f"studio_walker{index}_head", 0.095 * s, 0.015 * s, -0.015 * s, m_skin, coll,
                                   squash=1.1), (0, 0, 0.915 * h))
    for side, x in (("L", -1), ("R", 1)):
        leg_r = 0.065 * s
        parts["leg." + side] = child(_capsule(f"studio_walker{index}_leg.{side}", leg_r, 0.0, -(hip - leg_r),
                                              m_trousers, coll), (x * 0.09 * s, 0, hip))
        parts["arm." + side] = child(_capsule(f"studio_walker{index}_arm.{side}", 0.045 * s, 0.0, -0.36 * h,
                                              m_shirt, coll), (x * 0.205 * s, 0, sh - 0.02 * s))
    look = {"shirt": [round(float(v), 3) for v in shirt], "trousers": [round(float(v), 3) for v in trousers],
            "skin": [round(float(v), 3) for v in skin]}
    return root, parts, look


def animate(path, root, parts, times):
    """Key the figure at scene frames 0..len(times)-1 to its pose at ``times`` (s)."""
    for ob in [root] + list(parts.values()):
        ob.animation_data_clear()
    pos, yaw, drop, swing = pose_at(path, times)
    for f in range(len(times)):
        root.location = (pos[f, 0], pos[f, 1], -drop[f])
        root.rotation_euler = (0.0, 0.0, yaw[f])
        root.keyframe_insert("location", frame=f)
        root.keyframe_insert("rotation_euler", frame=f)
        for name, ang in (("leg.L", swing[f]), ("leg.R", -swing[f]),
                          ("arm.L", -0.7 * swing[f]), ("arm.R", 0.7 * swing[f])):
            parts[name].rotation_euler = (ang, 0.0, 0.0)
            parts[name].keyframe_insert("rotation_euler", frame=f)


def build_distractors(coll, cams, frames, fps, capture_radius, capture_center, clutter=(), seed=0,
                      n_take=0, n_both=0, plate_frames=5):
    """``n_take`` figures walking in the take only (absent from the plates: they came by after
    the plates were shot), then ``n_both`` walking in the take and in the plates (the plates
    shot ``PLATE_OFFSET_S`` before the take, so they are elsewhere on their paths).  Returns a list of
    figures, each a dict: "objects" (to hide or re-key), "root", "parts", "path", "in_plates",
    "record" (for take.json)."""
    plans = plan_paths(n_take, cams, capture_radius, capture_center, clutter, seed=seed + 53)
    plans2 = plan_paths(n_both, cams, capture_radius, capture_center, clutter, seed=seed + 59,
                        avoid=[p for q in plans for p in (q["start"], 0.5 * (q["start"] + q["end"]), q["end"])])
    out = []
    t_take = np.arange(int(frames)) / float(fps)
    for i, (path, both) in enumerate([(p, False) for p in plans] + [(p, True) for p in plans2]):
        root, parts, look = build_figure(path, i, coll)
        animate(path, root, parts, t_take)
        rec = {"kind": "walker", "in_plates": both, "path_start": [round(float(v), 3) for v in path["start"]],
               "path_end": [round(float(v), 3) for v in path["end"]], "height": round(path["height"], 3),
               "length": round(path["length"], 4), "mean_speed": round(path["speed"], 4),
               "phase": round(path["phase"], 4), "seen_by_cameras": path["cameras"], "look": look}
        if both:
            rec["plate_time_s"] = PLATE_OFFSET_S
        out.append({"root": root, "parts": parts, "path": path, "in_plates": both, "record": rec,
                    "objects": [root] + list(parts.values())})
    return out


def prepare_plates(figures, fps, plate_frames, offset_s=PLATE_OFFSET_S):
    """Before the plates are rendered: hide the take-only figures and re-key the others at
    the plates' times (``offset_s`` seconds from the take's start)."""
    t = offset_s + np.arange(int(plate_frames)) / float(fps)
    for fig in figures:
        if fig["in_plates"]:
            animate(fig["path"], fig["root"], fig["parts"], t)
        else:
            for ob in fig["objects"]:
                ob.hide_render = True
