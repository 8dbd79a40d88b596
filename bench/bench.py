"""Benchmark: accuracy and speed of the tracker on the studio's synthetic takes.

    python bench/bench.py [--motions arms,walk,kick] [--cameras 4,6] [--resolution 800x600]
                          [--frames 40] [--cache cache/takes] [--json out/bench.json]

For each motion a 6-camera take is rendered once (cached, cameras every 60 degrees on a
ring); the 4-camera rows use cameras 1, 2, 3, 5 of the same renders: any 4 of the 6 hold
an opposite pair (whose silhouettes mirror each other), this subset holds only one.  Prints, per motion,
camera count and resolution: MPJPE over the 12 limb joints (raw and after removing each
joint's mean offset), mean bone-direction angle error, the fraction of frames not
flagged lost, and the median seconds per frame with the machine's core count.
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


def ensure_take(cache, motion, resolution, frames, n_cameras=6):
    d = os.path.join(cache, f"{motion}_{n_cameras}cam_{resolution[0]}x{resolution[1]}_{frames}f")
    if os.path.isfile(os.path.join(d, "take.json")):
        return d
    from markerless_mocap.studio.take import make_take
    print(f"rendering {d} ...", flush=True)
    make_take(d, motion=motion, n_cameras=n_cameras, resolution=resolution, frames=frames, seed=0)
    return d


def run_one(take, cam_idx, frames=None, config=None):
    cams_all = load_calibration(os.path.join(take, "calib.toml"))
    cams = [cams_all[i] for i in cam_idx]
    src = open_footage([os.path.join(take, "videos", f"{c.name}.mp4") for c in cams], cams)
    plates = [FrameSource(os.path.join(take, "plates", f"{c.name}.mp4")) for c in cams]
    _, joints = load_init_joints(os.path.join(take, "gt", "init_joints.json"), cams)
    gt = read_trc(os.path.join(take, "gt", "joints.trc"))
    rng = range(src[0].frame_count if frames is None else min(frames, src[0].frame_count))
    t0 = time.perf_counter()
    state = None
    for state, *_ in track_frames(cams, src, rng, joints, plates=plates, config=config):
        pass
    wall = time.perf_counter() - t0
    est = np.array(state.joints)
    s = evaluate.summary(est, gt["positions"][list(rng)], state.lost)
    s.update(seconds_per_frame=float(np.median(state.seconds)), wall_seconds=wall,
             max_penetration_m=float(max(state.penetration_m)) if state.penetration_m else 0.0,
             lost=state.lost, cameras=len(cams), resolution=list(cams[0].size))
    return s


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--motions", default="arms,walk,kick")
    ap.add_argument("--cameras", default="4,6")
    ap.add_argument("--resolution", default="800x600")
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--cache", default=os.path.join(ROOT, "cache", "takes"))
    ap.add_argument("--json", default=os.path.join(ROOT, "out", "bench.json"))
    ap.add_argument("--ablation", action="store_true",
                    help="4-camera runs with each robustness extension switched off / on")
    a = ap.parse_args(argv)
    if a.ablation:
        return ablation(a)
    res = tuple(int(v) for v in a.resolution.lower().split("x"))
    rows = []
    for motion in a.motions.split(","):
        take = ensure_take(a.cache, motion, res, a.frames)
        for nc in (int(v) for v in a.cameras.split(",")):
            idx = SUBSET4 if nc == 4 else tuple(range(nc))
            s = run_one(take, idx)
            s["motion"] = motion
            rows.append(s)
            print(f"{motion:5s} {nc} cams {res[0]}x{res[1]}: MPJPE {s['mpjpe_mm']:6.1f} mm, offset-removed "
                  f"{s['mpjpe_offset_removed_mm']:6.1f} mm, wrists/ankles {s['wrist_ankle_mm']:6.1f} mm, "
                  f"angles {s['angle_error_deg']:5.1f} deg, tracked {100 * s['tracked_fraction']:5.1f}%, "
                  f"{s['seconds_per_frame']:.2f} s/frame", flush=True)
    print()
    print(f"| motion | cameras | resolution | MPJPE (mm) | offset-removed (mm) | wrist+ankle (mm) | "
          f"angle (deg) | frames tracked | s/frame ({os.cpu_count()} cores) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for s in rows:
        print(f"| {s['motion']} | {s['cameras']} | {s['resolution'][0]}x{s['resolution'][1]} | "
              f"{s['mpjpe_mm']:.1f} | {s['mpjpe_offset_removed_mm']:.1f} | {s['wrist_ankle_mm']:.1f} | "
              f"{s['angle_error_deg']:.1f} | {100 * s['tracked_fraction']:.0f}% | {s['seconds_per_frame']:.2f} |")
    os.makedirs(os.path.dirname(a.json), exist_ok=True)
    from markerless_mocap.core.fileio import atomic_write_text
    atomic_write_text(a.json, json.dumps(rows, indent=1))
    return 0


ABLATION = (
    ("default (collisions on, recovery on)", {}),
    ("collisions off", {"collisions": False}),
    ("lost-frame recovery off", {"recover": False}),
    ("+ oriented-edge refinement", {"oriented_edges": True}),
)


def ablation(a):
    """What each extension contributes: the same takes with one switch changed."""
    from markerless_mocap.core.tracker import TrackerConfig
    res = tuple(int(v) for v in a.resolution.lower().split("x"))
    print("| motion | variant | MPJPE (mm) | wrist+ankle (mm) | frames lost | max penetration (cm) | s/frame |")
    print("|---|---|---|---|---|---|---|")
    for motion in a.motions.split(","):
        take = ensure_take(a.cache, motion, res, a.frames)
        for name, kw in ABLATION:
            s = run_one(take, SUBSET4, config=TrackerConfig(**kw))
            print(f"| {motion} | {name} | {s['mpjpe_mm']:.1f} | {s['wrist_ankle_mm']:.1f} | {len(s['lost'])} | "
                  f"{100 * s['max_penetration_m']:.1f} | {s['seconds_per_frame']:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
