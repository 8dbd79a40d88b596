"""core.video: FrameSource on mp4 / image sequences, open_footage checks, frame ranges."""
import os
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from markerless_mocap.core import video
from markerless_mocap.core.errors import FootageError, MocapInputError
from markerless_mocap.core.video import FrameSource, open_footage, parse_frame_range

W, H = 96, 64
NBITS = 8


def encode(i, w=W, h=H):
    """A frame showing index i as 8 big black / white blocks (robust to mp4v)."""
    img = np.zeros((h, w, 3), np.uint8)
    bw = w // NBITS
    for b in range(NBITS):
        if (i >> b) & 1:
            img[:, b * bw:(b + 1) * bw] = 255
    img[:4, :, 2] = 128  # a red-ish stripe so the frames are colour
    return img


def decode(img):
    bw = img.shape[1] // NBITS
    g = img[8:, :, :].mean(axis=(0, 2))
    return sum(1 << b for b in range(NBITS) if g[b * bw + 2:(b + 1) * bw - 2].mean() > 128)


def write_mp4(path, n, fps=25.0, size=(W, H), offset=0):
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    assert wr.isOpened()
    for i in range(n):
        wr.write(encode(i + offset, *size))
    wr.release()
    return str(path)


@pytest.fixture(scope="module")
def mp4(tmp_path_factory):
    return write_mp4(tmp_path_factory.mktemp("vid") / "take.mp4", 60)


def test_mp4_sequential_and_random(mp4):
    with FrameSource(mp4) as src:
        assert src.is_video and src.frame_count == 60
        assert src.size == (W, H) and abs(src.fps - 25.0) < 1e-6
        assert src.count_verified in ("header+last-frame", "decoded")
        got = [decode(f) for f in src]
        assert got == list(range(60))
        f = src.read(5)
        assert f.dtype == np.uint8 and f.shape == (H, W, 3)
        rng = np.random.default_rng(0)
        idx = list(rng.integers(0, 60, 25)) + [59, 0, 58, 1, 30, 29, 31, 13, 12, -1]
        for i in idx:
            assert decode(src.read(i)) == int(i) % 60, i
        with pytest.raises(FootageError, match="take.mp4.*frame 60"):
            src.read(60)
    with pytest.raises(FootageError, match="closed"):
        src.read(0)


_RealCapture = cv2.VideoCapture


class _BadCapture:
    """Wraps cv2.VideoCapture: the header lies about the count (+25) and seeks land
    3 frames late, as some containers do."""

    def __init__(self, path):
        self._c = _RealCapture(path)

    def get(self, prop):
        v = self._c.get(prop)
        return v + 25 if prop == cv2.CAP_PROP_FRAME_COUNT else v

    def set(self, prop, val):
        if prop == cv2.CAP_PROP_POS_FRAMES:
            val += 3
        return self._c.set(prop, val)

    def __getattr__(self, name):
        return getattr(self._c, name)


def test_unreliable_seek_and_wrong_count_fallback(mp4, monkeypatch):
    monkeypatch.setattr(video.cv2, "VideoCapture", _BadCapture)
    with FrameSource(mp4) as src:
        assert src.seek_reliable is False
        assert src.count_verified == "decoded"
        assert src.frame_count == 60
        for i in [40, 3, 59, 10, 11, 30, 0, 45]:
            assert decode(src.read(i)) == i


def test_header_count_too_small(mp4, monkeypatch):
    class Short(_BadCapture):
        def get(self, prop):
            v = self._c.get(prop)
            return v - 10 if prop == cv2.CAP_PROP_FRAME_COUNT else v

        def set(self, prop, val):
            return self._c.set(prop, val)

    monkeypatch.setattr(video.cv2, "VideoCapture", Short)
    with FrameSource(mp4) as src:
        assert src.seek_reliable and src.count_verified == "decoded"
        assert src.frame_count == 60


def test_seek_verdict_matches_raw_opencv(mp4):
    cap = cv2.VideoCapture(mp4)
    raw_ok = True
    for i in (50, 20, 37, 13):
        cap.set(cv2.CAP_PROP_POS_FRAMES, i)
        raw_ok &= decode(cap.read()[1]) == i
    cap.release()
    with FrameSource(mp4) as src:
        assert src.seek_reliable == raw_ok


def _write_seq(folder, names, offset=0, size=(W, H)):
    os.makedirs(folder, exist_ok=True)
    for k, n in enumerate(names):
        cv2.imwrite(os.path.join(folder, n), encode(k + offset, *size))


def test_image_sequences(tmp_path):
    d = tmp_path / "seq"
    _write_seq(d, [f"img_{i:04d}.png" for i in range(12)])
    for p in (str(d), str(d / "img_*.png"), str(d / "img_%04d.png")):
        with FrameSource(p) as src:
            assert not src.is_video and src.frame_count == 12 and src.fps == 30.0
            assert src.size == (W, H)
            assert [decode(f) for f in src] == list(range(12))
            assert decode(src.read(7)) == 7 and decode(src.read(-1)) == 11
    assert FrameSource(str(d), fps=None).fps is None
    assert FrameSource(str(d), fps=24).fps == 24.0
    # natural order without zero padding
    n = tmp_path / "nat"
    _write_seq(n, [f"f{i}.jpg" for i in range(12)])
    with FrameSource(str(n)) as src:
        assert [decode(f) for f in src] == list(range(12))
    with FrameSource(str(n / "f%d.jpg")) as src:
        assert src.frame_count == 12 and decode(src.read(10)) == 10
    # a single image
    assert FrameSource(str(n / "f3.jpg")).frame_count == 1


def test_image_sequence_errors(tmp_path):
    d = tmp_path / "gap"
    _write_seq(d, ["a_001.png", "a_002.png", "a_004.png"])
    with pytest.raises(FootageError, match=r"a_003\.png.*missing"):
        FrameSource(str(d / "a_%03d.png"))
    with pytest.raises(FootageError, match="no file matches"):
        FrameSource(str(d / "b_%03d.png"))
    with pytest.raises(FootageError, match="matches no file"):
        FrameSource(str(d / "zz*.png"))
    e = tmp_path / "empty"
    e.mkdir()
    with pytest.raises(FootageError, match="no image files"):
        FrameSource(str(e))
    m = tmp_path / "mixed"
    _write_seq(m, ["m0.png"])
    cv2.imwrite(str(m / "m1.png"), np.zeros((10, 10, 3), np.uint8))
    src = FrameSource(str(m))
    with pytest.raises(FootageError, match=r"m1\.png.*frame 1.*10x10"):
        src.read(1)
    (m / "m2.png").write_text("not a png")
    src = FrameSource(str(m))
    with pytest.raises(FootageError, match=r"m2\.png.*cannot be read"):
        src.read(2)


def _cam(name, size):
    return SimpleNamespace(name=name, size=size)


def test_open_footage_ok(tmp_path, mp4):
    b = write_mp4(tmp_path / "b.mp4", 60)
    d = tmp_path / "seq"
    _write_seq(d, [f"i{k}.png" for k in range(60)])
    cams = [_cam("left", (W, H)), _cam("right", None)]
    srcs = open_footage([mp4, b], cams)
    assert [s.path for s in srcs] == [mp4, b]
    srcs = open_footage({"right": b, "left": mp4}, cams)
    assert [s.path for s in srcs] == [mp4, b]
    for s in srcs:
        s.close()
    # image sequence with the video's fps
    srcs = open_footage([mp4, str(d)], cams, fps=25.0)
    assert srcs[1].frame_count == 60


def test_open_footage_errors(tmp_path, mp4):
    cams = [_cam("left", (W, H)), _cam("right", (W, H))]
    bad = tmp_path / "garbage.mp4"
    bad.write_bytes(b"\x00" * 1000)
    short = write_mp4(tmp_path / "short.mp4", 40)
    slow = write_mp4(tmp_path / "slow.mp4", 60, fps=24.0)
    big = write_mp4(tmp_path / "big.mp4", 60, size=(128, 64))
    empty = tmp_path / "empty"
    empty.mkdir()
    missing = str(tmp_path / "nope.mp4")
    cases = [
        ([mp4, missing], "nope.mp4", "does not exist"),
        ([mp4, str(bad)], "garbage.mp4", "cannot be opened"),
        ([mp4, str(empty)], "empty", "no image files"),
        ([mp4, short], "short.mp4", "40 frames"),
        ([mp4, slow], "slow.mp4", "24 fps"),
        ([mp4, big], "big.mp4", "128x64"),
    ]
    for paths, fname, what in cases:
        with pytest.raises(FootageError) as ei:
            open_footage(paths, cams)
        msg = str(ei.value)
        assert "'right'" in msg and fname in msg and what in msg, msg
    with pytest.raises(FootageError, match="'right'"):
        open_footage({"left": mp4}, cams)
    with pytest.raises(FootageError, match="'centre'"):
        open_footage({"left": mp4, "right": mp4, "centre": mp4}, cams)
    with pytest.raises(FootageError, match="1 footage file"):
        open_footage([mp4], cams)


def test_parse_frame_range():
    assert parse_frame_range("2:5", 10) == range(2, 5)
    assert parse_frame_range(":5", 10) == range(0, 5)
    assert parse_frame_range("3:", 10) == range(3, 10)
    assert parse_frame_range(":-2", 10) == range(0, 8)
    assert parse_frame_range("-3:", 10) == range(7, 10)
    assert parse_frame_range("", 10) == range(10)
    assert parse_frame_range(None, 10) == range(10)
    assert parse_frame_range(":", 10) == range(10)
    assert parse_frame_range("4", 10) == range(4, 5)
    for bad, msg in [("a:3", "not an integer"), ("5:2", "empty"), ("0:11", "end 11"),
                     ("1:2:3", "one colon"), ("12:", "start 12"), ("10", "outside"),
                     ("3:3", "empty")]:
        with pytest.raises(MocapInputError, match=msg):
            parse_frame_range(bad, 10)


def _calibrated(size=(1920, 1080)):
    from markerless_mocap.core.camera import Camera, rodrigues
    w, h = size
    K = [[1400.0, 0.0, w / 2 - 3.2], [0.0, 1398.0, h / 2 + 4.1], [0.0, 0.0, 1.0]]
    return Camera("cam07", K, (-0.12, 0.05, 0.001, -0.0007, 0.0), rodrigues([0.1, -0.3, 0.05]),
                  [0.2, -0.1, 5.0], size)


def _world_points(cam, n=50):
    rng = np.random.default_rng(3)
    Xc = np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-0.6, 0.6, n), rng.uniform(3, 7, n)])
    return (Xc - cam.t) @ cam.R


def test_footage_of_another_size_is_fitted_and_said():
    """Real footage and its calibration disagree on the image size: a proxy at another
    resolution is the same picture (a world point lands where cv2.resize puts its pixel);
    a few pixels off (codec padding to 16, a trimmed sensor window) are cropped or padded
    at the right / bottom edge (pixels stay where they were); the note says which."""
    cam = _calibrated()
    X = _world_points(cam)
    uv = cam.project(X)
    same, note = video.fit_camera_to_footage(cam, (1920, 1080))
    assert same is cam and note is None
    half, note = video.fit_camera_to_footage(cam, (960, 540))
    assert half.size == (960, 540) and "scaled by 0.5" in note and "cam07" in note
    np.testing.assert_allclose(half.project(X), (uv + 0.5) * 0.5 - 0.5, atol=1e-9)
    for size, words in (((1920, 1088), "8 px taller"), ((1912, 1080), "8 px narrower"),
                        ((1904, 1071), "16 px narrower and 9 px shorter")):
        c, note = video.fit_camera_to_footage(cam, size)
        assert c.size == size and words in note and "right / bottom edge" in note, note
        np.testing.assert_allclose(c.project(X), uv, atol=1e-9)
    both, note = video.fit_camera_to_footage(cam, (960, 544))       # a proxy, padded to 16
    assert both.size == (960, 544) and "scaled by 0.5" in note and "4 px taller" in note
    np.testing.assert_allclose(both.project(X), (uv + 0.5) * 0.5 - 0.5, atol=1e-9)
    import dataclasses
    blind, note = video.fit_camera_to_footage(dataclasses.replace(cam, size=None), (640, 480))  # EasyMocap
    assert blind.size == (640, 480) and note is None
    with pytest.raises(FootageError, match=r"cam07.*1080x1920.*1920x1080.*rotated"):
        video.fit_camera_to_footage(cam, (1080, 1920))
    with pytest.raises(FootageError, match=r"cam07.*1280x1024.*1920x1080") as e:
        video.fit_camera_to_footage(cam, (1280, 1024))
    assert "rotated" not in str(e.value)
    small = cam.resized((640, 360))                                   # 360 encoded as 368
    assert video.fit_camera_to_footage(small, (640, 368))[0].size == (640, 368)
    with pytest.raises(FootageError, match="rotated"):                # the slack is 3% of a side at most
        video.fit_camera_to_footage(cam.resized((64, 48)), (48, 64))
    cams, notes = video.fit_cameras_to_footage([cam, cam], [SimpleNamespace(size=(1920, 1080)),
                                                            SimpleNamespace(size=(960, 540))])
    assert cams[0] is cam and cams[1].size == (960, 540) and len(notes) == 1


def test_footage_lengths_are_aligned_or_refused():
    """Cameras stopped a few frames apart: the take is the frames all have (said); lengths
    far apart without offsets: refused as a likely wrong file, saying how to give offsets;
    with offsets, camera c's frame f + offset is take frame f."""
    names = ["cam01", "cam02", "cam03"]
    assert video.common_frames(names, [40, 40, 40]) == (0, 40, None)
    lo, hi, note = video.common_frames(names, [40, 38, 41])
    assert (lo, hi) == (0, 38) and "cam02 38" in note and "the 38 frames every camera has" in note
    with pytest.raises(FootageError, match=r"'cam02' has 5 frames but camera 'cam01' has 40.*--offset"):
        video.common_frames(["cam01", "cam02"], [40, 5], how="give --offset NAME=K")
    lo, hi, note = video.common_frames(names, [100, 60, 75], [40, 0, 12])
    assert (lo, hi) == (0, 60) and "cam01 100 from frame 40" in note
    assert video.common_frames(names, [10, 10, 10], [0, 3, -2])[:2] == (2, 7)
    with pytest.raises(FootageError, match="no frame is in every camera's footage"):
        video.common_frames(names, [10, 10, 10], [0, 12, 0])

    class Src:
        def __init__(self, n):
            self.frame_count, self.size, self.fps, self.path, self.reads = n, (4, 3), 30.0, f"v{n}", []

        def read(self, i):
            assert 0 <= i < self.frame_count
            self.reads.append(i)
            return i

        def close(self):
            pass

    srcs = [Src(100), Src(60), Src(75)]
    out, note = video.align_footage(names, srcs, [40, 0, 12])
    assert [s.frame_count for s in out] == [60] * 3 and [s.read(5) for s in out] == [45, 5, 17]
    with pytest.raises(FootageError, match="outside the 60 frames"):
        out[0].read(60)
    same, note = video.align_footage(names, [Src(40), Src(40), Src(40)])
    assert note is None and all(isinstance(s, Src) for s in same)
    with pytest.raises(FootageError, match="0 or more"):
        video.align_footage(names, srcs, [0, -1, 0])


def test_take_fps_comes_from_the_footage_or_the_user(tmp_path, mp4):
    from markerless_mocap.core.video import DEFAULT_FPS, take_fps
    d = tmp_path / "seq"
    _write_seq(d, [f"i{k}.png" for k in range(60)])
    cams = [_cam("left", (W, H)), _cam("right", (W, H))]
    # a sequence mixed with a video takes the video's rate (it used to be refused: 30 vs 25)
    srcs = open_footage([mp4, str(d)], cams, fps=None)
    assert take_fps(["left", "right"], srcs) == (25.0, []) and srcs[1].fps == 25.0
    # sequences alone: the default, said unless the user chose it
    srcs = open_footage([str(d), str(d)], cams, fps=None)
    fps, notes = take_fps(["left", "right"], srcs, how="give --fps")
    assert fps == DEFAULT_FPS and len(notes) == 1 and notes[0].endswith("give --fps")
    srcs = open_footage([str(d), str(d)], cams, fps=None)          # (take_fps wrote 30 on them)
    assert take_fps(["left", "right"], srcs, default=50.0, how=None) == (50.0, [])
    assert [s.fps for s in srcs] == [50.0, 50.0]
    # a rate given overrides the video's, with a note naming the camera and both rates
    srcs = open_footage([mp4, str(d)], cams, fps=None)
    fps, notes = take_fps(["left", "right"], srcs, 100.0)
    assert fps == 100.0 and [s.fps for s in srcs] == [100.0, 100.0]
    assert len(notes) == 1 and "camera left" in notes[0] and "25 fps" in notes[0] and "100 fps" in notes[0]
    assert take_fps(["left", "right"], srcs, 100.0 * (1 + 1e-4))[1] == []
    for bad in (0.0, -5.0, float("nan")):
        with pytest.raises(MocapInputError, match="frame rate"):
            take_fps(["left", "right"], srcs, bad)


def test_a_plate_at_another_resolution_is_resized_else_refused(tmp_path):
    """A proxy take's full-resolution plate is the same picture at another resolution:
    resized on reading, and said; a plate of another shape is refused naming the camera,
    the file and both sizes."""
    from markerless_mocap.core.video import ScaledSource, open_plate
    cam = _calibrated((1920, 1080)).resized((960, 540))
    big = tmp_path / "big"
    _write_seq(big, ["p0.png", "p1.png"], size=(1920, 1080))
    src, note = open_plate(str(big), cam)
    assert isinstance(src, ScaledSource) and src.size == (960, 540) and src.read(1).shape == (540, 960, 3)
    assert "plate" in note and "1920x1080" in note and "960x540" in note
    same = tmp_path / "same"
    _write_seq(same, ["p0.png"], size=(960, 540))
    src, note = open_plate(str(same), cam)
    assert note is None and not isinstance(src, ScaledSource)
    odd = tmp_path / "odd"
    _write_seq(odd, ["p0.png"], size=(960, 720))
    with pytest.raises(FootageError, match=r"odd.*960x720.*960x540"):
        open_plate(str(odd), cam)
    with pytest.raises(FootageError, match="plate of camera"):
        open_plate(str(tmp_path / "missing.mp4"), cam)
