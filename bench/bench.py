"""Benchmark: accuracy and speed of the tracker on the studio's synthetic takes.

    python bench/bench.py [--motions arms,walk,kick] [--cameras 4,6 | --camera-sets '1,3,5;1,2'] [--resolution 800x600]
                          [--frames 40] [--cache cache/takes] [--json out/bench.json] [--film noise,h264,all]
                          [--scene-conditions dim,hard,black,floor,bare,distractors2,...]
    python bench/bench.py --conditions [--motions ...] [--condition-list clean,noise 12,...]

For each motion a 6-camera take is rendered once (cached, cameras every 60 degrees on a
ring), and a 4-camera take of another actor (other height and build) on a generated rig; the 4-camera rows use cameras 1, 2, 3, 5 of the same renders: any 4 of the 6 hold
an opposite pair (whose silhouettes mirror each other), this subset holds only one.  Prints, per motion,
camera count and resolution: MPJPE over the 12 limb joints (raw and after removing each
joint's mean offset), mean bone-direction angle error, the fraction of frames not
flagged lost, the frames where a limb is folded into the trunk (core.evaluate.folded_limbs),
and the median seconds per frame with the machine's core count.
A benchmark prints figures; it never fails on a slow machine.
"""
import argparse
import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
import _pkgalias  # noqa: E402

_pkgalias.install()

import numpy as np  # noqa: E402

from markerless_mocap.core import evaluate  # noqa: E402
from markerless_mocap.core.calib_io import load_calibration  # noqa: E402
from markerless_mocap.core.pipeline import load_init_joints, track_frames  # noqa: E402
from markerless_mocap.core.trc import read_trc  # noqa: E402
from markerless_mocap.core.video import FrameSource, open_footage  # noqa: E402

SUBSET4 = (0, 1, 2, 4)


def ensure_take(cache, motion, resolution, frames, n_cameras=6, condition=None):
    """The main take of ``motion`` (rendered once into ``cache``); ``condition``: a studio scene
    condition (``studio.take.condition_keywords``, e.g. "dim" or "hard+black"), the same take
    in other conditions, in a folder of its own."""
    d = os.path.join(cache, f"{motion}_{n_cameras}cam_{resolution[0]}x{resolution[1]}_{frames}f")
    kw = {}
    if condition:
        from markerless_mocap.studio.take import condition_keywords, condition_name
        kw = condition_keywords(condition)
        if kw:
            d += "_" + condition_name(kw)
    if os.path.isfile(os.path.join(d, "take.json")):
        return d
    from markerless_mocap.studio.take import make_take
    print(f"rendering {d} ...", flush=True)
    make_take(d, motion=motion, n_cameras=n_cameras, resolution=resolution, frames=frames, seed=0, **kw)
    return d


def ensure_filmed(take, name, seed=0):
    """``take`` re-filmed through the camera condition ``name`` of studio.film.CONDITIONS
    (cached beside it as ``<take>_film-<name>``; re-filmed when missing or made with other
    settings) -> (folder, its take.json "film" entry)."""
    from markerless_mocap.studio import film as F
    kw = dict(F.CONDITIONS[name], seed=seed)
    d = f"{take}_film-{name}"
    meta = os.path.join(d, "take.json")
    film = None
    if os.path.isfile(meta):
        with open(meta, encoding="utf-8") as f:
            film = json.load(f).get("film")
    if film is None or film.get("asked") != F.asked(**kw):
        print(f"re-filming {d} ...", flush=True)
        film = F.refilm_take(take, d, **kw)
    film["description"] = F.describe(**kw)
    return d, film


def open_take(take, cam_idx=None):
    """A studio take's cameras (``cam_idx`` of the calibration, default all), their videos
    and plates, and the ground-truth joints (F, 15, 3)."""
    cams = load_calibration(os.path.join(take, "calib.toml"))
    if cam_idx is not None:
        cams = [cams[i] for i in cam_idx]
    def footage(kind, name):          # a studio video, or a re-photographed image sequence
        p = os.path.join(take, kind, f"{name}.mp4")
        return p if os.path.exists(p) else os.path.join(take, kind, name)

    src = open_footage([footage("videos", c.name) for c in cams], cams)
    plates = [FrameSource(footage("plates", c.name)) for c in cams]
    gt = read_trc(os.path.join(take, "gt", "joints.trc"))["positions"]
    return cams, src, plates, gt


class _Rotated:
    """A FrameSource whose frames are turned 90 degrees clockwise (a portrait-mounted camera)."""

    def __init__(self, src):
        self.src, self.frame_count = src, src.frame_count

    def read(self, i):
        import cv2
        return cv2.rotate(self.src.read(i), cv2.ROTATE_90_CLOCKWISE)

    def close(self):
        self.src.close()


def roll_camera(cam):
    """The camera whose image is ``cam``'s turned 90 degrees clockwise (cv2.ROTATE_90_CLOCKWISE:
    pixel (u, v) -> (H - 1 - v, u)): camera axes x' = -y, y' = x; no lens distortion."""
    from markerless_mocap.core.camera import Camera
    if cam.has_distortion:
        raise ValueError(f"camera {cam.name}: roll_camera handles undistorted cameras only")
    P = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    W, H = cam.size
    return Camera.from_intrinsics(cam.name, (H, W), cam.fy, cam.fx, H - 1 - cam.cy, cam.cx, None, P @ cam.R, P @ cam.t)


def run_one(take, cam_idx, frames=None, config=None, background=None, roll=(), work_actor_px=0):
    """Track ``take`` with cameras ``cam_idx``; ``background``: BackgroundModel keyword
    arguments (None: the defaults); ``roll``: positions in ``cam_idx`` of cameras turned
    90 degrees (frames and calibration, :func:`roll_camera`); ``work_actor_px``: as
    track_frames' (0: full resolution) -> dict of figures."""
    cams, src, plates, gt = open_take(take, cam_idx)
    for i in roll:
        cams[i], src[i], plates[i] = roll_camera(cams[i]), _Rotated(src[i]), _Rotated(plates[i])
    bgs = None
    if background is not None:
        from markerless_mocap.core.features import BackgroundModel
        bgs = [BackgroundModel(**background).fit([p.read(i) for i in range(min(p.frame_count, 10))])
               for p in plates]
    _, joints = load_init_joints(os.path.join(take, "gt", "init_joints.json"), cams)
    rng = range(src[0].frame_count if frames is None else min(frames, src[0].frame_count))
    t0 = time.perf_counter()
    state = None
    for state, *_ in track_frames(cams, src, rng, joints, plates=plates, config=config, bgs=bgs,
                                  work_actor_px=work_actor_px):
        pass
    wall = time.perf_counter() - t0
    est = np.array(state.joints)
    s = evaluate.summary(est, gt[list(rng)], state.lost)
    s.update(seconds_per_frame=float(np.median(state.seconds)), wall_seconds=wall,
             max_penetration_m=float(max(state.penetration_m)) if state.penetration_m else 0.0,
             lost=state.lost, cameras=len(cams), resolution=list(cams[0].size))
    return s


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--motions", default="arms,walk,kick")
    ap.add_argument("--cameras", default="4,6")
    ap.add_argument("--camera-sets", default=None, metavar="SETS",
                    help="instead of --cameras: subsets of the 6-camera ring by camera number (60 degrees "
                         "apart), ';'-separated, e.g. '1,3,5;1,2,3;1,2;1,3' for the fewer-cameras rows")
    ap.add_argument("--resolution", default="800x600")
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--cache", default=os.path.join(ROOT, "cache", "takes"))
    ap.add_argument("--json", default=os.path.join(ROOT, "out", "bench.json"))
    ap.add_argument("--ablation", action="store_true",
                    help="4-camera runs with each robustness extension switched off / on")
    ap.add_argument("--others", action=argparse.BooleanOptionalAction, default=True,
                    help="also track the other actors' takes (generated 4-camera rig) from their joints")
    ap.add_argument("--hires", action="store_true",
                    help="also the kick rendered at 1600x1200 (4 cameras; about 14 minutes to render once), "
                         "at full resolution and resized so that the actor is 400 px tall")
    ap.add_argument("--lenses", action="store_true",
                    help="also the 4-camera arms take re-photographed through fisheye lenses (OpenCV's model, "
                         "focal x0.75) and, for the same actor size in pixels, through pinholes of focal x0.75")
    ap.add_argument("--film", default=None, metavar="CONDITIONS",
                    help="also each motion's take re-filmed through a camera (studio.film), tracked with the same "
                         "cameras: comma-separated names of studio.film.CONDITIONS (noise, noise12, drift, flicker, "
                         "h264, h264low; all: every effect at once)")
    ap.add_argument("--high-rig", action="store_true",
                    help="also takes of the generic actor seen by 4 cameras 2.8-3.4 m up and 3.6 m away "
                         "(looking down 20-30 degrees; with --auto: started automatically)")
    ap.add_argument("--scene-conditions", default=None, metavar="LIST",
                    help="also the main takes rendered in these studio conditions, ','-separated (each "
                         "rendered once into its own cache folder, tracked with the --cameras sets): dim, "
                         "hard (lighting); black, dark_grey, white, floor, wall, bare (clothes); skin1..skin6; "
                         "distractorsN, plate-distractorsN (people walking in the background: the take only, "
                         "or the plates too); several joined by '+', e.g. 'dim,hard,black,dim+black,distractors2'")
    ap.add_argument("--conditions", action="store_true",
                    help="the conditions table: an actor and a room the tracker was not tuned on, 4 cameras, "
                         "each camera and scene condition alone and all together, from the frame-0 joints and "
                         "with --init auto (renders one take per motion and scene condition, 7 per motion, "
                         "several minutes each, cached)")
    ap.add_argument("--condition-list", default=None, metavar="LIST",
                    help="with --conditions: the rows, ','-separated names of CONDITION_ROWS "
                         "(default all of them)")
    ap.add_argument("--auto", action="store_true",
                    help="--init auto on takes whose actor differs from the generic model")
    ap.add_argument("--calibrate-frame", type=int, default=None, metavar="F",
                    help="with --auto: also start each take automatically with the actor's body model, "
                         "calibrated once from joints marked on frame F (the truth + 1 cm seeded noise)")
    a = ap.parse_args(argv)
    if a.film:
        from markerless_mocap.studio.film import CONDITIONS
        unknown = [n for n in a.film.split(",") if n not in CONDITIONS]
        if unknown:
            ap.error(f"--film: unknown condition(s) {', '.join(unknown)}; choose from {', '.join(CONDITIONS)}")
    conditions = [c.strip() for c in (a.scene_conditions or "").split(",") if c.strip()]
    if conditions:
        from markerless_mocap.core.errors import MocapInputError
        from markerless_mocap.studio.take import condition_keywords
        for c in conditions:
            try:
                condition_keywords(c)               # a misspelt condition fails before any render
            except MocapInputError as e:
                ap.error(f"--scene-conditions: {e}")
    if a.ablation:
        return ablation(a)
    if a.conditions:
        return conditions_table(a)
    if a.auto:
        return auto(a)
    res = tuple(int(v) for v in a.resolution.lower().split("x"))
    rows = []
    sets = _camera_sets(a)
    for motion in a.motions.split(","):
        take = ensure_take(a.cache, motion, res, a.frames)
        for idx in sets:
            nc = len(idx)
            s = run_one(take, idx)
            s["motion"] = motion if not a.camera_sets else f"{motion} (cameras {', '.join(str(i + 1) for i in idx)})"
            rows.append(s)
            print(f"{s['motion']:5s} {nc} cams {res[0]}x{res[1]}: MPJPE {s['mpjpe_mm']:6.1f} mm, offset-removed "
                  f"{s['mpjpe_offset_removed_mm']:6.1f} mm, wrists/ankles {s['wrist_ankle_mm']:6.1f} mm, "
                  f"angles {s['angle_error_deg']:5.1f} deg, tracked {100 * s['tracked_fraction']:5.1f}%, "
                  f"{s['seconds_per_frame']:.2f} s/frame", flush=True)
    # other actors and other (generated) 4-camera rigs, also from the frame-0 joints
    for motion, height, girth, arm, leg, seed, ring in generated_takes(a.others, a.high_rig):
        if motion not in a.motions.split(","):
            continue
        take = ensure_auto_take(a.cache, motion, height, girth, arm, leg, seed, res, a.frames, ring=ring)
        for roll in ((), (1, 2)) if (arm, leg) != (1.0, 1.0) else ((),):
            s = run_one(take, (0, 1, 2, 3), roll=roll)
            s["motion"] = f"{motion} ({_actor(height, girth, arm, leg)}, {_rig(ring)}" + (
                f", cameras {', '.join(str(i + 1) for i in roll)} rolled 90 deg)" if roll else ")")
            rows.append(s)
            print(f"{s['motion']} 4 cams: MPJPE {s['mpjpe_mm']:6.1f} mm, tracked "
                  f"{100 * s['tracked_fraction']:5.1f}%, {s['seconds_per_frame']:.2f} s/frame", flush=True)
    if conditions:
        for motion in a.motions.split(","):
            for cond in conditions:
                take = ensure_take(a.cache, motion, res, a.frames, condition=cond)
                for idx in sets:
                    s = run_one(take, idx)
                    s["motion"] = f"{motion} ({cond}" + (
                        f", cameras {', '.join(str(i + 1) for i in idx)})" if a.camera_sets else ")")
                    rows.append(s)
                    print(f"{s['motion']} {len(idx)} cams: MPJPE {s['mpjpe_mm']:6.1f} mm, wrists/ankles "
                          f"{s['wrist_ankle_mm']:6.1f} mm, tracked {100 * s['tracked_fraction']:5.1f}%, "
                          f"{s['seconds_per_frame']:.2f} s/frame", flush=True)
    if a.lenses:
        import dataclasses
        from markerless_mocap.studio.lens import fisheye_twin, rephotograph_take

        def pinhole(c):
            K = c.K.copy()
            K[:2, :2] *= 0.75
            return dataclasses.replace(c, K=K)

        take = ensure_take(a.cache, "arms", res, a.frames)
        for name, lens in (("fisheye", fisheye_twin), ("pinhole", pinhole)):
            d = os.path.join(a.cache, f"arms_6cam_{res[0]}x{res[1]}_{a.frames}f_{name}075")
            if not os.path.isfile(os.path.join(d, "calib.toml")):
                rephotograph_take(take, d, lens=lens)
            s = run_one(d, SUBSET4)
            s["motion"] = f"arms (re-photographed: {name}, focal x0.75)"
            rows.append(s)
            print(f"{s['motion']} 4 cams: MPJPE {s['mpjpe_mm']:6.1f} mm, tracked "
                  f"{100 * s['tracked_fraction']:5.1f}%, {s['seconds_per_frame']:.2f} s/frame", flush=True)
    if a.film:
        for motion in a.motions.split(","):
            take = ensure_take(a.cache, motion, res, a.frames)
            for name in a.film.split(","):
                d, film = ensure_filmed(take, name)
                for idx in sets:
                    s = run_one(d, idx)
                    s["motion"] = f"{motion} (filmed: {name}: {film['description']})"
                    s["film"] = {"condition": name, "kbps": {c: r.get("kbps_videos", {}).get("measured")
                                                             for c, r in film["cameras"].items()}}
                    rows.append(s)
                    print(f"{s['motion']} {len(idx)} cams: MPJPE {s['mpjpe_mm']:6.1f} mm, wrists/ankles "
                          f"{s['wrist_ankle_mm']:6.1f} mm, tracked {100 * s['tracked_fraction']:5.1f}%, "
                          f"{s['seconds_per_frame']:.2f} s/frame", flush=True)
    if a.hires:
        take = ensure_take(a.cache, "kick", (1600, 1200), a.frames, n_cameras=4)
        for work in (0, 400):
            s = run_one(take, (0, 1, 2, 3), work_actor_px=work)
            s["motion"] = "kick (4-camera ring" + (", resized: actor 400 px)" if work else ")")
            rows.append(s)
            print(f"{s['motion']} 1600x1200: MPJPE {s['mpjpe_mm']:6.1f} mm, tracked {100 * s['tracked_fraction']:5.1f}%, "
                  f"{s['seconds_per_frame']:.2f} s/frame", flush=True)
    print()
    print(f"| motion | cameras | resolution | MPJPE (mm) | offset-removed (mm) | wrist+ankle (mm) | "
          f"angle (deg) | frames tracked | frames with a limb folded | s/frame ({os.cpu_count()} cores) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for s in rows:
        print(f"| {s['motion']} | {s['cameras']} | {s['resolution'][0]}x{s['resolution'][1]} | "
              f"{s['mpjpe_mm']:.1f} | {s['mpjpe_offset_removed_mm']:.1f} | {s['wrist_ankle_mm']:.1f} | "
              f"{s['angle_error_deg']:.1f} | {100 * s['tracked_fraction']:.0f}% | {len(s['folded_frames'])} | "
              f"{s['seconds_per_frame']:.2f} |")
    os.makedirs(os.path.dirname(a.json), exist_ok=True)
    from markerless_mocap.core.fileio import atomic_write_text
    atomic_write_text(a.json, json.dumps(rows, indent=1))
    return 0


def _camera_sets(a):
    """The camera index sets of the 6-camera ring that the main rows track (--camera-sets, or
    --cameras: 4 is cameras 1, 2, 3, 5)."""
    if a.camera_sets:
        return [tuple(int(v) - 1 for v in t.split(",")) for t in a.camera_sets.split(";")]
    return [SUBSET4 if nc == 4 else tuple(range(nc)) for nc in (int(v) for v in a.cameras.split(","))]


ABLATION = (
    ("default (collisions, recovery, re-initialisation, mirror hypotheses on)", {}),
    ("collisions off", {"collisions": False}),
    ("lost-frame recovery and re-initialisation off", {"recover": False, "reinit_after": 0}),
    ("mirror and folded-arm hypotheses off", {"limb_flips": (), "relax_dofs": ()}),
    ("folded-arm hypothesis off", {"relax_dofs": ()}),
    ("+ oriented-edge refinement", {"oriented_edges": True}),
    ("+ hand/foot/head particle filters", {"particle_filters": True}),
    ("all on (+ oriented edges + particle filters)", {"oriented_edges": True, "particle_filters": True}),
)


def ablation(a):
    """What each extension contributes: the same takes with one switch changed; then the
    walk again with degraded silhouettes (the shadow model without its texture test loses
    the far, dark leg in two of four views), the hard case the extensions are for."""
    from markerless_mocap.core.tracker import TrackerConfig
    res = tuple(int(v) for v in a.resolution.lower().split("x"))
    print("| motion | silhouettes | variant | MPJPE (mm) | wrist+ankle (mm) | frames lost | max penetration (cm) | s/frame |")
    print("|---|---|---|---|---|---|---|---|")
    runs = [(m, "default", None) for m in a.motions.split(",")]
    if "walk" in a.motions.split(","):
        runs.append(("walk", "degraded (no texture test)", {"shadow_texture": False}))
    for motion, sil, bg in runs:
        take = ensure_take(a.cache, motion, res, a.frames)
        for name, kw in ABLATION:
            s = run_one(take, SUBSET4, config=TrackerConfig(**kw), background=bg)
            print(f"| {motion} | {sil} | {name} | {s['mpjpe_mm']:.1f} | {s['wrist_ankle_mm']:.1f} | {len(s['lost'])} | "
                  f"{100 * s['max_penetration_m']:.1f} | {s['seconds_per_frame']:.2f} |", flush=True)
    return 0


#: (motion, stature at leg scale 1 (m), girth, arm scale, leg scale, seed): actors off the
#: generic model; the last one has the generic table's height and girth but long arms and
#: short legs (its stature is 1.61 m)
AUTO_TAKES = (("arms", 1.50, 1.2, 1.0, 1.0, 3), ("walk", 2.0, 0.85, 1.0, 1.0, 3), ("kick", 1.55, 1.2, 1.0, 1.0, 3),
              ("walk", 1.70, 1.0, 1.15, 0.88, 5))
#: ``--high-rig``: 4 cameras close under a low ceiling (3.6 m from the actor, 2.8-3.4 m up:
#: 20-30 degrees down at the chest, the floor behind the actor in most of every view), the
#: generic actor, so the layout is what differs from the main rows
HIGH_RING = {"radius": 3.6, "heights": (2.8, 3.4)}
HIGH_TAKES = (("arms", 1.75, 1.0, 1.0, 1.0, 11), ("walk", 1.75, 1.0, 1.0, 1.0, 11), ("kick", 1.75, 1.0, 1.0, 1.0, 11))
#: segment -> the two TRC joints whose distance is its length
SEGMENT_JOINTS = {"thigh": ("hip", "knee"), "shin": ("knee", "ankle"), "upper arm": ("shoulder", "elbow"),
                  "forearm": ("elbow", "wrist")}


def generated_takes(others=True, high_rig=False):
    """(motion, height, girth, arm, leg, seed, ring) of the takes on generated rigs:
    :data:`AUTO_TAKES` on the default ring (ring None) when ``others``, then
    :data:`HIGH_TAKES` on :data:`HIGH_RING` when ``high_rig``."""
    return ([t + (None,) for t in AUTO_TAKES] if others else []) + \
        ([t + (HIGH_RING,) for t in HIGH_TAKES] if high_rig else [])


def _rig(ring):
    if ring is None:
        return "other rig"
    lo, hi = ring["heights"]
    return f"cameras {lo:g}-{hi:g} m up, {ring['radius']:g} m away"


def _actor(height, girth, arm, leg):
    out = f"{height:.2f} m, girth {girth}"
    return out + (f", arms x{arm}, legs x{leg}" if (arm, leg) != (1.0, 1.0) else "")


def ensure_auto_take(cache, motion, height, girth, arm_scale, leg_scale, seed, resolution, frames, n_cameras=4,
                     ring=None):
    """A take of the actor ``height``, ``girth``, ... on a generated rig (``ring``: its
    generate_rig keywords, None: the default ring, 1.5-2.5 m high), rendered once."""
    tag = f"{motion}_h{int(round(height * 100))}_g{int(round(girth * 100))}"
    if (arm_scale, leg_scale) != (1.0, 1.0):
        tag += f"_a{int(round(arm_scale * 100))}_l{int(round(leg_scale * 100))}"
    if ring is not None:
        tag += "_r{:.0f}_z{:.0f}-{:.0f}".format(100 * ring["radius"], *(100 * z for z in ring["heights"]))
    d = os.path.join(cache, f"{tag}_{n_cameras}cam_{resolution[0]}x{resolution[1]}_{frames}f")
    if os.path.isfile(os.path.join(d, "take.json")):
        return d
    from markerless_mocap.studio.actor import ActorParams
    from markerless_mocap.studio.take import make_take
    print(f"rendering {d} ...", flush=True)
    make_take(d, motion=motion, n_cameras=n_cameras, resolution=resolution, frames=frames, seed=seed,
              actor=ActorParams(height=height, girth=girth, arm_scale=arm_scale, leg_scale=leg_scale, seed=seed),
              ring=ring)
    return d


#: the conditions table's actor and room: 1.68 m, girth 1.1, actor seed 7 (clothes, face,
#: skin), room, rig and Cycles seed 11; none of the tracker's settings was read off them
CONDITION_ACTOR = dict(height=1.68, girth=1.1, seed=7)
CONDITION_SEED = 11
#: the scene conditions of "all together" (hard sun, dark grey clothes, two passers-by,
#: a 1/60 s shutter) and the camera conditions (studio.film.CONDITIONS["camera"])
CONDITION_ALL_SCENE = "hard+dark_grey+distractors2+blur"
#: row name -> (studio scene condition, studio.film condition or None)
CONDITION_ROWS = {
    "clean": ("studio", None),
    "noise 12": ("studio", "noise12"),
    "H.264": ("studio", "h264"),
    "exposure drift": ("studio", "drift"),
    "flicker": ("studio", "flicker"),
    "motion blur": ("blur", None),
    "dim light": ("dim", None),
    "hard light": ("hard", None),
    "dark grey clothes": ("dark_grey", None),
    "passers-by": ("distractors2", None),
    "all together": (CONDITION_ALL_SCENE, "camera"),
}


def ensure_condition_take(cache, motion, condition, resolution=(800, 600), frames=40):
    """``motion`` by the conditions table's actor in its room (:data:`CONDITION_ACTOR`), 4
    generated cameras, in the studio scene ``condition`` (``studio.take.condition_keywords``),
    rendered once into ``cache``."""
    from markerless_mocap.studio.take import condition_keywords, condition_name
    kw = condition_keywords(condition)
    h, g, s = CONDITION_ACTOR["height"], CONDITION_ACTOR["girth"], CONDITION_ACTOR["seed"]
    d = os.path.join(cache, f"{motion}_h{round(100 * h)}_g{round(100 * g)}_a{s}_room{CONDITION_SEED}_4cam_"
                            f"{resolution[0]}x{resolution[1]}_{frames}f")
    if kw:
        d += "_" + condition_name(kw)
    if os.path.isfile(os.path.join(d, "take.json")):
        return d
    from markerless_mocap.studio.actor import ActorParams
    from markerless_mocap.studio.take import make_take
    print(f"rendering {d} ...", flush=True)
    make_take(d, motion=motion, n_cameras=4, resolution=resolution, frames=frames, seed=CONDITION_SEED,
              actor=ActorParams(height=h, girth=g, seed=s), **kw)
    return d


def run_auto(take, frames=None, detector_start=True):
    """``take`` tracked with ``--init auto`` (no joints given; ``detector_start``: as
    auto_track_frames') -> dict of figures, or {"refused": why} when it cannot start."""
    from markerless_mocap.core.autoinit import auto_track_frames
    from markerless_mocap.core.errors import MocapInputError
    cams, src, plates, gt = open_take(take)
    rng = range(src[0].frame_count if frames is None else min(frames, src[0].frame_count))
    rep = {}
    t0 = time.perf_counter()
    state = None
    try:
        for state, *_ in auto_track_frames(cams, src, rng, plates=plates, report=rep,
                                           detector_start=detector_start):
            pass
    except MocapInputError as e:
        return {"refused": str(e)}
    finally:
        for x in src + plates:
            x.close()
    wall = time.perf_counter() - t0
    s = evaluate.summary(np.array(state.joints), gt[list(rng)], state.lost)
    start = rep.get("auto_init", {})
    s.update(seconds_per_frame=float(np.median(state.seconds)), wall_seconds=wall, lost=state.lost,
             confident=start.get("confident"), start=start.get("start", "silhouettes"))
    return s


def _auto_text(au):
    if "refused" in au:
        return f"refused: {au['refused']}"
    return (f"{au['mpjpe_mm']:.1f} mm ({au['start']} start), {len(au['lost'])} lost, "
            f"{len(au['folded_frames'])} folded")


def conditions_table(a):
    """The conditions table (README): for each motion, the take of an actor and a room the
    tracker was not tuned on, clean, in each camera or scene condition alone, and in all of
    them together; tracked from the frame-0 joints and with ``--init auto``."""
    res = tuple(int(v) for v in a.resolution.lower().split("x"))
    names = list(CONDITION_ROWS) if not a.condition_list else [n.strip() for n in a.condition_list.split(",")]
    unknown = [n for n in names if n not in CONDITION_ROWS]
    if unknown:
        raise SystemExit(f"--condition-list: unknown row(s) {', '.join(unknown)}; choose from "
                         f"{', '.join(CONDITION_ROWS)}")
    rows = []
    for motion in a.motions.split(","):
        for name in names:
            scene, film = CONDITION_ROWS[name]
            take = ensure_condition_take(a.cache, motion, scene, res, a.frames)
            if film:
                take, _ = ensure_filmed(take, film, seed=CONDITION_SEED)
            j = run_one(take, None)
            au = run_auto(take)
            rows.append(dict(motion=motion, condition=name, joints=j, auto=au))
            print(f"{motion} {name}: from joints {j['mpjpe_mm']:.1f} mm, {len(j['lost'])} lost, "
                  f"{len(j['folded_frames'])} folded, {j['seconds_per_frame']:.2f} s/frame; --init auto "
                  f"{_auto_text(au)}", flush=True)
    print()
    print("| motion | condition | from joints: MPJPE (mm) | lost | folded | x clean | --init auto: MPJPE (mm) | lost "
          "| folded | s/frame |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    clean = {r["motion"]: r["joints"]["mpjpe_mm"] for r in rows if r["condition"] == "clean"}
    for r in rows:
        j, au = r["joints"], r["auto"]
        ratio = f"{j['mpjpe_mm'] / clean[r['motion']]:.2f}" if r["motion"] in clean else "-"
        auto_cells = ("refused | - | -" if "refused" in au else
                      f"{au['mpjpe_mm']:.1f}{' (detector start)' if au['start'] == 'detector' else ''} | "
                      f"{len(au['lost'])} | {len(au['folded_frames'])}")
        print(f"| {r['motion']} | {r['condition']} | {j['mpjpe_mm']:.1f} | {len(j['lost'])} | "
              f"{len(j['folded_frames'])} | {ratio} | {auto_cells} | {j['seconds_per_frame']:.2f} |")
    os.makedirs(os.path.dirname(a.json), exist_ok=True)
    from markerless_mocap.core.fileio import atomic_write_text
    atomic_write_text(a.json, json.dumps(rows, indent=1))
    return 0


def segment_lengths(J, names=None):
    """Mean left/right segment lengths (m) and hip / shoulder widths from joints (F, 15, 3)."""
    from markerless_mocap.core.joints import TRC_JOINTS
    ix = {n: k for k, n in enumerate(names or TRC_JOINTS)}
    J = np.asarray(J)
    out = {}
    for seg, (a, b) in SEGMENT_JOINTS.items():
        out[seg] = float(np.mean([np.linalg.norm(J[:, ix[f"{s}_{b}"]] - J[:, ix[f"{s}_{a}"]], axis=1).mean()
                                  for s in "lr"]))
    out["hip width"] = float(np.linalg.norm(J[:, ix["l_hip"]] - J[:, ix["r_hip"]], axis=1).mean())
    out["shoulder width"] = float(np.linalg.norm(J[:, ix["l_shoulder"]] - J[:, ix["r_shoulder"]], axis=1).mean())
    return out


def auto(a):
    """``--init auto`` (no joints given) on actors of other heights and builds: MPJPE, lost
    frames, fitted segment lengths against the truth, cone girth against the actor's."""
    from markerless_mocap.core import body as bd
    from markerless_mocap.core.autoinit import auto_track_frames
    res = tuple(int(v) for v in a.resolution.lower().split("x"))
    rows = []
    for motion, height, girth, arm, leg, seed, ring in generated_takes(True, a.high_rig):
        if a.motions and motion not in a.motions.split(","):
            continue
        take = ensure_auto_take(a.cache, motion, height, girth, arm, leg, seed, res, a.frames, ring=ring)
        cams, src, plates, gt = open_take(take)
        rng = range(min(a.frames, src[0].frame_count))
        starts = [("auto", None)]
        if a.calibrate_frame is not None:
            starts.append((f"auto + body model marked on frame {a.calibrate_frame}",
                           calibrate(cams, src, plates, gt, a.calibrate_frame)))
        for label, actor in starts:
            rep = {}
            t0 = time.perf_counter()
            state = None
            for state, *_ in auto_track_frames(cams, src, rng, plates=plates, report=rep, actor_model=actor):
                pass
            wall = time.perf_counter() - t0
            est = np.array(state.joints)
            s = evaluate.summary(est, gt[list(rng)], state.lost)
            Lt, Le = segment_lengths(gt[list(rng)]), segment_lengths(est)
            gen = bd.make_body(state.skel, 17)
            ratio = state.body.a / gen.a
            limbs = [i for i, n in enumerate(state.body.names) if n.split("_", 1)[-1] in
                     ("upper_arm", "forearm", "thigh", "shin")] + [state.body.index(n) for n in ("abdomen", "thorax")]
            s.update(motion=motion, start=label, height=height, girth=girth, arm_scale=arm, leg_scale=leg, ring=ring,
                     wall_seconds=wall, length_error_cm={k: 100 * (Le[k] - Lt[k]) for k in Lt},
                     girth_ratio_median=float(np.median(ratio[limbs])),
                     confident=rep.get("auto_init", {}).get("confident"))
            rows.append(s)
            errs = ", ".join(f"{k} {v:+.1f}" for k, v in s["length_error_cm"].items())
            print(f"{motion:5s} {label}, actor {_actor(height, girth, arm, leg)}"
                  f"{', ' + _rig(ring) if ring else ''}: MPJPE {s['mpjpe_mm']:.1f} mm, "
                  f"wrists/ankles {s['wrist_ankle_mm']:.1f} mm, lost {len(state.lost)}, lengths (cm) {errs}; "
                  f"limb/trunk cone girth {s['girth_ratio_median']:.2f} x generic (actor {girth}), "
                  f"confident {s['confident']}", flush=True)
        for x in src + plates:
            x.close()
    return 0


def calibrate(cams, src, plates, gt, frame, noise_m=0.01, seed=0):
    """The actor's body model as a studio would make it once per actor: joints marked on one
    frame (here the truth plus seeded Gaussian noise of ``noise_m`` per axis, about what
    clicks triangulated from two or more views give), the skeleton fitted to them and the
    cones sized to that frame's silhouettes.  Returns (Skeleton, Body)."""
    from markerless_mocap.core.joints import TRC_JOINTS
    from markerless_mocap.core.pipeline import track_frames
    rng = np.random.default_rng(seed)
    joints = {n: gt[frame, i] + rng.normal(0.0, noise_m, 3) for i, n in enumerate(TRC_JOINTS)}
    state = None
    for state, *_ in track_frames(cams, src, [frame], joints, plates=plates):
        pass
    return state.skel, state.body


if __name__ == "__main__":
    sys.exit(main())
