"""The shipped arms take through a noisy camera (studio.film: 6 grey levels at mid-grey, drawn
afresh for every frame of the take and of its 30-frame plates, lossless), tracked from the
command line with and without the model prior (core.features.prior_silhouette), the
plate's noise measured and the images denoised in both."""
import json
import os
import subprocess
import sys

import pytest

from markerless_mocap.core import evaluate
from markerless_mocap.core.trc import read_trc
from markerless_mocap.studio.film import Noise, refilm_take

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TAKE = os.path.join(ROOT, "data", "demo_take")
CAMS = ("cam01", "cam02", "cam03", "cam05")
FRAMES = 6


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    d = tmp_path_factory.mktemp("noisy") / "take"
    refilm_take(TAKE, d, noise=Noise(6.0), plate_frames=30, seed=1, frames=FRAMES)
    return d


def _track(take, out, *extra):
    a = [sys.executable, os.path.join(ROOT, "cli.py"), "track", "--calib", os.path.join(take, "calib.toml")]
    for c in CAMS:
        a += ["--video", os.path.join(take, "videos", c)]
    for c in CAMS:
        a += ["--plate", os.path.join(take, "plates", c)]
    a += ["--init-joints", os.path.join(take, "gt", "init_joints.json"), "--fps", "30", "--no-blend",
          "--quiet", "--out", str(out), *extra]
    r = subprocess.run(a, capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((out / "report.json").read_text())
    est = read_trc(str(out / "take.trc"))["positions"]
    gt = read_trc(os.path.join(take, "gt", "joints.trc"))["positions"][:len(est)]
    return rep, evaluate.summary(est, gt)["mpjpe_mm"]


@pytest.mark.slow
def test_a_noisy_camera_is_tracked_with_the_model_prior(noisy, tmp_path):
    """With the prior (the default) the noisy take tracks within 20 mm, no frame lost.  The
    plate alone used to lose the dark trousers (taken for the floor's shadow under the
    noise); with the plate's noise measured and the images denoised (core.features,
    ``denoise``) it holds too (6.2 mm with the prior, 7.4 without, 2026-12-20)."""
    rep, on = _track(noisy, tmp_path / "on")
    assert rep["model_prior"] is True and rep["lost"] == [] and rep["frames"] == FRAMES
    assert on < 20.0
    rep_off, off = _track(noisy, tmp_path / "off", "--model-prior", "off")
    assert rep_off["model_prior"] is False
    print(f"noisy take: {on:.1f} mm with the prior, {off:.1f} mm without")
    assert off < 20.0 and rep_off["lost"] == []
