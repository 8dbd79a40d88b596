"""Calibration readers (Pose2Sim / anipose / FreeMoCap TOML, EasyMocap / OpenCV yml,
Qualisys ``.qca.txt``) and the Pose2Sim TOML writer.

``load_calibration(path, extra=None, units="auto", image_size=None) -> list[Camera]``
returns the cameras in file order, in metres, OpenCV conventions (``core.camera``).
Every problem raises :class:`core.errors.CalibrationError` naming the file (and the
camera / table).  See each reader's docstring for the format's details.
"""
from __future__ import annotations

import json
import math
import os
import tomllib
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Sequence

import cv2
import numpy as np

from .camera import Camera, rodrigues, rotation_to_rodrigues
from .errors import CalibrationError
from .fileio import atomic_write_text

__all__ = ["load_calibration", "load_toml", "load_opencv_yml", "load_qca", "save_toml",
           "MM_THRESHOLD"]

#: ``units="auto"``: translations are taken as millimetres when the median camera
#: distance to the world origin exceeds this many (file) units, else as metres.
#: Real rigs stand 1-20 m from the origin; 50 m is implausible, 50 mm too.
MM_THRESHOLD = 50.0


# ---------------------------------------------------------------------- helpers
def _check_rotation(R, path, cam, tol=1e-3):
    """Validate a 3x3 rotation (orthonormal within ``tol``, det +1); return the nearest
    exact rotation (SVD projection) so later maths sees an orthonormal matrix."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise CalibrationError(f"{path}: camera {cam!r}: rotation is not a finite 3x3 matrix")
    err = np.abs(R @ R.T - np.eye(3)).max()
    det = np.linalg.det(R)
    if err > tol or det < 0:
        raise CalibrationError(
            f"{path}: camera {cam!r}: not a rotation matrix (|R R^T - I| = {err:.2g}, det = {det:.3g})")
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt


def _make_camera(path, name, K, dist, R, t, size, fisheye=False):
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise CalibrationError(f"{path}: camera {name!r}: camera matrix is not a finite 3x3 matrix")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CalibrationError(
            f"{path}: camera {name!r}: focal length must be positive (fx={K[0, 0]}, fy={K[1, 1]})")
    if abs(K[2, 2] - 1.0) > 1e-9 or abs(K[2, 0]) > 1e-12 or abs(K[2, 1]) > 1e-12 or abs(K[1, 0]) > 1e-12:
        raise CalibrationError(f"{path}: camera {name!r}: camera matrix last row must be [0, 0, 1]")
    if abs(K[0, 1]) > 1e-9 * K[0, 0]:
        raise CalibrationError(f"{path}: camera {name!r}: skew K[0,1]={K[0, 1]} is not supported")
    K = K.copy()
    K[0, 1] = 0.0
    dist = np.asarray(dist, dtype=np.float64).ravel()
    if fisheye:
        if dist.size not in (0, 4) or not np.all(np.isfinite(dist)):
            raise CalibrationError(f"{path}: camera {name!r}: a fisheye camera has 4 distortion values "
                                   f"(k1..k4), got {dist.size}")
        dist = dist if dist.size else np.zeros(4)
    elif dist.size not in (0, 4, 5, 8, 12, 14) or not np.all(np.isfinite(dist)):
        raise CalibrationError(f"{path}: camera {name!r}: expected 4 or 5 distortion values, got {dist.size}")
    if dist.size > 5 and not fisheye:
        if np.any(dist[5:] != 0):
            raise CalibrationError(
                f"{path}: camera {name!r}: rational / thin-prism distortion (k4..) is not supported")
        dist = dist[:5]
    if dist.size == 0:
        dist = np.zeros(5)
    t = np.asarray(t, dtype=np.float64).ravel()
    if t.size != 3 or not np.all(np.isfinite(t)):
        raise CalibrationError(f"{path}: camera {name!r}: translation must have 3 finite values")
    R = _check_rotation(R, path, name)
    if size is not None:
        try:
            w, h = (float(v) for v in size)
        except (TypeError, ValueError):
            raise CalibrationError(f"{path}: camera {name!r}: size must be [width, height]") from None
        if not (w > 0 and h > 0 and math.isfinite(w) and math.isfinite(h)):
            raise CalibrationError(f"{path}: camera {name!r}: bad image size {size!r}")
        size = (int(round(w)), int(round(h)))
    return Camera(name=name, K=K, dist=dist, R=R, t=t, size=size, fisheye=fisheye)


def _check_unique(cams, path):
    seen = set()
    for c in cams:
        if c.name in seen:
            raise CalibrationError(f"{path}: duplicate camera name {c.name!r}")
        seen.add(c.name)


def _apply_units(cams, units, path):
    """Convert translations to metres (see MM_THRESHOLD)."""
    if units not in ("auto", "m", "mm"):
        raise ValueError(f"units must be 'auto', 'm' or 'mm', not {units!r}")
    if not cams:
        return cams
    if units == "auto":
        med = float(np.median([np.linalg.norm(c.t) for c in cams]))  # |t| = |centre|
        units = "mm" if med > MM_THRESHOLD else "m"
    if units == "mm":
        for c in cams:
            c.t = c.t / 1000.0
    return cams


def _apply_image_size(cams, image_size, path):
    if image_size is None:
        return cams
    per_camera = not isinstance(image_size, dict) and not (
        len(image_size) == 2 and np.isscalar(image_size[0]))
    if per_camera and len(image_size) != len(cams):
        raise CalibrationError(f"{path}: image_size lists {len(image_size)} sizes for {len(cams)} cameras")
    for i, c in enumerate(cams):
        if isinstance(image_size, dict):
            s = image_size.get(c.name)
        elif per_camera:
            s = image_size[i]
        else:
            s = image_size
        if s is not None and c.size is None:
            cams[i] = c.with_size(s)
    return cams


# ---------------------------------------------------------------------- TOML
def load_toml(path: str | os.PathLike, units: str = "auto") -> list[Camera]:
    """Pose2Sim / anipose / FreeMoCap calibration TOML.

    One table per camera (any table name; ``[metadata]`` and any table without a
    ``matrix`` key are skipped), in file order, with keys ``name`` (optional; defaults
    to the table name), ``size = [width, height]``, ``matrix`` (3x3), ``distortions``
    (4 or 5 values, OpenCV order), ``rotation`` (Rodrigues, world -> camera),
    ``translation`` (world -> camera) and optionally ``fisheye`` (``true``: OpenCV's
    fisheye model, anipose's, with 4 distortions k1..k4; see core.camera).

    ``units``: ``"m"`` or ``"mm"`` force the unit of ``translation``; ``"auto"`` takes
    millimetres when the median camera distance to the origin is > 50 (MM_THRESHOLD),
    metres otherwise.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise CalibrationError(f"{path}: calibration file not found") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise CalibrationError(f"{path}: not a valid TOML calibration: {e}") from None
    cams = []
    for table, d in data.items():
        if table == "metadata" or not isinstance(d, dict):
            continue
        if "matrix" not in d:
            if any(k in d for k in ("rotation", "translation", "distortions", "size")):
                raise CalibrationError(f"{path}: [{table}]: missing key 'matrix'")
            continue
        name = str(d.get("name", table))
        where = f"[{table}] ({name!r})"
        fisheye = d.get("fisheye", False)
        if not isinstance(fisheye, bool):
            raise CalibrationError(f"{path}: {where}: fisheye must be true or false, not {fisheye!r}")
        for k in ("size", "distortions", "rotation", "translation"):
            if k not in d:
                raise CalibrationError(f"{path}: {where}: missing key {k!r}")
        try:
            K = np.array(d["matrix"], dtype=np.float64)
            dist = np.array(d["distortions"], dtype=np.float64).ravel()
            rvec = np.array(d["rotation"], dtype=np.float64).ravel()
            t = np.array(d["translation"], dtype=np.float64).ravel()
        except (TypeError, ValueError) as e:
            raise CalibrationError(f"{path}: {where}: non-numeric value ({e})") from None
        if rvec.size != 3 or not np.all(np.isfinite(rvec)):
            raise CalibrationError(f"{path}: {where}: rotation must be a Rodrigues vector of 3 values")
        if dist.size not in ((4,) if fisheye else (4, 5)):
            raise CalibrationError(f"{path}: {where}: expected {'4 fisheye' if fisheye else '4 or 5'} "
                                   f"distortions, got {dist.size}")
        if K.shape != (3, 3):
            raise CalibrationError(f"{path}: {where}: matrix must be 3x3, got shape {K.shape}")
        if len(d["size"]) != 2:
            raise CalibrationError(f"{path}: {where}: size must be [width, height]")
        cams.append(_make_camera(path, name, K, dist, rodrigues(rvec), t, d["size"], fisheye=fisheye))
    if not cams:
        raise CalibrationError(f"{path}: no camera table found (expected tables with 'matrix', 'rotation', ...)")
    _check_unique(cams, path)
    return _apply_units(cams, units, path)


def _fmt(x):
    return repr(float(x))


def _fmt_list(v):
    return "[ " + ", ".join(_fmt(x) for x in v) + "]"


def save_toml(cameras: Sequence[Camera], path: str | os.PathLike, error: float = 0.0) -> None:
    """Write a Pose2Sim / anipose calibration TOML atomically.

    Tables ``[cam_01]``, ``[cam_02]``... in list order, each with ``name``,
    ``size = [width, height]``, ``matrix``, 5 ``distortions`` (4 for a fisheye camera),
    ``rotation`` (Rodrigues), ``translation`` (metres), ``fisheye``; then ``[metadata]``
    (``adjusted = false``, ``error``).  Floats are written with ``repr`` (exact round trip).
    Cameras without an image size raise CalibrationError.
    """
    path = os.fspath(path)
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise CalibrationError(f"{path}: duplicate camera names {names}")
    lines = []
    for i, c in enumerate(cameras):
        if c.size is None:
            raise CalibrationError(f"{path}: camera {c.name!r} has no image size (use Camera.with_size)")
        lines.append(f"[cam_{i + 1:02d}]")
        lines.append(f"name = {json.dumps(c.name, ensure_ascii=False)}")
        lines.append(f"size = {_fmt_list(c.size)}")
        lines.append("matrix = [ " + ", ".join(_fmt_list(r) for r in c.K) + "]")
        lines.append(f"distortions = {_fmt_list(c.dist)}")
        lines.append(f"rotation = {_fmt_list(rotation_to_rodrigues(c.R))}")
        lines.append(f"translation = {_fmt_list(c.t)}")
        lines.append(f"fisheye = {'true' if c.fisheye else 'false'}")
        lines.append("")
    lines.append("[metadata]")
    lines.append("adjusted = false")
    lines.append(f"error = {_fmt(error)}")
    lines.append("")
    atomic_write_text(path, "\n".join(lines))


# ---------------------------------------------------------------------- OpenCV yml
def _open_fs(path):
    if not os.path.isfile(path):
        raise CalibrationError(f"{path}: calibration file not found")
    try:
        fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as e:  # OpenCV's parser error surfaces as either
        raise CalibrationError(f"{path}: not a readable OpenCV FileStorage file: {str(e).strip()}") from None
    if not fs.isOpened():
        raise CalibrationError(f"{path}: not a readable OpenCV FileStorage file")
    return fs


def _fs_names(fs, path):
    node = fs.getNode("names")
    if node.empty():
        return None
    if not node.isSeq():
        raise CalibrationError(f"{path}: 'names' must be a sequence")
    out = []
    for i in range(node.size()):
        n = node.at(i)
        out.append(n.string() if n.isString() else str(int(n.real())) if n.isReal() or n.isInt() else "")
    return out


def _fs_mat(fss, key):
    """First non-empty matrix ``key`` among the FileStorages ``fss`` [(fs, path)], or (None, None)."""
    for fs, path in fss:
        node = fs.getNode(key)
        if not node.empty():
            try:
                m = node.mat()
            except cv2.error as e:
                raise CalibrationError(f"{path}: {key!r} is not a valid matrix: {str(e).strip()}") from None
            if m is None:
                raise CalibrationError(f"{path}: {key!r} is not a matrix")
            return np.asarray(m, dtype=np.float64), path
    return None, None


def _find_sibling(path):
    d, base = os.path.split(path)
    low = base.lower()
    for a, b in (("intri", "extri"), ("extri", "intri")):
        if a in low:
            i = low.index(a)
            cand = os.path.join(d, base[:i] + b + base[i + len(a):])
            if os.path.isfile(cand):
                return cand
    return None


def load_opencv_yml(path: str | os.PathLike, extra: str | os.PathLike | None = None, units: str = "auto",
                    image_size: Sequence[float] | Sequence[Sequence[float] | None]
                    | dict[str, Sequence[float] | None] | None = None) -> list[Camera]:
    """EasyMocap / OpenCV FileStorage calibration: ``intri.yml`` + ``extri.yml``.

    ``path`` may be either file; ``extra`` is the other one, else the sibling with
    ``intri`` <-> ``extri`` swapped in the file name is used when it exists (a single
    file holding every key also works).  Keys: ``names`` (sequence), ``K_<name>``
    (3x3), ``dist_<name>`` (1x5 or 1x4, optional: zeros), ``Rot_<name>`` (3x3) or
    ``R_<name>`` (Rodrigues 3x1; ``Rot_`` wins when both exist), ``T_<name>`` (3x1),
    world -> camera.

    The image size is not stored in these files: pass ``image_size=(w, h)`` (or a
    dict name -> (w, h), or one size per camera); otherwise ``Camera.size`` is None
    and the footage must supply it (``Camera.with_size``).
    """
    path = os.fspath(path)
    files = [path]
    if extra is not None:
        files.append(os.fspath(extra))
    else:
        sib = _find_sibling(path)
        if sib is not None:
            files.append(sib)
    fss = [(_open_fs(p), p) for p in files]
    names = None
    for fs, p in fss:
        names = _fs_names(fs, p)
        if names is not None:
            break
    label = " + ".join(files)
    if names is None:
        raise CalibrationError(f"{label}: missing key 'names' (the camera list)")
    cams = []
    for name in names:
        K, _ = _fs_mat(fss, f"K_{name}")
        if K is None:
            raise CalibrationError(f"{label}: camera {name!r}: missing key 'K_{name}'"
                                   + ("" if len(files) > 1 else " (no extri/intri sibling found)"))
        dist, _ = _fs_mat(fss, f"dist_{name}")
        Rm, _ = _fs_mat(fss, f"Rot_{name}")
        if Rm is None:
            rv, _ = _fs_mat(fss, f"R_{name}")
            if rv is None:
                raise CalibrationError(f"{label}: camera {name!r}: missing key 'Rot_{name}' or 'R_{name}'")
            if rv.size == 9:
                Rm = rv.reshape(3, 3)
            elif rv.size == 3:
                Rm = rodrigues(rv.ravel())
            else:
                raise CalibrationError(f"{label}: camera {name!r}: 'R_{name}' must be 3x1 or 3x3")
        T, _ = _fs_mat(fss, f"T_{name}")
        if T is None:
            raise CalibrationError(f"{label}: camera {name!r}: missing key 'T_{name}'")
        if K.shape != (3, 3):
            raise CalibrationError(f"{label}: camera {name!r}: 'K_{name}' must be 3x3")
        cams.append(_make_camera(label, name, K, np.zeros(5) if dist is None else dist, Rm, T, None))
    for fs, _ in fss:
        fs.release()
    if not cams:
        raise CalibrationError(f"{label}: 'names' is empty")
    _check_unique(cams, label)
    _apply_units(cams, units, label)
    return _apply_image_size(cams, image_size, label)


# ---------------------------------------------------------------------- Qualisys
def _qattr(el, key, path, cam):
    v = el.get(key)
    if v is None:
        raise CalibrationError(f"{path}: camera {cam!r}: <{el.tag}> lacks attribute {key!r}")
    try:
        return float(v)
    except ValueError:
        raise CalibrationError(f"{path}: camera {cam!r}: <{el.tag} {key}={v!r}> is not a number") from None


def load_qca(path: str | os.PathLike, units: str = "mm") -> list[Camera]:
    """Qualisys QTM calibration export ``.qca.txt`` (XML).

    Per ``<camera serial=... model=...>`` (camera name = serial):

    * image size from ``<fov_video left top right bottom>``: ``(right - left + 1,
      bottom - top + 1)``; a camera with no ``<fov_video>`` (a marker-only camera may
      lack one) takes its ``<fov_marker>``;
    * ``<intrinsic>``: ``focalLengthU/V`` and ``centerPointU/V`` are in 1/64 pixel:
      divided by 64, then the principal point is shifted by the window's ``left`` /
      ``top`` (``cx = centerPointU / 64 - left``);
    * distortion ``(radialDistortion1, radialDistortion2, tangentalDistortion1,
      tangentalDistortion2, radialDistortion3)`` **as stored** (not divided by 64).
      Tools disagree here (Pose2Sim divides by 64); the values are dimensionless
      coefficients of normalised coordinates, and typical stored values
      (k1 ~ -0.05, k2 ~ 0.1) are already of OpenCV's magnitude, so no factor is applied;
    * ``<transform x y z r11..r33>``: camera centre C in millimetres and the matrix
      whose rows (r11 r12 r13), (r21 ...), (r31 ...) are the Qualisys camera axes
      (x right, y up, z backwards) in world coordinates, i.e. world -> Qualisys camera.
      OpenCV: ``R = diag(1, -1, -1) @ R_q``, ``t = -R @ C``.

    Every camera is loaded whatever its ``model`` (``"Miqus Video"``, a marker-only
    ``"Oqus 7+"``, or ``"none"`` as in Pose2Sim's converted files); only the cameras the
    file marks inactive (``active="0"``) are **skipped**, with a ``UserWarning`` naming
    them.  Cameras that have no footage are left out when the footage is matched to the
    cameras (``cli.py track --video NAME=PATH``), not here.
    ``units`` is the unit of the transform position (``"mm"`` per QTM; ``"auto"`` and
    ``"m"`` as in :func:`load_toml`).
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise CalibrationError(f"{path}: calibration file not found")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise CalibrationError(f"{path}: not a valid Qualisys XML calibration: {e}") from None
    cam_els = root.findall("cameras/camera") if root.tag != "cameras" else root.findall("camera")
    if not cam_els:
        raise CalibrationError(f"{path}: no <cameras>/<camera> element found")
    cams, skipped = [], []
    flip = np.diag([1.0, -1.0, -1.0])
    for i, el in enumerate(cam_els):
        name = el.get("serial") or f"camera_{i + 1}"
        model = el.get("model")
        if el.get("active", "1") == "0":
            skipped.append(f"{name} (model={model!r})")
            continue
        fov = el.find("fov_video")
        if fov is None:
            fov = el.find("fov_marker")
        intr = el.find("intrinsic")
        tr = el.find("transform")
        for tag, e in (("fov_video", fov), ("intrinsic", intr), ("transform", tr)):
            if e is None:
                raise CalibrationError(f"{path}: camera {name!r}: missing <{tag}>")
        left, top = _qattr(fov, "left", path, name), _qattr(fov, "top", path, name)
        right, bottom = _qattr(fov, "right", path, name), _qattr(fov, "bottom", path, name)
        size = (right - left + 1, bottom - top + 1)
        fx = _qattr(intr, "focalLengthU", path, name) / 64.0
        fy = _qattr(intr, "focalLengthV", path, name) / 64.0
        cx = _qattr(intr, "centerPointU", path, name) / 64.0 - left
        cy = _qattr(intr, "centerPointV", path, name) / 64.0 - top
        skew = float(intr.get("skew", 0.0) or 0.0)
        if skew != 0.0:
            raise CalibrationError(f"{path}: camera {name!r}: skew={skew} is not supported")
        dist = [float(intr.get(k, 0.0) or 0.0) for k in
                ("radialDistortion1", "radialDistortion2", "tangentalDistortion1",
                 "tangentalDistortion2", "radialDistortion3")]
        C = np.array([_qattr(tr, k, path, name) for k in "xyz"])
        Rq = np.array([[_qattr(tr, f"r{a}{b}", path, name) for b in "123"] for a in "123"])
        Rq = _check_rotation(Rq, path, name)
        R = flip @ Rq
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        cams.append(_make_camera(path, name, K, dist, R, -R @ C, size))
    if skipped:
        warnings.warn(f"{path}: skipped {len(skipped)} inactive camera(s) (active=\"0\"): "
                      + ", ".join(skipped), UserWarning, stacklevel=3)
    if not cams:
        raise CalibrationError(f"{path}: no active camera in the calibration")
    _check_unique(cams, path)
    return _apply_units(cams, units, path)


# ---------------------------------------------------------------------- dispatch
def _sniff(path):
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except FileNotFoundError:
        raise CalibrationError(f"{path}: calibration file not found") from None
    except OSError as e:
        raise CalibrationError(f"{path}: cannot read calibration file: {e}") from None
    low = path.lower()
    text = head.lstrip(b"\xef\xbb\xbf").lstrip()
    if text.startswith(b"%YAML") or b"opencv_storage" in text or b"!!opencv-matrix" in head:
        return "yml"
    if text.startswith(b"<"):
        return "qca"
    if low.endswith(".toml"):
        return "toml"
    if low.endswith((".yml", ".yaml")):
        return "yml"
    if low.endswith(".qca.txt") or low.endswith(".xml"):
        return "qca"
    return "toml"


def load_calibration(path: str | os.PathLike, extra: str | os.PathLike | None = None, units: str = "auto",
                     image_size: Sequence[float] | Sequence[Sequence[float] | None]
                     | dict[str, Sequence[float] | None] | None = None) -> list[Camera]:
    """Load a calibration file -> ``list[Camera]`` in file order, metres.

    Dispatches on content (then extension): OpenCV FileStorage (``%YAML`` header) ->
    :func:`load_opencv_yml` (``extra`` = the other file of the intri / extri pair);
    XML -> :func:`load_qca` (Qualisys); otherwise TOML -> :func:`load_toml`.

    ``units``: ``"auto"`` (translations in millimetres when the median camera distance
    to the origin is > 50, else metres; Qualisys is always millimetres under "auto"),
    or ``"m"`` / ``"mm"`` to force.  ``image_size``: ``(w, h)``, a dict name -> size
    or a list, used only for cameras whose file does not store a size.
    Raises CalibrationError naming the file for any problem.
    """
    path = os.fspath(path)
    kind = _sniff(path)
    if kind == "yml":
        return load_opencv_yml(path, extra, units=units, image_size=image_size)
    if kind == "qca":
        cams = load_qca(path, units="mm" if units == "auto" else units)
    else:
        cams = load_toml(path, units=units)
    return _apply_image_size(cams, image_size, path)
