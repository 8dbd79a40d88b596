"""The demo: make (or reuse) a 4-camera studio take, track it headless, write everything.

``cli.py demo [--out out] [--take DIR] [--motion arms] [--frames 40]``

Writes into the output folder: ``take.blend`` (cameras with the footage as backgrounds,
the cone-model armature keyed per frame), ``take.bvh``, ``take.fbx``, ``take.trc``,
``report.json`` and a visual report ``report.html`` (model contours over every camera,
per-frame error plots in pixels and in mm against the ground truth).
"""
import argparse
import json
import os
import warnings

import numpy as np

from ..core.errors import MocapInputError

HELP = "render (or reuse) a demo take, track it and write .blend, BVH, FBX, TRC and a report"
NEEDS_ADDON = True
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHIPPED = os.path.join(ROOT, "data", "demo_take")


def add_arguments(p):
    p.add_argument("--out", default="out", metavar="DIR")
    p.add_argument("--take", default=None, metavar="DIR", help="an existing studio take to use")
    p.add_argument("--motion", default="arms", choices=("arms", "walk", "kick"))
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--cameras", type=int, default=4)
    p.add_argument("--resolution", default="800x600")


def _take_dir(args):
    if args.take:
        if not os.path.isfile(os.path.join(args.take, "calib.toml")):
            raise MocapInputError(f"--take {args.take}: no calib.toml there (not a studio take)")
        return args.take
    if os.path.isfile(os.path.join(SHIPPED, "take.json")) and args.motion == "arms":
        return SHIPPED
    take = os.path.join(args.out, f"demo_take_{args.motion}")
    meta = os.path.join(take, "take.json")
    w, h = (int(v) for v in args.resolution.lower().split("x"))
    if os.path.isfile(meta):
        with open(meta) as f:
            m = json.load(f)
        if m.get("frames") == args.frames and list(m.get("resolution", [])) == [w, h] \
                and len(m.get("cameras", [])) == args.cameras:
            print(f"using the demo take already rendered in {take}")
            return take
    from ..studio.take import make_take
    print(f"rendering a {args.cameras}-camera {w}x{h} take of {args.frames} frames ({args.motion}) "
          f"into {take} (Cycles, CPU; a few minutes)...", flush=True)
    make_take(take, motion=args.motion, n_cameras=args.cameras, resolution=(w, h),
              frames=args.frames, seed=0)
    return take


def run(args):
    from . import track as track_cmd
    take = _take_dir(args)
    out = os.path.abspath(args.out)
    from ..core.calib_io import load_calibration
    cams = load_calibration(os.path.join(take, "calib.toml"))
    vids = [os.path.join(take, "videos", f"{c.name}.mp4") for c in cams]
    plates = [os.path.join(take, "plates", f"{c.name}.mp4") for c in cams]
    targs = argparse.Namespace(
        calib=[os.path.join(take, "calib.toml")], video=vids, plate=plates, frames=None,
        init_joints=os.path.join(take, "gt", "init_joints.json"), init=None, model=17, units="auto",
        no_blend=False, out=out, quiet=False)
    track_cmd.run(targs)
    # FBX from the written .blend
    import bpy
    from ..blender.export import export_fbx, find_body
    bpy.ops.wm.open_mainfile(filepath=os.path.join(out, "take.blend"))
    body = find_body(bpy.context.scene)
    export_fbx(os.path.join(out, "take.fbx"), body)
    summary = visual_report(take, out, cams, vids)
    print("\nresults:")
    for n in ("take.blend", "take.bvh", "take.fbx", "take.trc", "report.json", "report.html", "body_model.json"):
        print(f"  {os.path.join(out, n)}")
    print(f"MPJPE {summary['mpjpe_mm']:.1f} mm (offset-removed {summary['mpjpe_offset_removed_mm']:.1f} mm), "
          f"bone angles {summary['angle_error_deg']:.1f} deg, tracked {100 * summary['tracked_fraction']:.0f}% "
          f"of frames")
    return 0


def visual_report(take, out, cams, vids, n_overlay=3):
    """Overlays + plots + report.html; returns the accuracy summary."""
    import cv2

    from ..core import evaluate, report as rp, skeleton as sk
    from ..core.body import Body
    from ..core.trc import read_trc
    from ..core.video import FrameSource
    with open(os.path.join(out, "report.json")) as f:
        rep = json.load(f)
    est = read_trc(os.path.join(out, "take.trc"))
    gt = read_trc(os.path.join(take, "gt", "joints.trc"))
    frames = rep["frame_indices"]
    G = gt["positions"][frames]
    summ = evaluate.summary(est["positions"], G, rep["lost"], names=tuple(est["names"]))
    rep["accuracy"] = summ
    from ..core.fileio import atomic_write_text
    atomic_write_text(os.path.join(out, "report.json"), json.dumps(rep, indent=1))
    # re-create skeleton / poses for drawing from the BVH-independent data in the report
    body = Body.from_dict(rep["body"])
    skel = sk.Skeleton.from_lengths(rep["segment_lengths_m"])
    poses = [sk.Pose.from_vector(v) for v in rep["pose_vectors"]]
    figs = []
    os.makedirs(os.path.join(out, "report"), exist_ok=True)
    picks = sorted(set(np.linspace(0, len(frames) - 1, n_overlay).astype(int)))
    cone_conf = rep.get("cone_confidence") or [None] * len(frames)
    for k in picks:
        tiles = []
        cc = cone_conf[k]
        conf = None if cc is None else np.array([np.nan if cc.get(n) is None else cc[n] for n in body.names])
        for cam, v in zip(cams, vids):
            with FrameSource(v) as src:
                img = src.read(frames[k])
            t = rp.draw_model(img, skel, body, poses[k], cam, joints=est["positions"][k], gt=G[k],
                              confidence=conf)
            tiles.append(rp.crop_to_points(t, cam, G[k], margin=0.35))
        h = 480
        row = np.concatenate([cv2.resize(t, (int(t.shape[1] * h / t.shape[0]), h)) for t in tiles], axis=1)
        scale = min(1.0, 1800 / row.shape[1])
        row = cv2.resize(row, (int(row.shape[1] * scale), int(row.shape[0] * scale)))
        p = os.path.join("report", f"overlay_{frames[k]:04d}.png")
        rp.write_png(os.path.join(out, p), row)
        figs.append((f"frame {frames[k]}: model contours (visible: green, orange where the images support "
                     f"the cone under {rp.CONF_FAIR:g}, magenta under {rp.CONF_LOW:g}; hidden: grey), "
                     f"joints (blue), ground truth (red), every camera", p))
    idx = [frames.index(f) for f in rep["lost"]]
    p1 = os.path.join("report", "residual_px.png")
    rp.write_png(os.path.join(out, p1), rp.plot_series([rep["residual_px"]], ["median contour distance (px)"],
                                                       title="per-frame image residual (red bands: lost)",
                                                       ylabel="px", marks=idx))
    p2 = os.path.join("report", "error_mm.png")
    rp.write_png(os.path.join(out, p2), rp.plot_series([summ["per_frame_mm"]], ["MPJPE, 12 limb joints (mm)"],
                                                       title="per-frame joint error against ground truth",
                                                       ylabel="mm", marks=idx))
    figs = [("per-frame residual", p1), ("per-frame error", p2)] + figs
    conf = [[np.nan if v is None else v for v in row.values()] for row in rep.get("joint_confidence") or []]
    if conf:
        C = np.array(conf, float)
        p3 = os.path.join("report", "confidence.png")
        with warnings.catch_warnings():          # all-NaN rows (frames without a confidence)
            warnings.simplefilter("ignore", RuntimeWarning)
            series = [np.nanmin(C, 1), np.nanmean(C, 1)]
        rp.write_png(os.path.join(out, p3), rp.plot_series(series, ["lowest joint", "mean over the 15 joints"],
                                                           title="per-frame joint confidence (0-1)",
                                                           marks=idx))
        figs.insert(2, ("per-frame joint confidence (take_confidence.csv)", p3))
    table = {"take": os.path.abspath(take), "cameras": len(cams), "resolution": rep["resolution"],
             "frames": rep["frames"], "MPJPE (mm)": summ["mpjpe_mm"],
             "MPJPE offset-removed (mm)": summ["mpjpe_offset_removed_mm"],
             "wrist/ankle error (mm)": summ["wrist_ankle_mm"], "bone angle error (deg)": summ["angle_error_deg"],
             "tracked fraction": summ["tracked_fraction"], "lost frames": rep["lost"],
             "seconds per frame (median)": rep["seconds_per_frame"], "cores": rep.get("cpu_count")}
    rp.write_html(os.path.join(out, "report.html"), "Markerless Mocap: demo take", figs, table)
    return summ
