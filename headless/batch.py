"""Track the takes of a manifest on Dask: a local cluster, or one started elsewhere.

``cli.py batch MANIFEST [--workers N] [--scheduler tcp://HOST:8786] [--force]``

MANIFEST is TOML: an optional ``[defaults]`` table, then one ``[[take]]`` table per take with
``name``, ``calib``, ``videos`` (calibration order, or a table camera = path) and optionally
``plates``, ``frames`` ("A:B"), ``init`` ("auto", "detect" or a joints JSON as --init-joints
reads), ``body_model``, ``offsets``, ``fps``, ``gt`` (a ground-truth TRC: MPJPE in the
summary) and ``out`` (the take's folder; default ``<[defaults] out>/<name>``, and
``<manifest>_out/<name>`` without one).  Any other key is a ``track`` switch by its long name
(``work_actor_px = 300``, ``no_blend = true``).  Relative paths are relative to the manifest.
Each take's folder gets what ``cli.py track`` writes, its ``report.json`` a ``batch`` entry
(the fingerprint of its inputs and settings, the MPJPE against ``gt``).

One take is one Dask task, run as a tracker process of its own (bpy is not thread-safe;
``headless/batch_task.py``).  Without ``--scheduler`` a local cluster of N workers runs in
this process (threads, each supervising one tracker process at a time: nothing to start).
With ``--scheduler`` the takes go to a cluster started with ``dask scheduler`` and ``dask
worker`` in this project's Python environment on machines that see the manifest's paths
(and the repository) at the same places; ``--python`` names the workers' Python if its path
differs.  A take whose worker dies is handed to another worker by the scheduler (up to its
``distributed.scheduler.allowed-failures`` times, default 3); a tracker killed under a living
worker is retried twice.  A take whose outputs are done with the same inputs and settings is
skipped (``--force``: track it again).  A take that fails (a bad video, a refused
calibration) is reported with its error and the others go on.  At the end a table (take,
frames, lost, s/frame, MPJPE, status) and its JSON, ``<manifest>_summary.json`` beside the
manifest (``--summary PATH``).  Exit code 0 when every take is done, 1 when one failed, 2
for a manifest refused before anything ran.
"""
import argparse
import dataclasses
import glob
import json
import os
import pickle
import shutil
import sys
import threading
import time

from ..core import batch as B
from ..core.errors import MocapInputError

HELP = "track the takes of a TOML manifest on Dask (local or a cluster), resumable"
NEEDS_ADDON = False
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

def add_arguments(p):
    p.add_argument("manifest", metavar="MANIFEST", help="TOML manifest: [defaults], then [[take]] tables")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local cluster: N workers, each tracking one take at a time (default: the core count)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a running Dask scheduler (tcp://HOST:8786, started with `dask scheduler`; "
                        "workers: `dask worker ADDRESS` in this project's Python environment)")
    p.add_argument("--python", default=None, metavar="PATH",
                   help="the Python (with bpy) that tracks each take on the workers (default: this one)")
    p.add_argument("--force", action="store_true", help="track every take again, even those already done")
    p.add_argument("--summary", default=None, metavar="FILE",
                   help="the summary JSON (default: <manifest>_summary.json beside the manifest)")
    p.add_argument("--quiet", action="store_true", help="no per-frame progress lines")


def known_switches():
    """``{dest: is_flag}`` of the ``track`` options a manifest key may set."""
    p = track_parser()
    return {a.dest: isinstance(a, (argparse._StoreTrueAction, argparse._StoreFalseAction))
            for a in p._actions if a.dest not in ("help",)}


def tracker_command(python=None):
    """The command (without the take's JSON) of a tracker process: this Python (it has bpy)
    or ``python``; inside Blender, Blender itself in the background, the running session's
    ``sys.path`` passed on (the extension's wheels)."""
    bpy = sys.modules.get("bpy")
    binary = getattr(getattr(bpy, "app", None), "binary_path", "") if bpy else ""
    if binary and python is None:
        return [binary, "-b", "--factory-startup", "--python-exit-code", "1", "--python-expr", B.BOOTSTRAP,
                "--", ROOT, "batch_child"], {"MOCAP_BATCH_PATHS": os.pathsep.join(p for p in sys.path if p)}
    return [python or sys.executable, "-c", B.BOOTSTRAP, "--", ROOT, "batch_child"], {}


class _Parser(argparse.ArgumentParser):
    """``track``'s parser refusing with MocapInputError instead of exiting."""

    def error(self, message):
        raise MocapInputError(message)


def track_parser():
    from . import track
    p = _Parser(prog="track", add_help=False)
    track.add_arguments(p)
    return p


def load(manifest):
    """The manifest's takes, checked against ``track``'s options: unknown keys, and values its
    parser refuses (``model = 18``), are refused naming the take before anything runs."""
    takes = B.load_manifest(manifest, known_switches())
    parser = track_parser()
    for take in takes:
        try:
            parser.parse_args(B.track_argv(take, take.out))
        except MocapInputError as e:
            raise MocapInputError(f"manifest {os.path.abspath(manifest)}, take {take.name!r}: {e}") from None
    return takes


def _dashboard_note(client):
    """The dashboard's address, or why there is none: it needs bokeh where the scheduler runs
    (without it the scheduler still lists a "dashboard" service, serving no dashboard)."""
    try:
        bokeh = client.run_on_scheduler(lambda: __import__("importlib.util").util.find_spec("bokeh") is not None)
    except Exception:  # noqa: BLE001 - only informative
        bokeh = None
    if bokeh is False:
        return ("Dask dashboard: none (bokeh is not installed where the scheduler runs: "
                "`pip install bokeh` there to get it)")
    if "dashboard" in client.scheduler_info().get("services", {}):
        return f"Dask dashboard: {client.dashboard_link}"
    return "Dask dashboard: none (the scheduler serves none)"


class _Progress:
    """Terminal lines: one per frame of each take (unless quiet), one per finished take."""

    def __init__(self, total, quiet=False):
        self.total, self.quiet, self.finished = total, quiet, 0
        self.starts = {}                     # take -> tracker processes started (a retry: 2)
        self.lock = threading.Lock()

    def say(self, text):
        with self.lock:
            print(f"[{self.finished}/{self.total}] {text}", flush=True)

    def event(self, event):
        msg = event[1] if isinstance(event, tuple) else event
        if msg.get("event") == "start":
            with self.lock:
                self.starts[msg["take"]] = self.starts.get(msg["take"], 0) + 1
                again = " again" if self.starts[msg["take"]] > 1 else ""
            self.say(f"{msg['take']}: started{again} on {msg.get('worker')}")
        elif msg.get("event") == "frame" and not self.quiet:
            of = f"/{msg['of']}" if msg.get("of") else ""
            self.say(f"{msg['take']}: frame {msg['frame']} ({msg['done']}{of})")

    def finished_take(self, row):
        with self.lock:
            self.finished += 1
        extra = ""
        if row.get("seconds_per_frame") is not None:
            extra = f", {row['frames']} frames, {row['seconds_per_frame']:.2f} s/frame, lost {row['lost']}"
        if row.get("error"):
            extra = f": {row['error']}"
        self.say(f"{row['take']}: {row['status']}{extra}")


def _frames_total(take):
    if not take.frames:
        return None
    a, _, b = take.frames.partition(":")
    try:
        return int(b) - int(a or 0) if b else None
    except ValueError:
        return None


def _cleanup(takes):
    """Remove what killed tracker processes left: their temporary folders beside the takes'."""
    for take in takes:
        pattern = os.path.join(glob.escape(os.path.dirname(take.out)),
                               f".{glob.escape(os.path.basename(take.out))}.batch-*")
        for d in glob.glob(pattern):
            shutil.rmtree(d, ignore_errors=True)


def _start(args, n_todo):
    """``(client, cluster or None)``."""
    import dask
    from distributed import Client, LocalCluster
    if args.scheduler:
        try:
            return Client(args.scheduler, timeout="20s"), None
        except (OSError, TimeoutError) as e:
            raise MocapInputError(f"--scheduler {args.scheduler}: no Dask scheduler answers there ({e})") from e
    n = args.workers or os.cpu_count() or 1
    if n < 1:
        raise MocapInputError(f"--workers {n}: give 1 or more")
    dask.config.set({"distributed.scheduler.allowed-failures": 3})
    cluster = LocalCluster(n_workers=min(n, max(n_todo, 1)), threads_per_worker=1, processes=False,
                           dashboard_address=":8787", silence_logs=40)
    return Client(cluster), cluster


def run(args):
    takes = load(args.manifest)
    try:
        import cloudpickle
        import distributed  # noqa: F401
    except ImportError as e:
        raise MocapInputError(f"batch needs Dask distributed: pip install \"dask[distributed]\" ({e})") from e
    from . import batch_task
    cloudpickle.register_pickle_by_value(batch_task)
    summary_file = os.path.abspath(args.summary) if args.summary else B.summary_path(args.manifest)
    rows = {}
    todo = []
    for take in takes:
        status, text = B.take_status(take)
        if status == "done" and not args.force:
            rows[take.name] = B.summary_row(take, "skipped")
            print(f"{take.name}: already done (same inputs and settings), skipped: {take.out}", flush=True)
        else:
            todo.append(take)
    progress = _Progress(len(takes), quiet=args.quiet)
    progress.finished = len(rows)
    t0 = time.perf_counter()
    extra = {"workers": None, "scheduler": args.scheduler}
    if todo:
        command, env = tracker_command(args.python)
        client, cluster = _start(args, len(todo))
        try:
            info = client.scheduler_info()
            extra["workers"] = len(info.get("workers", {}))
            where = args.scheduler or "a local cluster"
            print(f"{len(todo)} of {len(takes)} takes to track on {where} ({extra['workers']} workers)", flush=True)
            print(_dashboard_note(client), flush=True)
            if not extra["workers"]:
                print(f"no worker yet: the takes wait for workers (`dask worker {args.scheduler}`)", flush=True)
            if args.scheduler:
                try:
                    n = client.run_on_scheduler(lambda dask_scheduler: dask_scheduler.allowed_failures)
                    print(f"a take whose worker dies goes to another worker up to {n} times "
                          f"(the scheduler's distributed.scheduler.allowed-failures)", flush=True)
                except Exception:  # noqa: BLE001 - only informative
                    pass
            client.subscribe_topic(batch_task.TOPIC, progress.event)
            futures = {}
            for take in todo:
                payload = json.dumps(dataclasses.asdict(take))
                key = f"take-{take.name}-{B.take_hash(take)[:10]}"
                call = batch_task.Call(take.name, command, payload, _frames_total(take), env)
                fut = client.submit(pickle.loads, cloudpickle.dumps(call), key=key, retries=2, pure=False)
                futures[fut] = take
            from distributed import as_completed
            for fut in as_completed(list(futures)):
                take = futures[fut]
                result = fut.exception() if fut.status == "error" else fut.result()
                if isinstance(result, BaseException):   # KilledWorker, or a tracker killed 3 times
                    row = B.summary_row(take, "failed", error=f"{type(result).__name__}: {result}")
                elif result["status"] == "done":
                    row = B.summary_row(take, "done")
                    row["worker"] = result.get("worker")
                else:
                    row = B.summary_row(take, "failed", error=result.get("error"))
                    row["log_tail"] = result.get("tail", [])[-20:]
                row["attempts"] = progress.starts.get(take.name)
                rows[take.name] = row
                progress.finished_take(row)
            try:
                client.unsubscribe_topic(batch_task.TOPIC)
            except Exception:  # noqa: BLE001
                pass
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
            _cleanup(todo)
    ordered = [rows[t.name] for t in takes]
    extra["wall_seconds"] = time.perf_counter() - t0
    B.write_summary(summary_file, args.manifest, ordered, extra)
    print()
    print(B.format_table(ordered))
    print(f"\nsummary: {summary_file}")
    return 1 if any(r["status"] == "failed" for r in ordered) else 0


def main(argv):
    """``batch`` run from :data:`core.batch.BOOTSTRAP` (the Blender panel's subprocess): exit
    codes as ``cli.py``'s."""
    p = argparse.ArgumentParser(prog="batch", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    try:
        args = p.parse_args(argv)
    except SystemExit as ex:
        return int(ex.code or 0)
    try:
        return run(args)
    except MocapInputError as ex:
        print(f"error: {ex}", file=sys.stderr, flush=True)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr, flush=True)
        return 130
