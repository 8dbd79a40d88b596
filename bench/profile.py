"""Where a tracked frame's time goes: ``python bench/profile.py [track options]``.

Runs ``cli.py track`` in this process (same options; ``--out`` defaults to a temporary
folder) with a timer around each stage of the pipeline, then prints one table: per stage,
the calls, the total seconds and the milliseconds per tracked frame.

    python bench/profile.py --calib data/demo_take/calib.toml \\
        --video data/demo_take/videos/cam01.mp4 ... --init-joints data/demo_take/gt/init_joints.json --frames 0:10

Stages nest (``features, all cameras`` holds ``grabCut`` ...; ``a frame's fit`` holds the LM
and the hypotheses), so the column does not add up.  The per-camera feature stages run on
two threads: their seconds are summed over the threads and may exceed the wall time they
took.  The next frame's images and cues (decoding, the segmenter, the background
probability, the edge strength: ``core.pipeline.frame_cues``) are computed on a third
thread while a frame is fitted, so on the second core; only the first frame computes them
inside ``observe``.  The first frame carries the start (sizing, the detector's start, the
rig check).
"""
import argparse
import functools
import os
import shutil
import sys
import tempfile
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
import _pkgalias  # noqa: E402

_pkgalias.install()
PKG = "markerless_mocap"

#: (label, module, qualified name) of each timed stage, in the order printed
STAGES = (
    ("decode a frame (one camera)", "core.video", "FrameSource.read"),
    ("resize to the working resolution", "core.video", "ScaledSource.read"),
    ("next frame's cues, read ahead during the fit", "core.pipeline", "frame_cues"),
    ("features, all cameras (observe)", "core.pipeline", "observe"),
    ("  model priors (projection masks)", "core.pipeline", "model_priors"),
    ("  person segmenter (one camera)", "core.detector", "PersonDetector.detect"),
    ("  background probability", "core.features", "BackgroundModel.foreground_probability"),
    ("  silhouette around the model", "core.features", "prior_silhouette"),
    ("    grabCut", "core.features", "_grabcut"),
    ("  silhouette from the background", "core.features", "silhouette"),
    ("  colour edges", "core.features", "color_edges"),
    ("  chamfer map", "core.features", "chamfer_map"),
    ("  silhouette contour + outside distance", "core.pipeline", "silhouette_contour"),
    ("  outside distance", "core.pipeline", "outside_distance"),
    ("first frame (initialise)", "core.tracker", "Tracker.initialise"),
    ("a frame's fit (track)", "core.tracker", "Tracker.track"),
    ("  Levenberg-Marquardt", "core.cost", "levenberg_marquardt"),
    ("    cost: residuals + Jacobians", "core.cost", "ChamferCost.__call__"),
    ("      visible rim samples (rims + visibility)", "core.cost", "visible_rim_samples_all"),
    ("  evaluate a pose (lost test)", "core.tracker", "Tracker.evaluate"),
    ("  mirror / folded-arm hypotheses", "core.tracker", "Tracker.try_flips"),
    ("  recovery of a lost frame", "core.tracker", "Tracker.recover"),
    ("  re-initialisation", "core.tracker", "Tracker.reinitialise"),
    ("joint confidence", "core.confidence", "frame_confidence"),
    ("rig check (before the first frame)", "core.pipeline", "check_rig"),
    ("detector start (--init detect)", "core.detector", "detect_start_joints"),
    ("background models (before the first frame)", "core.pipeline", "background_models"),
)


class Timers:
    def __init__(self):
        self.lock = threading.Lock()
        self.total = {}
        self.calls = {}

    def wrap(self, label, fn):
        @functools.wraps(fn)
        def timed(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                dt = time.perf_counter() - t0
                with self.lock:
                    self.total[label] = self.total.get(label, 0.0) + dt
                    self.calls[label] = self.calls.get(label, 0) + 1
        timed.__wrapped_for_profile__ = fn
        return timed


def instrument(timers):
    """Wrap every stage where it is defined and wherever a module of the package holds it
    (``from .features import compute_features`` binds the function into the importer).
    Returns the stages found (a renamed function is reported, not silently skipped)."""
    import importlib
    found, missing = [], []
    for label, mod_name, qual in STAGES:
        mod = importlib.import_module(f"{PKG}.{mod_name}")
        owner, _, name = qual.rpartition(".")
        holder = getattr(mod, owner) if owner else mod
        fn = getattr(holder, name, None)
        if fn is None:
            missing.append(f"{mod_name}.{qual}")
            continue
        w = timers.wrap(label, fn)
        setattr(holder, name, w)
        if not owner:
            for m in list(sys.modules.values()):
                if getattr(m, "__name__", "").startswith(PKG) and getattr(m, name, None) is fn:
                    setattr(m, name, w)
        found.append(label)
    return found, missing


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    from markerless_mocap.headless import track as track_cmd
    p = argparse.ArgumentParser(prog="bench/profile.py", description=__doc__.split("\n\n")[0])
    track_cmd.add_arguments(p)
    if "--out" not in argv:
        tmp = tempfile.mkdtemp(prefix="profile-")
        argv += ["--out", os.path.join(tmp, "out")]
    else:
        tmp = None
    if "--quiet" not in argv:
        argv.append("--quiet")
    args = p.parse_args(argv)
    # import everything the run will use before wrapping, so every binding is seen
    import markerless_mocap.core.autoinit  # noqa: F401
    import markerless_mocap.core.confidence  # noqa: F401
    import markerless_mocap.core.detector  # noqa: F401
    import markerless_mocap.core.rig_refine  # noqa: F401
    timers = Timers()
    found, missing = instrument(timers)
    t0 = time.perf_counter()
    try:
        track_cmd.run(args)
    finally:
        wall = time.perf_counter() - t0
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)
    import json
    rep = None
    out = args.out
    if tmp is None and os.path.isfile(os.path.join(out, "report.json")):
        with open(os.path.join(out, "report.json")) as f:
            rep = json.load(f)
    frames = timers.calls.get("a frame's fit (track)", 0) + timers.calls.get("first frame (initialise)", 0)
    frames = max(frames, 1)
    print(f"\n{frames} frames, {wall:.1f} s wall in all ({wall / frames:.2f} s per frame, start and "
          f"outputs included); {os.cpu_count()} cores")
    print("| stage | calls | s | ms / frame |")
    print("|---|---|---|---|")
    for label, _, _ in STAGES:
        if label not in found or label not in timers.total:
            continue
        s = timers.total[label]
        print(f"| {label.strip()}{' (nested)' if label.startswith('  ') else ''} | {timers.calls[label]} | "
              f"{s:.2f} | {1000 * s / frames:.0f} |")
    if missing:
        print("not found (renamed?): " + ", ".join(missing), file=sys.stderr)
    if rep:
        print(f"report: {rep['frames']} frames, lost {len(rep['lost'])}, median {rep['seconds_per_frame']:.2f} s/frame")
    return 0


if __name__ == "__main__":
    sys.exit(main())
