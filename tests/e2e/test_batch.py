"""cli.py batch (issue 21): the manifest, the fingerprint, the folder swap, and a real Dask
cluster (a `dask scheduler` and two `dask worker` processes on localhost) that loses a worker
mid-run.

The cluster test tracks 2 frames of data/demo_take at a small working resolution per take
(about 15 s each on a loaded 2-core machine; a minute and a half in all).  It runs on the
Python 3.11 environment only (not in conftest.BOTH_PYTHONS): end-to-end tracking is left to
3.11, like tests/e2e/test_track_cli.py.
"""
import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from markerless_mocap.core import batch as B
from markerless_mocap.core.errors import MocapInputError

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DEMO = os.path.join(ROOT, "data", "demo_take")
CAMS = ("cam01", "cam02", "cam03", "cam05")
SWITCHES = {"work_actor_px": False, "no_report": True, "no_blend": True, "oriented_edges": True, "model": False}


def _write(path, text):
    path.write_text(text)
    return str(path)


# ------------------------------------------------------------------ the manifest
def test_manifest_defaults_relative_paths_and_argv(tmp_path):
    (tmp_path / "takes").mkdir()
    m = _write(tmp_path / "takes" / "m.toml", """
[defaults]
calib = "../rig/calib.toml"
frames = "0:10"
out = "../results"
work-actor-px = 300
no_report = true

[[take]]
name = "walk"
videos = ["walk/c1.mp4", "walk/c2.mp4"]
plates = {c1 = "plates/c1.mp4", c2 = "plates/c2.mp4"}
init = "walk/joints.json"
gt = "walk/joints.trc"

[[take]]
name = "kick"
videos = {c2 = "kick/c2.mp4", c1 = "kick/c1.mp4"}
frames = "5:8"
no_report = false
oriented_edges = true
out = "elsewhere/kick"
""")
    walk, kick = B.load_manifest(m, SWITCHES)
    d = str(tmp_path / "takes")
    assert walk.calib == [str(tmp_path / "rig" / "calib.toml")]
    assert walk.videos == [os.path.join(d, "walk", "c1.mp4"), os.path.join(d, "walk", "c2.mp4")]
    assert walk.plates == [f"c1={os.path.join(d, 'plates', 'c1.mp4')}", f"c2={os.path.join(d, 'plates', 'c2.mp4')}"]
    assert walk.out == str(tmp_path / "results" / "walk") and walk.init == os.path.join(d, "walk", "joints.json")
    assert walk.gt == os.path.join(d, "walk", "joints.trc")
    assert walk.switches == {"work_actor_px": 300, "no_report": True}
    assert kick.out == os.path.join(d, "elsewhere", "kick") and kick.init == "auto" and kick.frames == "5:8"
    assert kick.videos[0] == f"c2={os.path.join(d, 'kick', 'c2.mp4')}"
    argv = B.track_argv(walk, "/o")
    assert argv[:2] == ["--calib", walk.calib[0]] and argv.count("--video") == 2 and argv.count("--plate") == 2
    assert argv[-2:] == ["--out", "/o"] and ["--frames", "0:10"] == argv[argv.index("--frames"):][:2]
    assert "--init-joints" in argv and "--no-report" in argv
    assert argv[argv.index("--work-actor-px") + 1] == "300"
    kargv = B.track_argv(kick, "/o")
    assert ["--init", "auto"] == kargv[kargv.index("--init"):][:2]
    assert "--no-report" not in kargv and "--oriented-edges" in kargv
    # the hash: settings (not name / out), and false switches are the same as none
    kick2 = B.Take(**{**kick.__dict__, "name": "other", "out": "/x"})
    assert B.take_hash(kick) == B.take_hash(kick2)
    kick2.switches = {k: v for k, v in kick.switches.items() if v is not False}
    assert B.take_hash(kick) == B.take_hash(kick2)
    kick2.frames = "5:9"
    assert B.take_hash(kick) != B.take_hash(kick2)


@pytest.mark.parametrize("body, says", [
    ("[[take]]\nname = 'a'\nvideos = ['v.mp4']\n", "no calib"),
    ("[[take]]\ncalib = 'c.toml'\nvideos = ['v.mp4']\n", "give each take a name"),
    ("[[take]]\nname = 'a/b'\ncalib = 'c.toml'\nvideos = ['v.mp4']\n", "give each take a name"),
    ("[[take]]\nname = 'a'\ncalib = 'c.toml'\nvideos = ['v.mp4']\n[[take]]\nname = 'a'\ncalib = 'c.toml'\n"
     "videos = ['v.mp4']\n", "the name is given to takes 1 and 2"),
    ("[[take]]\nname = 'a'\ncalib = 'c.toml'\nvideos = ['v.mp4']\nout = 'x'\n[[take]]\nname = 'b'\n"
     "calib = 'c.toml'\nvideos = ['v.mp4']\nout = 'x'\n", "is take 'a''s too"),
    ("[[take]]\nname = 'a'\ncalib = 'c.toml'\nvideos = ['v.mp4']\nwork_px = 3\n", "unknown key 'work_px'"),
    ("[[take]]\nname = 'a'\ncalib = 'c.toml'\nvideos = ['v.mp4']\nno_blend = 'yes'\n", "give true or false"),
    ("[[take]]\nname = 'a'\ncalib = 'c.toml'\nvideos = ['v.mp4']\nquiet = true\n", "set by the manifest's own keys"),
    ("[[take]]\nname = 'a'\ncalib = 'c.toml'\nvideos = []\n", "videos must be a list"),
    ("[take]\nname = 'a'\n", "[[take]] table"),
    ("[defaults]\nframes = '0:2'\n", "no [[take]]"),
    ("[[take]\n", "not valid TOML"),
])
def test_manifest_refusals_name_the_take(tmp_path, body, says):
    m = _write(tmp_path / "m.toml", body)
    with pytest.raises(MocapInputError, match=None) as ei:
        B.load_manifest(m, SWITCHES)
    assert says in str(ei.value), str(ei.value)


def test_status_follows_the_inputs_and_the_folder_swap(tmp_path):
    calib = tmp_path / "calib.toml"
    calib.write_text("x")
    (tmp_path / "v.mp4").write_text("v")
    m = _write(tmp_path / "m.toml", "[[take]]\nname = 'a'\ncalib = 'calib.toml'\nvideos = ['v.mp4']\n")
    take, = B.load_manifest(m)
    assert take.out == str(tmp_path / "m_out" / "a")
    assert B.take_status(take)[0] == "not done"
    old = take.out
    os.makedirs(old)
    (tmp_path / "m_out" / "a" / "stale.txt").write_text("old take")
    tmp = B.work_folder(take)
    assert os.path.dirname(tmp) == os.path.dirname(take.out) and os.path.basename(tmp).startswith(".a.batch-")
    for n in B.REQUIRED_OUTPUTS:
        with open(os.path.join(tmp, n), "w") as f:
            f.write("{}" if n == "report.json" else "data")
    B.stamp_report(tmp, take, B.take_inputs(take))
    B.commit_folder(tmp, take.out)
    assert not os.path.exists(tmp) and sorted(os.listdir(take.out)) == sorted(B.REQUIRED_OUTPUTS)
    assert os.listdir(tmp_path / "m_out") == ["a"]                     # the old folder went whole
    assert B.take_status(take)[0] == "done"
    os.utime(calib, ns=(1, 1))                                         # another calibration file
    assert B.take_status(take)[0] == "changed"
    os.remove(calib)
    assert B.take_status(take) == ("missing input", f"missing {calib}")
    row = B.summary_row(take, "done")
    text = B.format_table([row, B.summary_row(take, "failed", error="bad video\nmore")])
    assert text.splitlines()[0].split() == ["take", "frames", "lost", "s/frame", "MPJPE", "mm", "status"]
    assert text.splitlines()[2].endswith("failed: bad video")


def test_batch_refuses_a_bad_manifest_before_anything_runs(tmp_path):
    m = _write(tmp_path / "m.toml", "[[take]]\nname = 'a'\ncalib = 'c.toml'\nvideos = ['v.mp4']\nwork_px = 3\n")
    r = subprocess.run([sys.executable, os.path.join(ROOT, "cli.py"), "batch", m], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "unknown key 'work_px'" in r.stderr
    assert not os.path.exists(tmp_path / "m_summary.json")


def test_values_tracks_parser_refuses_are_refused_before_anything_runs(tmp_path):
    from markerless_mocap.headless import batch as hb
    m = _write(tmp_path / "m.toml", "[[take]]\nname = 'a'\ncalib = 'c.toml'\nvideos = ['v.mp4']\nmodel = 18\n")
    with pytest.raises(MocapInputError, match=r"take 'a': argument --model: invalid choice: '?18"):
        hb.load(m)
    switches = hb.known_switches()
    assert switches["no_blend"] is True and switches["work_actor_px"] is False and "out" in switches


# ------------------------------------------------------------------ a real cluster
def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _demo_manifest(path, names, broken):
    vids = ", ".join(f'"{os.path.join(DEMO, "videos", c + ".mp4")}"' for c in CAMS)
    plates = ", ".join(f'"{os.path.join(DEMO, "plates", c + ".mp4")}"' for c in CAMS)
    text = f"""[defaults]
calib = "{os.path.join(DEMO, 'calib.toml')}"
videos = [{vids}]
plates = [{plates}]
init = "{os.path.join(DEMO, 'gt', 'init_joints.json')}"
gt = "{os.path.join(DEMO, 'gt', 'joints.trc')}"
frames = "0:2"
work_actor_px = 150
no_report = true
out = "results"
"""
    for n in names:
        text += f'\n[[take]]\nname = "{n}"\n'
        if n == broken:
            text += 'videos = ["missing/cam01.mp4"' + vids[vids.index(","):] + "]\n"
    return _write(path, text)


def _descendants(pid):
    import psutil
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def _kill_group(proc):
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=30)


@pytest.mark.slow
def test_cluster_loses_a_worker_and_every_good_take_is_written_once(tmp_path):
    pytest.importorskip("distributed")
    import psutil  # noqa: F401  (distributed's own requirement)
    t_start = time.perf_counter()
    names = ["t1", "t2", "broken", "t3"]
    manifest = _demo_manifest(tmp_path / "m.toml", names, "broken")
    takes = B.load_manifest(manifest)
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "dask"]
    procs = []
    logs = tmp_path / "logs"
    logs.mkdir()

    def start(name, cmd):
        f = open(logs / f"{name}.log", "w")
        p = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, start_new_session=True, cwd=tmp_path)
        procs.append(p)
        return p

    cli = [sys.executable, os.path.join(ROOT, "cli.py")]
    try:
        start("scheduler", dask + ["scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"])
        worker_cmd = dask + ["worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
                             "--host", "127.0.0.1"]
        workers = [start(f"worker{i}", worker_cmd) for i in range(2)]
        # the single-machine reference, meanwhile: the same take tracked by `cli.py track`
        ref = tmp_path / "ref"
        reference = subprocess.Popen(cli + ["track"] + B.track_argv(takes[0], str(ref)) + ["--quiet"],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        time.sleep(3)
        batch = subprocess.Popen(cli + ["batch", manifest, "--scheduler", address], stdout=subprocess.PIPE,
                                 stderr=subprocess.STDOUT, text=True)
        # kill a worker (its nanny, the worker and the tracker it runs: its process group) as soon
        # as it is tracking a take
        killed = None
        deadline = time.monotonic() + 90
        while killed is None and time.monotonic() < deadline and batch.poll() is None:
            for w in workers:
                if any("batch_child" in " ".join(c.cmdline()) for c in _descendants(w.pid)
                       if c.is_running()):
                    time.sleep(2)                    # mid-take: the tracker has started reading
                    _kill_group(w)
                    killed = w
                    # a machine joins in its place (keeps the test at two workers' pace)
                    start("worker2", worker_cmd)
                    break
            time.sleep(0.3)
        assert killed is not None, "no worker was seen tracking a take: " + (batch.communicate()[0] if batch.poll() is not None else "")
        out, _ = batch.communicate(timeout=240)
        assert reference.wait(timeout=120) == 0, reference.stderr.read()
    finally:
        for p in procs:
            _kill_group(p)
    assert batch.returncode == 1, out                         # the broken take failed
    summary = json.load(open(tmp_path / "m_summary.json"))
    status = {r["take"]: r for r in summary["takes"]}
    assert [r["take"] for r in summary["takes"]] == names
    assert {n: status[n]["status"] for n in names} == {"t1": "done", "t2": "done", "t3": "done",
                                                      "broken": "failed"}, out
    assert "missing/cam01.mp4" in status["broken"]["error"] and "does not exist" in status["broken"]["error"]
    assert not os.path.exists(tmp_path / "results" / "broken")
    # the take on the killed worker was started again on the other one
    starts = [ln for ln in out.splitlines() if ": started on " in ln or ": started again on " in ln]
    assert len(starts) > len(names), out
    assert sorted(status[n]["attempts"] for n in names)[-1] == 2, out
    ref_trc = (ref / "take.trc").read_text()
    for n in ("t1", "t2", "t3"):
        d = tmp_path / "results" / n
        assert (d / "take.trc").read_text() == ref_trc, n
        report = json.load(open(d / "report.json"))
        assert report["batch"]["take"] == n and report["batch"]["hash"] == B.take_hash(takes[names.index(n)])
        assert status[n]["frames"] == 2 and status[n]["mpjpe_mm"] > 0
        assert sorted(os.listdir(d)) == sorted(["body_model.json", "report.json", "take.blend", "take.bvh",
                                                "take.trc", "take_confidence.csv"])
    assert sorted(os.listdir(tmp_path / "results")) == ["t1", "t2", "t3"]   # no temporary folder left
    assert "MPJPE mm" in out and "broken" in out.split("take  ")[-1]

    # the re-run: every finished take skipped (no cluster needed for them); the broken one again
    r = subprocess.run(cli + ["batch", manifest, "--workers", "1"], capture_output=True, text=True, timeout=180)
    assert r.returncode == 1, r.stdout + r.stderr
    for n in ("t1", "t2", "t3"):
        assert f"{n}: already done (same inputs and settings), skipped" in r.stdout
    again = {row["take"]: row["status"] for row in json.load(open(tmp_path / "m_summary.json"))["takes"]}
    assert again == {"t1": "skipped", "t2": "skipped", "t3": "skipped", "broken": "failed"}
    assert "1 of 4 takes to track" in r.stdout
    print(f"cluster test: {time.perf_counter() - t_start:.0f} s")
