"""Make a take: actor + motion + room + cameras -> videos, plates, calibration and ground truth.

Folder layout written by :func:`make_take` (the contract the rest of the project relies on)::

    DIR/calib.toml             Pose2Sim TOML of the cameras, named cam01.. in order, zero distortion
    DIR/videos/camNN.mp4       one H.264 mp4 per camera, same frame count + fps (video frame i = motion frame i)
    DIR/plates/camNN.mp4       empty-room plate per camera (5 frames, same cameras + lighting, no actor)
    DIR/gt/joints.trc          world joint centres per frame, metres, TRC_JOINTS, frame numbers 1..N
    DIR/gt/angles.json         {"bones": {bone: [[x, y, z] per frame]}, ...}: pose-bone local rotations
                               (Euler XYZ, degrees, relative to the rest pose), "root": {"bone": "hips",
                               "location": pose-bone local location per frame (m), "head_world": world
                               position of the root bone's head per frame (m)}, "parents": bone -> parent
    DIR/gt/init_joints.json    {"frame": 0, "units": "m", "joints": {name: [x, y, z]}} at frame 0
    DIR/take.json              metadata (motion, frames, fps, resolution, cameras, seed, actor, render, timing,
                               "conditions": the scene switches below, "distractors": the figures' paths)

Scene switches of :func:`make_take` (conditions of ordinary rooms; the defaults are the clean studio):
``lighting`` (room.LIGHTINGS: "studio", "dim", "hard"), ``clothes`` (actor.CLOTHES: "black",
"dark_grey", "white", "floor", "wall", "bare"), ``skin`` (1..6, actor.SKIN_TYPES),
``distractors`` (people walking in the background of the take, not in the plates) and
``plate_distractors`` (people walking in the background of both).  :func:`condition_keywords`
turns a condition name such as "dim+black" into these keywords.

Everything is built in a dedicated scene (the user's scenes are left alone) and removed afterwards.
:func:`take_steps` is :func:`make_take` one step at a time (a generator: Blender's Rehearse runs
one step per timer tick, so it shows progress and can be stopped between renders).
"""
import contextlib
import json
import os
import time

import numpy as np

import bpy

from ..core.camera import Camera, look_at_rotation
from ..core.errors import MocapInputError
from ..core.fileio import atomic_write_text
from ..core.joints import TRC_JOINTS
from ..core.trc import write_trc
from .actor import BONE_PARENTS, CLOTHES, ActorParams, build_actor, joint_positions, wear
from .motions import MOTIONS, keyframe_motion
from .render import configure, render_video
from .room import LIGHTINGS, build_room

PLATE_FRAMES = 5
RIG_COLLECTION = "Mocap Rig"


@contextlib.contextmanager
def scene_context(scene):
    """Make ``scene`` (and its first view layer) the context scene through a context override.

    The window's scene is never switched: doing so inside an operator call headless crashes
    Blender later on, and the override is all the operators used here need."""
    with bpy.context.temp_override(scene=scene, view_layer=scene.view_layers[0]):
        yield


def capture_points(joints, pad=0.22):
    """Points the cameras must see: every joint of every frame padded by ``pad`` metres in the
    six axis directions, the head top and the floor under the feet.  joints: (F, J, 3) -> (M, 3)."""
    P = np.asarray(joints, float).reshape(-1, 3)
    offs = np.vstack([np.eye(3) * pad, -np.eye(3) * pad, [[0, 0, 0]]])
    Q = (P[:, None, :] + offs[None]).reshape(-1, 3)
    Q[:, 2] = np.maximum(Q[:, 2], 0.0)
    sk = np.asarray(joints)[:, TRC_JOINTS.index("skullbase")]
    return np.vstack([Q, sk + [0, 0, 0.3]])


def generate_rig(n_cameras, resolution, points, target, seed=0, radius=4.6, heights=(1.5, 2.5), margin=0.88):
    """``n_cameras`` cameras on a ring of ``radius`` m around ``target`` (3,), at seeded heights in
    ``heights`` m, looking at ``target`` (the actor's chest), with seeded jitter; the focal length of
    each is the largest that keeps every point of ``points`` (M, 3) inside ``margin`` of the image
    half-size.  Zero distortion, centred principal point, square pixels.  Returns list[Camera]."""
    if not 1 <= int(n_cameras) <= 12:
        raise MocapInputError(f"studio: number of cameras must be 1..12, got {n_cameras}")
    W, H = int(resolution[0]), int(resolution[1])
    rng = np.random.RandomState(int(seed) + 31)
    target = np.asarray(target, float)
    a0 = rng.uniform(0, 2 * np.pi / n_cameras)
    cams = []
    for i in range(int(n_cameras)):
        a = a0 + 2 * np.pi * i / n_cameras + rng.uniform(-0.1, 0.1)
        r = radius + rng.uniform(-0.3, 0.3)
        eye = np.array([target[0] + r * np.cos(a), target[1] + r * np.sin(a), rng.uniform(*heights)])
        look = target + rng.uniform(-0.05, 0.05, 3)
        R = look_at_rotation(eye, look)
        Xc = (np.asarray(points) - eye) @ R.T
        x, y = np.abs(Xc[:, 0] / Xc[:, 2]).max(), np.abs(Xc[:, 1] / Xc[:, 2]).max()
        f = margin * min((W / 2) / x, (H / 2) / y)
        cams.append(Camera.look_at(f"cam{i + 1:02d}", eye, look, (W, H), f))
    return cams


def _resolve_rig(rig, resolution):
    """rig: None, a calibration path, a list of Camera, or a bpy Scene (its rig cameras)."""
    from ..core.calib_io import load_calibration
    if rig is None:
        return None
    if isinstance(rig, (str, os.PathLike)):
        cams = load_calibration(os.fspath(rig), image_size=tuple(resolution))
    elif isinstance(rig, bpy.types.Scene):
        from ..blender.cameras import read_rig
        cams = read_rig(rig)
    else:
        cams = list(rig)
    if not cams:
        raise MocapInputError(f"studio: the rig {rig!r} has no camera")
    out = []
    for i, c in enumerate(cams):
        size = c.size if c.size is not None else tuple(resolution)
        out.append((c.name, Camera(name=f"cam{i + 1:02d}", K=c.K.copy(), dist=np.zeros(5), R=c.R.copy(),
                                   t=c.t.copy(), size=tuple(int(v) for v in size))))
    return out


def _remove_scene(scene):
    colls = list(scene.collection.children_recursive)
    objs = set(scene.collection.all_objects)
    datas = []
    for ob in objs:
        if ob.data is not None:
            datas.append(ob.data)
        bpy.data.objects.remove(ob, do_unlink=True)
    kinds = ((bpy.types.Mesh, bpy.data.meshes), (bpy.types.Armature, bpy.data.armatures),
             (bpy.types.Camera, bpy.data.cameras), (bpy.types.Light, bpy.data.lights))
    for d in datas:
        for typ, coll in kinds:
            if isinstance(d, typ):
                if d.users == 0:
                    coll.remove(d)
                break
    for c in colls:
        bpy.data.collections.remove(c)
    world = scene.world
    bpy.data.scenes.remove(scene)
    if world is not None and world.users == 0:
        bpy.data.worlds.remove(world)
    for m in list(bpy.data.materials):
        if m.users == 0 and m.name.startswith("studio_"):
            bpy.data.materials.remove(m)
    for a in list(bpy.data.actions):
        if a.users == 0 and a.name.startswith("studio_"):
            bpy.data.actions.remove(a)


def condition_keywords(name):
    """make_take keywords of a scene condition name: "studio" (none), a lighting ("dim",
    "hard"), clothes ("black", "dark_grey", "white", "floor", "wall", "bare"), "skinN"
    (N = 1..6), "distractorsN" / "plate-distractorsN" (N people; no N: 2), "blurN" (motion
    blur of a 1/N s shutter; no N: 1/60 s), or several joined by "+", e.g. "dim+black+skin6"."""
    kw = {}
    for part in str(name).strip().lower().split("+"):
        part = part.strip().replace("-", "_")
        if part == "studio":
            continue
        key, value = None, None
        if part in LIGHTINGS:
            key, value = "lighting", part
        elif part in CLOTHES:
            key, value = "clothes", part
        elif part.startswith("skin") and part[4:]:
            key, value = "skin", part[4:]
            try:
                value = float(value)
                value = int(value) if value.is_integer() else value
            except ValueError:
                key = None
        elif part.startswith("blur") and (part[4:] == "" or part[4:].isdigit()) and part[4:] != "0":
            key, value = "shutter", 1.0 / int(part[4:] or 60)
        else:
            for k in ("plate_distractors", "distractors"):
                if part.startswith(k):
                    rest = part[len(k):]
                    if rest == "" or rest.isdigit():
                        key, value = k, int(rest) if rest else 2
                    break
        if key is None:
            raise MocapInputError(f"studio: unknown scene condition {part!r} in {name!r}: use studio, "
                                  f"{', '.join(LIGHTINGS[1:])}, {', '.join(CLOTHES)}, skin1..skin6, "
                                  f"distractorsN, plate-distractorsN, blurN, joined by '+'")
        if key in kw:
            raise MocapInputError(f"studio: scene condition {name!r} sets {key} twice")
        kw[key] = value
    return kw


def condition_name(keywords):
    """The canonical name of make_take scene keywords (:func:`condition_keywords`' inverse):
    "" for the studio's defaults, else e.g. "dim+black+skin6+distractors2"."""
    kw = dict(keywords)
    parts = []
    if kw.get("lighting", "studio") != "studio":
        parts.append(kw["lighting"])
    if kw.get("clothes"):
        parts.append(kw["clothes"])
    if kw.get("skin") is not None:
        parts.append(f"skin{kw['skin']:g}")
    for k, label in (("distractors", "distractors"), ("plate_distractors", "plate-distractors")):
        if kw.get(k):
            parts.append(f"{label}{int(kw[k])}")
    if kw.get("shutter"):
        n = 1.0 / float(kw["shutter"])
        parts.append("blur" if abs(n - 60) < 1e-6 else f"blur{n:.0f}")
    return "+".join(parts)


def make_take(out_dir, motion="arms", n_cameras=4, resolution=(800, 600), frames=48, fps=30, seed=0,
              actor=None, rig=None, samples=None, grain=0.1, plate_frames=PLATE_FRAMES, progress=None,
              keep_scene=False, ring=None, shutter=None, lighting="studio", clothes=None, skin=None,
              distractors=0, plate_distractors=0):
    """Render a synthetic multi-camera take with exact ground truth into ``out_dir``.

    Parameters
    ----------
    out_dir : folder (created); see the module doc for its layout.
    motion : one of ``MOTIONS`` ("arms", "walk", "kick").
    n_cameras : cameras generated when ``rig`` is None (ring of ~4.6 m, heights 1.5-2.5 m).
    resolution : (width, height) pixels of generated cameras (and of rig cameras without a size).
    frames, fps : motion length (video frame i = motion frame i, i = 0..frames-1) and rate.
    seed : everything random (clothing, room, camera jitter, Cycles noise) derives from it.
    actor : :class:`ActorParams` (its own ``seed`` is replaced by ``seed`` when left at 0).
    ring : with ``rig`` None, :func:`generate_rig` keywords for the generated ring, e.g.
          ``{"radius": 3.6, "heights": (2.8, 3.4)}`` for cameras on a low ceiling looking down.
    rig : None, a calibration file path, a list of core.camera.Camera, or a bpy Scene whose rig
          cameras are used.  Cameras are renamed cam01.. in order; distortion is dropped (the
          renders are ideal pinhole images and calib.toml says so).
    samples : Cycles max samples (default render.DEFAULT_SAMPLES); grain: raw noise mixed back.
    shutter : exposure time in seconds rendered as motion blur (e.g. 1 / 60), None: none
          (``render.configure``); recorded in take.json's "render" entry.
    progress : optional callable(fraction in [0, 1], message).
    lighting : "studio" (a sun 40-65 degrees up with soft shadows, bright sky), "dim" (no sun,
          one warm ceiling lamp, dark sky: images about 60-80 grey levels) or "hard" (a low,
          sharp sun 20-35 degrees up through the open side, long shadows, a weak sky as fill).
    clothes : None (seeded colours) or one of actor.CLOTHES: "black", "dark_grey", "white",
          "floor" (trousers of the floor's material), "wall" (a top of the walls' material),
          "bare" (tank top and shorts).  skin : None (seeded) or a skin type 1..6 (I..VI).
    distractors : number of people (capsule figures) walking in the background of the take,
          outside the capture area, never between a camera and the actor, absent from the
          plates; plate_distractors : more of them, walking in the plates as well.

    Returns the summary dict also written as ``take.json``.
    """
    progress = progress or (lambda f, m: None)
    steps = take_steps(out_dir, motion=motion, n_cameras=n_cameras, resolution=resolution, frames=frames,
                       fps=fps, seed=seed, actor=actor, rig=rig, samples=samples, grain=grain,
                       plate_frames=plate_frames, keep_scene=keep_scene, ring=ring, shutter=shutter,
                       lighting=lighting, clothes=clothes, skin=skin, distractors=distractors,
                       plate_distractors=plate_distractors)
    try:
        while True:
            try:
                fraction, message = next(steps)
            except StopIteration as stop:
                summary = stop.value
                break
            progress(fraction, message)
    finally:
        steps.close()            # a progress callback that raised: the steps clean up as on a cancel
    progress(1.0, "done")
    return summary


def take_steps(out_dir, motion="arms", n_cameras=4, resolution=(800, 600), frames=48, fps=30, seed=0,
               actor=None, rig=None, samples=None, grain=0.1, plate_frames=PLATE_FRAMES, keep_scene=False,
               ring=None, shutter=None, lighting="studio", clothes=None, skin=None, distractors=0,
               plate_distractors=0):
    """:func:`make_take` one step at a time: a generator (main thread: it is bpy) yielding
    ``(fraction in [0, 1], message)`` before each step (building the actor and its ground
    truth, the cameras and the room, each camera's render, each plate's render) and
    returning the summary dict (``StopIteration.value``); ``mocap.rehearse`` runs one step
    per timer tick (``blender.jobs.StepJob``).  Same keywords as :func:`make_take`, same
    files.  Closed before the end (a cancel: ``GeneratorExit`` at a yield), it removes its
    scene and the files it wrote so far (with the folder's ``take.json``, which no longer
    describes what the folder holds).  No bpy context override is held across a yield.
    """
    from ..blender.cameras import read_rig, sync_rig
    from ..core.calib_io import save_toml
    t0 = time.time()
    if motion not in MOTIONS:
        raise MocapInputError(f"studio: unknown motion {motion!r}; choose one of {sorted(MOTIONS)}")
    frames, fps = int(frames), float(fps)
    if frames < 3:
        raise MocapInputError(f"studio: need at least 3 frames, got {frames}")
    if not fps > 0:
        raise MocapInputError(f"studio: fps must be positive, got {fps}")
    if shutter is not None and not 0 < float(shutter) * fps <= 1:
        raise MocapInputError(f"studio: shutter {shutter:g} s at {fps:g} fps: give 0 < shutter <= one frame "
                              f"({1 / fps:g} s)")
    W, H = int(resolution[0]), int(resolution[1])
    if W < 16 or H < 16:
        raise MocapInputError(f"studio: resolution {W}x{H} too small")
    if lighting not in LIGHTINGS:
        raise MocapInputError(f"studio: unknown lighting {lighting!r}; choose one of {list(LIGHTINGS)}")
    if clothes is not None and clothes not in CLOTHES:
        raise MocapInputError(f"studio: unknown clothes {clothes!r}; choose one of {list(CLOTHES)}")
    if skin is not None:
        from .actor import skin_albedo
        skin_albedo(skin)
    from .distractors import MAX_FIGURES
    distractors, plate_distractors = int(distractors), int(plate_distractors)
    if not (0 <= distractors and 0 <= plate_distractors and distractors + plate_distractors <= MAX_FIGURES):
        raise MocapInputError(f"studio: distractors + plate_distractors must be 0..{MAX_FIGURES}, "
                              f"got {distractors} + {plate_distractors}")
    p = ActorParams(**(actor.as_dict() if actor is not None else {}))
    if p.seed == 0:
        p.seed = int(seed)
    given = _resolve_rig(rig, (W, H))
    out_dir = os.fspath(out_dir)
    created = [d for d in [out_dir] + [os.path.join(out_dir, sub) for sub in ("videos", "plates", "gt")]
               if not os.path.isdir(d)]
    written = []        # files of this take written so far (removed when cancelled)
    try:
        for sub in ("videos", "plates", "gt"):
            os.makedirs(os.path.join(out_dir, sub), exist_ok=True)
        scene = bpy.data.scenes.new("Studio Take")
        try:
            yield 0.0, "building actor"
            with scene_context(scene):
                actor_coll = bpy.data.collections.new("Studio Actor")
                scene.collection.children.link(actor_coll)
                built = build_actor(p, actor_coll, clothes=clothes, skin=skin)
                rig_obj = built["rig"]
                keys = keyframe_motion(rig_obj, motion, frames, fps)
                if rig_obj.animation_data and rig_obj.animation_data.action:
                    rig_obj.animation_data.action.name = "studio_" + motion

                # ground truth from the evaluated scene
                J = np.zeros((frames, len(TRC_JOINTS), 3))
                angles = {pb.name: [] for pb in rig_obj.pose.bones}
                root_loc, root_head = [], []
                for f in range(frames):
                    scene.frame_set(f)
                    dg = bpy.context.evaluated_depsgraph_get()
                    ev = rig_obj.evaluated_get(dg)
                    jp = joint_positions(ev)
                    J[f] = [jp[n] for n in TRC_JOINTS]
                    for pb in ev.pose.bones:
                        angles[pb.name].append([round(float(np.degrees(v)), 6) for v in pb.rotation_euler])
                    hp = ev.pose.bones["hips"]
                    root_loc.append([round(float(v), 7) for v in hp.location])
                    M = np.array(ev.matrix_world)
                    root_head.append([round(float(v), 7) for v in M[:3, :3] @ np.array(hp.head) + M[:3, 3]])

            yield 0.02, "cameras and room"
            with scene_context(scene):
                # cameras
                chest = 0.5 * (
                    J[0, TRC_JOINTS.index("vc7")] + J[0, TRC_JOINTS.index("sacroiliac")])
                mid = 0.5 * (J[:, :, :2].reshape(-1, 2).min(0) + J[:, :, :2].reshape(-1, 2).max(0))
                target = np.array([mid[0], mid[1], chest[2] + 0.1])
                if given is None:
                    cams = generate_rig(n_cameras, (W, H), capture_points(J), target, seed=seed, **(ring or {}))
                    original = [c.name for c in cams]
                else:
                    original = [o for o, _ in given]
                    cams = [c for _, c in given]
                objs = sync_rig(scene, cams, RIG_COLLECTION)
                cams = read_rig(objs, scene=scene)          # what Blender renders, read back
                save_toml(cams, os.path.join(out_dir, "calib.toml"))
                written.append(os.path.join(out_dir, "calib.toml"))

                # room, clutter kept out of the cameras' view of the actor
                flat = J[:, :, :2].reshape(-1, 2)
                cap_r = float(np.linalg.norm(flat - mid, axis=1).max()) + 0.35
                room = build_room(seed, [c.center for c in cams], cap_r, (mid[0], mid[1], 0.0), lighting=lighting)
                if clothes in ("floor", "wall"):
                    obs = bpy.data.collections[room["collection"]].objects
                    surface = next(o for o in obs if o.name.startswith("studio_" + ("floor" if clothes == "floor" else
                                                                                      "wall_back")))
                    if clothes == "floor":
                        wear(built, "trousers", surface.data.materials[0], f"floor material ({room['floor']})")
                    else:
                        wear(built, "shirt", surface.data.materials[0], "wall material")
                figures = []
                if distractors or plate_distractors:
                    from .distractors import build_distractors
                    dcoll = bpy.data.collections.new("Studio Distractors")
                    scene.collection.children.link(dcoll)
                    figures = build_distractors(dcoll, cams, frames, fps, cap_r, (mid[0], mid[1], 0.0), room["clutter"],
                                                seed=seed, n_take=distractors, n_both=plate_distractors)

                settings = configure(scene, cams[0].size, fps, samples=samples, seed=seed, grain=grain,
                                     shutter=shutter)
            n = len(objs)
            timing = {}
            for i, ob in enumerate(objs):
                yield 0.05 + 0.8 * i / n, f"rendering {cams[i].name}"
                path = os.path.join(out_dir, "videos", f"{cams[i].name}.mp4")
                with scene_context(scene):
                    t1 = time.time()
                    render_video(scene, ob, path, 0, frames - 1)
                    timing[cams[i].name] = time.time() - t1
                written.append(path)
            with scene_context(scene):
                for ob in built["meshes"] + [rig_obj]:
                    ob.hide_render = True
                if figures:
                    from .distractors import prepare_plates
                    prepare_plates(figures, fps, plate_frames)
            t_plate = 0.0
            for i, ob in enumerate(objs):
                yield 0.85 + 0.14 * i / n, f"rendering plate {cams[i].name}"
                path = os.path.join(out_dir, "plates", f"{cams[i].name}.mp4")
                with scene_context(scene):
                    t1 = time.time()
                    render_video(scene, ob, path, 0, int(plate_frames) - 1)
                    t_plate += time.time() - t1
                written.append(path)
        finally:
            if not keep_scene:
                _remove_scene(scene)
    except GeneratorExit:           # cancelled at a yield: what was written goes too
        _remove_partial_take(out_dir, written, created)
        raise

    # ground-truth files
    gt = os.path.join(out_dir, "gt")
    write_trc(os.path.join(gt, "joints.trc"), TRC_JOINTS, J, fps, first_frame=1)
    atomic_write_text(os.path.join(gt, "angles.json"), json.dumps({
        "rotation_mode": "XYZ", "units": "deg", "space": "pose-bone local (relative to rest)",
        "frames": frames, "fps": fps, "bones": angles,
        "root": {"bone": "hips", "location": root_loc, "head_world": root_head,
                 "location_space": "pose-bone local (metres)"},
        "parents": dict(BONE_PARENTS),
    }, indent=1))
    atomic_write_text(os.path.join(gt, "init_joints.json"), json.dumps({
        "frame": 0, "units": "m", "joints": {n: [float(v) for v in J[0, j]] for j, n in enumerate(TRC_JOINTS)},
    }, indent=1))
    total_render = sum(timing.values())
    summary = {
        "motion": motion, "frames": frames, "fps": fps, "resolution": [int(cams[0].size[0]), int(cams[0].size[1])],
        "cameras": [c.name for c in cams], "camera_sources": original,
        "rig": ("generated" if given is None else (os.fspath(rig) if isinstance(rig, (str, os.PathLike)) else "given")),
        "seed": int(seed), "actor": dict(p.as_dict(), stature=built["stature"], look=built["look"],
                                        weight_fallback_vertices=built["weight_fallback_vertices"]),
        "keyframes": keys, "room": room, "render": settings,
        "conditions": {"lighting": lighting, "clothes": clothes or "seeded",
                       "skin": "seeded" if skin is None else float(skin),
                       "distractors": distractors, "plate_distractors": plate_distractors},
        "distractors": [f["record"] for f in figures],
        "blender_version": bpy.app.version_string,
        "seconds": {"total": round(time.time() - t0, 3), "render_per_camera": {k: round(v, 3) for k, v in timing.items()},
                    "render_per_frame": round(total_render / max(1, frames * len(cams)), 4),
                    "plates": round(t_plate, 3)},
        "out_dir": os.path.abspath(out_dir),
    }
    atomic_write_text(os.path.join(out_dir, "take.json"), json.dumps(summary, indent=1))
    return summary


def _remove_partial_take(out_dir, written, created):
    """What a cancelled :func:`take_steps` wrote: its files, the folder's ``take.json`` (it
    no longer describes what the folder holds) and the folders it created, when empty."""
    for path in written + ([os.path.join(out_dir, "take.json")] if written else []):
        try:
            os.remove(path)
        except FileNotFoundError:
            pass
    for d in reversed(created):
        try:
            os.rmdir(d)
        except OSError:
            pass
