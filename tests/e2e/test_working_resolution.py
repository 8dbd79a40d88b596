"""Footage at other resolutions than the studio's.

The tracker's near / lost tolerances were set where a 1.75 m actor at the rig's centre is
230-410 px tall; they scale with his projected height (core.pipeline.pixel_scale).  On
request (``work_actor_px``) footage is tracked on frames resized so that he is that tall.

On the shipped demo take upscaled 2x (cameras scaled to match), the default tracks the
first frames like the original footage, with none flagged lost; with the tolerances
unscaled they are flagged lost.  The resized cameras and frames are consistent."""
import os

import numpy as np
import pytest

from markerless_mocap.core.calib_io import load_calibration
from markerless_mocap.core.camera import Camera
from markerless_mocap.core.pipeline import (TUNED_ACTOR_PX, actor_heights_px, load_init_joints, pixel_scale,
                                            rig_centre, track_frames, working_cameras, working_rig)
from markerless_mocap.core.tracker import TrackerConfig
from markerless_mocap.core.video import FrameSource, ScaledSource, open_footage

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TAKE = os.path.join(ROOT, "data", "demo_take")
CAMS = ("cam01", "cam02", "cam03", "cam05")


def _take():
    cams = {c.name: c for c in load_calibration(os.path.join(TAKE, "calib.toml"))}
    cams = [cams[n] for n in CAMS]
    src = open_footage([os.path.join(TAKE, "videos", f"{n}.mp4") for n in CAMS], cams)
    plates = [FrameSource(os.path.join(TAKE, "plates", f"{n}.mp4")) for n in CAMS]
    return cams, src, plates


def _ring(size=(1920, 1080), fx=1600.0, dist=4.0, n=4):
    return [Camera.look_at(f"c{i}", (dist * np.sin(a), dist * np.cos(a), 1.5), (0.1, -0.2, 1.0), size, fx=fx)
            for i, a in enumerate(np.linspace(0, 2 * np.pi, n, endpoint=False) + 0.3)]


def test_rig_centre_and_actor_height():
    cams = _ring()
    np.testing.assert_allclose(rig_centre(cams), (0.1, -0.2, 1.0), atol=1e-9)
    h = actor_heights_px(cams)
    # a 1.75 m segment about 4 m away through a 1600 px lens: about 1600 * 1.75 / 4 px
    assert all(600 < v < 800 for v in h), h
    one = rig_centre(cams[:1])                    # one camera: 4 m along its axis
    np.testing.assert_allclose(np.linalg.norm(one - cams[0].center), 4.0)


def test_pixel_scale_follows_the_actor_outside_the_tuned_range():
    cams, src, plates = _take()
    for x in src + plates:
        x.close()
    assert pixel_scale(cams) == 1.0                       # the studio framing
    big = _ring(fx=1600.0)
    h = float(np.median(actor_heights_px(big)))
    assert abs(pixel_scale(big) - h / TUNED_ACTOR_PX[1]) < 1e-12 and pixel_scale(big) > 1.5
    small = _ring(fx=300.0)                            # smaller than tuned: kept
    assert max(actor_heights_px(small)) < 200 and pixel_scale(small) == 1.0
    h0 = float(np.median(actor_heights_px(cams)))
    assert abs(pixel_scale([c.scaled(2.0) for c in cams]) - 2 * h0 / TUNED_ACTOR_PX[1]) < 0.01


def test_working_cameras_scale_only_cameras_that_show_the_actor_too_tall():
    near = _ring(fx=1600.0)[:2]
    far = [Camera.look_at("far", (0.1, -12.0, 1.5), (0.1, -0.2, 1.0), (1920, 1080), fx=1600.0)]
    cams, scales = working_cameras(near + far, 400)
    h = actor_heights_px(near + far)
    assert scales[2] == 1.0 and cams[2] is far[0] and h[2] < 400
    for c0, c1, f, h0 in zip(near, cams, scales, h):
        assert abs(f - 400 / h0) < 1e-3 * f
        assert c1.size == (round(1920 * f), round(1080 * f))
    assert abs(actor_heights_px(cams)[0] - 400) < 2.0
    # the scaled camera sees a world point where the resized image shows it
    X = np.array([[0.2, 0.1, 1.2], [-0.3, 0.4, 0.5]])
    sx, sy = cams[0].size[0] / 1920, cams[0].size[1] / 1080
    np.testing.assert_allclose(cams[0].project(X), (near[0].project(X) + 0.5) * [sx, sy] - 0.5, atol=1e-9)
    assert working_cameras(near, 0)[0][0] is near[0] and working_cameras(near, None)[1] == [1.0, 1.0]


def test_scaled_source_resizes_frames():
    cams, src, plates = _take()
    try:
        w, h = cams[0].size
        s = ScaledSource(src[0], (w // 2, h // 2))
        assert s.frame_count == src[0].frame_count and s.read(1).shape == (h // 2, w // 2, 3)
        tall = min(actor_heights_px(cams))
        work, srcs, pls, scales = working_rig(cams, src, plates, actor_px=tall / 2)
        assert all(f < 0.51 for f in scales)
        assert srcs[2].read(0).shape[:2] == work[2].size[::-1] and pls[3].read(0).shape[:2] == work[3].size[::-1]
        _, same, _, _ = working_rig(cams, src, plates)
        assert same[0] is src[0]                       # the studio framing is kept
    finally:
        for x in src + plates:
            x.close()


@pytest.mark.slow
def test_upscaled_footage_tracks_like_the_original():
    cams, src, plates = _take()
    try:
        _, joints = load_init_joints(os.path.join(TAKE, "gt", "init_joints.json"), cams)
        ref = [J for _, _, _, J in track_frames(cams, src, range(3), joints, plates=plates)]
        big = [c.scaled(2.0) for c in cams]
        up = [ScaledSource(s, c.size) for s, c in zip(src, big)]
        up_pl = [ScaledSource(p, c.size) for p, c in zip(plates, big)]

        def err(out):
            return np.linalg.norm(np.array([J for *_, J in out]) - np.array(ref), axis=2).mean()
        out = list(track_frames(big, up, range(3), joints, plates=up_pl))
        assert out[-1][0].lost == [] and out[-1][0].config.pixel_scale > 1.3
        assert err(out) < 0.010, err(out)
        # resized so that the actor is as tall as in the original footage
        half = list(track_frames(big, up, range(3), joints, plates=up_pl,
                                 work_actor_px=float(np.median(actor_heights_px(cams)))))
        assert half[-1][0].lost == [] and err(half) < 0.010, err(half)
        # unscaled tolerances: the same fit looks far worse (the lost test's near fraction
        # and coverage count model / image distances within them)
        raw = list(track_frames(big, up, range(3), joints, plates=up_pl, config=TrackerConfig(pixel_scale=1.0)))
        scaled, unscaled = out[-1][0], raw[-1][0]
        assert np.median(unscaled.near_fraction) < np.median(scaled.near_fraction) - 0.1
    finally:
        for x in src + plates:
            x.close()
