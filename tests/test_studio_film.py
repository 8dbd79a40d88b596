"""studio.film: each effect of re-filming a take measured on takes made in numpy (PNG
sequences, no Blender), H.264 and the 1/60 s shutter on tiny Blender encodes and renders."""
import json
import os

import cv2
import numpy as np
import pytest

from markerless_mocap.core.calib_io import load_calibration
from markerless_mocap.core.video import FrameSource


def _read(d, kind, cam="cam01"):
    p = os.path.join(d, kind, cam + ".mp4")
    src = FrameSource(p if os.path.exists(p) else os.path.join(d, kind, cam))
    try:
        return np.stack([src.read(i) for i in range(src.frame_count)]).astype(np.float64)
    finally:
        src.close()


def _meta(d):
    with open(os.path.join(d, "take.json")) as f:
        return json.load(f)


def test_shutter_smears_the_moving_arms(tmp_path):
    """A 1/60 s shutter at 30 fps blurs the arms (the arms motion raises them within a frame or
    two in a 5-frame take): the image gradient along the arms drops, along the still shins not."""
    pytest.importorskip("bpy")
    from markerless_mocap.core.joints import TRC_JOINTS
    from markerless_mocap.core.trc import read_trc
    from markerless_mocap.studio.take import make_take
    R = (160, 120)
    runs = {}
    for name, shutter in (("sharp", None), ("blur", 1 / 60)):
        d = str(tmp_path / name)
        s = make_take(d, motion="arms", n_cameras=1, resolution=R, frames=5, fps=30, samples=4, seed=0,
                      plate_frames=1, shutter=shutter)
        runs[name] = _read(d, "videos")
        if shutter:
            assert s["render"]["shutter_s"] == pytest.approx(1 / 60)
            assert s["render"]["motion_blur"]["shutter_frames"] == pytest.approx(0.5)
            assert _meta(d)["render"]["motion_blur"]["position"] == "CENTER"
        else:
            assert s["render"]["motion_blur"] is None
    cam = load_calibration(os.path.join(d, "calib.toml"))[0]
    J = read_trc(os.path.join(d, "gt", "joints.trc"))["positions"]
    ix = {n: i for i, n in enumerate(TRC_JOINTS)}

    def band(f, segs):
        m = np.zeros((R[1], R[0]), np.uint8)
        for a, b in segs:
            for side in "lr":
                uv = np.round(cam.project(J[f, [ix[f"{side}_{a}"], ix[f"{side}_{b}"]]])).astype(int)
                cv2.line(m, tuple(int(v) for v in uv[0]), tuple(int(v) for v in uv[1]), 1, 6)
        return m > 0

    def grad(im):
        g = cv2.cvtColor(im.astype(np.float32), cv2.COLOR_BGR2GRAY)
        return np.hypot(cv2.Sobel(g, cv2.CV_32F, 1, 0), cv2.Sobel(g, cv2.CV_32F, 0, 1))

    arms, shins = [], []
    for f in range(5):
        ga, gb = grad(runs["sharp"][f]), grad(runs["blur"][f])
        a = band(f, [("shoulder", "elbow"), ("elbow", "wrist")])
        s = band(f, [("knee", "ankle")])
        arms.append(gb[a].mean() / ga[a].mean())
        shins.append(gb[s].mean() / ga[s].mean())
    assert np.mean(arms) < 0.92, arms
    assert abs(np.mean(shins) - 1) < 0.03, shins
    assert np.mean(arms) < np.mean(shins) - 0.06
