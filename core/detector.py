"""A learned person detector as an extra, optional cue: 2D keypoints and a person mask.

The contour fit stays the measurement; the detector gives it what the images alone give
badly on real footage:

* **a first guess** for a take that does not start in an A-pose: the keypoints of every
  camera triangulated (:func:`triangulate_detections`) into the joints the first frame is
  fitted to (``cli.py track --init detect``);
* **a silhouette that does not hold on a background model**: footage without an empty
  plate, where the actor never leaves his spot (a treadmill), has no background to learn
  under him; the detector's person mask is then the foreground probability the silhouette
  is cut from (``features.compute_features(person_prob=...)``).

The detector is MediaPipe Pose (BlazePose GHUM, the "full" model; Bazarevsky et al. 2020,
"BlazePose: On-device Real-time Body Pose tracking"), whose weights ship inside the
``mediapipe`` 0.10.14 wheel on the package registry (``mediapipe/modules/pose_landmark/
pose_landmark_full.tflite``): nothing is downloaded at run time (the "lite" and "heavy"
models, which MediaPipe downloads, are not used).  That wheel exists for Python 3.11 only
(Blender 4.2-5.0); elsewhere :func:`available` is False and every caller works without the
cue.  It finds the most prominent person in each image; a camera where it finds none, or
sees a joint with low visibility, is left out of that joint's triangulation.
"""
from __future__ import annotations

import os
import threading
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import MocapInputError

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .camera import Camera

#: MediaPipe Pose landmark indices (``mediapipe.solutions.pose.PoseLandmark``)
MP = dict(nose=0, l_ear=7, r_ear=8, l_shoulder=11, r_shoulder=12, l_elbow=13, r_elbow=14,
          l_wrist=15, r_wrist=16, l_hip=23, r_hip=24, l_knee=25, r_knee=26, l_ankle=27, r_ankle=28)

#: the model's joints the landmarks give directly (the actor's left is MediaPipe's LEFT)
DIRECT = ("l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist", "l_hip", "r_hip",
          "l_knee", "r_knee", "l_ankle", "r_ankle")

_IMPORT_ERROR = None
# protobuf's deprecation of an API mediapipe 0.10.14 calls on every result (from the worker
# threads too, where catch_warnings blocks would race): this one message only
warnings.filterwarnings("ignore", message=r"SymbolDatabase\.GetPrototype\(\) is deprecated", category=UserWarning)
try:                                            # optional: the cue is off without it
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")         # protobuf deprecations inside mediapipe
        import mediapipe as _mp                 # noqa: F401
        from mediapipe.python.solutions import pose as _mp_pose
except Exception as e:                          # ImportError, or a broken install
    _mp_pose = None
    _IMPORT_ERROR = e


def available() -> bool:
    """True when the detector can run here (the ``mediapipe`` wheel with its shipped model)."""
    return _mp_pose is not None


def unavailable_reason() -> str | None:
    """Why :func:`available` is False (for messages), or None."""
    if _mp_pose is not None:
        return None
    return (f"the person detector needs the mediapipe package (0.10.14, Python 3.11), "
            f"which is not importable here: {_IMPORT_ERROR}")


class _stderr_held:
    """File descriptor 2 pointed at the null device for the block (C++ libraries' logs)."""

    def __enter__(self):
        import sys
        try:
            sys.stderr.flush()
            self._saved = os.dup(2)
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, 2)
            os.close(null)
        except OSError:              # no file descriptor 2 (an embedded interpreter): leave it
            self._saved = None
        return self

    def __exit__(self, *exc):
        if self._saved is not None:
            os.dup2(self._saved, 2)
            os.close(self._saved)


@dataclass
class Detection:
    """One image's detection: ``keypoints`` (33, 3) pixels (u, v) and visibility in [0, 1],
    or None (no person); ``mask`` (H, W) float32 person probability, or None."""
    keypoints: np.ndarray | None
    mask: np.ndarray | None


class PersonDetector:
    """MediaPipe Pose on one camera's images.  ``video=True`` tracks the person from one
    image to the next (a crop around the last landmarks: faster, for consecutive frames);
    ``False`` detects in every image on its own.  ``segmentation``: also return the mask.
    Not thread-safe: one detector per camera (each call is serialised by a lock)."""

    def __init__(self, video: bool = True, segmentation: bool = True, min_detection_confidence: float = 0.5) -> None:
        if _mp_pose is None:
            raise MocapInputError(unavailable_reason())
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)      # protobuf deprecations inside mediapipe
            self._pose = self._make(video, segmentation, min_detection_confidence)
        self._segmentation = bool(segmentation)
        self._lock = threading.Lock()
        # the graph starts on its first image and logs its TensorFlow Lite set-up to stderr
        # (C++ logging no environment variable silences): start it here on a blank image,
        # with stderr held (the caller's thread, before any worker runs a detection)
        with _stderr_held(), warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            self._pose.process(np.zeros((64, 64, 3), np.uint8))

    @staticmethod
    def _make(video, segmentation, min_detection_confidence):
        return _mp_pose.Pose(static_image_mode=not video, model_complexity=1, smooth_landmarks=False,
                             enable_segmentation=bool(segmentation), smooth_segmentation=False,
                             min_detection_confidence=min_detection_confidence, min_tracking_confidence=0.5)

    def detect(self, img: ArrayLike) -> Detection:
        """img: uint8 (H, W, 3) BGR -> :class:`Detection`."""
        img = np.asarray(img)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"PersonDetector.detect: expected a uint8 (H, W, 3) BGR image, got {img.dtype} {img.shape}")
        h, w = img.shape[:2]
        rgb = np.ascontiguousarray(img[:, :, ::-1])
        with self._lock:
            r = self._pose.process(rgb)
        kp = None
        if r.pose_landmarks is not None:
            kp = np.array([[p.x * w, p.y * h, p.visibility] for p in r.pose_landmarks.landmark], np.float64)
        mask = None
        if self._segmentation and r.segmentation_mask is not None and kp is not None:
            mask = np.asarray(r.segmentation_mask, np.float32)
        elif self._segmentation:
            mask = np.zeros((h, w), np.float32)
        return Detection(kp, mask)

    def close(self) -> None:
        with self._lock:
            if self._pose is not None:
                self._pose.close()
                self._pose = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def model_joints_2d(kp: np.ndarray, min_visibility: float = 0.5) -> dict[str, tuple[float, float, float]]:
    """The model's joints in one image from MediaPipe landmarks ``kp`` (33, 3):
    dict name -> (u, v, visibility).

    The twelve limb joints are landmarks; ``vc7`` is the shoulders' midpoint, ``skullbase``
    the ears' midpoint and ``sacroiliac`` the hips' midpoint (the caller lifts it: it lies
    above the hip joints, :func:`triangulate_detections`).  A joint whose landmarks are
    seen with visibility under ``min_visibility`` is left out."""
    out = {}
    for n in DIRECT:
        u, v, vis = kp[MP[n]]
        if vis >= min_visibility:
            out[n] = (u, v, vis)
    for n, (a, b) in (("vc7", ("l_shoulder", "r_shoulder")), ("skullbase", ("l_ear", "r_ear")),
                      ("sacroiliac", ("l_hip", "r_hip"))):
        pa, pb = kp[MP[a]], kp[MP[b]]
        vis = min(pa[2], pb[2])
        if vis >= min_visibility:
            out[n] = ((pa[0] + pb[0]) / 2, (pa[1] + pb[1]) / 2, vis)
    return out


#: left / right pairs a detector may swap in one camera (a person seen from behind, a
#: mannequin without a face), by limb: each group is swapped or not as a whole per camera
SWAP_GROUPS = {"arms": (("l_shoulder", "r_shoulder"), ("l_elbow", "r_elbow"), ("l_wrist", "r_wrist")),
               "legs": (("l_hip", "r_hip"), ("l_knee", "r_knee"), ("l_ankle", "r_ankle"))}
#: heel and toe landmarks (left, right): the feet say which way the actor faces
FEET = ((29, 31), (30, 32))


def _triangulate(cams, uv, max_rms_px):
    """(X, rms, kept view indices): the camera that disagrees most left out, one at a
    time, while the RMS exceeds ``max_rms_px`` and three or more remain."""
    from .triangulate import triangulate_point
    idx = list(range(len(cams)))
    while True:
        try:
            X, rms = triangulate_point([cams[i] for i in idx], uv[idx])
        except MocapInputError:
            return None, np.inf, idx
        if rms <= max_rms_px or len(idx) <= 2:
            return X, float(rms), idx
        err = [float(np.linalg.norm(cams[i].project(X[None])[0] - uv[i])) for i in idx]
        idx.pop(int(np.argmax(err)))


def _swapped(d, group):
    out = dict(d)
    for a, b in SWAP_GROUPS[group]:
        if a in d or b in d:
            out.pop(a, None)
            out.pop(b, None)
            if b in d:
                out[a] = d[b]
            if a in d:
                out[b] = d[a]
    return out


def _group_cost(cameras, per_cam, group, max_rms_px):
    """Sum over the group's joints of the triangulation RMS (capped at 3x ``max_rms_px``
    where a joint is seen by fewer than two cameras or not at all)."""
    cost = 0.0
    for pair in SWAP_GROUPS[group]:
        for n in pair:
            views = [(c, d[n]) for c, d in zip(cameras, per_cam) if d and n in d]
            if len(views) < 2:
                cost += 3 * max_rms_px
                continue
            _, rms, kept = _triangulate([c for c, _ in views], np.array([p[:2] for _, p in views]), max_rms_px)
            cost += min(rms, 3 * max_rms_px) + max_rms_px * (len(views) - len(kept))
    return cost


def _facing_sign(cameras, keypoints, joints, min_visibility):
    """+1 when the triangulated left side is on the actor's left (world Z up) by the feet
    (heel -> toe is forward: forward x left must point up), -1 when mirrored, 0 unknown."""
    fwd = []
    for heel, toe in FEET:
        P = []
        for lm in (heel, toe):
            views = [(c, k[lm]) for c, k in zip(cameras, keypoints) if k is not None and k[lm][2] >= min_visibility]
            if len(views) < 2:
                break
            X, rms, _ = _triangulate([c for c, _ in views], np.array([p[:2] for _, p in views]), np.inf)
            if X is None:
                break
            P.append(X)
        if len(P) == 2:
            fwd.append(P[1] - P[0])
    if not fwd or "l_hip" not in joints or "r_hip" not in joints:
        return 0
    f = np.mean(fwd, 0)
    left = joints["l_hip"] - joints["r_hip"]
    s = float(np.cross(f, left)[2])
    return 0 if abs(s) < 1e-9 else int(np.sign(s))


def triangulate_detections(cameras: Sequence[Camera], keypoints: Sequence[ArrayLike | None],
                           min_visibility: float = 0.5, max_rms_px: float | None = None,
                           sacroiliac_lift_m: float = 0.05) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Joints in 3-D from the keypoints of several cameras.

    cameras: list of Camera; keypoints: per camera (33, 3) MediaPipe landmarks in that
    camera's pixels, or None.  A detector may take an actor seen from behind for one seen
    from the front and swap his left and right, in one camera or in all: per camera, the
    arms and the legs are each taken as detected or swapped, whichever set of choices
    triangulates best (:data:`SWAP_GROUPS`; the choice and its mirror image triangulate
    alike: the one the feet confirm is kept, heel to toe being forward, else the one that
    swaps fewer cameras; the arms then take the side the hips give, the trunk not turning
    half a turn between them).  Each joint is then triangulated from the cameras that see it (at
    least two), leaving out, one at a time, the camera that disagrees most while the
    reprojection RMS exceeds ``max_rms_px`` (default 2% of the mean image height) and
    three or more remain.  ``sacroiliac`` is lifted ``sacroiliac_lift_m`` above the hips'
    midpoint (world +Z).

    Returns (joints dict name -> (3,) metres, info dict name -> {"cameras": [...],
    "rms_px": float}, plus info["swapped"] = {group: [camera names swapped]}).  Joints
    seen by fewer than two cameras are missing.
    """
    import itertools
    if max_rms_px is None:
        max_rms_px = 0.02 * float(np.mean([c.size[1] for c in cameras]))
    per_cam = [None if k is None else model_joints_2d(np.asarray(k, float), min_visibility) for k in keypoints]
    seen = [i for i, d in enumerate(per_cam) if d]
    swapped = {}
    for group in SWAP_GROUPS:
        best = None
        for flips in itertools.product((False, True), repeat=len(seen)):
            trial = list(per_cam)
            for i, f in zip(seen, flips):
                if f:
                    trial[i] = _swapped(per_cam[i], group)
            cost = _group_cost(cameras, trial, group, max_rms_px)
            key = (round(cost, 6), sum(flips))
            if best is None or key < best[0]:
                best = (key, flips)
        flips = best[1] if best else ()
        for i, f in zip(seen, flips):
            if f:
                per_cam[i] = _swapped(per_cam[i], group)
        swapped[group] = [i for i, f in zip(seen, flips) if f]
    joints, info = {}, {}
    names = sorted({n for d in per_cam if d for n in d})
    for n in names:
        views = [(c, d[n]) for c, d in zip(cameras, per_cam) if d and n in d]
        if len(views) < 2:
            continue
        X, rms, kept = _triangulate([c for c, _ in views], np.array([p[:2] for _, p in views]), max_rms_px)
        if X is None or not np.isfinite(rms):
            continue
        joints[n] = np.asarray(X, float)
        info[n] = {"cameras": [views[i][0].name for i in kept], "rms_px": float(rms)}
    # each group's choice and its mirror triangulate alike (with half the cameras swapped,
    # even the number of swaps ties), and the feet say only the legs' side: the trunk does
    # not turn half a turn between the hips and the shoulders, so the arms take the side
    # the hips give
    if all(n in joints for n in ("l_hip", "r_hip", "l_shoulder", "r_shoulder")):
        hips = (joints["l_hip"] - joints["r_hip"])[:2]
        shoulders = (joints["l_shoulder"] - joints["r_shoulder"])[:2]
        if float(hips @ shoulders) < 0:
            swapped["arms"] = [i for i in seen if i not in swapped["arms"]]
            for a, b in SWAP_GROUPS["arms"]:
                if a in joints and b in joints:
                    joints[a], joints[b] = joints[b], joints[a]
                    info[a], info[b] = info[b], info[a]
    # the choice and its mirror triangulate alike: the feet say which is the actor's left
    if _facing_sign(cameras, keypoints, joints, min_visibility) < 0:
        for group in SWAP_GROUPS:
            swapped[group] = [i for i in seen if i not in swapped[group]]
            for a, b in SWAP_GROUPS[group]:
                if a in joints and b in joints:
                    joints[a], joints[b] = joints[b], joints[a]
                    info[a], info[b] = info[b], info[a]
    if "sacroiliac" in joints:
        joints["sacroiliac"] = joints["sacroiliac"] + np.array([0.0, 0.0, sacroiliac_lift_m])
    info["swapped"] = {g: [cameras[i].name for i in v] for g, v in swapped.items()}
    return joints, info


def detect_start_joints(cameras: Sequence[Camera], images: Iterable[np.ndarray], min_visibility: float = 0.5,
                        ) -> tuple[dict[str, np.ndarray], dict[str, Any], list[np.ndarray | None]]:
    """The first frame's joints from the detector: every camera's image (BGR, at the
    cameras' resolution) detected on its own, the keypoints triangulated
    (:func:`triangulate_detections`).  Returns (joints, info, keypoints per camera)."""
    kps = []
    for img in images:
        with PersonDetector(video=False, segmentation=False) as det:
            kps.append(det.detect(img).keypoints)
    joints, info = triangulate_detections(cameras, kps, min_visibility=min_visibility)
    return joints, info, kps


def detect_start(cameras: Sequence[Camera], images: Iterable[np.ndarray], frame: int,
                 min_visibility: float = 0.5) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The detector start of one frame (the command line's ``--init detect``, Blender's
    Detect Start Pose): :func:`detect_start_joints` on ``images`` (one per camera, BGR, at
    the cameras' resolution), checked like an init joints file.  Returns ``(joints,
    report)``, report = {"frame", "cameras_with_person" (names), "per_camera" (name ->
    joints it gave to the triangulation, None where no person was found), "joints" (the
    triangulation's info: per joint its cameras and rms_px, and "swapped")}.  Raises
    MocapInputError naming the cameras that saw the actor and the required joints fewer
    than two cameras saw."""
    from .joints import REQUIRED_INIT_JOINTS
    joints, info, kps = detect_start_joints(cameras, images, min_visibility=min_visibility)
    seen = [c.name for c, k in zip(cameras, kps) if k is not None]
    missing = [n for n in REQUIRED_INIT_JOINTS if n not in joints]
    if missing:
        raise MocapInputError(f"frame {frame}: the person detector found the actor in "
                              f"{', '.join(seen) or 'no camera'}; joints {', '.join(missing)} are not seen by two "
                              f"cameras")
    per_camera = {}
    for c, k in zip(cameras, kps):
        per_camera[c.name] = None if k is None else sum(
            1 for n, v in info.items() if n != "swapped" and c.name in v["cameras"])
    return joints, {"frame": int(frame), "cameras_with_person": seen, "per_camera": per_camera, "joints": info}


def describe_start(report: Mapping[str, Any]) -> list[str]:
    """One line per camera of :func:`detect_start`'s report: what the detector found there
    ("cam01: 14 joints", "cam02: no person", a left / right swap undone)."""
    swapped = {}
    for group, names in (report["joints"].get("swapped") or {}).items():
        for n in names:
            swapped.setdefault(n, []).append(group)
    lines = []
    for name, n in report["per_camera"].items():
        if n is None:
            lines.append(f"{name}: no person")
            continue
        text = f"{name}: {n} joint{'' if n == 1 else 's'}"
        if swapped.get(name):
            text += f" (left / right of the {' and '.join(swapped[name])} swapped back)"
        lines.append(text)
    return lines
