"""cli.py: argv handling for both forms, command table, exit codes, `rig` end to end."""
import os
import subprocess
import sys
import types

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CLI = os.path.join(ROOT, "cli.py")
DATA = os.path.join(ROOT, "tests", "data", "calib")
POSE2SIM = os.path.join(DATA, "pose2sim_m.toml")
INTRI = os.path.join(DATA, "easymocap", "intri.yml")
EXTRI = os.path.join(DATA, "easymocap", "extri.yml")

sys.path.insert(0, ROOT)
import cli  # noqa: E402

from markerless_mocap.core import calib_io  # noqa: E402
from markerless_mocap.core.errors import CalibrationError  # noqa: E402


def _run(*args, timeout=120):
    return subprocess.run([sys.executable, CLI, *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


# ------------------------------------------------------------------ argv
def test_command_argv_blender_form():
    argv = ["blender", "-b", "--python-exit-code", "1", "-P", "cli.py", "--", "rig",
            "--calib", "a.toml", "--out", "b.toml"]
    assert cli.command_argv(argv) == ["rig", "--calib", "a.toml", "--out", "b.toml"]
    # Detected from the executable name, or forced.
    assert cli.command_argv(["/opt/blender-4.2/blender", "-b", "-P", "cli.py"]) == []
    assert cli.command_argv(["bl", "-P", "cli.py", "--", "rig"], blender=True) == ["rig"]
    # Only the first "--" splits: a later "--" belongs to the command.
    assert cli.command_argv(["blender", "-P", "cli.py", "--", "rig", "--", "x"]) == \
        ["rig", "--", "x"]


def test_command_argv_python_form():
    assert cli.command_argv(["cli.py", "rig", "--out", "x.toml"], blender=False) == \
        ["rig", "--out", "x.toml"]
    assert cli.command_argv(["cli.py", "rig", "--", "x"], blender=False) == ["rig", "--", "x"]


def test_main_parses_blender_argv(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["blender", "-b", "-P", "cli.py", "--", "rig", "--help"])
    assert cli.main() == 0
    assert "--calib" in capsys.readouterr().out


# ------------------------------------------------------------------ command table
def test_missing_command_modules_are_skipped():
    table = cli.available_commands(("rig", "no_such_command_xyz"))
    assert list(table) == ["rig"]
    for mod in table.values():
        assert callable(mod.add_arguments) and callable(mod.run)


def _fake_table(monkeypatch, run):
    mod = types.ModuleType("fake_cmd")
    mod.__doc__ = "fake command for tests"
    mod.add_arguments = lambda p: p.add_argument("--x", default="1")
    mod.run = run
    monkeypatch.setattr(cli, "available_commands", lambda names=cli.COMMANDS: {"fake": mod})


def test_exit_codes(monkeypatch, capsys):
    _fake_table(monkeypatch, lambda args: 7)
    assert cli.main(["cli.py", "fake"]) == 7

    def user_error(args):
        raise CalibrationError("rig.toml: camera 'c1' has no K")
    _fake_table(monkeypatch, user_error)
    assert cli.main(["cli.py", "fake"]) == 2
    err = capsys.readouterr().err
    assert "error: rig.toml: camera 'c1' has no K" in err and "Traceback" not in err

    def bug(args):
        raise ZeroDivisionError("boom")
    _fake_table(monkeypatch, bug)
    assert cli.main(["cli.py", "fake"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "ZeroDivisionError" in err

    assert cli.main(["cli.py"]) == 2                      # no command
    assert cli.main(["cli.py", "nope"]) == 2              # unknown command (argparse)
    assert cli.main(["cli.py", "fake", "--bad-flag"]) == 2


# ------------------------------------------------------------------ subprocess, both ends
def test_help_subprocess():
    r = _run("--help")
    assert r.returncode == 0, r.stderr
    assert "rig" in r.stdout and "<command>" in r.stdout


def test_rig_end_to_end(tmp_path):
    out = tmp_path / "sub" / "rig.toml"
    r = _run("rig", "--calib", POSE2SIM, "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "2 camera(s)" in r.stdout
    a, b = calib_io.load_calibration(POSE2SIM), calib_io.load_calibration(str(out))
    X = np.random.default_rng(0).uniform(-1, 1, size=(10, 3))
    assert [c.name for c in a] == [c.name for c in b]
    for ca, cb in zip(a, b):
        assert np.abs(ca.project(X) - cb.project(X)).max() < 1e-6


def test_rig_easymocap_pair_end_to_end(tmp_path):
    out = tmp_path / "rig.toml"
    r = _run("rig", "--calib", INTRI, "--calib", EXTRI, "--image-size", "1920x1080",
             "--units", "m", "--out", str(out))
    assert r.returncode == 0, r.stderr
    cams = calib_io.load_calibration(str(out))
    assert [c.name for c in cams] == ["01", "02"]
    assert all(tuple(c.size) == (1920, 1080) for c in cams)


def test_rig_missing_file_exits_2(tmp_path):
    missing = str(tmp_path / "nowhere" / "calib.toml")
    out = tmp_path / "rig.toml"
    r = _run("rig", "--calib", missing, "--out", str(out))
    assert r.returncode == 2
    assert "error:" in r.stderr and missing in r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists()


def test_rig_usage_error_exits_2():
    r = _run("rig", "--out", "x.toml")          # --calib is required
    assert r.returncode == 2
    assert "--calib" in r.stderr
