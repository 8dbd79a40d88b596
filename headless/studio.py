"""Render a synthetic studio take (actor, room, cameras) with exact ground truth.

``cli.py studio --motion arms --cameras 4 --resolution 800x600 --frames 48 --fps 30 --seed 0
--height 1.75 --girth 1.0 [--arm-scale 1] [--leg-scale 1] [--rig calib.toml | --rig-from-scene]
[--samples N] [--lighting studio|dim|hard] [--clothes black|dark_grey|white|floor|wall|bare]
[--skin 1..6] [--distractors N] [--plate-distractors N] --out DIR``

Writes DIR/calib.toml, DIR/videos/camNN.mp4, DIR/plates/camNN.mp4, DIR/gt/joints.trc,
DIR/gt/angles.json, DIR/gt/init_joints.json and DIR/take.json (see ``studio/take.py``).
"""
import json
import os

from ..core.errors import MocapInputError

HELP = "render a synthetic multi-camera take with ground truth (Cycles)"
NEEDS_ADDON = False


def _resolution(text):
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise MocapInputError(f"--resolution {text!r}: expected WIDTHxHEIGHT, e.g. 800x600") from None
    if w < 16 or h < 16:
        raise MocapInputError(f"--resolution {text!r}: width and height must be at least 16")
    return (w, h)


def add_arguments(parser):
    from ..studio.motions import MOTIONS
    parser.add_argument("--motion", choices=sorted(MOTIONS), default="arms", help="motion (default: arms)")
    parser.add_argument("--cameras", type=int, default=4, help="cameras generated on a ring (default 4)")
    parser.add_argument("--resolution", default="800x600", metavar="WxH", help="image size (default 800x600)")
    parser.add_argument("--frames", type=int, default=48, help="motion length in frames (default 48)")
    parser.add_argument("--fps", type=float, default=30.0, help="frame rate (default 30)")
    parser.add_argument("--seed", type=int, default=0, help="seed of everything random (default 0)")
    parser.add_argument("--height", type=float, default=1.75, help="actor stature, metres (default 1.75)")
    parser.add_argument("--girth", type=float, default=1.0, help="actor girth scale (default 1)")
    parser.add_argument("--arm-scale", type=float, default=1.0, help="arm length scale (default 1)")
    parser.add_argument("--leg-scale", type=float, default=1.0, help="leg length scale (default 1)")
    src = parser.add_mutually_exclusive_group()
    src.add_argument("--rig", default=None, metavar="CALIB", help="render through these calibrated cameras")
    src.add_argument("--rig-from-scene", action="store_true",
                     help="use the rig cameras of the open .blend's scene (inside Blender)")
    parser.add_argument("--samples", type=int, default=None, help="Cycles samples (default: studio default)")
    from ..studio.actor import CLOTHES
    from ..studio.room import LIGHTINGS
    parser.add_argument("--lighting", choices=LIGHTINGS, default="studio",
                        help="studio (default), dim (one ceiling lamp) or hard (a low sharp sun, long shadows)")
    parser.add_argument("--clothes", choices=CLOTHES, default=None,
                        help="clothes against the background (default: seeded colours)")
    parser.add_argument("--skin", type=float, default=None, metavar="1..6",
                        help="skin type, 1 very light .. 6 very dark (default: seeded)")
    parser.add_argument("--distractors", type=int, default=0, metavar="N",
                        help="people walking in the background of the take, not in the plates")
    parser.add_argument("--plate-distractors", type=int, default=0, metavar="N",
                        help="people walking in the background of the take and the plates")
    parser.add_argument("--out", required=True, metavar="DIR", help="take folder to write")


def run(args):
    from ..studio.actor import ActorParams
    from ..studio.take import make_take
    rig = None
    if args.rig:
        if not os.path.isfile(args.rig):
            raise MocapInputError(f"--rig {args.rig!r}: calibration file does not exist")
        rig = args.rig
    elif args.rig_from_scene:
        import bpy
        rig = bpy.context.scene
    actor = ActorParams(height=args.height, girth=args.girth, arm_scale=args.arm_scale,
                        leg_scale=args.leg_scale, seed=args.seed)

    def progress(f, msg):
        print(f"studio: {100 * f:5.1f} % {msg}", flush=True)
    s = make_take(args.out, motion=args.motion, n_cameras=args.cameras, resolution=_resolution(args.resolution),
                  frames=args.frames, fps=args.fps, seed=args.seed, actor=actor, rig=rig,
                  samples=args.samples, progress=progress, lighting=args.lighting, clothes=args.clothes,
                  skin=args.skin, distractors=args.distractors, plate_distractors=args.plate_distractors)
    print(f"studio: take written to {s['out_dir']}: {len(s['cameras'])} cameras, {s['frames']} frames, "
          f"{s['seconds']['render_per_frame']:.2f} s per rendered frame, {s['seconds']['total']:.1f} s in all")
    print(json.dumps(s["seconds"]))
    return 0
