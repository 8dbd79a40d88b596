"""Batch tracking (``cli.py batch``): the manifest, each take's ``track`` command line, its
inputs' fingerprint, whether it is done, and the summary.  No bpy, no Dask (the Blender panel
lists a manifest's takes and their status with this module alone).

The manifest is TOML::

    [defaults]                      # optional: keys every take gets unless it sets them
    frames = "0:40"
    out = "results"                 # in [defaults]: the folder holding one folder per take
    work_actor_px = 300             # any `cli.py track` switch, by its long name ('-' or '_')

    [[take]]
    name = "walk01"
    calib = "rig/calib.toml"        # or a list: an EasyMocap intri/extri pair
    videos = ["walk01/cam1.mp4", "walk01/cam2.mp4"]   # calibration order, or a table cam = path
    plates = ["plates/cam1.mp4", "plates/cam2.mp4"]   # optional
    init = "auto"                   # "auto", "detect" or a joints JSON (--init-joints)
    body_model = "actor.json"       # optional (--body-model)
    gt = "walk01/joints.trc"        # optional ground truth: MPJPE in the summary
    out = "results/walk01"          # in a take: its own folder (default <defaults.out>/<name>)

Relative paths are relative to the manifest's folder.  A take's folder belongs to the batch:
it is written in a temporary folder beside it and swapped in whole when complete.  Its
``report.json`` gets a ``batch`` entry holding :func:`take_hash` (the take's settings and its
input files' sizes and modification times): a re-run skips a take whose hash is unchanged.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from .errors import MocapInputError
from .fileio import atomic_write_text, commit_folder, make_temp_dir, read_json  # noqa: F401 (commit_folder: used from here)

#: keys with a meaning of their own; every other key is a ``track`` switch
TAKE_KEYS = ("name", "calib", "videos", "plates", "frames", "init", "body_model", "out", "gt", "offsets",
             "fps")
#: track switches the manifest may not give (the batch sets them)
RESERVED_SWITCHES = ("out", "quiet", "video", "plate", "calib", "init_joints", "offset")
#: the outputs without which a take is not done (``track`` always writes them)
REQUIRED_OUTPUTS = ("take.trc", "take.bvh", "report.json")
SUMMARY_COLUMNS = ("take", "frames", "lost", "s/frame", "MPJPE mm", "status")
NAME_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.")


@dataclasses.dataclass
class Take:
    """One ``[[take]]`` of a manifest, paths absolute."""

    name: str
    calib: list[str]
    videos: list[str]            # PATH or NAME=PATH strings, as ``--video`` takes them
    out: str
    init: str = "auto"           # "auto", "detect" or a joints file
    plates: list[str] | None = None
    frames: str | None = None
    body_model: str | None = None
    gt: str | None = None
    offsets: list[str] | None = None  # NAME=K strings
    fps: float | None = None
    # other track switches, dest -> value
    switches: dict[str, bool | int | float | str] = dataclasses.field(default_factory=dict)
    index: int = 0

    def input_files(self) -> list[str]:
        """Every file or folder the take reads (for :func:`take_hash`)."""
        files = list(self.calib) + [_footage_path(v) for v in self.videos]
        files += [_footage_path(v) for v in self.plates or ()]
        if self.init not in ("auto", "detect"):
            files.append(self.init)
        files += [p for p in (self.body_model, self.gt) if p]
        return files

    def settings(self) -> dict[str, Any]:
        """What the take asks of the tracker, as plain JSON-able data (for :func:`take_hash`):
        every key but ``name`` and ``out``, false switches dropped (the same as not given)."""
        d = {k: getattr(self, k) for k in ("calib", "videos", "plates", "frames", "init", "body_model", "gt",
                                            "offsets", "fps") if getattr(self, k) is not None}
        d["switches"] = {k: v for k, v in sorted(self.switches.items()) if v is not False}
        return d


def _footage_path(v):
    """The path of a ``--video`` item (``NAME=PATH`` or ``PATH``)."""
    if "=" in v and not os.path.exists(v):
        return v.split("=", 1)[1]
    return v


def _abs(base, p):
    return os.path.normpath(os.path.join(base, os.path.expanduser(str(p))))


def _footage_list(base, value, key, where):
    """``videos`` / ``plates``: a list of paths (calibration order) or a table camera -> path."""
    if isinstance(value, dict):
        return [f"{k}={_abs(base, v)}" for k, v in value.items()]
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise MocapInputError(f"{where}: {key} must be a list of paths (calibration order) or a table "
                              f"camera = path")
    out = []
    for v in value:
        if "=" in v and not os.path.exists(_abs(base, v)):
            k, path = v.split("=", 1)
            out.append(f"{k}={_abs(base, path)}")
        else:
            out.append(_abs(base, v))
    return out


def switch_name(key: str) -> str:
    """A manifest key as a ``track`` option's dest: ``work-actor-px`` -> ``work_actor_px``."""
    return key.replace("-", "_")


def load_manifest(path: str | os.PathLike, known_switches: Mapping[str, bool] | None = None) -> list[Take]:
    """The takes of a manifest file (list of :class:`Take`, in order).

    ``known_switches``: ``{dest: is_flag}`` of the ``track`` options (headless/batch.py reads
    them off its parser); when given, an unknown key, or a flag given a value other than
    true / false, is refused naming the take.  A manifest that does not parse, a take without
    ``name``, ``calib`` or ``videos``, two takes with one name or one output folder: refused
    (MocapInputError)."""
    path = os.path.abspath(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as e:
        raise MocapInputError(f"cannot read manifest {path}: {e.strerror}") from e
    except tomllib.TOMLDecodeError as e:
        raise MocapInputError(f"manifest {path} is not valid TOML: {e}") from e
    base = os.path.dirname(path)
    unknown_top = sorted(set(data) - {"defaults", "take"})
    if unknown_top:
        raise MocapInputError(f"manifest {path}: unknown table(s) {', '.join(unknown_top)} "
                              f"(expected [defaults] and [[take]])")
    defaults = data.get("defaults", {})
    tables = data.get("take", [])
    if not isinstance(defaults, dict) or not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise MocapInputError(f"manifest {path}: [defaults] is a table and each take a [[take]] table")
    if not tables:
        raise MocapInputError(f"manifest {path}: no [[take]]")
    stem = os.path.splitext(os.path.basename(path))[0]
    out_root = _abs(base, defaults.get("out", f"{stem}_out"))
    takes, names, outs = [], {}, {}
    for i, table in enumerate(tables):
        where = f"manifest {path}, take {i + 1}"
        merged = {k: v for k, v in defaults.items() if k != "out"}
        merged.update(table)
        name = merged.get("name")
        if not isinstance(name, str) or not name or not set(name) <= NAME_CHARS or name.startswith("."):
            raise MocapInputError(f"{where}: give each take a name (letters, digits, '_', '-', '.'; got {name!r})")
        where = f"manifest {path}, take {name!r}"
        if name in names:
            raise MocapInputError(f"{where}: the name is given to takes {names[name]} and {i + 1}")
        names[name] = i + 1
        for key in ("calib", "videos"):
            if key not in merged:
                raise MocapInputError(f"{where}: no {key}")
        calib = merged["calib"] if isinstance(merged["calib"], list) else [merged["calib"]]
        if not 1 <= len(calib) <= 2 or not all(isinstance(c, str) for c in calib):
            raise MocapInputError(f"{where}: calib is a path, or a list of two (an EasyMocap intri/extri pair)")
        init = merged.get("init", "auto")
        if not isinstance(init, str) or not init:
            raise MocapInputError(f"{where}: init is \"auto\", \"detect\" or the path of a joints JSON file")
        frames = merged.get("frames")
        if frames is not None and not isinstance(frames, str):
            raise MocapInputError(f"{where}: frames is a string \"A:B\" (0-based, half-open)")
        offsets = merged.get("offsets")
        if isinstance(offsets, dict):
            offsets = [f"{k}={v}" for k, v in offsets.items()]
        elif offsets is not None and not (isinstance(offsets, list) and all(isinstance(o, str) for o in offsets)):
            raise MocapInputError(f"{where}: offsets is a table camera = K or a list of \"NAME=K\"")
        out = _abs(base, table["out"]) if "out" in table else os.path.join(out_root, name)
        if out in outs:
            raise MocapInputError(f"{where}: the output folder {out} is take {outs[out]!r}'s too")
        outs[out] = name
        switches = {}
        for key, value in merged.items():
            if key in TAKE_KEYS:
                continue
            dest = switch_name(key)
            if dest in RESERVED_SWITCHES:
                raise MocapInputError(f"{where}: {key} is set by the manifest's own keys "
                                      f"({', '.join(TAKE_KEYS)})")
            if known_switches is not None:
                if dest not in known_switches:
                    raise MocapInputError(f"{where}: unknown key {key!r}: not a `track` option "
                                          f"(the manifest's own keys are {', '.join(TAKE_KEYS)})")
                if known_switches[dest] and not isinstance(value, bool):
                    raise MocapInputError(f"{where}: {key} is a switch: give true or false")
            if not isinstance(value, (bool, int, float, str)):
                raise MocapInputError(f"{where}: {key} must be a number, a string or true / false")
            switches[dest] = value
        fps = merged.get("fps")
        takes.append(Take(
            name=name, calib=[_abs(base, c) for c in calib],
            videos=_footage_list(base, merged["videos"], "videos", where), out=out,
            init=init if init in ("auto", "detect") else _abs(base, init),
            plates=_footage_list(base, merged["plates"], "plates", where) if merged.get("plates") else None,
            frames=frames, body_model=_abs(base, merged["body_model"]) if merged.get("body_model") else None,
            gt=_abs(base, merged["gt"]) if merged.get("gt") else None, offsets=offsets,
            fps=float(fps) if fps is not None else None, switches=switches, index=i))
    return takes


def track_argv(take: Take, out: str) -> list[str]:
    """The ``cli.py track`` arguments of ``take`` writing into ``out``."""
    argv = []
    for c in take.calib:
        argv += ["--calib", c]
    for v in take.videos:
        argv += ["--video", v]
    for v in take.plates or ():
        argv += ["--plate", v]
    for v in take.offsets or ():
        argv += ["--offset", v]
    if take.fps is not None:
        argv += ["--fps", repr(take.fps)]
    if take.frames is not None:
        argv += ["--frames", take.frames]
    argv += ["--init", take.init] if take.init in ("auto", "detect") else ["--init-joints", take.init]
    if take.body_model:
        argv += ["--body-model", take.body_model]
    for dest, value in take.switches.items():
        opt = "--" + dest.replace("_", "-")
        if value is True:
            argv.append(opt)
        elif value is not False:
            argv += [opt, str(value)]
    return argv + ["--out", out]


def _stat(path):
    """``[size, mtime_ns]`` of a file; of a folder (an image sequence) its files' sums and
    count; None for a missing path."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    if not os.path.isdir(path):
        return [st.st_size, st.st_mtime_ns]
    size = mtime = n = 0
    for entry in sorted(os.scandir(path), key=lambda e: e.name):
        if entry.is_file():
            s = entry.stat()
            size, mtime, n = size + s.st_size, max(mtime, s.st_mtime_ns), n + 1
    return [size, mtime, n]


def take_inputs(take: Take) -> dict[str, list[int] | None]:
    """``{path: [size, mtime_ns] | None}`` of the take's input files (None: missing)."""
    return {p: _stat(p) for p in take.input_files()}


def take_hash(take: Take, inputs: Mapping[str, list[int] | None] | None = None) -> str:
    """The fingerprint of a take: its settings and its inputs' sizes and modification times
    (sha256, hex)."""
    inputs = take_inputs(take) if inputs is None else inputs
    text = json.dumps({"settings": take.settings(), "inputs": inputs}, sort_keys=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def read_report(take: Take) -> Any:
    """The take's ``report.json`` (dict), or None when there is none or it does not parse."""
    try:
        return read_json(os.path.join(take.out, "report.json"), "report")
    except MocapInputError:
        return None


def take_status(take: Take, inputs: Mapping[str, list[int] | None] | None = None) -> tuple[str, str]:
    """``(status, text)`` of a take's outputs: ``"done"`` (report.json with this take's hash
    and every required output there), ``"changed"`` (outputs made from other inputs or
    settings), ``"missing input"`` (an input file is not there) or ``"not done"``."""
    inputs = take_inputs(take) if inputs is None else inputs
    missing = [p for p, s in inputs.items() if s is None]
    report = read_report(take)
    done_hash = ((report or {}).get("batch") or {}).get("hash")
    have_all = all(os.path.exists(os.path.join(take.out, n)) for n in REQUIRED_OUTPUTS)
    if missing:
        return "missing input", f"missing {', '.join(missing)}"
    if done_hash and have_all and done_hash == take_hash(take, inputs):
        return "done", f"done in {take.out}"
    if done_hash:
        return "changed", "outputs are from other inputs or settings: to be tracked again"
    return "not done", "not tracked yet"


# ------------------------------------------------------------------ a fresh process
#: Runs ``headless/<MODULE>.py``'s ``main(ARGS)`` in a fresh interpreter from the add-on's
#: folder alone (no cli.py: the extension zip has none), exiting with its return value:
#: ``python -c BOOTSTRAP -- ROOT MODULE ARGS...`` (a Python with bpy as a module) or ``blender
#: -b --python-expr BOOTSTRAP -- ROOT MODULE ARGS...``.  ``MOCAP_BATCH_PATHS``
#: (os.pathsep-separated) goes in front of sys.path (a Blender started with
#: --factory-startup: the extension's wheels).  A string: core imports nothing above it.
BOOTSTRAP = "\n".join((
    "import importlib, os, sys, types",
    "a = sys.argv[sys.argv.index('--') + 1:]",
    "sys.path[:0] = [p for p in os.environ.get('MOCAP_BATCH_PATHS', '').split(os.pathsep) if p]",
    "pkg = types.ModuleType('markerless_mocap')",
    "pkg.__path__, pkg.__file__, pkg.__package__ = [a[0]], os.path.join(a[0], '__init__.py'), 'markerless_mocap'",
    "sys.modules['markerless_mocap'] = pkg",
    "code = importlib.import_module('markerless_mocap.headless.' + a[1]).main(a[2:])",
    "sys.stdout.flush(); sys.stderr.flush()",
    "os._exit(code)",
))


# ------------------------------------------------------------------ writing a take's folder
def work_folder(take: Take) -> str:
    """A new, empty temporary folder beside the take's output folder (same file system, so
    that :func:`commit_folder` is a rename)."""
    parent = os.path.dirname(take.out)
    os.makedirs(parent, exist_ok=True)
    return make_temp_dir(parent, f".{os.path.basename(take.out)}.batch-")


def stamp_report(folder: str | os.PathLike, take: Take, inputs: Mapping[str, list[int] | None],
                 extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Add the ``batch`` entry (hash, inputs, settings, ``extra``) to ``folder``'s report.json."""
    path = os.path.join(folder, "report.json")
    report = read_json(path, "report")
    report["batch"] = {"take": take.name, "hash": take_hash(take, inputs), "inputs": inputs,
                       "settings": take.settings(), **(extra or {})}
    atomic_write_text(path, json.dumps(report, indent=1))
    return report


def take_accuracy(take: Take, folder: str | os.PathLike) -> dict[str, float] | None:
    """MPJPE (mm) of the take's ``take.trc`` in ``folder`` against its ``gt`` TRC, on the
    tracked frames (report.json's ``frame_indices``); None without ``gt``."""
    if not take.gt:
        return None
    import numpy as np
    from .evaluate import summary
    from .trc import read_trc
    est = read_trc(os.path.join(folder, "take.trc"))
    gt = read_trc(take.gt)
    report = read_json(os.path.join(folder, "report.json"), "report")
    frames = np.asarray(report.get("frame_indices", range(len(est["positions"]))), int)
    if frames.max(initial=0) >= len(gt["positions"]):
        raise MocapInputError(f"take {take.name}: ground truth {take.gt} has {len(gt['positions'])} frames, "
                              f"the take tracked frames up to {frames.max()}")
    pos = gt["positions"][frames]
    if gt["names"] != est["names"]:
        idx = [gt["names"].index(n) for n in est["names"]]
        pos = pos[:, idx]
    scale = 0.001 if gt["units"] == "mm" else 1.0
    s = summary(est["positions"], pos * scale, lost_frames=report.get("lost", []), names=est["names"])
    return {"mpjpe_mm": s["mpjpe_mm"], "mpjpe_offset_removed_mm": s["mpjpe_offset_removed_mm"],
            "angle_error_deg": s["angle_error_deg"]}


# ------------------------------------------------------------------ the summary
def summary_row(take: Take, status: str, error: str | None = None, report: Mapping[str, Any] | None = None,
                attempts: int | None = None) -> dict[str, Any]:
    """One row of the summary (dict) from the take's report (read when not given)."""
    report = read_report(take) if report is None and status in ("done", "skipped") else report
    row = {"take": take.name, "status": status, "out": take.out, "frames": None, "lost": None,
           "seconds_per_frame": None, "mpjpe_mm": None}
    if report:
        lost = report.get("lost", [])
        row.update(frames=report.get("frames"), lost=len(lost), lost_frames=lost,
                   seconds_per_frame=report.get("seconds_per_frame"),
                   mpjpe_mm=((report.get("batch") or {}).get("accuracy") or {}).get("mpjpe_mm"))
    if error:
        row["error"] = error
    if attempts is not None:
        row["attempts"] = attempts
    return row


def format_table(rows: Iterable[Mapping[str, Any]]) -> str:
    """The summary as an aligned text table (:data:`SUMMARY_COLUMNS`)."""
    def cell(v, fmt="{}"):
        return "-" if v is None else fmt.format(v)
    lines = [list(SUMMARY_COLUMNS)]
    for r in rows:
        status = r["status"] + (f": {r['error']}" if r.get("error") else "")
        lines.append([r["take"], cell(r["frames"]), cell(r["lost"]), cell(r["seconds_per_frame"], "{:.2f}"),
                      cell(r["mpjpe_mm"], "{:.1f}"), status.splitlines()[0] if status else ""])
    widths = [max(len(ln[i]) for ln in lines) for i in range(len(SUMMARY_COLUMNS) - 1)]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(ln[:-1], widths)) + "  " + ln[-1] for ln in lines)


def summary_path(manifest: str | os.PathLike) -> str:
    """Where the summary JSON of ``manifest`` goes: beside it, ``<stem>_summary.json``."""
    manifest = os.path.abspath(manifest)
    return os.path.join(os.path.dirname(manifest), os.path.splitext(os.path.basename(manifest))[0] + "_summary.json")


def write_summary(path: str | os.PathLike, manifest: str | os.PathLike, rows: Sequence[dict[str, Any]],
                  extra: Mapping[str, Any] | None = None) -> None:
    """Write the summary JSON atomically."""
    counts = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    atomic_write_text(path, json.dumps({"manifest": os.path.abspath(manifest), "counts": counts, "takes": rows,
                                        **(extra or {})}, indent=1))
