"""studio.film: each effect of re-filming a take measured on takes made in numpy (PNG
sequences, no Blender), H.264 and the 1/60 s shutter on tiny Blender encodes and renders."""
import json
import os

import cv2
import numpy as np
import pytest

from markerless_mocap.core.calib_io import load_calibration, save_toml
from markerless_mocap.core.camera import Camera
from markerless_mocap.core.errors import MocapInputError
from markerless_mocap.core.video import FrameSource
from markerless_mocap.studio import film as F


def _take(d, frames, plates, ncam=2, fps=30.0):
    """A take folder (studio layout, PNG sequences) whose camera c shows ``frames[c]`` and
    ``plates[c]`` (lists of uint8 (H, W, 3))."""
    d = str(d)
    os.makedirs(os.path.join(d, "gt"), exist_ok=True)
    H, W = frames[0][0].shape[:2]
    cams = [Camera.look_at(f"cam{i + 1:02d}", (4 * np.cos(i), 4 * np.sin(i), 1.5), (0, 0, 1), (W, H), 200.0)
            for i in range(ncam)]
    save_toml(cams, os.path.join(d, "calib.toml"))
    for c, cam in enumerate(cams):
        for kind, ims in (("videos", frames[c]), ("plates", plates[c])):
            os.makedirs(os.path.join(d, kind, cam.name), exist_ok=True)
            for i, im in enumerate(ims):
                cv2.imwrite(os.path.join(d, kind, cam.name, f"f{i:04d}.png"), im)
    with open(os.path.join(d, "gt", "joints.trc"), "w") as f:
        f.write("ground truth stand-in\n")
    with open(os.path.join(d, "take.json"), "w") as f:
        json.dump({"motion": "test", "frames": len(frames[0]), "fps": fps}, f)
    return d


def _bands(levels, W=120, H=48):
    im = np.zeros((H, W, 3), np.uint8)
    for k, v in enumerate(levels):
        im[:, k * W // len(levels):(k + 1) * W // len(levels)] = v
    return im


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


LEVELS = (32, 128, 200)


@pytest.fixture(scope="module")
def flat(tmp_path_factory):
    """Two cameras looking at three flat grey bands (32, 128, 200), 24 frames and 5 plate frames."""
    im = _bands(LEVELS)
    return _take(tmp_path_factory.mktemp("flat"), [[im] * 24] * 2, [[im] * 5] * 2)


@pytest.fixture(scope="module")
def noisy(flat, tmp_path_factory):
    d = str(tmp_path_factory.mktemp("noisy") / "take")
    F.refilm_take(flat, d, noise=12.0, plate_frames=12, seed=3)
    return d


def _band(X, k, n=len(LEVELS), margin=3):
    W = X.shape[2]
    return X[:, margin:-margin, k * W // n + margin:(k + 1) * W // n - margin]


def test_noise_std_at_mid_grey_is_the_one_asked(flat, noisy, tmp_path):
    X = _read(noisy, "videos")
    got = np.sqrt(((_band(X, 1) - 128) ** 2).mean())
    assert abs(got / 12.0 - 1) < 0.10, got
    assert abs(got / 12.0 - 1) < 0.03, got            # it is in fact much closer than 10%
    F.refilm_take(flat, tmp_path / "n4", noise=4.0, seed=3)
    got4 = np.sqrt(((_band(_read(tmp_path / "n4", "videos"), 1) - 128) ** 2).mean())
    assert abs(got4 / 4.0 - 1) < 0.10, got4


def test_noise_depends_on_the_signal(noisy):
    """Darker pixels get less noise: std = sqrt(read^2 + gain v), read^2 a quarter of the
    variance at 128 (0.66 sigma at 32, 1.18 sigma at 200)."""
    X = _read(noisy, "videos")
    stds = [np.sqrt(((_band(X, k) - v) ** 2).mean()) for k, v in enumerate(LEVELS)]
    assert stds[0] < 0.8 * stds[1] and stds[2] > 1.1 * stds[1], stds
    model = F.Noise(12.0)
    for s, v in zip(stds, LEVELS):
        assert abs(s / model.std(v) - 1) < 0.05, (v, s, model.std(v))


def test_noise_is_fresh_every_frame_and_mildly_correlated_in_space(noisy):
    X = _read(noisy, "videos")
    N = _band(X, 1) - 128
    r_t = np.corrcoef(N[:-1].ravel(), N[1:].ravel())[0, 1]
    assert abs(r_t) < 0.02, r_t
    r_x = np.corrcoef(N[:, :, :-1].ravel(), N[:, :, 1:].ravel())[0, 1]
    r_y = np.corrcoef(N[:, :-1].ravel(), N[:, 1:].ravel())[0, 1]
    r_d = np.corrcoef(N[:, :-1, :-1].ravel(), N[:, 1:, 1:].ravel())[0, 1]
    assert abs(r_x - 0.44) < 0.04 and abs(r_y - 0.44) < 0.04 and abs(r_d - 0.20) < 0.04, (r_x, r_y, r_d)
    r_c = np.corrcoef(N[..., 0].ravel(), N[..., 1].ravel())[0, 1]
    assert abs(r_c) < 0.02, r_c                       # channels independent
    # the other camera's noise is its own
    M = _band(_read(noisy, "videos", "cam02"), 1) - 128
    assert abs(np.corrcoef(N.ravel(), M.ravel())[0, 1]) < 0.02


def test_plate_frames_and_their_noise(noisy):
    P, X = _read(noisy, "plates"), _read(noisy, "videos")
    assert len(P) == 12 and len(X) == 24
    assert _meta(noisy)["film"]["plate_frames"] == 12
    Np, Nx = _band(P, 1) - 128, _band(X, 1) - 128
    # plate frame i against take frame i (the same seed, camera and frame number), and plate
    # frames 5 apart (the same source frame): over 12 and 5 frames a correlation varies by under 0.01
    assert abs(np.corrcoef(Np.ravel(), Nx[:12].ravel())[0, 1]) < 0.03
    assert abs(np.corrcoef(Np[:5].ravel(), Np[5:10].ravel())[0, 1]) < 0.03
    assert abs(np.sqrt((Np ** 2).mean()) / 12 - 1) < 0.05


def test_noise_only_where_asked(flat, tmp_path):
    """Without effects a re-filmed take is its source, pixel for pixel."""
    F.refilm_take(flat, tmp_path / "same", seed=3)
    assert np.array_equal(_read(tmp_path / "same", "videos"), _read(flat, "videos"))
    assert np.array_equal(_read(tmp_path / "same", "plates"), _read(flat, "plates"))


@pytest.fixture(scope="module")
def textured(tmp_path_factory):
    """A textured scene (values 40..215), still, 30 frames at 30 fps, 5 plate frames."""
    rng = np.random.default_rng(1)
    im = cv2.resize(rng.integers(40, 216, (12, 16, 3)).astype(np.uint8), (160, 120), interpolation=cv2.INTER_LINEAR)
    return _take(tmp_path_factory.mktemp("textured"), [[im] * 30] * 3, [[im] * 5] * 3, ncam=3)


def test_drift_between_plate_and_take(textured, tmp_path):
    d = str(tmp_path / "drift")
    # a little noise dithers the gains (without it a 0.3% gain rounds back to the same 8-bit values)
    F.refilm_take(textured, d, drift=F.Drift(exposure=0.04, wb=0.03), noise=2.0, seed=5)
    film = _meta(d)["film"]
    src = _read(textured, "videos")[0].reshape(-1, 3).mean(0)
    ratios = []
    for cam in ("cam01", "cam02", "cam03"):
        g = film["cameras"][cam]["drift_bgr"]
        plate = _read(d, "plates", cam).reshape(-1, 3).mean(0)          # 5 frames, 30 in the take
        take = _read(d, "videos", cam).reshape(-1, 3).mean(0)
        np.testing.assert_allclose(plate / src, g["plate"], atol=1e-3)
        np.testing.assert_allclose(take / src, g["take"], atol=1e-3)
        r = take / plate
        np.testing.assert_allclose(r, g["take_over_plate"], atol=1.5e-3)
        # green carries the exposure alone; red and blue their white balance on top
        e = r[1]
        assert 0.02 - 1e-3 <= abs(e - 1) <= 0.04 + 1e-3 or 0.02 - 1e-3 <= abs(1 / e - 1) <= 0.04 + 1e-3, e
        for c in (0, 2):
            w = r[c] / e
            assert 0.015 - 1e-3 <= max(w, 1 / w) - 1 <= 0.03 + 1e-3, (cam, c, w)
        assert abs(g["plate"][1] - 1) > 5e-3 and abs(g["take"][1] - 1) > 5e-3   # neither is the studio's
        ratios.append(r)
    assert np.ptp(np.array(ratios), axis=0).max() > 0.01                # each camera drifts its own way


def test_flicker_is_slow_and_of_the_asked_amplitude(textured, tmp_path):
    d = str(tmp_path / "flicker")
    F.refilm_take(textured, d, flicker=0.02, noise=2.0, plate_frames=30, seed=5)
    film = _meta(d)["film"]
    src = _read(textured, "videos")[0].mean()
    for cam in ("cam01", "cam02"):
        X = _read(d, "videos", cam)
        g = X.reshape(len(X), -1).mean(1) / src
        want = np.array(film["cameras"][cam]["flicker_videos"])
        np.testing.assert_allclose(g, want, atol=5e-4)
        assert abs(np.abs(g - 1).max() - 0.02) < 1e-3                    # peak deviation = amplitude
        assert abs(g.mean() - 1) < 1e-3                                   # a modulation, not a step
        m = g - g.mean()
        assert np.corrcoef(m[:-1], m[1:])[0, 1] > 0.85                    # slow: smooth from frame to frame
        P = _read(d, "plates", cam)
        gp = P.reshape(len(P), -1).mean(1) / src
        np.testing.assert_allclose(gp, film["cameras"][cam]["flicker_plates"], atol=5e-4)
        assert np.abs(gp - g).max() > 0.005                               # drawn apart from the take's


def test_reproducible_from_the_seed(flat, tmp_path):
    kw = dict(noise=8.0, drift=0.03, flicker=0.02, plate_frames=7)
    for name, seed in (("a", 11), ("b", 11), ("c", 12)):
        F.refilm_take(flat, tmp_path / name, seed=seed, **kw)
    a, b, c = (_read(tmp_path / n, "videos") for n in "abc")
    assert np.array_equal(a, b) and np.array_equal(_read(tmp_path / "a", "plates"), _read(tmp_path / "b", "plates"))
    assert not np.array_equal(a, c)
    assert _meta(tmp_path / "a")["film"]["cameras"] == _meta(tmp_path / "b")["film"]["cameras"]


def test_take_folder(flat, noisy, tmp_path):
    meta = _meta(noisy)
    assert meta["motion"] == "test" and meta["fps"] == 30.0 and meta["film"]["seed"] == 3
    assert meta["film"]["noise"] == {"sigma": 12.0, "read_share": 0.25, "neighbour": 0.25}
    assert meta["film"]["bitrate"] is None and meta["film"]["drift"] is None
    assert meta["film"]["asked"] == F.asked(noise=12.0, plate_frames=12, seed=3)
    assert meta["film"]["asked"] != F.asked(noise=12.0, plate_frames=12, seed=4)
    assert F.describe(**F.CONDITIONS["all"]) == ("noise 6 at grey 128, drift 4% exposure, 3% white balance, "
                                                 "flicker 2%, H.264 0.15 bpp, 30-frame plates")
    assert [c.name for c in load_calibration(os.path.join(noisy, "calib.toml"))] == ["cam01", "cam02"]
    assert os.path.isfile(os.path.join(noisy, "gt", "joints.trc"))
    assert not [p for p in os.listdir(os.path.dirname(noisy)) if p.startswith(".")]   # no work folder left
    # a take folder is replaced, any other folder refused
    F.refilm_take(flat, noisy, noise=12.0, plate_frames=12, seed=3, frames=10)
    assert len(_read(noisy, "videos")) == 10 and _meta(noisy)["frames"] == 10
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(MocapInputError, match="not a take folder"):
        F.refilm_take(flat, other, noise=1.0)
    assert (other / "notes.txt").read_text() == "mine"
    with pytest.raises(MocapInputError):
        F.refilm_take(flat, flat, noise=1.0)


def test_flicker_and_drift_gains_are_seeded():
    fl = F.Flicker(0.03)
    a = F.flicker_gains(fl, 90, 30.0, 0, 1, "videos")
    assert np.array_equal(a, F.flicker_gains(fl, 90, 30.0, 0, 1, "videos"))
    assert not np.allclose(a, F.flicker_gains(fl, 90, 30.0, 0, 1, "plates"))
    assert not np.allclose(a, F.flicker_gains(fl, 90, 30.0, 0, 2, "videos"))
    assert abs(np.abs(a - 1).max() - 0.03) < 1e-12
    g = F.drift_gains(F.Drift(0.05, 0.02), 0, 0)
    np.testing.assert_allclose(g["take"] / g["plate"], g["take_over_plate"])


# -- Blender: H.264 and motion blur ---------------------------------------------------

def test_h264_bitrate_and_colours(textured, tmp_path):
    pytest.importorskip("bpy")
    d = str(tmp_path / "h264")
    film = F.refilm_take(textured, d, noise=6.0, bitrate=0.3, plate_frames=30, seed=2)
    W, H = 160, 120
    for cam in ("cam01", "cam02", "cam03"):
        for kind in ("videos", "plates"):
            rec = film["cameras"][cam]["kbps_" + kind]
            assert rec["asked"] == pytest.approx(0.3 * W * H * 30 / 1000)
            size = os.path.getsize(os.path.join(d, kind, cam + ".mp4"))
            measured = size * 8 / (30 / 30.0) / 1000
            assert measured == pytest.approx(rec["measured"], abs=0.01)
            assert abs(measured / rec["asked"] - 1) < 0.10, (cam, kind, rec)
        src = FrameSource(os.path.join(d, "videos", cam + ".mp4"))
        assert src.frame_count == 30 and abs(src.fps - 30) < 1e-3 and src.size == (W, H)
        src.close()
    # the re-filmed frames read back as the textured scene, within a few levels once noise and
    # compression are averaged over the 30 frames (the writer's 8-bit conversions darken by
    # about one level)
    X = _read(d, "videos")
    S = _read(textured, "videos")[0]
    err = (X.mean(0) - S).reshape(-1, 3)
    assert np.abs(err.mean(0)).max() < 2.0 and np.sqrt((err ** 2).mean()) < 6.0, (err.mean(0), np.sqrt((err ** 2).mean()))
    assert np.corrcoef(X.mean(0).ravel(), S.ravel())[0, 1] > 0.98
    assert _read(d, "plates").shape[0] == 30
    meta = _meta(d)
    assert meta["film"]["encoder"]["preset"] == "REALTIME" and meta["film"]["output"].startswith("H.264")


def test_h264_keeps_saturated_colours(tmp_path):
    """Blender's writer (BT.709) and OpenCV's reader (BT.601) disagree on colours: a studio
    video of pure green 200 reads (16, 234, 6).  encode_h264 undoes that round trip, so the
    colours a studio video holds read back as given instead of growing more saturated each
    time (234 would read back 255)."""
    pytest.importorskip("bpy")
    studio = [tuple(np.clip(F.ROUND_TRIP_BGR @ c, 0, 255)) for c in [(0, 0, 200), (0, 200, 0), (200, 0, 0)]]
    colours = [(128, 128, 128), (30, 30, 30), (220, 220, 220), (60, 120, 180), (40, 180, 90)] + studio
    im = np.zeros((64, 16 * len(colours), 3), np.uint8)
    for k, c in enumerate(colours):
        im[:, 16 * k:16 * (k + 1)] = c
    p = str(tmp_path / "c.mp4")
    F.encode_h264([im] * 4, p, 30.0, F.H264(bpp=4.0, preset="GOOD", passes=1))
    got = FrameSource(p).read(1).astype(float)
    for k, c in enumerate(colours):
        patch = got[16:48, 16 * k + 4:16 * (k + 1) - 4].reshape(-1, 3).mean(0)
        assert np.abs(patch - c).max() < 4, (c, patch)
    # what the round trip does, which the pre-correction undoes
    assert np.allclose(F.ROUND_TRIP_BGR @ [0, 200, 0], [6.4, 234.4, 15.7], atol=0.1)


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
