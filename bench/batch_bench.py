"""Benchmark of ``cli.py batch``: the same takes on a local cluster of 1 worker, then of 2
workers (more with ``--workers``), wall-clock seconds and their ratio, in one run.

    python bench/batch_bench.py [--takes DIR,DIR,... | --copies N] [--frames 0:10] [--work-actor-px PX]
                                [--workers 1,2] [--work out/batch_bench] [--json out/batch_bench.json]

``--takes``: studio take folders (``cli.py studio`` / bench/bench.py's cache: calib.toml,
videos/, plates/, gt/); default ``--copies`` copies of the shipped data/demo_take (the same
footage under several take names).  Each worker count tracks every take afresh into its own
folder (``--force``).  Prints the per-take table of each run and the ratio; a benchmark
prints figures, it never fails on a slow machine.  ``make bench-batch`` runs it.
"""
import argparse
import json
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEMO = os.path.join(ROOT, "data", "demo_take")


def take_table(name, take_dir):
    """A ``[[take]]`` of a studio take folder (its cameras: calib.toml's, videos/<cam>.mp4)."""
    sys.path.insert(0, ROOT)
    import _pkgalias
    _pkgalias.install()
    from markerless_mocap.core.calib_io import load_calibration
    cams = [c.name for c in load_calibration(os.path.join(take_dir, "calib.toml"))]

    def q(p):
        return json.dumps(p)
    lines = ["[[take]]", f"name = {q(name)}", f"calib = {q(os.path.join(take_dir, 'calib.toml'))}",
             "videos = [" + ", ".join(q(os.path.join(take_dir, "videos", c + ".mp4")) for c in cams) + "]"]
    if os.path.isdir(os.path.join(take_dir, "plates")):
        lines.append("plates = [" + ", ".join(q(os.path.join(take_dir, "plates", c + ".mp4")) for c in cams) + "]")
    lines.append(f"init = {q(os.path.join(take_dir, 'gt', 'init_joints.json'))}")
    if os.path.isfile(os.path.join(take_dir, "gt", "joints.trc")):
        lines.append(f"gt = {q(os.path.join(take_dir, 'gt', 'joints.trc'))}")
    return "\n".join(lines) + "\n"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--takes", default=None, help="comma-separated studio take folders")
    p.add_argument("--copies", type=int, default=4, help="takes made of data/demo_take (without --takes)")
    p.add_argument("--frames", default="0:10")
    p.add_argument("--work-actor-px", type=int, default=0)
    p.add_argument("--workers", default="1,2", help="worker counts to compare, comma-separated")
    p.add_argument("--work", default=os.path.join(ROOT, "out", "batch_bench"))
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    dirs = args.takes.split(",") if args.takes else [DEMO] * args.copies
    names = ([os.path.basename(d.rstrip("/")) for d in dirs] if args.takes else
             [f"demo{i + 1:02d}" for i in range(len(dirs))])
    if len(set(names)) != len(names):
        names = [f"{n}_{i + 1}" for i, n in enumerate(names)]
    os.makedirs(args.work, exist_ok=True)
    body = ""
    for n, d in zip(names, dirs):
        body += "\n" + take_table(n, d)
    results = {"takes": names, "take_dirs": dirs, "frames": args.frames, "work_actor_px": args.work_actor_px,
               "cpu_count": os.cpu_count(), "runs": []}
    for w in (int(x) for x in args.workers.split(",")):
        manifest = os.path.join(args.work, f"workers{w}.toml")
        with open(manifest, "w") as f:
            f.write(f'[defaults]\nframes = "{args.frames}"\nwork_actor_px = {args.work_actor_px}\n'
                    f'no_report = true\nout = "workers{w}"\n' + body)
        cmd = [sys.executable, os.path.join(ROOT, "cli.py"), "batch", manifest, "--workers", str(w), "--force",
               "--quiet"]
        print(f"$ {' '.join(cmd)}", flush=True)
        t0 = time.perf_counter()
        r = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        table = r.stdout[r.stdout.find("take  "):].strip()
        print(table, flush=True)
        print(f"{w} worker(s): {wall:.1f} s wall clock, exit code {r.returncode}\n", flush=True)
        if r.returncode != 0:
            print(r.stderr[-2000:], file=sys.stderr)
        summary = json.load(open(os.path.join(args.work, f"workers{w}_summary.json")))
        results["runs"].append({"workers": w, "wall_seconds": wall, "returncode": r.returncode,
                                "takes": summary["takes"]})
    base = results["runs"][0]["wall_seconds"]
    for run in results["runs"]:
        run["speedup"] = base / run["wall_seconds"]
    print(", ".join(f"{r['workers']} worker(s) {r['wall_seconds']:.1f} s" for r in results["runs"])
          + "; speed-up " + ", ".join(f"x{r['speedup']:.2f}" for r in results["runs"][1:])
          + f" ({len(names)} takes of {args.frames} frames, {os.cpu_count()} cores"
          + (f", load average {os.getloadavg()[0]:.1f}" if hasattr(os, "getloadavg") else "") + ")")
    if args.json:
        sys.path.insert(0, ROOT)
        import _pkgalias
        _pkgalias.install()
        from markerless_mocap.core.fileio import atomic_write_text
        atomic_write_text(args.json, json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
