"""The panel's Batch section: a manifest's takes and their status, the batch run in a
background process, a finished take brought into the scene.

* :func:`load` reads the manifest (``core.batch``) and each take's status from its outputs'
  fingerprint (done / not done / changed / missing input); the rows are kept here for the
  panel to draw.
* :func:`start` runs the batch (``headless/batch.py``, the command line's ``batch``) in a
  process of its own, never in this Blender: tracking resets the Blender session to write
  each take's .blend, and the batch runs Dask.  The process is the Python of
  :func:`batch_python` (the add-on's development environment, which has bpy as a module and
  dask[distributed]), else Blender itself in the background when its Python can import Dask
  (``pip install "dask[distributed]"`` into Blender's Python: the extension zip does not
  bundle it, see docs/architecture.md).  Its output goes to ``<manifest>_batch.log``; a
  timer refreshes the rows while it runs.
* :func:`import_take` appends a finished take's objects (the armature and the cameras) from
  its ``take.blend`` into a collection of the take's name, or imports its BVH when the take
  was tracked without a .blend.
"""
import importlib.util
import os
import subprocess
import sys

import bpy

from ..core import batch as B
from ..core.errors import MocapInputError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: seconds between two refreshes of the rows while a batch runs
POLL_S = 2.0

_STATE = {"manifest": None, "rows": [], "error": None, "proc": None, "log_file": None, "returncode": None,
          "log": None}


def manifest_path():
    return _STATE["manifest"]


def rows():
    """``[(take, status, text)]`` of the loaded manifest (core.batch.Take, status string)."""
    return list(_STATE["rows"])


def load_error():
    return _STATE["error"]


def load(manifest):
    """Read ``manifest`` and each take's status; returns the rows.  A manifest that does not
    read raises MocapInputError (the rows are emptied)."""
    manifest = os.path.abspath(bpy.path.abspath(manifest))
    _STATE.update(manifest=manifest, rows=[], error=None)
    try:
        takes = B.load_manifest(manifest)
    except MocapInputError as e:
        _STATE["error"] = str(e)
        raise
    _STATE["rows"] = [(t,) + B.take_status(t) for t in takes]
    return rows()


def refresh():
    """Re-read the loaded manifest's statuses (nothing loaded: nothing done)."""
    if _STATE["manifest"]:
        try:
            load(_STATE["manifest"])
        except MocapInputError:
            pass


def find_take(name):
    for take, status, _text in _STATE["rows"]:
        if take.name == name:
            return take, status
    raise MocapInputError(f"no take {name!r} in the loaded manifest")


def _venv_python(root=ROOT):
    for rel in (("bin", "python"), ("Scripts", "python.exe")):
        p = os.path.join(root, ".venv", *rel)
        if os.path.isfile(p):
            return p
    return None


def batch_python(setting=""):
    """``(kind, path)`` running the batch: ``("python", PATH)`` for a Python with bpy and Dask
    (``setting``, else the ``.venv`` beside the add-on), ``("blender", binary)`` when this
    Blender's Python has Dask; MocapInputError saying what to install otherwise."""
    if setting:
        path = bpy.path.abspath(setting)
        if not os.path.isfile(path):
            raise MocapInputError(f"Batch Python {path} is not a file")
        return "python", path
    venv = _venv_python()
    if venv:
        return "python", venv
    if bpy.app.binary_path and importlib.util.find_spec("distributed") is not None:
        return "blender", bpy.app.binary_path
    raise MocapInputError("the batch needs Dask: set Batch Python to a Python with bpy and dask[distributed] "
                          "(the add-on's development environment), or install dask[distributed] into "
                          "Blender's Python")


def batch_command(manifest, python_setting="", workers=0):
    """``(command, env)`` of the batch process for ``manifest``."""
    kind, exe = batch_python(python_setting)
    args = ["--", ROOT, "batch", os.path.abspath(manifest)] + (["--workers", str(workers)] if workers else [])
    if kind == "blender":
        return ([exe, "-b", "--factory-startup", "--python-exit-code", "1", "--python-expr", B.BOOTSTRAP] + args,
                {"MOCAP_BATCH_PATHS": os.pathsep.join(p for p in sys.path if p)})
    return [exe, "-c", B.BOOTSTRAP] + args, {}


def running():
    p = _STATE["proc"]
    return p is not None and p.poll() is None


def log_file(manifest=None):
    manifest = manifest or _STATE["manifest"]
    stem = os.path.splitext(manifest)[0]
    return stem + "_batch.log"


def last_line():
    """The batch log's last line (progress), or ''."""
    path = _STATE["log_file"]
    if not path or not os.path.isfile(path):
        return ""
    with open(path, "rb") as f:
        f.seek(max(0, os.path.getsize(path) - 4096))
        lines = [ln for ln in f.read().decode("utf-8", "replace").splitlines() if ln.strip()]
    return lines[-1] if lines else ""


def state_text():
    """What the batch process is doing, for the panel ('' when none was started)."""
    if _STATE["proc"] is None:
        return ""
    if running():
        return "Running: " + (last_line() or "starting...")
    code = _STATE["returncode"]
    return {0: "Finished: every take done", 1: "Finished: some takes failed (see the log)"}.get(
        code, f"Stopped (exit code {code})")


def start(manifest, python_setting="", workers=0):
    """Start the batch process for ``manifest`` (loaded first); returns its process."""
    if running():
        raise MocapInputError("a batch is already running")
    load(manifest)
    cmd, env = batch_command(_STATE["manifest"], python_setting, workers)
    path = log_file()
    log = open(path, "w", encoding="utf-8")
    kw = {"start_new_session": True} if os.name == "posix" else {}
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            env=dict(os.environ, **env, PYTHONUNBUFFERED="1"), cwd=os.path.dirname(path), **kw)
    _STATE.update(proc=proc, log_file=path, returncode=None, log=log)
    if not bpy.app.background and not bpy.app.timers.is_registered(_tick):
        bpy.app.timers.register(_tick, first_interval=POLL_S)
    return proc


def poll():
    """Refresh the rows; when the process has ended, note its exit code.  Returns whether it
    still runs."""
    p = _STATE["proc"]
    alive = running()
    if p is not None and not alive and _STATE["returncode"] is None:
        _STATE["returncode"] = p.returncode
        if _STATE["log"] is not None:
            _STATE["log"].close()
            _STATE["log"] = None
    refresh()
    return alive


def wait(timeout=None):
    """Wait for the batch process to end (tests, background Blender); returns its exit code."""
    p = _STATE["proc"]
    if p is None:
        return None
    p.wait(timeout=timeout)
    poll()
    return p.returncode


def stop():
    """Stop the batch process (its trackers end with it); the takes not finished stay not done."""
    p = _STATE["proc"]
    if p is None or p.poll() is not None:
        return False
    p.terminate()
    try:
        p.wait(timeout=10)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
    poll()
    return True


def _tick():
    alive = poll()
    for window in getattr(bpy.context.window_manager, "windows", ()):
        for area in window.screen.areas:
            if area.type == 'VIEW_3D':
                area.tag_redraw()
    return POLL_S if alive else None


def import_take(scene, take):
    """Bring finished take ``take`` into ``scene``: its take.blend's objects appended into a
    new collection named after the take (or its take.bvh imported).  Returns the objects."""
    blend = os.path.join(take.out, "take.blend")
    bvh = os.path.join(take.out, "take.bvh")
    if os.path.isfile(blend):
        with bpy.data.libraries.load(blend, link=False) as (src, dst):
            dst.objects = list(src.objects)
        coll = bpy.data.collections.new(take.name)
        scene.collection.children.link(coll)
        objs = [o for o in dst.objects if o is not None]
        for obj in objs:
            coll.objects.link(obj)
        return objs
    if os.path.isfile(bvh):
        if not hasattr(bpy.types, "IMPORT_ANIM_OT_bvh"):
            raise MocapInputError(f"take {take.name} has no take.blend and Blender's BVH importer is not enabled")
        before = set(bpy.data.objects)
        bpy.ops.import_anim.bvh(filepath=bvh)
        return [o for o in bpy.data.objects if o not in before]
    raise MocapInputError(f"take {take.name}: no take.blend or take.bvh in {take.out}")
