"""A take seen through fisheye lenses (anipose's ``fisheye = true`` calibrations): the
studio's pinhole renders re-photographed through OpenCV's fisheye model
(``studio.lens``), tracked from the command line with the fisheye calibration."""
import json
import os

import numpy as np
import pytest

from markerless_mocap.core import evaluate
from markerless_mocap.core.calib_io import load_calibration
from markerless_mocap.core.trc import read_trc
from markerless_mocap.studio.lens import fisheye_twin, rephotograph_take, warp_maps

from test_track_cli import CAMS, TAKE, cli


def test_warp_maps_send_each_fisheye_pixel_to_its_ray_in_the_render():
    pin = load_calibration(os.path.join(TAKE, "calib.toml"))[1]
    fish = fisheye_twin(pin)
    mx, my = warp_maps(pin, fish)
    rng = np.random.default_rng(5)
    v, u = rng.integers(0, fish.size[1], 50), rng.integers(0, fish.size[0], 50)
    q = np.column_stack([mx[v, u], my[v, u]]).astype(float)
    rays = np.column_stack([(q[:, 0] - pin.cx) / pin.fx, (q[:, 1] - pin.cy) / pin.fy, np.ones(len(q))])
    X = (rays * 3.0 - pin.t) @ pin.R                     # 3 m along each ray, in the world
    np.testing.assert_allclose(fish.project(X), np.column_stack([u, v]), atol=2e-3)


@pytest.mark.slow
def test_a_fisheye_take_tracks_from_the_command_line(tmp_path):
    d = rephotograph_take(TAKE, str(tmp_path / "fish"), frames=3, plate_frames=5)
    cams = load_calibration(os.path.join(d, "calib.toml"))
    assert all(c.fisheye for c in cams)
    args = ["track", "--calib", os.path.join(d, "calib.toml")]
    for c in CAMS:
        args += ["--video", os.path.join(d, "videos", c)]
    for c in CAMS:
        args += ["--plate", os.path.join(d, "plates", c)]
    args += ["--init-joints", os.path.join(d, "gt", "init_joints.json"), "--frames", "0:3",
             "--out", str(tmp_path / "out"), "--quiet", "--no-blend"]
    r = cli(*args)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["lost"] == []
    est = read_trc(str(tmp_path / "out" / "take.trc"))["positions"]
    gt = read_trc(os.path.join(TAKE, "gt", "joints.trc"))["positions"][:3]
    assert evaluate.summary(est, gt)["mpjpe_mm"] < 40.0
