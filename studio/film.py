"""Re-film a studio take through a camera (numpy / OpenCV; Blender's video writer for H.264).

The studio's renders are clean: near noise-free, the plate 5 almost identical frames, the
same exposure for the plate and the take, written at a high bitrate.  Real cameras give
none of that.  :func:`refilm_take` reads a rendered take (``studio.take`` layout: mp4s or
the PNG sequences of ``studio.lens``) and writes a new take folder whose videos and plates
went through a camera model, each effect switched on by its own argument:

Sensor noise (``noise``, :class:`Noise`)
    Added to the **8-bit values** (the camera's processed output, not linear light), in
    every channel independently: variance ``read**2 + gain * v`` at value ``v`` (0..255),
    the heteroscedastic (Poisson-Gaussian) noise level function of a camera's output.
    ``sigma`` is the std asked at mid-grey (v = 128); ``read_share`` of that variance is
    read noise (signal-independent), the rest shot noise (proportional to ``v``): with
    the defaults the std is 0.5 sigma at black and 1.3 sigma at white.  (In linear light
    with a pure gamma encode, shot noise would come out nearly flat in 8-bit values and
    the shadows the noisiest; processed camera video, black level and shadow denoising
    applied, does not look like that, so the model is written on the output values.)
    Demosaicing spreads each photosite's noise over its neighbours: the white noise is
    filtered by the separable kernel ``[a, 1, a]`` (``a = neighbour``, 0.25: correlation
    0.44 between horizontal or vertical neighbours, 0.20 between diagonal ones), its
    variance renormalised so the per-pixel std is exactly the model's.  Drawn afresh for
    every frame of every camera, plates and take alike, from
    ``np.random.default_rng([seed, 0, camera index, 0 take / 1 plate, frame])``; values
    are clipped to 0..255 (a saturated sensor) and rounded.
Plates (``plate_frames``)
    ``N`` plate frames, cycling the source's (5, nearly identical), each with its own
    noise: the many noisy empty-room frames a real plate is.
Exposure and white-balance drift (``drift``, :class:`Drift`)
    Between the plate and the take, per camera: the take's global gain over the
    plate's is ``(1 + e) ** +-1`` and its red and blue gains over the plate's (green
    fixed, as white balance works) ``(1 + w) ** +-1`` each, with magnitudes ``e``, ``w``
    drawn uniformly in [1/2, 1] of the amplitudes and seeded signs; the plate and the
    take each get half of it (geometric), so neither is the studio's own exposure.
Slow flicker (``flicker``, :class:`Flicker`)
    Within the take (and, drawn independently, within the plate), per camera: a gain
    ``1 + A s(t)`` per frame, ``s`` a sum of ``components`` sinusoids of seeded
    frequencies (log-uniform in ``freq_hz``, 0.3-2 Hz), weights and phases, made zero-mean
    over the frames written and scaled so that its largest ``|s|`` there is 1: ``A`` is
    the peak deviation, and the mean exposure is the drift's.  Lights on mains beating
    slowly with the frame rate, auto-exposure hunting.
H.264 at a device's bitrate (``bitrate``, :class:`H264`)
    Given in bits per pixel per frame (bpp; ``kbit/s = bpp * W * H * fps / 1000``), so
    it means the same at any resolution.  What devices record, H.264 (the figures are
    the devices' usual ones, rounded): a phone at 1080p30 about 16-20 Mbit/s (0.26-0.32
    bpp), at 4K30 about 45-50 Mbit/s (0.18-0.20 bpp); an action camera at 4K60 60 Mbit/s
    (0.12 bpp) or 100 Mbit/s at 4K30 (0.40 bpp); a messaging app's or video call's 720p30
    1-2 Mbit/s (0.04-0.07 bpp).  Encoded by Blender's own FFMPEG writer (``bpy``, already
    the studio's dependency: x264 asked for a bitrate, no rate factor, capped at it over a
    one-second buffer as a device's constant-bitrate encoder is), the plate and the take
    as separate files, a keyframe every second and no B-frames, x264 preset
    ``superfast`` (Blender's "REALTIME") by default: a phone's hardware encoder is nearer
    that than x264's medium in quality per bit.  x264's one-pass rate control overshoots
    a take of a second or two (10-25% at 0.15-0.3 bpp on 40 frames), so the encode is
    repeated with the target scaled by the miss, up to 3 times, until the file is within
    5%; the file's real bitrate (its size over its duration) is recorded.  Without
    ``bitrate`` the frames are written losslessly, as PNG sequences
    (``videos/<cam>/f0000.png``, as ``studio.lens`` does).

Order: source frame -> gains (drift x flicker) -> noise (of the gained signal) -> clip,
round -> encode.  The source is the studio's crf-20 H.264 (or PNG) decoded: the noise-free
scene, already compressed once.  The gains apply to 8-bit values: without noise to dither
them, a gain under 0.4% rounds mid-grey back to itself.

Colour: Blender's writer encodes with BT.709 coefficients, and OpenCV (FrameSource) decodes
with BT.601's, which makes saturated colours more saturated on every round trip (pure green
200 reads back 234).  The studio's takes have that once; to not apply it a second time, each
frame is given to the encoder through the inverse of that round trip
(:data:`ROUND_TRIP_BGR`), so the re-filmed video reads back as the re-filmed frames.

``take.json`` is copied with a "film" entry: what was asked, and per camera the gains
drawn, the flicker per frame and the measured bitrates.
"""
import dataclasses
import json
import os
import shutil
import tempfile
import time

import cv2
import numpy as np

from ..core.errors import MocapInputError
from ..core.fileio import atomic_path, atomic_write_text

__all__ = ["Noise", "Drift", "Flicker", "H264", "CONDITIONS", "refilm_take", "asked", "describe", "encode_h264",
           "flicker_gains", "drift_gains", "add_noise", "video_bitrate_bps", "ROUND_TRIP_BGR"]

_NOISE, _DRIFT, _FLICKER = 0, 1, 2
_KINDS = {"videos": 0, "plates": 1}


@dataclasses.dataclass(frozen=True)
class Noise:
    """Sensor noise on the 8-bit values: ``sigma`` grey levels at v = 128, ``read_share`` of
    that variance signal-independent, ``neighbour`` the demosaicing kernel's side weight."""
    sigma: float = 6.0
    read_share: float = 0.25
    neighbour: float = 0.25

    def __post_init__(self):
        if not (self.sigma >= 0 and 0 <= self.read_share <= 1 and 0 <= self.neighbour <= 1):
            raise MocapInputError(f"film: noise {self}: need sigma >= 0, 0 <= read_share <= 1, 0 <= neighbour <= 1")

    @property
    def read(self):
        """Read-noise std (grey levels)."""
        return float(np.sqrt(self.read_share) * self.sigma)

    @property
    def gain(self):
        """Shot-noise variance per grey level."""
        return float((1 - self.read_share) * self.sigma ** 2 / 128.0)

    def std(self, v):
        """The noise std at value(s) ``v`` (0..255)."""
        return np.sqrt(self.read ** 2 + self.gain * np.clip(np.asarray(v, float), 0, 255))

    def kernel(self):
        """1-D kernel (3,) whose separable 2-D filter keeps white noise's variance."""
        k = np.array([self.neighbour, 1.0, self.neighbour])
        return (k / np.sqrt((k ** 2).sum())).astype(np.float32)


@dataclasses.dataclass(frozen=True)
class Drift:
    """Take-over-plate gains: global ``exposure`` and per-channel (red, blue) ``wb`` amplitudes."""
    exposure: float = 0.03
    wb: float = 0.02

    def __post_init__(self):
        if not (0 <= self.exposure < 0.5 and 0 <= self.wb < 0.5):
            raise MocapInputError(f"film: drift {self}: amplitudes must be in [0, 0.5)")


@dataclasses.dataclass(frozen=True)
class Flicker:
    """Per-frame gain ``1 + amplitude * s(t)``, ``s`` a sum of slow sinusoids, peak |s| = 1."""
    amplitude: float = 0.02
    components: int = 3
    freq_hz: tuple = (0.3, 2.0)

    def __post_init__(self):
        if not (0 <= self.amplitude < 0.5 and int(self.components) >= 1 and 0 < self.freq_hz[0] <= self.freq_hz[1]):
            raise MocapInputError(f"film: flicker {self}: need 0 <= amplitude < 0.5, components >= 1, "
                                  f"0 < freq_hz[0] <= freq_hz[1]")


@dataclasses.dataclass(frozen=True)
class H264:
    """H.264 at ``bpp`` bits per pixel per frame (Blender's writer: x264 ``preset`` GOOD =
    medium, BEST = slower, REALTIME = superfast), a keyframe every ``gop_s`` seconds, the rate
    capped at the target over a ``vbv_s`` seconds buffer (0: no cap), re-encoded up to
    ``passes`` times until the file is within ``tolerance`` of the target."""
    bpp: float = 0.15
    preset: str = "REALTIME"
    gop_s: float = 1.0
    vbv_s: float = 1.0
    passes: int = 3
    tolerance: float = 0.05

    def __post_init__(self):
        if not self.bpp > 0 or self.preset not in ("GOOD", "BEST", "REALTIME") or not self.gop_s > 0:
            raise MocapInputError(f"film: bitrate {self}: need bpp > 0, preset GOOD, BEST or REALTIME, gop_s > 0")

    def kbps(self, size, fps):
        return self.bpp * size[0] * size[1] * float(fps) / 1000.0


#: named conditions (``bench.py --film``): keyword arguments of :func:`refilm_take`.  "all"
#: is every effect at once, about a phone filming indoors, its plate 30 frames long
CONDITIONS = {
    "noise": dict(noise=Noise(6.0), plate_frames=30),
    "noise12": dict(noise=Noise(12.0), plate_frames=30),
    "drift": dict(drift=Drift(0.04, 0.03)),
    "flicker": dict(flicker=Flicker(0.02)),
    "h264": dict(bitrate=H264(0.15)),
    "h264low": dict(bitrate=H264(0.05)),
    "all": dict(noise=Noise(6.0), drift=Drift(0.04, 0.03), flicker=Flicker(0.02), bitrate=H264(0.15),
                plate_frames=30),
    "camera": dict(noise=Noise(12.0), drift=Drift(0.04, 0.03), flicker=Flicker(0.02), bitrate=H264(0.15),
                   plate_frames=30),
}


def _as(cls, v, field):
    if v is None or isinstance(v, cls):
        return v
    if isinstance(v, dict):
        return cls(**v)
    return cls(**{field: float(v)})


def _normalise(noise=None, bitrate=None, drift=None, flicker=None):
    if drift is not None and not isinstance(drift, (Drift, dict)):
        drift = Drift(float(drift), float(drift))
    return (_as(Noise, noise, "sigma"), _as(H264, bitrate, "bpp"), _as(Drift, drift, "exposure"),
            _as(Flicker, flicker, "amplitude"))


def asked(noise=None, bitrate=None, drift=None, flicker=None, plate_frames=None, seed=0, frames=None):
    """What :func:`refilm_take` is asked, as the JSON-able dict its "film" entry records
    under "asked" (to tell whether a re-filmed take was made with these settings)."""
    n, b, d, f = _normalise(noise, bitrate, drift, flicker)
    return {"noise": _plain(n), "bitrate": _plain(b), "drift": _plain(d), "flicker": _plain(f),
            "plate_frames": None if plate_frames is None else int(plate_frames), "seed": int(seed),
            "frames": None if frames is None else int(frames)}


def describe(noise=None, bitrate=None, drift=None, flicker=None, plate_frames=None, **_):
    """A short text of the effects asked, e.g. "noise 6 at grey 128, H.264 0.15 bpp"."""
    n, b, d, f = _normalise(noise, bitrate, drift, flicker)
    out = []
    if n:
        out.append(f"noise {n.sigma:g} at grey 128")
    if d:
        out.append(f"drift {100 * d.exposure:g}% exposure, {100 * d.wb:g}% white balance")
    if f:
        out.append(f"flicker {100 * f.amplitude:g}%")
    if b:
        out.append(f"H.264 {b.bpp:g} bpp")
    if plate_frames:
        out.append(f"{int(plate_frames)}-frame plates")
    return ", ".join(out) or "as rendered"


# -- the effects ------------------------------------------------------------------

def add_noise(frame, noise, rng):
    """``frame`` (H, W, 3) float (values 0..255, already gained) plus :class:`Noise` drawn
    from ``rng``; returns float32, not clipped."""
    h, w = frame.shape[:2]
    n = rng.standard_normal((h + 2, w + 2, 3), dtype=np.float32)
    if noise.neighbour > 0:
        k = noise.kernel()
        n = cv2.sepFilter2D(n, cv2.CV_32F, k, k, borderType=cv2.BORDER_CONSTANT)
    n = n[1:-1, 1:-1]
    var = noise.read ** 2 + noise.gain * np.clip(frame, 0, 255)
    return (frame + np.sqrt(var, dtype=np.float32) * n).astype(np.float32)


def drift_gains(drift, seed, cam_index):
    """``{"plate": (b, g, r) gains, "take": (b, g, r) gains, "take_over_plate": ...}`` of
    camera ``cam_index`` (BGR order, the frames'), from :class:`Drift` ``drift``."""
    one = np.ones(3)
    if drift is None:
        return {"plate": one, "take": one, "take_over_plate": one}
    rng = np.random.default_rng([int(seed), _DRIFT, int(cam_index)])
    mag = rng.uniform(0.5, 1.0, 3) * np.array([drift.exposure, drift.wb, drift.wb])
    sign = rng.choice([-1.0, 1.0], 3)
    e, wr, wb = (1 + mag) ** sign                  # take over plate: exposure, red, blue
    ratio = e * np.array([wb, 1.0, wr])            # BGR
    return {"plate": ratio ** -0.5, "take": ratio ** 0.5, "take_over_plate": ratio}


def flicker_gains(flicker, n, fps, seed, cam_index, kind):
    """(n,) gains per frame of camera ``cam_index``'s ``kind`` ("videos" or "plates")."""
    if flicker is None or flicker.amplitude == 0 or n == 0:
        return np.ones(n)
    rng = np.random.default_rng([int(seed), _FLICKER, int(cam_index), _KINDS[kind]])
    m = int(flicker.components)
    lo, hi = np.log(flicker.freq_hz[0]), np.log(flicker.freq_hz[1])
    f = np.exp(rng.uniform(lo, hi, m))
    wt = rng.uniform(0.5, 1.0, m)
    ph = rng.uniform(0, 2 * np.pi, m)
    t = np.arange(n) / float(fps)
    s = (wt[:, None] * np.sin(2 * np.pi * f[:, None] * t[None] + ph[:, None])).sum(0)
    s = s - s.mean()                       # a modulation within the frames, not a step of exposure
    peak = np.abs(s).max()
    s = s / peak if peak > 0 else s
    return 1.0 + flicker.amplitude * s


def _expose(frame, gains_bgr, noise, rng):
    y = frame.astype(np.float32) * np.asarray(gains_bgr, np.float32)
    if noise is not None and noise.sigma > 0:
        y = add_noise(y, noise, rng)
    return np.clip(np.rint(y), 0, 255).astype(np.uint8)


# -- H.264 through Blender's writer -------------------------------------------------

def _yuv(kr, kb):
    kg = 1 - kr - kb
    return np.array([[kr, kg, kb],
                     [-kr / (2 * (1 - kb)), -kg / (2 * (1 - kb)), 0.5],
                     [0.5, -kg / (2 * (1 - kr)), -kb / (2 * (1 - kr))]])


def _bgr(m):
    return m[::-1, ::-1]


#: RGB -> what reads back after Blender's writer (BT.709 YCbCr) and OpenCV's reader (BT.601),
#: in BGR order: the round trip a frame goes through (greys are kept)
ROUND_TRIP_BGR = _bgr(np.linalg.inv(_yuv(0.299, 0.114)) @ _yuv(0.2126, 0.0722))
_PRE = np.linalg.inv(ROUND_TRIP_BGR).astype(np.float32)


def video_bitrate_bps(path, frames, fps):
    """The file's bits over its duration (``frames / fps`` seconds), bit/s: container
    overhead included (a few kB for an mp4)."""
    return os.path.getsize(path) * 8.0 / (int(frames) / float(fps))


def encode_h264(frames, path, fps, h264, tmp_dir=None):
    """Encode ``frames`` (an iterable of uint8 (H, W, 3) BGR, all the same size) to the H.264
    mp4 ``path`` (written atomically) at ``h264.bpp`` with Blender's FFMPEG writer (imports
    bpy), through the inverse of :data:`ROUND_TRIP_BGR`.  Up to ``h264.passes`` encodes, each
    asking x264 for the target scaled by how far the last one was off, until the file is
    within ``h264.tolerance`` of the target; the closest is kept.  Returns ``(bit/s
    measured, kbit/s asked, [{"asked_kbps", "kbps"} per pass])``."""
    import bpy
    from .render import set_file_format
    fps = float(fps)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    stage = tempfile.mkdtemp(prefix=".h264_", dir=tmp_dir or os.path.dirname(os.path.abspath(path)))
    scene = None
    try:
        names, size = [], None
        for i, im in enumerate(frames):          # staged one by one: a long take is never all in memory
            if size is None:
                size = (im.shape[1], im.shape[0])
                if size[0] % 2 or size[1] % 2:
                    raise MocapInputError(f"film: H.264 (4:2:0) needs an even frame size, got {size[0]}x{size[1]}")
            elif (im.shape[1], im.shape[0]) != size:
                raise MocapInputError(f"film: frame {i} for {path} is {im.shape[1]}x{im.shape[0]}, not "
                                      f"{size[0]}x{size[1]}")
            pre = cv2.transform(im.astype(np.float32), _PRE)
            names.append(f"f{i:05d}.bmp")
            cv2.imwrite(os.path.join(stage, names[-1]), np.clip(np.rint(pre), 0, 255).astype(np.uint8))
        if not names:
            raise MocapInputError(f"film: no frame to encode into {path}")
        w, h = size
        kbps = h264.kbps(size, fps)
        scene = bpy.data.scenes.new("Studio Film Encode")
        ed = scene.sequence_editor_create()
        strips = ed.strips if hasattr(ed, "strips") else ed.sequences   # renamed in 5.0
        st = strips.new_image("film", os.path.join(stage, names[0]), 1, 1)
        for nm in names[1:]:
            st.elements.append(nm)
        r = scene.render
        r.resolution_x, r.resolution_y, r.resolution_percentage = w, h, 100
        r.pixel_aspect_x = r.pixel_aspect_y = 1.0
        r.fps = max(1, int(round(fps)))
        r.fps_base = r.fps / fps
        scene.frame_start, scene.frame_end, scene.frame_step = 1, len(names), 1
        r.use_sequencer, r.use_compositing = True, False
        r.dither_intensity = 0.0
        scene.view_settings.view_transform = "Standard"
        scene.view_settings.look = "None"
        scene.view_settings.exposure, scene.view_settings.gamma = 0.0, 1.0
        set_file_format(r.image_settings, "FFMPEG")
        f = r.ffmpeg
        f.format, f.codec = "MPEG4", "H264"
        f.constant_rate_factor = "NONE"
        f.ffmpeg_preset = h264.preset
        f.gopsize = max(1, int(round(h264.gop_s * fps)))
        f.use_max_b_frames, f.max_b_frames = True, 0
        f.audio_codec = "NONE"
        r.use_file_extension = True
        # x264's one-pass rate control overshoots a short take (its first keyframes cost most):
        # asked again with the target scaled by how far the last pass was off
        target, best, passes = kbps, None, []
        for k in range(max(1, int(h264.passes))):
            f.video_bitrate = max(1, int(round(target)))
            f.minrate = 0
            f.maxrate = f.video_bitrate if h264.vbv_s else 0
            f.buffersize = max(1, int(round(target * h264.vbv_s))) if h264.vbv_s else 0
            r.filepath = os.path.join(stage, f"p{k}_")
            with bpy.context.temp_override(scene=scene):
                bpy.ops.render.render(animation=True, scene=scene.name)
            out = [p for p in os.listdir(stage) if p.startswith(f"p{k}_")]
            if len(out) != 1:
                raise RuntimeError(f"film: Blender's writer left {out} in {stage}, expected one video")
            got = video_bitrate_bps(os.path.join(stage, out[0]), len(names), fps) / 1000.0
            passes.append({"asked_kbps": f.video_bitrate, "kbps": round(got, 2)})
            if best is None or abs(got - kbps) < abs(best[1] - kbps):
                best = (out[0], got)
            if abs(got / kbps - 1) <= h264.tolerance:
                break
            target *= kbps / got
        with atomic_path(path) as tmp:
            shutil.move(os.path.join(stage, best[0]), tmp)
    finally:
        if scene is not None:
            bpy.data.scenes.remove(scene)
        shutil.rmtree(stage, ignore_errors=True)
    return video_bitrate_bps(path, len(names), fps), kbps, passes


# -- the take ----------------------------------------------------------------------

def _footage(take, kind, name):
    p = os.path.join(take, kind, f"{name}.mp4")
    return p if os.path.exists(p) else os.path.join(take, kind, name)


def _write_png_sequence(folder, frames):
    os.makedirs(folder, exist_ok=True)
    for i, im in enumerate(frames):
        if not cv2.imwrite(os.path.join(folder, f"f{i:04d}.png"), im):
            raise OSError(f"film: cannot write {folder}/f{i:04d}.png")


def _plain(v):
    return None if v is None else {k: (list(x) if isinstance(x, tuple) else x)
                                   for k, x in dataclasses.asdict(v).items()}


def refilm_take(src_dir, dst_dir, *, noise=None, bitrate=None, drift=None, flicker=None, plate_frames=None,
                seed=0, frames=None, progress=None):
    """Write the take folder ``dst_dir``: ``src_dir``'s videos and plates re-filmed through a
    camera (module doc), its calibration and ground truth copied, its take.json with a
    "film" entry.  Every effect is off unless given:

    noise : :class:`Noise`, or its ``sigma`` (grey levels at v = 128), e.g. 12.0
    bitrate : :class:`H264`, or its ``bpp`` (bits per pixel per frame), e.g. 0.15; None:
        lossless PNG sequences
    drift : :class:`Drift`, or one amplitude for both exposure and white balance, e.g. 0.03
    flicker : :class:`Flicker`, or its amplitude, e.g. 0.02
    plate_frames : plate frames written (cycling the source's); None: as many as the source
    seed : seeds every random draw (noise, gains, flicker); frames : take frames written
        (default all); progress : optional callable(fraction, message)

    ``dst_dir`` is built beside itself and moved into place at the end; an existing
    ``dst_dir`` is replaced only if it is a take folder (holds take.json) or empty.
    Returns the "film" entry."""
    from ..core.calib_io import load_calibration
    from ..core.video import FrameSource
    t0 = time.time()
    want = asked(noise, bitrate, drift, flicker, plate_frames, seed, frames)
    noise, bitrate, drift, flicker = _normalise(noise, bitrate, drift, flicker)
    if plate_frames is not None and int(plate_frames) < 1:
        raise MocapInputError(f"film: plate_frames must be at least 1, got {plate_frames}")
    progress = progress or (lambda f, m: None)
    src_dir, dst_dir = os.path.abspath(src_dir), os.path.abspath(dst_dir)
    if src_dir == dst_dir:
        raise MocapInputError(f"film: the re-filmed take must go to another folder than {src_dir}")
    if os.path.exists(dst_dir) and os.listdir(dst_dir) and not os.path.isfile(os.path.join(dst_dir, "take.json")):
        raise MocapInputError(f"film: {dst_dir} exists and is not a take folder: not replaced")
    meta_path = os.path.join(src_dir, "take.json")
    meta = {}
    if os.path.isfile(meta_path):
        with open(meta_path, encoding="utf-8") as f:
            meta = json.load(f)
    cams = load_calibration(os.path.join(src_dir, "calib.toml"))
    parent = os.path.dirname(dst_dir)
    os.makedirs(parent, exist_ok=True)
    work = tempfile.mkdtemp(prefix="." + os.path.basename(dst_dir) + ".part-", dir=parent)
    film = {"source": src_dir, "asked": want, "seed": int(seed), "noise": _plain(noise), "bitrate": _plain(bitrate),
            "drift": _plain(drift), "flicker": _plain(flicker), "plate_frames": None,
            "noise_domain": "8-bit output values, variance read^2 + gain * v",
            "output": "H.264 mp4 (Blender FFMPEG writer)" if bitrate else "PNG sequences (lossless)",
            "cameras": {}}
    if bitrate:
        import bpy
        film["encoder"] = {"writer": f"Blender {bpy.app.version_string} FFMPEG writer, x264 at a bitrate "
                                     f"(no rate factor), capped over a {bitrate.vbv_s:g} s buffer",
                           "preset": bitrate.preset, "gop_s": bitrate.gop_s, "b_frames": 0,
                           "passes_at_most": bitrate.passes, "tolerance": bitrate.tolerance}
    try:
        shutil.copy2(os.path.join(src_dir, "calib.toml"), os.path.join(work, "calib.toml"))
        shutil.copytree(os.path.join(src_dir, "gt"), os.path.join(work, "gt"))
        n_take = None
        for ci, cam in enumerate(cams):
            progress(ci / len(cams), f"re-filming {cam.name}")
            gains = drift_gains(drift, seed, ci)
            rec = {"drift_bgr": {k: [round(float(x), 6) for x in v] for k, v in gains.items()}}
            for kind in ("videos", "plates"):
                src = FrameSource(_footage(src_dir, kind, cam.name))
                try:
                    fps = float(meta.get("fps") or src.fps or 30.0)
                    if kind == "videos":
                        n = src.frame_count if frames is None else min(int(frames), src.frame_count)
                        n_take = n
                    else:
                        n = src.frame_count if plate_frames is None else int(plate_frames)
                        film["plate_frames"] = n
                    fl = flicker_gains(flicker, n, fps, seed, ci, kind)
                    g = gains["take" if kind == "videos" else "plate"]
                    plate = [src.read(j) for j in range(min(n, src.frame_count))] if kind == "plates" else None

                    def filmed(kind=kind, n=n, fl=fl, g=g, plate=plate, src=src):
                        for i in range(n):
                            im = plate[i % len(plate)] if plate is not None else src.read(i)
                            rng = np.random.default_rng([int(seed), _NOISE, ci, _KINDS[kind], i])
                            yield _expose(im, g * fl[i], noise, rng)

                    rec["flicker_" + kind] = [round(float(x), 6) for x in fl]
                    if bitrate:
                        bps, kbps, passes = encode_h264(filmed(), os.path.join(work, kind, f"{cam.name}.mp4"),
                                                        fps, bitrate, tmp_dir=work)
                        rec["kbps_" + kind] = {"asked": round(kbps, 2), "measured": round(bps / 1000, 2),
                                               "bpp_measured": round(bitrate.bpp * bps / (1000 * kbps), 5),
                                               "passes": passes}
                    else:
                        _write_png_sequence(os.path.join(work, kind, cam.name), filmed())
                finally:
                    src.close()
            film["cameras"][cam.name] = rec
        film["seconds"] = round(time.time() - t0, 3)
        meta = dict(meta)
        if n_take is not None and frames is not None:
            meta["frames"] = n_take
        meta["film"] = film
        meta["out_dir"] = dst_dir
        atomic_write_text(os.path.join(work, "take.json"), json.dumps(meta, indent=1))
        if os.path.exists(dst_dir):
            shutil.rmtree(dst_dir)
        os.replace(work, dst_dir)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    progress(1.0, "done")
    return film
