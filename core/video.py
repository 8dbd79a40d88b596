"""Frame streaming from a video file or an image sequence (docs/method.md §0, steps 1-2).

``FrameSource`` gives random and sequential access to the frames of one camera's
footage without ever holding the whole take in memory.  Frames are numpy
``uint8`` arrays ``(H, W, 3)`` in **BGR** order (OpenCV's); frame indices are
0-based.

Video files (anything ``cv2.VideoCapture`` opens)
-------------------------------------------------
* The capture is kept open.  Reading frame ``i`` right after frame ``i - 1`` just
  decodes the next frame; a forward jump of a few frames (``<= forward_skip``)
  decodes forward with ``grab()``; any other jump seeks with
  ``CAP_PROP_POS_FRAMES``.
* **Seek check.**  ``CAP_PROP_POS_FRAMES`` is not frame-accurate for every
  container / codec.  On opening, frame ``k = min(n - 1, 37)`` (beyond the first
  GOP of a default ffmpeg/mp4v encode, which is 12 frames) is read once by
  seeking and once by decoding forward from frame 0; if the two differ, seeking
  is marked unreliable (``seek_reliable = False``) and every non-sequential read
  reopens the file (for a backward jump) and decodes forward to the target.
  Slow but exact.
* **Frame count check.**  ``CAP_PROP_FRAME_COUNT`` comes from the container
  header and may be wrong.  It is accepted only if frame ``n - 1`` decodes and
  frame ``n`` does not (both read by a verified seek).  Otherwise (or when the
  header gives no count, or seeking is unreliable) the frames are counted by
  decoding the whole file once with ``grab()``.  ``count_verified`` records
  which path was taken ("header+last-frame" or "decoded").
* ``fps`` is ``CAP_PROP_FPS`` (``None`` if the container gives 0).

Image sequences
---------------
``path`` may be a folder (all files with an image extension, sorted naturally so
``img2.png`` < ``img10.png``), a glob pattern (``shots/cam1_*.jpg``, natural
order), a printf pattern (``img_%04d.png``: every existing index from the lowest
one up; a gap in the numbering is a FootageError naming the missing file), or a
single image file (one frame).  ``fps`` is the ``fps`` argument (default 30.0;
pass ``None`` for unknown).  The size is taken from the first image; a later
image of another size raises FootageError when read.
"""
from __future__ import annotations

import glob
import os
import re
from collections.abc import Iterable, Iterator, Sequence
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .errors import FootageError, MocapInputError

if TYPE_CHECKING:
    from typing import TypeAlias

    from .camera import Camera

    #: what frames are read from: one camera's footage, resized or offset (same ``read``,
    #: ``close``, ``frame_count``, ``fps``, ``size``, ``path``)
    AnySource: TypeAlias = "FrameSource | ScaledSource | OffsetSource"

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".exr", ".webp",
                    ".ppm", ".pgm", ".jp2")

_PRINTF_RE = re.compile(r"%(0?)(\d*)d")


def natural_key(s: str) -> list[int | str]:
    """Sort key that orders embedded integers numerically ('a2' < 'a10')."""
    parts = re.split(r"(\d+)", s)
    return [int(p) if p.isdigit() else p.lower() for p in parts]


def _is_image_file(p):
    return os.path.splitext(p)[1].lower() in IMAGE_EXTENSIONS


def _list_sequence(path):
    """Return the ordered list of image files for an image-sequence ``path``,
    or None if ``path`` is not an image sequence (i.e. a video file)."""
    if os.path.isdir(path):
        files = [os.path.join(path, f) for f in os.listdir(path)
                 if _is_image_file(f) and os.path.isfile(os.path.join(path, f))]
        if not files:
            raise FootageError(f"image folder {path!r} holds no image files "
                               f"({', '.join(IMAGE_EXTENSIONS[:5])}, ...)")
        return sorted(files, key=lambda f: natural_key(os.path.basename(f)))
    if os.path.isfile(path):
        return [path] if _is_image_file(path) else None
    m = _PRINTF_RE.search(os.path.basename(path))
    if m:
        folder = os.path.dirname(path) or "."
        base = os.path.basename(path)
        prefix, suffix = base[:m.start()], base[m.end():]
        width = int(m.group(2)) if m.group(2) else 0
        rx = re.compile(re.escape(prefix) + r"(\d+)" + re.escape(suffix) + r"$")
        if not os.path.isdir(folder):
            raise FootageError(f"image sequence {path!r}: folder {folder!r} does not exist")
        idx = []
        for f in os.listdir(folder):
            mm = rx.match(f)
            if mm and (not m.group(1) or len(mm.group(1)) >= width):
                idx.append(int(mm.group(1)))
        if not idx:
            raise FootageError(f"image sequence {path!r}: no file matches the pattern")
        idx = sorted(set(idx))
        for a, b in zip(idx, idx[1:]):
            if b != a + 1:
                missing = os.path.join(folder, base[:m.start()] + (m.group(0) % (a + 1)) + suffix)
                raise FootageError(f"image sequence {path!r}: frame file {missing!r} is missing "
                                   f"(numbering jumps from {a} to {b})")
        return [os.path.join(folder, prefix + (m.group(0) % i) + suffix) for i in idx]
    if any(c in path for c in "*?["):
        files = [f for f in glob.glob(path) if os.path.isfile(f)]
        if not files:
            raise FootageError(f"image pattern {path!r} matches no file")
        return sorted(files, key=lambda f: natural_key(os.path.basename(f)))
    return None


class FrameSource:
    """Frames of one camera: a video file or an image sequence (see module docstring).

    Attributes
    ----------
    path : str            what was given
    frame_count : int     number of frames (verified, see module docstring)
    fps : float or None   frames per second
    size : (w, h)         frame size in pixels
    is_video : bool
    seek_reliable : bool  (videos) CAP_PROP_POS_FRAMES found frame-accurate
    count_verified : str  (videos) "header+last-frame" or "decoded"

    ``read(i)`` returns frame ``i`` as uint8 ``(H, W, 3)`` BGR; iteration yields the
    frames in order; use as a context manager or call ``close()``.

    Parameters: ``fps`` is used for image sequences only (videos take the
    container's); ``forward_skip``: forward jumps up to this many frames decode
    forward instead of seeking.
    """

    SEEK_CHECK_FRAME = 37

    def __init__(self, path: str | os.PathLike, fps: float | None = 30.0, forward_skip: int = 16) -> None:
        self.path = os.fspath(path)
        self.forward_skip = int(forward_skip)
        self._cap = None
        self._pos = 0                 # index of the frame the next cap.read() returns
        self.seek_reliable = True
        self.count_verified = None
        self._files = None
        if not any(c in self.path for c in "*?[%") and not os.path.exists(self.path):
            raise FootageError(f"footage file {self.path!r} does not exist")
        files = _list_sequence(self.path)
        if files is not None:
            self.is_video = False
            self._files = files
            self.frame_count = len(files)
            self.fps = None if fps is None else float(fps)
            first = self._imread(0)
            self.size = (int(first.shape[1]), int(first.shape[0]))
        else:
            self.is_video = True
            self._open_video()

    # -- video -----------------------------------------------------------------
    def _new_capture(self):
        cap = cv2.VideoCapture(self.path)
        if not cap.isOpened():
            cap.release()
            raise FootageError(f"footage file {self.path!r} cannot be opened as a video "
                               f"or image sequence")
        return cap

    def _open_video(self):
        self._cap = self._new_capture()
        self._pos = 0
        fps = self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if fps and np.isfinite(fps) and fps > 0 else None
        ok, frame = self._cap.read()
        if not ok or frame is None:
            self.close()
            raise FootageError(f"footage file {self.path!r} has no decodable frame")
        self._pos = 1
        self.size = (int(frame.shape[1]), int(frame.shape[0]))
        n0 = self._cap.get(cv2.CAP_PROP_FRAME_COUNT)
        n0 = int(round(n0)) if n0 and np.isfinite(n0) and n0 > 0 else 0
        checked = False
        if n0 > 1:
            res = self._check_seek(min(n0 - 1, self.SEEK_CHECK_FRAME))
            if res is not None:
                self.seek_reliable, checked = res, True
        if n0 > 0 and (checked or n0 == 1) and self.seek_reliable and self._header_count_ok(n0):
            self.frame_count = n0
            self.count_verified = "header+last-frame"
            return
        self.frame_count = self._count_by_decoding()
        self.count_verified = "decoded"
        if self.frame_count == 0:
            self.close()
            raise FootageError(f"footage file {self.path!r} has no decodable frame")
        if not checked and self.frame_count > 1:
            res = self._check_seek(min(self.frame_count - 1, self.SEEK_CHECK_FRAME))
            self.seek_reliable = bool(res)

    def _rewind(self):
        """Reopen the capture at frame 0 (exact, unlike a seek)."""
        if self._cap is not None:
            self._cap.release()
        self._cap = self._new_capture()
        self._pos = 0

    def _check_seek(self, k):
        """True if a CAP_PROP_POS_FRAMES seek to frame k gives the same image as
        decoding forward from frame 0 (None if frame k cannot be reached by decoding).
        Leaves the capture at frame 0."""
        self._rewind()
        ref = None
        for _ in range(k + 1):
            ok, ref = self._cap.read()
            if not ok:
                ref = None
                break
        if ref is None:          # fewer frames than the header claims: cannot tell
            self._rewind()
            return None
        self._rewind()
        self._cap.set(cv2.CAP_PROP_POS_FRAMES, k)
        ok, got = self._cap.read()
        self._rewind()
        if not ok or got is None or got.shape != ref.shape:
            return False
        return float(np.abs(got.astype(np.int16) - ref).mean()) < 0.5

    def _header_count_ok(self, n):
        """Frame n-1 decodes and frame n does not."""
        self._cap.set(cv2.CAP_PROP_POS_FRAMES, n - 1)
        ok_last = self._cap.grab()
        ok_after = self._cap.grab() if ok_last else True
        self._rewind()
        return ok_last and not ok_after

    def _count_by_decoding(self):
        self._rewind()
        n = 0
        while self._cap.grab():
            n += 1
        self._rewind()
        return n

    def _seek(self, i):
        """Position the capture so that the next read() returns frame i."""
        if i == self._pos:
            return
        if self._pos < i <= self._pos + self.forward_skip or (not self.seek_reliable
                                                                and i > self._pos):
            while self._pos < i:
                if not self._cap.grab():
                    raise FootageError(f"footage file {self.path!r}: frame {self._pos} "
                                       f"cannot be decoded")
                self._pos += 1
            return
        if not self.seek_reliable:
            self._rewind()
            self._seek(i)
            return
        if i == 0:
            self._rewind()
            return
        self._cap.set(cv2.CAP_PROP_POS_FRAMES, i)
        self._pos = i

    # -- image sequences ---------------------------------------------------------
    def _imread(self, i):
        f = self._files[i]
        img = cv2.imread(f, cv2.IMREAD_COLOR)
        if img is None:
            raise FootageError(f"image {f!r} (frame {i} of {self.path!r}) cannot be read")
        if img.dtype != np.uint8:
            img = cv2.convertScaleAbs(img, alpha=255.0 / max(1.0, float(img.max())))
        if getattr(self, "size", None) is not None and (img.shape[1], img.shape[0]) != self.size:
            raise FootageError(f"image {f!r} (frame {i} of {self.path!r}) is "
                               f"{img.shape[1]}x{img.shape[0]}, the sequence is "
                               f"{self.size[0]}x{self.size[1]}")
        return img

    # -- public ------------------------------------------------------------------
    def read(self, i: int) -> np.ndarray:
        """Frame ``i`` (0-based; negative counts from the end) as uint8 (H, W, 3) BGR."""
        i = int(i)
        if i < 0:
            i += self.frame_count
        if not 0 <= i < self.frame_count:
            raise FootageError(f"footage {self.path!r}: frame {i} out of range "
                               f"(0..{self.frame_count - 1})")
        if not self.is_video:
            return self._imread(i)
        if self._cap is None:
            raise FootageError(f"footage {self.path!r} was closed")
        self._seek(i)
        ok, frame = self._cap.read()
        if not ok or frame is None:
            self._rewind()
            raise FootageError(f"footage file {self.path!r}: frame {i} cannot be decoded")
        self._pos = i + 1
        return frame

    def frames(self, frame_range: Iterable[int] | None = None) -> Iterator[tuple[int, np.ndarray]]:
        """Yield ``(i, frame)`` for i in ``frame_range`` (a range; default all)."""
        rng = range(self.frame_count) if frame_range is None else frame_range
        for i in rng:
            yield i, self.read(i)

    def __iter__(self):
        for _, f in self.frames():
            yield f

    def __len__(self):
        return self.frame_count

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    def __repr__(self):
        kind = "video" if self.is_video else "image sequence"
        return (f"FrameSource({self.path!r}, {kind}, {self.frame_count} frames, "
                f"{self.size[0]}x{self.size[1]}, fps={self.fps})")


class ScaledSource:
    """A frame source whose frames are resized to ``size`` (w, h) on reading
    (``cv2.INTER_AREA``, the pixel-centre convention of ``core.camera.Camera.resized``).
    Passes ``frame_count``, ``fps`` and ``path`` through; ``close()`` closes the source."""

    def __init__(self, src: AnySource, size: Sequence[float]) -> None:
        self.src = src
        self.size = (int(size[0]), int(size[1]))
        self.frame_count = src.frame_count
        self.fps = getattr(src, "fps", None)
        self.path = getattr(src, "path", None)

    def read(self, i: int) -> np.ndarray:
        return cv2.resize(self.src.read(i), self.size, interpolation=cv2.INTER_AREA)

    def close(self) -> None:
        self.src.close()


def open_footage(paths: Sequence[str | os.PathLike] | dict[str, str | os.PathLike],
                 cameras: Sequence[Camera] | None = None, fps_tolerance: float = 1e-3, fps: float | None = 30.0,
                 check_size: bool = True, same_length: bool = True) -> list[FrameSource]:
    """Open one FrameSource per camera and check that the footage is consistent.

    Parameters
    ----------
    paths : list of paths in camera order, or dict {camera_name: path}
    cameras : list of objects with ``.name`` and ``.size`` = (w, h) or None
              (None: any size accepted).  If ``cameras`` is None the cameras are
              called "camera 0", "camera 1", ... (list) or by the dict keys.
    fps_tolerance : relative tolerance on fps, |a - b| <= tol * max(a, b).
                    Sources with unknown fps (None) are not compared.
    fps : fps given to image sequences (see FrameSource).

    Returns list[FrameSource] in camera order.  Raises FootageError naming the
    camera and the file for: missing / unreadable file, no frames, a camera with
    no footage, footage for an unknown camera, different frame counts or fps
    across cameras (unless ``same_length`` is False: then align them with
    :func:`common_frames`), image size different from the camera's ``size`` (unless
    ``check_size`` is False: then reconcile them with :func:`fit_cameras_to_footage`).
    """
    if cameras is None:
        if isinstance(paths, dict):
            names = list(paths.keys())
        else:
            names = [f"camera {i}" for i in range(len(paths))]
        sizes = [None] * len(names)
    else:
        names = [str(c.name) for c in cameras]
        sizes = [None if getattr(c, "size", None) is None else
                 (int(c.size[0]), int(c.size[1])) for c in cameras]
    if isinstance(paths, dict):
        unknown = [k for k in paths if str(k) not in names]
        if unknown:
            raise FootageError(f"footage given for unknown camera(s) {unknown}: "
                               f"the rig has {names}")
        by_name = {str(k): v for k, v in paths.items()}
        missing = [n for n in names if n not in by_name or by_name[n] in (None, "")]
        if missing:
            raise FootageError(f"no footage for camera(s) {missing}")
        plist = [by_name[n] for n in names]
    else:
        plist = list(paths)
        if len(plist) != len(names):
            raise FootageError(f"{len(plist)} footage file(s) given for {len(names)} "
                               f"camera(s) {names}")
    sources = []
    try:
        for name, p, size in zip(names, plist, sizes):
            try:
                src = FrameSource(p, fps=fps)
            except FootageError as e:
                raise FootageError(f"camera {name!r}: {e}") from None
            except (cv2.error, OSError) as e:
                raise FootageError(f"camera {name!r}: footage {os.fspath(p)!r} "
                                   f"cannot be read ({e})") from None
            sources.append(src)
            if src.frame_count <= 0:
                raise FootageError(f"camera {name!r}: footage {src.path!r} has no frames")
            if check_size and size is not None and tuple(src.size) != size:
                raise FootageError(f"camera {name!r}: footage {src.path!r} is "
                                   f"{src.size[0]}x{src.size[1]} but the calibration says "
                                   f"{size[0]}x{size[1]}")
        if sources:
            ref_name, ref = names[0], sources[0]
            for name, src in zip(names[1:], sources[1:]):
                if same_length and src.frame_count != ref.frame_count:
                    raise FootageError(
                        f"camera {name!r}: footage {src.path!r} has {src.frame_count} "
                        f"frames but camera {ref_name!r} ({ref.path!r}) has "
                        f"{ref.frame_count}")
            known = [(n, s) for n, s in zip(names, sources) if s.fps is not None]
            if known:
                n0, s0 = known[0]
                for name, src in known[1:]:
                    if abs(src.fps - s0.fps) > fps_tolerance * max(src.fps, s0.fps):
                        raise FootageError(
                            f"camera {name!r}: footage {src.path!r} is at {src.fps:g} fps "
                            f"but camera {n0!r} ({s0.path!r}) is at {s0.fps:g} fps")
    except BaseException:
        for s in sources:
            s.close()
        raise
    return sources


class OffsetSource:
    """Frames ``offset .. offset + frame_count - 1`` of ``src`` as frames ``0 ..
    frame_count - 1`` (a camera that started recording ``offset`` frames before the
    take's first frame).  Passes ``size``, ``fps`` and ``path`` through; ``close()``
    closes the source."""

    def __init__(self, src: AnySource, offset: int, frame_count: int) -> None:
        self.src, self.offset, self.frame_count = src, int(offset), int(frame_count)
        self.size = src.size
        self.fps = getattr(src, "fps", None)
        self.path = getattr(src, "path", None)

    def read(self, i: int) -> np.ndarray:
        if not 0 <= i < self.frame_count:
            raise FootageError(f"{self.path}: take frame {i} is outside the {self.frame_count} frames "
                               f"every camera has")
        return self.src.read(int(i) + self.offset)

    def close(self) -> None:
        self.src.close()


#: footage lengths further apart than this fraction of the longest, with no frame offset
#: given, are refused: more likely a wrong file (a 5-frame plate given as a camera's video)
#: than cameras stopped a few frames apart
MAX_LENGTH_MISMATCH = 0.10


def common_frames(names: Sequence[str], counts: Iterable[int], offsets: Sequence[int] | None = None,
                  how: str = "give each camera's frame offset") -> tuple[int, int, str | None]:
    """``(lo, hi, note)``: the take frames ``lo <= f < hi`` that every camera has, when
    camera ``c``'s footage frame ``f + offsets[c]`` is take frame ``f`` (offsets default
    0: the footage starts together), and a note when the cameras' lengths differ.

    ``names``, ``counts`` (frames per camera), ``offsets`` (ints, any sign) in camera
    order.  Raises FootageError naming the cameras when no frame is common, or when no
    offset is given and the lengths are more than :data:`MAX_LENGTH_MISMATCH` apart
    (the message ends with ``how`` offsets are given).
    """
    counts = [int(n) for n in counts]
    given = offsets is not None and any(int(o) for o in offsets)
    offsets = [int(o) for o in offsets] if offsets is not None else [0] * len(counts)
    if not counts:
        return 0, 0, None
    a, b = int(np.argmax(counts)), int(np.argmin(counts))
    if not given and counts[a] - counts[b] > MAX_LENGTH_MISMATCH * counts[a]:
        raise FootageError(f"camera {names[b]!r} has {counts[b]} frames but camera {names[a]!r} has "
                           f"{counts[a]}: is it the right file?  If the cameras started recording "
                           f"at different times, {how}")
    lo = max(max(-o for o in offsets), 0)
    hi = min(n - o for n, o in zip(counts, offsets))
    if hi <= lo:
        raise FootageError("no frame is in every camera's footage with these offsets: " + ", ".join(
            f"{n} {c} frames from {o:+d}" for n, c, o in zip(names, counts, offsets)))
    ends = {n - o for n, o in zip(counts, offsets)}
    note = None
    if len(ends) > 1 or lo > 0:
        note = ("the footage lengths differ (" + ", ".join(
            f"{n} {c}" + (f" from frame {o}" if o else "") for n, c, o in zip(names, counts, offsets))
            + f"): the take is the {hi - lo} frames every camera has")
    return lo, hi, note


def align_footage(names: Sequence[str], sources: Sequence[AnySource], offsets: Iterable[int] | None = None,
                  how: str = "give each camera's frame offset") -> tuple[list[AnySource], str | None]:
    """``(sources, note)``: each FrameSource seen from the take's first common frame
    (:func:`common_frames`; offsets >= 0), all ``hi - lo`` frames long."""
    offsets = list(offsets) if offsets is not None else [0] * len(sources)
    if any(int(o) < 0 for o in offsets):
        raise FootageError("frame offsets count the frames a camera recorded before the take starts: "
                           "give 0 or more")
    lo, hi, note = common_frames(names, [s.frame_count for s in sources], offsets, how)
    if note is None and not any(offsets):
        return list(sources), None
    return [OffsetSource(s, lo + int(o), hi - lo) for s, o in zip(sources, offsets)], note


#: frame rate a take is given when no footage states one and none is given
DEFAULT_FPS = 30.0


def take_fps(names: Iterable[str], sources: Sequence[AnySource], fps: float | None = None,
             default: float = DEFAULT_FPS, how: str | None = "give the frame rate") -> tuple[float, list[str]]:
    """``(fps, notes)``: the take's frame rate, written on every source (``.fps``).

    ``fps`` given (a user's setting): it is the take's, and each video whose container
    states another (relative difference over 1e-3: 29.97 is not 30) gets a note naming
    its camera and both rates; a high-speed camera is often written out as a 30 fps
    file.  Else the first rate a source states (:func:`open_footage` has checked they
    agree), and sources without one (image sequences opened with ``fps=None``) take
    it; with none at all ``default``, with a note ending ``how`` (``how`` None: no note,
    the user chose ``default``).  ``names``: the cameras' names, in the order of
    ``sources``."""
    notes = []
    if fps is not None:
        fps = float(fps)
        if not (np.isfinite(fps) and fps > 0):
            raise MocapInputError(f"frame rate {fps:g}: give a positive number of frames per second")
        for name, src in zip(names, sources):
            if src.fps and abs(src.fps - fps) > 1e-3 * max(src.fps, fps):
                notes.append(f"camera {name}: {src.path} says {src.fps:g} fps; tracked and "
                             f"written at {fps:g} fps as asked")
    else:
        fps = next((float(s.fps) for s in sources if s.fps), None)
        if fps is None:
            fps = float(default)
            if how is not None:
                notes.append(f"no footage states a frame rate (image sequences): {fps:g} fps "
                             f"assumed for the animation; {how}")
    for src in sources:
        src.fps = fps
    return fps, notes


#: footage at most this many pixels (and :data:`EDGE_SLACK_FRACTION` of the side) off its
#: calibrated size in an axis, after any uniform resize, is taken as cropped or padded at
#: its right / bottom edge: encoders round frame sizes to multiples of 8 or 16 (1920x1080
#: calibrated, 1920x1088 encoded), and capture software trims a few columns off the sensor
#: window
EDGE_SLACK_PX = 16
EDGE_SLACK_FRACTION = 0.03


def _edge_slack(side):
    return min(EDGE_SLACK_PX, EDGE_SLACK_FRACTION * side)


def fit_camera_to_footage(cam: Camera, size: Sequence[float], what: str = "footage") -> tuple[Camera, str | None]:
    """``(camera, note)``: ``cam`` (core.camera.Camera) describing images of ``size`` (w, h).

    Real footage often disagrees with its calibration's image size.  In order:

    * the same size (or the calibration has none): ``cam`` as it is (or with that size),
      note None;
    * the same picture at another resolution (a proxy, 1920x1080 calibrated, 960x540
      footage): ``Camera.resized`` (focal lengths and principal point scaled);
    * at most :data:`EDGE_SLACK_PX` pixels (and 3% of the side) off in each axis, after
      such a resize if one is needed (960x544 from 1920x1080): cropped or padded at the right / bottom edge,
      ``Camera.with_size`` (intrinsics kept: the pixels that remain are where they were).

    ``note`` says what was done (camera, both sizes).  Anything else raises FootageError
    naming the camera and both sizes (a portrait video for a landscape calibration: "is
    it rotated?").
    """
    size = (int(size[0]), int(size[1]))
    if cam.size is None:
        return cam.with_size(size), None
    cw, ch = (int(v) for v in cam.size)
    if (cw, ch) == size:
        return cam, None
    w, h = size
    head = f"camera {cam.name!r}: {what} is {w}x{h}, the calibration {cw}x{ch}"

    def edge(c, how):
        dw, dh = w - c.size[0], h - c.size[1]
        if not (dw or dh):
            return c, f"{head}: {how}"
        off = " and ".join([f"{abs(dw)} px {'wider' if dw > 0 else 'narrower'}"] * bool(dw)
                           + [f"{abs(dh)} px {'taller' if dh > 0 else 'shorter'}"] * bool(dh))
        return c.with_size(size), (f"{head}: {how + '; then ' if how else ''}{off}, taken as cropped or "
                                   f"padded at its right / bottom edge (the principal point kept)")

    def near(nw, nh):
        return abs(w - nw) <= _edge_slack(nw) and abs(h - nh) <= _edge_slack(nh)

    if near(cw, ch):
        return edge(cam, "")
    fits = []
    for s in (w / cw, h / ch):           # a uniform resize that matches one axis exactly
        nw, nh = int(round(cw * s)), int(round(ch * s))
        if 0.1 <= s <= 10 and near(nw, nh):
            fits.append((abs(w - nw) + abs(h - nh), s, (nw, nh)))
    if fits:
        _, s, new = min(fits)
        return edge(cam.resized(new), f"the intrinsics scaled by {s:.4g} (the same picture at another "
                                      f"resolution)")
    hint = ""
    if abs(w / h - ch / cw) < 0.01 * ch / cw:
        hint = ": is it rotated (portrait against landscape)?"
    raise FootageError(f"{head}, and not the same picture resized, or cropped or padded by a few "
                       f"pixels{hint}")


def fit_cameras_to_footage(cameras: Iterable[Camera], sources: Iterable[AnySource],
                           what: str = "footage") -> tuple[list[Camera], list[str]]:
    """``(cameras, notes)``: :func:`fit_camera_to_footage` for each camera and its source
    (a FrameSource, ``.size``); ``notes`` lists what was done (empty when every size
    matched)."""
    out, notes = [], []
    for cam, src in zip(cameras, sources):
        c, note = fit_camera_to_footage(cam, src.size, what)
        out.append(c)
        if note:
            notes.append(note)
    return out, notes


def open_plate(path: str | os.PathLike, cam: Camera) -> tuple[FrameSource | ScaledSource, str | None]:
    """``(source, note)``: camera ``cam``'s empty-room plate ``path`` at the camera's image
    size.  A plate of the camera's size is read as it is (note None).  A plate that is
    the same picture at another resolution (the full-resolution plate of a proxy take) is
    resized on reading (:class:`ScaledSource`), and ``note`` says so.  Anything else
    (cropped, padded, another picture) raises FootageError naming the camera, the file
    and both sizes: a plate is compared pixel by pixel with the footage, so it is never
    taken as cropped or padded."""
    try:
        src = FrameSource(path)
    except MocapInputError as e:
        raise FootageError(f"plate of camera {cam.name}: {e}") from e
    size, want = tuple(src.size), tuple(int(v) for v in cam.size)
    if size == want:
        return src, None
    sx, sy = want[0] / size[0], want[1] / size[1]
    if abs(sx - sy) <= 1.0 / min(size):           # the same aspect, to a pixel's rounding
        return ScaledSource(src, want), (f"camera {cam.name!r}: plate {src.path} is {size[0]}x{size[1]}, "
                                         f"the footage {want[0]}x{want[1]}: resized on reading")
    src.close()
    raise FootageError(f"plate {path} of camera {cam.name} is {size[0]}x{size[1]}, the camera's footage "
                       f"{want[0]}x{want[1]}: not the same picture at another resolution")


def parse_frame_range(text: str | None, n: int) -> range:
    """Parse ``"A:B"`` into ``range(A, B)`` over ``n`` frames (0-based, half-open).

    A or B may be empty (start / end); negative values count from the end
    (``":-1"`` drops the last frame, ``"-10:"`` is the last ten).  A single
    integer ``"A"`` means just that frame.  ``None``, ``""`` or ``":"`` is every
    frame.  Raises MocapInputError with the offending text for malformed or empty
    ranges and for bounds outside 0..n.
    """
    n = int(n)
    if text is None:
        return range(n)
    s = str(text).strip()
    if s in ("", ":"):
        return range(n)
    parts = s.split(":")
    if len(parts) > 2:
        raise MocapInputError(f"frame range {text!r}: expected 'A:B' (one colon)")

    def _int(p, what):
        p = p.strip()
        if p == "":
            return None
        try:
            return int(p)
        except ValueError:
            raise MocapInputError(f"frame range {text!r}: {what} {p!r} is not an integer") \
                from None

    if len(parts) == 1:
        a = _int(parts[0], "frame")
        if a < 0:
            a += n
        if not 0 <= a < n:
            raise MocapInputError(f"frame range {text!r}: frame {a} outside 0..{n - 1}")
        return range(a, a + 1)
    a, b = _int(parts[0], "start"), _int(parts[1], "end")
    a = 0 if a is None else (a + n if a < 0 else a)
    b = n if b is None else (b + n if b < 0 else b)
    if a < 0 or a > n:
        raise MocapInputError(f"frame range {text!r}: start {a} outside 0..{n} "
                              f"({n} frames)")
    if b < 0 or b > n:
        raise MocapInputError(f"frame range {text!r}: end {b} outside 0..{n} ({n} frames)")
    if b <= a:
        raise MocapInputError(f"frame range {text!r}: empty range {a}:{b} ({n} frames)")
    return range(a, b)
