"""Blender's Track against the command line, back to back on the same take:
``python bench/blender_speed.py [--take data/demo_take] [--frames 20] [--rounds 2]``.

Each round tracks the take's first ``--frames`` frames twice, alternately: ``cli.py track``
in a subprocess (from the take's joints file, plates beside the videos), then Blender's
Import Rig, Import Footage, Build Body, Initialise Pose (from the same joints file) and
Track in this process (``bpy``, background mode: the operator runs its job blocking, as a
headless Blender does).  Prints, per round, the seconds each took to track (the command
line's tracking loop as its report.json gives it, ``wall_seconds``; Blender's Track
operator from its call to its return, keys written), the ratio Blender / command line,
and whether the poses agree.  A benchmark
prints figures; it never fails on a slow machine.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
import _pkgalias  # noqa: E402

_pkgalias.install()

import numpy as np  # noqa: E402


def cli_run(take, cams, frames, out):
    args = [sys.executable, os.path.join(ROOT, "cli.py"), "track", "--calib", os.path.join(take, "calib.toml"),
            "--init-joints", os.path.join(take, "gt", "init_joints.json"), "--frames", f"0:{frames}",
            "--no-blend", "--no-report", "--quiet", "--out", out]
    for c in cams:
        args += ["--video", os.path.join(take, "videos", f"{c}.mp4"), "--plate", os.path.join(take, "plates", f"{c}.mp4")]
    r = subprocess.run(args, capture_output=True, text=True, cwd=ROOT)
    if r.returncode != 0:
        raise SystemExit(f"cli.py track failed:\n{r.stderr[-2000:]}")
    with open(os.path.join(out, "report.json"), encoding="utf-8") as f:
        rep = json.load(f)
    return float(rep["wall_seconds"]), np.array(rep["pose_vectors"])


def blender_run(take, frames):
    import bpy
    mod = _pkgalias.load_addon()
    from markerless_mocap.operators import track as op_module
    bpy.ops.wm.read_homefile(use_empty=True)
    mod.register()
    try:
        init = os.path.join(take, "gt", "init_joints.json")
        assert bpy.ops.mocap.import_rig(filepath=os.path.join(take, "calib.toml")) == {'FINISHED'}
        assert bpy.ops.mocap.import_footage(directory=os.path.join(take, "videos")) == {'FINISHED'}
        assert bpy.ops.mocap.build_body(proportions='FILE', filepath=init) == {'FINISHED'}
        assert bpy.ops.mocap.initialise(source='FILE', filepath=init) == {'FINISHED'}
        jobs = []
        make = op_module.make_job

        def keep(*a, **k):
            jobs.append(make(*a, **k))
            return jobs[-1]
        op_module.make_job = keep
        f0 = bpy.context.scene.frame_start
        t0 = time.perf_counter()
        try:
            assert bpy.ops.mocap.track(use_custom_range=True, frame_start=f0, frame_end=f0 + frames - 1) == {'FINISHED'}
        finally:
            op_module.make_job = make
        wall = time.perf_counter() - t0
        return wall, np.array([p.as_vector() for p in jobs[0].poses])
    finally:
        mod.unregister()       # (bpy deadlocks at exit while add-on classes stay registered)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--take", default=os.path.join(ROOT, "data", "demo_take"))
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=2)
    a = ap.parse_args(argv)
    take = os.path.abspath(a.take)
    cams = json.load(open(os.path.join(take, "take.json"), encoding="utf-8"))["cameras"]
    print("| round | command line: wall s (s/frame) | Blender Track: wall s (s/frame) | ratio | same poses |")
    print("|---|---|---|---|---|")
    for k in range(a.rounds):
        with tempfile.TemporaryDirectory() as tmp:
            cwall, cposes = cli_run(take, cams, a.frames, os.path.join(tmp, "out"))
        bwall, bposes = blender_run(take, a.frames)
        same = cposes.shape == bposes.shape and bool(np.allclose(cposes, bposes, atol=1e-6))
        print(f"| {k + 1} | {cwall:.1f} ({cwall / a.frames:.2f}) | {bwall:.1f} ({bwall / a.frames:.2f}) | "
              f"{bwall / cwall:.2f} | {same} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
