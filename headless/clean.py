"""Clean the tracked motion of a .blend into a new action and save a NEW .blend.

``cli.py clean --blend take.blend --out cleaned.blend [--cutoff 6] [--lock-feet] [--tolerance-deg 0.5]``

Flip repair, Euler unwrapping, joint-limit report, zero-phase low-pass (``--cutoff`` for every
body part, or ``--cutoff-trunk / -head / -arms / -legs``; 0 = off), optional foot lock, key
reduction to ``--tolerance-deg`` / ``--tolerance-mm``.  The raw action stays in the file (fake
user); the armature plays the new "<action> clean".  ``--in-place`` overwrites --blend
(atomically) instead of writing --out.
"""
import os

from ..core.errors import MocapInputError
from .export import body_object, open_blend

HELP = "clean the tracked motion (flips, filter, foot lock, key reduction) into a new action"
NEEDS_ADDON = True


def add_arguments(p):
    p.add_argument("--blend", required=True, metavar="take.blend")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--out", metavar="cleaned.blend")
    g.add_argument("--in-place", action="store_true", help="overwrite --blend")
    p.add_argument("--cutoff", type=float, default=6.0, help="low-pass cutoff (Hz) of every part, 0 = off")
    for part in ("trunk", "head", "arms", "legs"):
        p.add_argument(f"--cutoff-{part}", type=float, default=None, help=f"cutoff (Hz) of the {part}")
    p.add_argument("--lock-feet", action="store_true")
    p.add_argument("--tolerance-deg", type=float, default=0.5)
    p.add_argument("--tolerance-mm", type=float, default=1.0)
    p.add_argument("--no-flips", action="store_true", help="skip the flip repair")
    p.add_argument("--object", default=None)
    p.add_argument("--action", default=None)


def save_blend(path):
    import bpy

    from ..core.fileio import atomic_path
    path = os.path.abspath(path)
    with atomic_path(path) as tmp:
        os.remove(tmp)     # saved over an existing file, Blender would leave it as a .blend1 backup
        bpy.ops.wm.save_as_mainfile(filepath=tmp, copy=True, compress=False)
    return path


def run(args):
    from ..blender import clean as bc
    out = os.path.abspath(args.blend if args.in_place else args.out)
    if not args.in_place and out == os.path.abspath(args.blend):
        raise MocapInputError(f"--out {args.out} is --blend: use --in-place to overwrite it")
    scene = open_blend(args.blend)
    obj = body_object(scene, args.blend, args.object, args.action)
    cut = {p: (getattr(args, f"cutoff_{p}") if getattr(args, f"cutoff_{p}") is not None else args.cutoff)
           for p in ("trunk", "head", "arms", "legs")}
    opts = bc.CleanOptions(repair_flips=not args.no_flips, lock_feet=args.lock_feet,
                           tolerance_deg=args.tolerance_deg, tolerance_mm=args.tolerance_mm,
                           **{f"cutoff_{k}": v for k, v in cut.items()})
    rep = bc.clean_action(obj, opts)
    save_blend(out)
    print("clean: " + rep.text())
    print(f"clean: wrote {out}")
    return 0
