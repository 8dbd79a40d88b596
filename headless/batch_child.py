"""The tracker process of one batch take (started by ``headless/batch_task.py``).

``main([take_json])``: the take (``core.batch.Take`` as JSON) is tracked by ``track``'s own
``run`` into a temporary folder beside the take's output folder; its ``report.json`` gets the
``batch`` entry (the inputs' fingerprint, and the MPJPE when the take has ground truth); then
the folder is swapped into place whole (``core.batch.commit_folder``).  A failure leaves the
output folder as it was.  Exit codes as ``cli.py``'s: 2 for a refused input (``error:``
line), 1 for an unexpected error (traceback).

Run through :data:`core.batch.BOOTSTRAP` (``python -c`` with the bpy module, or
``blender -b --python-expr``), which makes the add-on's folder importable as a package.
"""
import argparse
import importlib.util
import json
import os
import shutil
import sys
import threading
import time
import traceback

from ..core.batch import Take, commit_folder, stamp_report, take_accuracy, take_inputs, track_argv, work_folder
from ..core.errors import MocapInputError

PACKAGE = __package__.rpartition(".")[0]
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _watch_parent():
    """End this process when the worker that started it dies (POSIX: the parent id changes
    when a process is orphaned).  Linux also has the worker's PR_SET_PDEATHSIG."""
    want = os.environ.get("MOCAP_PARENT_PID")
    if not want or os.name != "posix":
        return

    def watch():
        while True:
            if os.getppid() != int(want):
                os._exit(137)
            time.sleep(0.5)
    threading.Thread(target=watch, daemon=True, name="mocap-parent-watch").start()


def _register_addon():
    """Register the add-on (operators, ``scene.mocap``: ``track`` writes take.blend with
    them) unless it is already; returns the module to unregister, or None."""
    import bpy
    if hasattr(bpy.types, "MOCAP_OT_import_rig") and hasattr(bpy.types.Scene, "mocap"):
        return None
    mod = sys.modules.get(PACKAGE)
    if mod is None or not hasattr(mod, "register"):
        spec = importlib.util.spec_from_file_location(PACKAGE, os.path.join(ROOT, "__init__.py"),
                                                      submodule_search_locations=[ROOT])
        mod = importlib.util.module_from_spec(spec)
        sys.modules[PACKAGE] = mod
        spec.loader.exec_module(mod)
    mod.register()
    return mod


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise MocapInputError(f"the take's track options: {message}")


def track_one(take):
    """Track ``take`` into a temporary folder and swap it in; returns the stamped report."""
    from . import track
    inputs = take_inputs(take)
    tmp = work_folder(take)
    try:
        inner = os.path.join(tmp, "out")        # track's own temporary folder goes into tmp too
        parser = _Parser(prog="track")
        track.add_arguments(parser)
        args = parser.parse_args(track_argv(take, inner))
        t0 = time.perf_counter()
        track.run(args)
        accuracy = take_accuracy(take, inner)
        report = stamp_report(inner, take, inputs, {"accuracy": accuracy,
                                                     "wall_seconds": time.perf_counter() - t0})
        commit_folder(inner, take.out)
        return report
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv):
    """Exit code of tracking the take ``argv[0]`` (JSON)."""
    _watch_parent()
    addon = None
    try:
        take = Take(**json.loads(argv[0]))
        addon = _register_addon()
        report = track_one(take)
        acc = (report.get("batch") or {}).get("accuracy")
        print(f"batch: take {take.name} written to {take.out}"
              + (f", MPJPE {acc['mpjpe_mm']:.1f} mm" if acc else ""), flush=True)
        return 0
    except MocapInputError as ex:
        print(f"error: {ex}", file=sys.stderr, flush=True)
        return 2
    except Exception:  # noqa: BLE001 - reported with its traceback, the batch goes on
        traceback.print_exc()
        return 1
    finally:
        if addon is not None:
            try:
                addon.unregister()
            except Exception:  # noqa: BLE001
                traceback.print_exc()
