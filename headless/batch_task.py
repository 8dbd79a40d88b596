"""The Dask task of ``cli.py batch``: track one take in a tracker process of its own.

Standard library only, and sent to the workers *by value* (``cloudpickle``'s
``register_pickle_by_value``): a ``dask scheduler`` and ``dask worker`` started in the
project's Python environment run it without this package on their ``sys.path``.  Dask pickles
a task's function by reference (the scheduler unpickles the graph), so the task is
``pickle.loads`` of a :class:`Call`, which unpickles as the call of :func:`run_take`.  The tracker process is the command the
client built (``headless/batch.py``: ``python -c <bootstrap> -- ROOT`` with the bpy module,
or Blender itself in the background), running ``headless/batch_child.py``: ``track`` into a
temporary folder, then the folder swapped into place.

Why a process per take: bpy is not thread-safe and Dask runs tasks in worker threads;
``track`` resets the Blender session to write ``take.blend``; and a process ends with all
its memory.  The tracker process dies with its worker (Linux: ``PR_SET_PDEATHSIG``; other
POSIX systems: it watches its parent, ``batch_child``), so a take whose worker died is not
still being written when the scheduler hands it to another worker.
"""
import collections
import os
import re
import subprocess
import sys
import time

#: Dask event topic of the per-frame progress (``Client.subscribe_topic``)
TOPIC = "mocap-batch"
_FRAME = re.compile(r"^frame (\d+): ")


class Call:
    """``run_take(*args)`` as a pickle: ``pickle.loads(cloudpickle.dumps(Call(...)))`` runs
    the take and is its result (the task Dask runs on a worker)."""

    def __init__(self, *args):
        self.args = args

    def __reduce__(self):
        return run_take, self.args


def _die_with_parent():
    """preexec_fn: on Linux the child gets SIGKILL when the thread that started it ends."""
    try:
        import ctypes
        import signal
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)          # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - best effort; batch_child watches its parent too
        pass


def _log_event(msg):
    try:
        from distributed import get_worker
        get_worker().log_event(TOPIC, msg)
    except Exception:  # noqa: BLE001 - not on a worker (a test calling it directly)
        pass


def _worker_address():
    try:
        from distributed import get_worker
        return get_worker().address
    except Exception:  # noqa: BLE001
        return None


def run_take(name, command, take_json, frames_total=None, env=None):
    """Run the tracker ``command + [take_json]`` and return the take's result::

        {"take", "status": "done" | "failed", "returncode", "error", "tail", "worker", "seconds"}

    A take the tracker refuses (exit 2: bad video, refused calibration) or that fails
    (exit 1, a traceback) is a result, not an exception: retrying would fail the same way.
    A tracker killed by a signal (not a failure of the take) raises ChildProcessError: Dask's
    ``retries`` runs the take again."""
    t0 = time.perf_counter()
    worker = _worker_address()
    full_env = dict(os.environ, **(env or {}), MOCAP_PARENT_PID=str(os.getpid()), PYTHONUNBUFFERED="1")
    kw = {"preexec_fn": _die_with_parent} if sys.platform.startswith("linux") else {}
    _log_event({"take": name, "event": "start", "worker": worker})
    proc = subprocess.Popen(list(command) + [take_json], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, text=True, encoding="utf-8", errors="replace",
                            env=full_env, **kw)
    tail = collections.deque(maxlen=60)
    done_frames = 0
    with proc.stdout:
        for line in proc.stdout:
            line = line.rstrip("\n")
            tail.append(line)
            m = _FRAME.match(line)
            if m:
                done_frames += 1
                _log_event({"take": name, "event": "frame", "frame": int(m.group(1)), "done": done_frames,
                            "of": frames_total, "worker": worker})
    rc = proc.wait()
    seconds = time.perf_counter() - t0
    if rc < 0:
        raise ChildProcessError(f"take {name}: the tracker process was killed by signal {-rc} on {worker}")
    errors = [ln for ln in tail if ln.startswith("error: ")]
    error = None
    if rc != 0:
        if errors:
            error = errors[-1][len("error: "):]
        else:
            last = [ln for ln in tail if ln.strip() and not ln.startswith((" ", "Traceback"))]
            error = (last[-1] if last else f"the tracker exited with code {rc}")
    return {"take": name, "status": "done" if rc == 0 else "failed", "returncode": rc, "error": error,
            "tail": list(tail), "worker": worker, "seconds": seconds}
