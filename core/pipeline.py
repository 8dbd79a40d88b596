"""Track a take: calibration + footage (+ plates) + init joints -> poses, joints, report.

Streams frames (one frame of every camera in memory at a time), so memory stays flat
with take length.  :func:`track_frames` is a generator, used by the headless command
(blocking) and by the Blender operator's worker thread (progress and cancel between
frames).
"""
from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from . import body as bd
from . import skeleton as sk
from .bvh import hanim_from_world, write_bvh
from .confidence import CSV_FILE as CONFIDENCE_CSV, write_confidence_csv
from .cost import CameraObs
from .errors import MocapInputError
from .features import BackgroundModel, compute_features, image_cues
from .floor_shadows import floor_shadow_test
from .threads import one_blas_thread
from .fileio import atomic_write_text, read_json
from .joints import REQUIRED_INIT_JOINTS, TRC_JOINTS
from .rims import body_mask
from .sizing import save_body_model
from .joint_fit import fit_pose_to_joints, fit_skeleton_to_joints, length_mismatch
from .tracker import Tracker, TrackerConfig
from .trc import write_trc

if TYPE_CHECKING:
    import threading
    from concurrent.futures import Executor

    from numpy.typing import ArrayLike

    from .bvh import BvhSkeleton
    from .camera import Camera
    from .detector import PersonDetector
    from .features import ImageCues
    from .tracker import FrameResult
    from .video import AnySource


def load_init_joints(path: str | os.PathLike,
                     cameras: Sequence[Camera] | None = None) -> tuple[int, dict[str, np.ndarray]]:
    """Read ``{"frame": 0, "units": "m", "joints": {"l_hip": [x, y, z], ...}}``.

    Returns (frame, joints dict in metres).  Checks the required joints and that every
    joint projects inside at least one camera's image (names the joint otherwise).
    """
    d = read_json(path, "init joints file")
    if not isinstance(d, dict) or not isinstance(d.get("joints"), dict):
        raise MocapInputError(f'init joints file {path}: expected {{"frame": 0, "units": "m", "joints": {{...}}}}')
    scale = {"m": 1.0, "mm": 1e-3, "cm": 1e-2}.get(str(d.get("units", "m")).lower())
    if scale is None:
        raise MocapInputError(f"init joints file {path}: unknown units {d.get('units')!r} (m, cm or mm)")
    joints = {}
    for n, v in d["joints"].items():
        if n not in TRC_JOINTS:
            raise MocapInputError(f"init joints file {path}: unknown joint {n!r} (known: {', '.join(TRC_JOINTS)})")
        a = np.asarray(v, float)
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise MocapInputError(f"init joints file {path}: joint {n!r} is not [x, y, z]")
        joints[n] = a * scale
    missing = [n for n in REQUIRED_INIT_JOINTS if n not in joints]
    if missing:
        raise MocapInputError(f"init joints file {path}: missing joints {', '.join(missing)}")
    if cameras:
        for n, p in joints.items():
            seen = False
            for cam in cameras:
                if cam.to_camera(p[None])[0, 2] <= 0:
                    continue
                u, v = cam.project(p[None])[0]
                w, h = cam.size
                if 0 <= u <= w - 1 and 0 <= v <= h - 1:
                    seen = True
                    break
            if not seen:
                raise MocapInputError(f"init joints file {path}: joint {n!r} at {p.round(3).tolist()} m "
                                      f"is outside every camera's view (check units and world frame)")
    return int(d.get("frame", 0)), joints


def save_init_joints(path: str | os.PathLike, frame: int, joints: Mapping[str, Iterable[float]],
                     digits: int = 4) -> None:
    """Write ``joints`` (dict name -> (3,) m) as an init joints file of ``frame`` (what
    :func:`load_init_joints` reads; metres rounded to ``digits`` decimals), atomically."""
    atomic_write_text(path, json.dumps({"frame": int(frame), "units": "m",
                                        "joints": {n: [round(float(x), digits) for x in v]
                                                   for n, v in joints.items()}}, indent=1))


def background_models(plates: Sequence[AnySource | None] | None, sources: Sequence[AnySource],
                      frames: Sequence[int], n_median: int = 15) -> list[BackgroundModel]:
    """One BackgroundModel per camera, from its plate or (no plate) from the take itself.

    Without a plate the background is learnt from ``n_median`` frames spread over the
    camera's whole footage (not only ``frames``, the tracked range: the further the actor
    moves between them, the more of each pixel's mixture is background).  Where the actor
    stays in those frames he is learnt as background: see :func:`start_warning`.
    """
    def one(ci):
        from_take = not (plates and plates[ci] is not None)
        if not from_take:
            pl = plates[ci]
            imgs = [pl.read(i) for i in range(min(pl.frame_count, 10))]
        else:
            n = getattr(sources[ci], "frame_count", None)
            lo, hi = (0, n - 1) if n else (min(frames), max(frames))
            idx = np.linspace(lo, hi, min(n_median, hi - lo + 1)).astype(int)
            imgs = [sources[ci].read(int(i)) for i in idx]
        bg = BackgroundModel().fit(imgs)
        bg.learnt_from_take = from_take      # it may hold the actor (features.prior_silhouette)
        return bg

    # one camera per thread: the EM is numpy on large arrays, which releases the GIL
    # (with the EM's per-channel differences; the models are the same bit for bit, the
    # time saved is in docs/benchmarks.md)
    workers = max(1, min(len(sources), os.cpu_count() or 1))
    if workers == 1:
        return [one(ci) for ci in range(len(sources))]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(one, range(len(sources))))


def learnt_from_take(plates: Sequence[AnySource | None] | None) -> bool:
    """True when no camera has a plate (every background is learnt from the footage)."""
    return not plates or all(p is None for p in plates)


#: why a take without plates may not see its actor (start_warning, the --init auto refusal)
NO_PLATE_HINT = ("no background plate was given, and where the actor stays still in the footage the "
                 "background learnt from it holds him: give an empty-room plate per camera")


def start_warning(frame: int, res: FrameResult, plates: Sequence[AnySource | None] | None,
                  segmenter: bool = False) -> str | None:
    """The warning a take deserves when its first frame (``res``, a tracker FrameResult)
    is flagged lost, or None.  Without plates the likely cause is named: where the actor
    stays still in the frames the background was learnt from, he is background (measured
    on a studio walk with and without its plates: docs/benchmarks.md)."""
    if not res.lost:
        return None
    text = (f"frame {frame}: the first pose is flagged lost (median residual {res.residual_px:.1f} px, "
            f"{100 * res.near_fraction:.0f}% of the model's contours near an image contour)")
    if learnt_from_take(plates) and not segmenter:
        return f"{text}; {NO_PLATE_HINT}"
    if segmenter:
        return text + ("; the person segmenter found the silhouettes (no plate): check the start (init joints, "
                       "or the detector's start_joints.json) and the calibration (--refine-rig)")
    return text + "; check the start (init joints or body armature), the calibration and the plates"


@dataclass
class TakeResult:
    frames: list[int] = field(default_factory=list)          #: video frame indices
    poses: list[sk.Pose] = field(default_factory=list)       #: skeleton.Pose per frame
    joints: list[np.ndarray] = field(default_factory=list)   #: (15, 3) TRC_JOINTS per frame
    residual_px: list[float] = field(default_factory=list)
    near_fraction: list[float] = field(default_factory=list)
    lost: list[int] = field(default_factory=list)            #: video frame indices flagged lost
    seconds: list[float] = field(default_factory=list)
    penetration_m: list[float] = field(default_factory=list)
    coverage: list[float] = field(default_factory=list)
    #: per frame, FrameResult.unexplained_m (the longest unexplained outline, metres)
    unexplained_m: list[float] = field(default_factory=list)
    recovered: list[int] = field(default_factory=list)      #: video frame indices re-fitted after a loss
    coupled: list[tuple[str, ...]] = field(default_factory=list)  #: per frame, particle-filter targets used in the fit
    flipped: dict[str, list[int]] = field(default_factory=dict)  #: mirror hypothesis DOF -> frames where it was kept
    #: folded-arm hypothesis DOF -> frames where it was kept
    straightened: dict[str, list[int]] = field(default_factory=dict)
    reinitialised: list[int] = field(default_factory=list)  #: video frame indices re-initialised after a run of losses
    #: per frame, (15,) confidence of the TRC_JOINTS (core.confidence; NaN where not evaluated)
    joint_confidence: list[np.ndarray] = field(default_factory=list)
    #: per frame, (C,) confidence of the body's cones
    cone_confidence: list[np.ndarray | None] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)       #: what the user should know about this take (text)
    config: TrackerConfig | None = None                     #: the TrackerConfig used
    skel: sk.Skeleton | None = None
    body: bd.Body | None = None
    init_rms_m: float | None = None
    segmenter: bool = False                            #: the learned person segmenter found the silhouettes
    rig: dict[str, Any] | None = None                  #: check_rig's report (the rig checked / refined), or None
    #: the floor test on cast shadows (core.floor_shadows): {"on": bool, "why_off": text ("" when not asked)}
    floor_test: dict[str, Any] = field(default_factory=lambda: {"on": False, "why_off": ""})

    def record(self, frame: int, res: FrameResult, joints: np.ndarray) -> None:
        """Append one tracked frame (a tracker FrameResult and its (15, 3) joints)."""
        self.frames.append(int(frame))
        self.poses.append(res.pose)
        self.joints.append(joints)
        self.residual_px.append(res.residual_px)
        self.near_fraction.append(res.near_fraction)
        self.seconds.append(res.seconds)
        self.penetration_m.append(res.penetration_m)
        self.coverage.append(res.coverage)
        self.unexplained_m.append(res.unexplained_m)
        self.coupled.append(tuple(res.coupled))
        jc, cc = getattr(res, "joint_confidence", None), getattr(res, "cone_confidence", None)
        self.joint_confidence.append(np.full(len(TRC_JOINTS), np.nan) if jc is None else np.asarray(jc, float))
        self.cone_confidence.append(None if cc is None else np.asarray(cc, float))
        if res.recovered:
            self.recovered.append(int(frame))
        if res.reinitialised:
            self.reinitialised.append(int(frame))
        for d in res.flipped:
            self.flipped.setdefault(d, []).append(int(frame))
        for d in res.straightened:
            self.straightened.setdefault(d, []).append(int(frame))
        if res.lost:
            self.lost.append(int(frame))

    def extensions_report(self) -> dict[str, Any]:
        """What each robustness extension did in this take (report.json ``extensions``)."""
        cfg = self.config
        on = (lambda k: bool(getattr(cfg, k))) if cfg is not None else (lambda k: None)
        n = max(len(self.frames) - 1, 1)
        counts = {}
        for c in self.coupled:
            for t in c:
                counts[t] = counts.get(t, 0) + 1
        return {
            "collisions": {"on": on("collisions"),
                           "max_penetration_m": float(max(self.penetration_m)) if self.penetration_m else 0.0},
            "recovery": {"on": on("recover"), "recovered_frames": list(self.recovered)},
            "reinitialisation": {"after_lost_frames": getattr(cfg, "reinit_after", None),
                                 "reinitialised_frames": list(self.reinitialised)},
            "mirror_hypotheses": {"dofs": list(getattr(cfg, "limb_flips", ()) or ()),
                                  "kept_frames": {d: list(v) for d, v in sorted(self.flipped.items())}},
            "folded_arm_hypotheses": {"dofs": list(getattr(cfg, "relax_dofs", ()) or ()),
                                      "min_deg": getattr(cfg, "relax_min_deg", None),
                                      "kept_frames": {d: list(v) for d, v in sorted(self.straightened.items())}},
            "oriented_edges": {"on": on("oriented_edges")},
            "particle_filters": {"on": on("particle_filters"),
                                 "coupled_fraction": {t: v / n for t, v in sorted(counts.items())}},
            "silhouette_sizing": {"on": on("size_from_silhouettes")},
            "person_segmenter": {"on": bool(self.segmenter)},
            "floor_shadow_test": dict(self.floor_test),
        }


def silhouette_contour(sil: np.ndarray, step: int = 2) -> np.ndarray:
    """(K, 2) points (u, v) along the outer boundaries of a silhouette, every ``step`` px."""
    return silhouette_contours(sil, step)[0]


def silhouette_contours(sil: np.ndarray, step: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The outer boundaries of a silhouette: ((K, 2) points (u, v) every ``step`` px, in
    order along each closed outline, (n,) index of each outline's first point)."""
    import cv2
    cs, _ = cv2.findContours(sil.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not cs:
        return np.zeros((0, 2)), np.zeros(0, int)
    parts = [c.reshape(-1, 2)[::step] for c in cs]
    starts = np.cumsum([0] + [len(q) for q in parts[:-1]])
    return np.concatenate(parts).astype(float), starts


def outside_distance(sil: np.ndarray, max_dist: float = 100.0) -> np.ndarray:
    """(H, W) float32: distance (px) from each pixel outside the silhouette to it; 0 inside."""
    import cv2
    d = cv2.distanceTransform((~sil).astype(np.uint8), cv2.DIST_L2, 5)
    return np.minimum(d, max_dist).astype(np.float32)


def observe(images: Sequence[np.ndarray], cameras: Sequence[Camera], bgs: Sequence[BackgroundModel | None],
            pool: Executor | None = None, priors: Sequence[np.ndarray] | None = None,
            detectors: Sequence[PersonDetector] | None = None,
            cues: Sequence[ImageCues] | None = None) -> list[CameraObs]:
    """Features of one frame for every camera -> list of CameraObs.  ``priors``: None, or
    per camera the body model's expected projection (bool (H, W), :func:`model_priors`):
    the silhouettes are then found around it (``features.prior_silhouette``).
    ``detectors``: None, or per camera a ``core.detector.PersonDetector`` whose person
    mask is the foreground probability where no plate was given
    (``features.compute_features(person_prob=...)``).  ``cues``: None, or the frame's
    :func:`frame_cues` (same ``priors is not None`` and detectors), computed beforehand."""
    def one(ci):
        c = cues[ci] if cues is not None else camera_cues(images[ci], bgs[ci], priors is not None,
                                                          None if detectors is None else detectors[ci])
        # with detectors, the cues' probability is the segmenter's mask where there is no plate
        f = compute_features(images[ci], bgs[ci], down=cameras[ci].image_down(),
                             prior=None if priors is None else priors[ci], cues=c,
                             person_prob=None if detectors is None else c.prob)
        pts, starts = silhouette_contours(f.silhouette)
        return CameraObs(cameras[ci], f.dmap, f.edge_points, f.silhouette, pts, outside_distance(f.silhouette),
                         contour_starts=starts)
    if pool is None:
        return [one(i) for i in range(len(cameras))]
    return list(pool.map(one, range(len(cameras))))


def camera_cues(img: np.ndarray, bg: BackgroundModel | None, prior: bool = True,
                detector: PersonDetector | None = None) -> ImageCues:
    """One camera image's ``features.ImageCues`` (its person segmenter's mask first, when
    ``detector``: a ``core.detector.PersonDetector``, which follows the actor from frame to
    frame, so call it in frame order)."""
    pp = None if detector is None else detector.detect(img).mask
    return image_cues(img, bg, prior=prior, person_prob=pp)


def frame_cues(images: Iterable[np.ndarray], bgs: Iterable[BackgroundModel | None], prior: bool = True,
               detectors: Sequence[PersonDetector] | None = None) -> list[ImageCues]:
    """:func:`camera_cues` of every camera of a frame: what :func:`observe` needs before the
    body model's projection is known (track_loop computes the next frame's during a fit)."""
    return [camera_cues(img, bg, prior, None if detectors is None else detectors[ci])
            for ci, (img, bg) in enumerate(zip(images, bgs))]


#: m: the floor test (:func:`shadow_floor`) assumes the calibration's floor, z = 0, when the
#: start pose's lowest joint is within this of it and every camera is higher than this
FLOOR_TOLERANCE_M = 0.2


def shadow_floor(cameras: Sequence[Camera], joints: np.ndarray | None, bgs: Sequence[BackgroundModel | None]
                 ) -> tuple[float | None, str]:
    """The floor height for the floor test on cast shadows (``floor_shadows``), or None
    with why not: ``(floor_z, why)``.  It needs plates (the direct background
    probability) in at least two cameras and the calibration's world Z-up with the floor at
    z = 0: every camera above it, the point the cameras look at (:func:`rig_centre`)
    between the floor and 2.5 m above it, and, given the start pose's ``joints`` (J, 3),
    its lowest joint (an ankle) within :data:`FLOOR_TOLERANCE_M` of z = 0 (without them, as
    for the automatic start's first frame, the cameras alone decide)."""
    plates = sum(bg is not None and not bg.learnt_from_take for bg in bgs)
    if plates < 2:
        return None, "fewer than two cameras with an empty plate"
    if min(float(c.center[2]) for c in cameras) <= FLOOR_TOLERANCE_M:
        return None, "a camera is at or below z = 0: the calibration's world is not Z-up from the floor"
    aim = float(rig_centre(cameras)[2])
    if not 0.0 <= aim <= 2.5:
        return None, f"the cameras look at a point at z = {aim:.2f} m: the calibration's floor is not at z = 0"
    if joints is not None:
        low = float(np.min(np.asarray(joints)[:, 2]))
        if abs(low) > FLOOR_TOLERANCE_M:
            return None, (f"the start pose's lowest joint is at z = {low:.2f} m: the calibration's floor is "
                          f"not at z = 0")
    return 0.0, ""


def model_priors(skel: sk.Skeleton, body: bd.Body, pose: sk.Pose, cameras: Iterable[Camera],
                 cones: Sequence[str] | None = None) -> list[np.ndarray]:
    """The body model's projection at ``pose`` in every camera: list of bool (H, W);
    ``cones``: only these cones (by name; None: all)."""
    R, o = body.world_frames(sk.forward_kinematics(skel, pose))
    i = slice(None) if cones is None else [body.index(n) for n in cones]
    return [body_mask(c, R[i], o[i], body.a[i], body.b[i], body.k[i], body.h[i]) for c in cameras]


#: the tracker's pixel tolerances (near / lost thresholds) were set on studio takes where
#: a 1.75 m actor at the rig's centre is this many pixels tall (core.tracker.TrackerConfig
#: pixel_scale; :func:`pixel_scale`)
TUNED_ACTOR_PX = (230.0, 410.0)
#: default working resolution (:func:`working_rig`): 0 = track at full resolution.  With
#: the tolerances scaled, full resolution is the more accurate and resizing the faster
#: (docs/benchmarks.md, 2026-12-12, "Other resolutions")
WORK_ACTOR_PX = 0
ACTOR_HEIGHT_M = 1.75


def rig_centre(cameras: Sequence[Camera], fallback_depth: float = 4.0) -> np.ndarray:
    """World point (3,) nearest to every camera's optical axis (least squares); for one
    camera or near-parallel axes, ``fallback_depth`` metres in front of the first."""
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for cam in cameras:
        d = cam.R[2]                          # optical axis in world
        M = np.eye(3) - np.outer(d, d)
        A += M
        b += M @ cam.center
    if len(cameras) < 2 or np.linalg.cond(A) > 1e6:
        return cameras[0].center + fallback_depth * cameras[0].R[2]
    return np.linalg.solve(A, b)


def actor_heights_px(cameras: Sequence[Camera], height_m: float = ACTOR_HEIGHT_M) -> list[float | None]:
    """Projected height (px) per camera of a vertical ``height_m`` segment centred on the
    rig's centre (:func:`rig_centre`; world Z up); None for a camera it is not in front of."""
    c = rig_centre(cameras)
    seg = np.array([c - [0, 0, height_m / 2], c + [0, 0, height_m / 2]])
    out = []
    for cam in cameras:
        if not cam.in_front(seg).all():
            out.append(None)
            continue
        uv = cam.project(seg)
        out.append(float(np.linalg.norm(uv[1] - uv[0])))
    return out


def pixel_scale(cameras: Sequence[Camera], tuned: Sequence[float] = TUNED_ACTOR_PX) -> float:
    """Factor for the tracker's pixel tolerances (``TrackerConfig.pixel_scale``): the
    actor's median projected height over the cameras (:func:`actor_heights_px`) over the
    top of ``tuned`` when he is taller, else 1.  Unscaled, the thresholds flag a large
    actor's frames lost, and the recovery then runs on every frame (measured at 1600x1200:
    docs/benchmarks.md, 2026-12-12, "Other resolutions").  Smaller actors keep the
    tolerances (never measured below the tuned range: edge noise does not shrink with
    the image)."""
    h = [v for v in actor_heights_px(cameras) if v is not None]
    if not h:
        return 1.0
    m = float(np.median(h))
    return max(1.0, m / tuned[1])


def with_pixel_scale(config: TrackerConfig | None, cameras: Sequence[Camera]) -> TrackerConfig:
    """``config`` (TrackerConfig or None) with ``pixel_scale`` from :func:`pixel_scale`
    unless it was set."""
    cfg = config or TrackerConfig()
    if cfg.pixel_scale is None:
        cfg = dataclasses.replace(cfg, pixel_scale=pixel_scale(cameras))
    return cfg


def take_config(config: TrackerConfig | None, cameras: Sequence[Camera],
                sources: Iterable[AnySource] | None) -> TrackerConfig:
    """The tracker configuration of a take, the same from the command line and Blender:
    ``config`` (TrackerConfig or None) with the pixel tolerances of :func:`with_pixel_scale`
    for ``cameras`` (at the working resolution) and ``fps`` from the first footage that
    states one (``sources``: FrameSources), else as configured."""
    cfg = with_pixel_scale(config, cameras)
    fps = next((float(f) for f in (getattr(s, "fps", None) for s in sources or ()) if f), None)
    return dataclasses.replace(cfg, fps=fps) if fps else cfg


def working_cameras(cameras: Sequence[Camera],
                    actor_px: float | None = WORK_ACTOR_PX) -> tuple[list[Camera], list[float]]:
    """(cameras at the working resolution, scale per camera).

    A camera in which a 1.75 m actor at the rig's centre would be taller than
    ``actor_px`` pixels (:func:`actor_heights_px`) is scaled down so that he is that tall
    (``Camera.scaled``: intrinsics follow ``cv2.resize``'s pixel centres); the others
    (and cameras without an image size) are kept.  Never scales up.  ``actor_px`` 0 or
    None: full resolution.  Idempotent: a camera already at the working size (the actor
    within a pixel of the image's rounding of ``actor_px``) is kept."""
    heights = actor_heights_px(cameras) if actor_px else [None] * len(cameras)
    cams, scales = [], []
    for cam, h in zip(cameras, heights):
        small = (not actor_px or cam.size is None or h is None
                 or h <= actor_px * (1.0 + 1.0 / min(cam.size)))
        f = 1.0 if small else actor_px / h
        cams.append(cam.scaled(f) if f < 1.0 else cam)
        scales.append(f)
    return cams, scales


def working_rig(cameras: Sequence[Camera], sources: Sequence[AnySource],
                plates: Sequence[AnySource | None] | None = None, actor_px: float | None = WORK_ACTOR_PX,
                ) -> tuple[list[Camera], list[AnySource], Sequence[AnySource | None] | None, list[float]]:
    """Cameras, footage and plates at the working resolution.

    The cameras are :func:`working_cameras`'; the frames (and plates) of a scaled camera
    are resized on reading (:class:`core.video.ScaledSource`).  The poses and joints
    tracked are in world units either way; pixel figures (residuals) are working pixels.
    Returns (cameras, sources, plates, scales (list of float per camera)).
    """
    cams, scales = working_cameras(cameras, actor_px)
    srcs, pls = scaled_sources(cams, scales, sources, plates)
    return cams, srcs, pls, scales


def scaled_sources(work_cams: Sequence[Camera], scales: Sequence[float], sources: Sequence[AnySource],
                   plates: Sequence[AnySource | None] | None = None,
                   ) -> tuple[list[AnySource], Sequence[AnySource | None] | None]:
    """``(sources, plates)`` of :func:`working_rig`: those of cameras with a scale below 1
    wrapped to resize their frames to the working camera's size."""
    from .video import ScaledSource
    srcs, pls = [], []
    for ci, (cam, f) in enumerate(zip(work_cams, scales)):
        pl = plates[ci] if plates else None
        srcs.append(ScaledSource(sources[ci], cam.size) if f < 1.0 else sources[ci])
        pls.append(ScaledSource(pl, cam.size) if (f < 1.0 and pl is not None) else pl)
    return srcs, (pls if plates else plates)


#: ``refine_rig="auto"``: the rig is refined when a camera's silhouettes sit further than
#: this fraction of the actor's height in its images from the other cameras' hull
RIG_SHIFT_FRACTION = 0.01


def check_rig(cameras: Sequence[Camera], sources: Sequence[AnySource], frames: Iterable[int],
              joints: Mapping[str, ArrayLike], bgs: Sequence[BackgroundModel | None], segmenter: bool = False,
              mode: str = "auto", n_frames: int = 8, read_images: Callable[[int], Sequence[np.ndarray]] | None = None,
              ) -> tuple[Sequence[Camera], dict[str, Any] | None]:
    """The rig checked, and refined if asked, on the take's silhouettes before tracking
    (``core.rig_refine``).

    cameras / sources / bgs at the working resolution; joints: dict name -> (3,) of the
    first frame (the actor's region: their box widened by 0.6 m, from 15 cm under the
    lowest to 35 cm over the highest); silhouettes on ``n_frames`` frames spread over the
    take, from the person segmenter (``segmenter`` True) or the background models.
    ``mode``: ``"off"`` (nothing done: returns (cameras, None)), ``"check"`` (the agreement
    measured, the cameras kept), ``"on"`` (refined), ``"auto"`` (refined when a camera's
    shift exceeds :data:`RIG_SHIFT_FRACTION` of the actor's height in its images and
    gains agreement: ``core.rig_refine.evident_shift``).
    Returns (cameras, report) with report = {"mode", "refined", "agreement" (per camera,
    the first check's), "off" (a camera's evident shift exceeds the threshold),
    "threshold_px", "frames"} plus :func:`core.rig_refine.refine_rig`'s "cameras",
    "search" and "agreement_before" / "agreement_after" when refined, and "rotations": per camera the (3, 3) rotation
    applied (new R = rotation @ old R).  ``read_images``: callable(frame) -> one image per
    camera, for frames that are not the sources' own indices (Blender's scene frames
    through the cameras' offsets); default ``[s.read(frame) for s in sources]``."""
    from .rig_refine import candidate_voxels, evident_shift, refine_rig, rig_agreement
    if mode not in ("off", "check", "on", "auto"):
        raise MocapInputError(f"refine_rig {mode!r}: expected off, check, on or auto")
    if mode == "off" or len(cameras) < 3 or not joints:
        return cameras, None
    frames = list(frames)
    pick = sorted({frames[int(i)] for i in np.linspace(0, len(frames) - 1, min(n_frames, len(frames))).round()})
    read = read_images or (lambda f: [s.read(f) for s in sources])
    sils = []
    if segmenter:
        from .detector import PersonDetector
        with _closing([PersonDetector(video=False) for _ in cameras]) as dets:
            for f in pick:
                sils.append([d.detect(img).mask > 0.5 for d, img in zip(dets, read(f))])
    else:
        for f in pick:
            sils.append([o.sil for o in observe(read(f), cameras, bgs)])
    P = np.array(list(joints.values()), float)
    lo, hi = P.min(0) - 0.6, P.max(0) + 0.6
    lo[2], hi[2] = P[:, 2].min() - 0.15, P[:, 2].max() + 0.35
    heights = [h for h in actor_heights_px(cameras) if h is not None]
    thr = RIG_SHIFT_FRACTION * (float(np.median(heights)) if heights else 300.0)
    voxels = candidate_voxels(cameras, sils, (lo, hi))
    agreement = rig_agreement(cameras, sils, (lo, hi), voxels=voxels)
    worst = max(float(np.hypot(*evident_shift(a))) for a in agreement)
    rep = {"mode": mode, "frames": [int(f) for f in pick], "threshold_px": round(thr, 2),
           "agreement": [{"camera": c.name, "shift_px": a["shift_px"], "iou": round(a["iou"], 3),
                          "iou_shifted": round(a["iou_shifted"], 3)} for c, a in zip(cameras, agreement)],
           "off": worst > thr, "refined": False}
    if mode == "on" or (mode == "auto" and rep["off"]):
        new, r = refine_rig(cameras, sils, (lo, hi), voxels=voxels)
        rep.update(r)
        rep["refined"] = True
        rep["rotations"] = [(n.R @ c.R.T).tolist() for c, n in zip(cameras, new)]
        return new, rep
    return cameras, rep


def rotate_rig(cameras: Iterable[Camera], rotations: Iterable[ArrayLike]) -> list[Camera]:
    """``cameras`` (any resolution) turned by ``check_rig``'s rotations about their centres."""
    out = []
    for c, Rd in zip(cameras, rotations):
        R = np.asarray(Rd, float) @ c.R
        out.append(dataclasses.replace(c, R=R, t=-R @ c.center))
    return out


#: refuse a given skeleton whose lengths differ from the init joints' by more than this
#: (median over the segments the joints measure)
MAX_MODEL_LENGTH_MISMATCH = 0.10


def track_frames(cameras: Sequence[Camera], sources: Sequence[AnySource], frames: Sequence[int],
                 init_joints: Mapping[str, ArrayLike] | None = None, plates: Sequence[AnySource | None] | None = None,
                 model: int = 17, config: TrackerConfig | None = None, skel: sk.Skeleton | None = None,
                 body: bd.Body | None = None, pose0: sk.Pose | None = None,
                 bgs: Sequence[BackgroundModel | None] | None = None, work_actor_px: float | None = WORK_ACTOR_PX,
                 model_prior: bool = True, segmenter: str | bool | None = "auto", refine_rig: str = "off",
                 floor_shadows: bool = True) -> Iterator[tuple[TakeResult, int, FrameResult, np.ndarray]]:
    """Generator over the take: yields ``(state, frame_index, FrameResult, joints (15,3))``.

    Start either from ``init_joints`` (dict name -> (3,) metres: the skeleton is sized and
    the first pose fitted to them, and they stay in the first frame's fit) or from a given
    ``skel``, ``body`` and ``pose0`` (e.g. an armature the artist sized and posed).  Given
    both a skeleton and joints (a body model of this actor and the joints of this take),
    the pose is fitted to the joints with the skeleton's lengths; a skeleton whose lengths
    are off the joints' by more than ``MAX_MODEL_LENGTH_MISMATCH`` is refused.
    ``state`` is the :class:`TakeResult` being filled (the same object every time), so a
    consumer that stops early keeps what was tracked.  ``bgs``: background models already
    learnt (one per camera, at the working resolution), else they are learnt from the
    plates (or the take).  ``work_actor_px``: footage that shows the actor taller than
    this is tracked on frames resized to it (:func:`working_rig`; 0: full resolution).
    The tracker's pixel tolerances follow the actor's size in the images
    (:func:`with_pixel_scale`).  ``model_prior``, ``segmenter``, ``floor_shadows``: see
    :func:`track_loop`.
    ``refine_rig``: :func:`check_rig`'s mode, run before the first frame on the
    ``init_joints`` (or the joints of ``pose0``); its report is ``state.rig``.
    """
    cameras, sources, plates, _ = working_rig(cameras, sources, plates, work_actor_px)
    skel, body, pose0, rms = take_start(skel, body, pose0, init_joints, model)
    start = prepare_take(cameras, sources, frames, skel, pose0, plates=plates, init_joints=init_joints,
                         config=config, bgs=bgs, segmenter=segmenter, refine_rig=refine_rig)
    state = TakeResult(skel=skel, body=body, init_rms_m=rms, config=start.config, rig=start.rig)
    tracker = Tracker(skel, body, start.config)
    yield from track_loop(tracker, state, frames, lambda fi: [s.read(fi) for s in sources], start.cameras,
                          start.bgs, pose0, plates=plates, init_joints=init_joints, model_prior=model_prior,
                          segmenter=segmenter, floor_shadows=floor_shadows)


def take_start(skel: sk.Skeleton | None = None, body: bd.Body | None = None, pose0: sk.Pose | None = None,
               init_joints: Mapping[str, ArrayLike] | None = None, model: int = 17, check_lengths: bool = True,
               ) -> tuple[sk.Skeleton, bd.Body, sk.Pose, float | None]:
    """The skeleton, cones and first pose a take starts from, the same for the command line
    (:func:`track_frames`) and Blender's track job: ``(skel, body, pose0, rms)``.

    From ``init_joints`` alone the skeleton is sized to them
    (``joint_fit.fit_skeleton_to_joints``) and the pose fitted to them; given a skeleton
    and joints (and no ``pose0``), the pose is fitted to the joints with the skeleton's
    lengths, and with ``check_lengths`` a skeleton whose lengths are off the joints' by
    more than :data:`MAX_MODEL_LENGTH_MISMATCH` is refused (it is not this actor's model);
    without ``body`` the generic cones of ``model`` (17 / 24) are made.  ``rms``: the joint
    fit's residual (m), None when ``pose0`` was given."""
    rms = None
    if check_lengths and skel is not None and init_joints is not None:
        off = length_mismatch(skel, init_joints)
        if off > MAX_MODEL_LENGTH_MISMATCH:
            raise MocapInputError(f"the body model's segment lengths differ from those the init joints measure "
                                  f"by {100 * off:.0f}% (median): is it this actor's model?")
    if skel is None:
        if init_joints is None:
            raise ValueError("track_frames needs init_joints or skel + body + pose0")
        skel = fit_skeleton_to_joints(init_joints)
        pose0, rms = fit_pose_to_joints(skel, init_joints)
    if body is None:
        body = bd.make_body(skel, model)
    if pose0 is None:
        if init_joints is None:
            raise ValueError("take_start needs a first pose or init joints")
        pose0, rms = fit_pose_to_joints(skel, init_joints)
    return skel, body, pose0, rms


@dataclass
class TakeStart:
    """What :func:`prepare_take` found before the first frame."""
    cameras: list[Camera]         #: the cameras to track with (refined when the rig was refined)
    bgs: list[BackgroundModel | None]  #: one background model per camera (None: the segmenter's masks instead)
    config: TrackerConfig         #: the TrackerConfig of the take (:func:`take_config`)
    rig: dict[str, Any] | None = None  #: :func:`check_rig`'s report (the rig checked / refined), or None


def prepare_take(cameras: Sequence[Camera], sources: Sequence[AnySource], frames: Sequence[int], skel: sk.Skeleton,
                 pose0: sk.Pose, plates: Sequence[AnySource | None] | None = None,
                 init_joints: Mapping[str, ArrayLike] | None = None, config: TrackerConfig | None = None,
                 bgs: Sequence[BackgroundModel | None] | None = None, segmenter: str | bool | None = "auto",
                 refine_rig: str = "off",
                 read_images: Callable[[int], Sequence[np.ndarray]] | None = None) -> TakeStart:
    """Everything a take does between its inputs and its first frame, the same for the
    command line (:func:`track_frames`) and Blender's track job
    (``blender.take_inputs.track_take``): returns a :class:`TakeStart`.

    ``cameras``, ``sources``, ``plates`` at the working resolution (:func:`working_rig`),
    ``sources`` numbered as the take (a camera's frame offset already applied: their
    ``frame_count`` frames are those every camera has); ``frames``: the frames to track, read
    with ``read_images(frame)`` (one image per camera; default each source's
    ``read(frame)``).  In order:

    * the tracker's configuration (:func:`take_config`: pixel tolerances for these cameras,
      the footage's frame rate);
    * the backgrounds: ``bgs`` when given, else none where the person segmenter replaces a
      background learnt from the take (:func:`segmenter_on`), else
      :func:`background_models` (the plates, or the take);
    * ``refine_rig`` (``"off"``, ``"check"``, ``"on"``, ``"auto"``): :func:`check_rig` on the
      ``init_joints`` (or the joints of ``skel`` at ``pose0``), on the person segmenter's
      masks when it can run, else on the plates' silhouettes; a background learnt from the
      take may hold the actor, and its silhouettes would "find" the rig off: the check is
      then skipped (the report says why).
    """
    cfg = take_config(config, cameras, sources)
    if bgs is None and learnt_from_take(plates) and segmenter_on(segmenter, plates):
        bgs = [None] * len(cameras)         # the segmenter's masks replace a background learnt from the take
    if bgs is None:
        bgs = background_models(plates, sources, frames)
    rig = None
    if refine_rig != "off":
        region = init_joints if init_joints else dict(zip(TRC_JOINTS, sk.joint_positions(
            skel, sk.forward_kinematics(skel, pose0), TRC_JOINTS)))
        from .detector import available
        # the segmenter's masks when it can run (no shadows, nothing of the room), else the
        # plates' silhouettes
        use_seg = segmenter != "off" and available()
        if use_seg or not learnt_from_take(plates):
            cameras, rig = check_rig(cameras, sources, frames, region, bgs, segmenter=use_seg, mode=refine_rig,
                                     read_images=read_images)
        else:
            rig = {"mode": refine_rig, "refined": False,
                   "skipped": "no plate and no person segmenter: a background learnt from the take "
                              "is no measure of the rig"}
    return TakeStart(list(cameras), bgs, cfg, rig)


def segmenter_on(segmenter: str | bool | None, plates: Sequence[AnySource | None] | None) -> bool:
    """Whether the learned person segmenter (``core.detector``) finds the silhouettes:
    ``"on"`` (an error if it cannot run here), ``"off"``, or ``"auto"``: on when it can run
    and no empty plate was given (with plates, the plates decide: the segmenter is not
    used for the silhouettes).  True / False are taken as "on" / "off"."""
    from . import detector
    mode = {True: "on", False: "off", None: "auto"}.get(segmenter, segmenter)
    if mode not in ("auto", "on", "off"):
        raise MocapInputError(f"segmenter {segmenter!r}: expected auto, on or off")
    if mode == "off":
        return False
    if mode == "on":
        if not detector.available():
            raise MocapInputError(detector.unavailable_reason())
        return True
    return detector.available() and learnt_from_take(plates)


def track_loop(tracker: Tracker, state: TakeResult, frames: Iterable[int],
               read_images: Callable[[int], Sequence[np.ndarray]], cameras: Sequence[Camera],
               bgs: Sequence[BackgroundModel | None], pose0: sk.Pose, plates: Sequence[AnySource | None] | None = None,
               init_joints: Mapping[str, ArrayLike] | None = None, cancel: threading.Event | None = None,
               model_prior: bool = True, segmenter: str | bool | None = "auto", floor_shadows: bool = True,
               ) -> Iterator[tuple[TakeResult, int, FrameResult, np.ndarray]]:
    """The per-frame loop of :func:`track_frames` and of Blender's track job: for each of
    ``frames``, ``read_images(frame)`` (one image per camera), silhouettes and edges
    (:func:`observe`), the first frame initialised from ``pose0`` (the cones sized, a lost
    start warned of: :func:`start_warning`), the others tracked; each frame recorded in
    ``state`` (a :class:`TakeResult`).  ``cancel`` (a threading.Event) is checked before
    each frame.  ``model_prior``: the silhouettes are found around the body model's
    projection (``features.prior_silhouette``; at ``pose0`` on the first frame, at the
    tracker's prediction after): with a plate, the plate decides where it sees the actor
    or the background clearly and the prior where it cannot (a dark actor taken for a
    shadow, sensor noise); without one (a background learnt from the take holds an actor
    who stays on his spot), the prior and the image's colours.  False: the background
    model alone (``features.silhouette``).  ``segmenter`` (:func:`segmenter_on`): without a
    plate, a learned person segmenter's mask (one ``core.detector.PersonDetector`` per
    camera, following the actor from frame to frame) is the foreground probability
    instead of the background learnt from the take; ``state.segmenter`` says whether it ran.
    ``floor_shadows`` (with ``model_prior``): the pixels the plates explain only as a shadow
    are checked against the other cameras (``core.floor_shadows``: a dark actor in shade
    is given back, a cast shadow on the floor kept out of the silhouette), where
    :func:`shadow_floor` finds the calibration's floor; ``state.floor_test`` says whether it ran.
    Yields ``(state, frame, FrameResult, joints (15, 3))``."""
    skel = tracker.skel
    detectors = None
    state.segmenter = segmenter_on(segmenter, plates)
    if state.segmenter:
        from .detector import PersonDetector
        detectors = [PersonDetector(video=True) for _ in cameras]
    frames = list(frames)
    floor_z = None
    if model_prior and floor_shadows:
        J0 = sk.joint_positions(skel, sk.forward_kinematics(skel, pose0), TRC_JOINTS)
        floor_z, why = shadow_floor(cameras, J0, bgs)
        state.floor_test = {"on": floor_z is not None, "why_off": why}
    feet_cones = [c for c in tracker.body.names if "foot" in c or "toe" in c]

    def read(fi):
        """A frame's images and cues (:func:`frame_cues`)."""
        images = read_images(fi)
        return images, frame_cues(images, bgs, prior=model_prior, detectors=detectors)

    # the next frame's images and cues are read on another thread while this one is fitted
    # one BLAS thread: the fit's matrices are small, and the read-ahead needs the other core
    with ThreadPoolExecutor(max_workers=min(2, len(cameras))) as pool, \
            ThreadPoolExecutor(max_workers=1) as ahead, _closing(detectors), one_blas_thread():
        nxt = None
        for n, fi in enumerate(frames):
            if cancel is not None and cancel.is_set():
                return
            t0 = time.perf_counter()
            images, cues = read(fi) if nxt is None else nxt.result()
            nxt = None
            pred = pose0 if n == 0 else tracker.predict()
            priors = model_priors(skel, tracker.body, pred, cameras) if model_prior else None
            if floor_z is not None:         # no shadow marked around the predicted feet
                feet = model_priors(skel, tracker.body, pred, cameras, cones=feet_cones)
                cues, _ = floor_shadow_test(cues, cameras, floor_z, feet=feet)
            obs = observe(images, cameras, bgs, pool, priors=priors, detectors=detectors, cues=cues)
            if n + 1 < len(frames):
                nxt = ahead.submit(read, frames[n + 1])
            if n == 0:
                res = tracker.initialise(obs, pose0, joints=init_joints, images=images)
                state.body = tracker.body          # sized to the silhouettes (if configured)
                w = start_warning(fi, res, plates, segmenter=state.segmenter)
                if w:
                    state.warnings.append(w)
            else:
                res = tracker.track(obs, images)
            res.seconds = time.perf_counter() - t0
            J = sk.joint_positions(skel, sk.forward_kinematics(skel, res.pose), TRC_JOINTS)
            state.record(fi, res, J)
            yield state, int(fi), res, J


class _closing:
    """Close every detector of a list (or None) on leaving the block."""

    def __init__(self, items):
        self.items = items or []

    def __enter__(self):
        return self.items

    def __exit__(self, *exc):
        for d in self.items:
            d.close()


# ----------------------------------------------------------------------------- outputs

BVH_SEGMENTS = tuple(i for i, s in enumerate(sk.SEGMENTS) if s[3] is not None)


def bvh_arrays(skel: sk.Skeleton, poses: Sequence[sk.Pose]) -> tuple[BvhSkeleton, np.ndarray, np.ndarray]:
    """H-Anim BVH of tracked poses: (BvhSkeleton, root_positions (F,3), local_rotations (F,J,3,3)).

    Twist frames of the gimbal split are merged into their joint (a BVH joint has a full
    3-axis rotation); the joint's orientation is that of the twist frame.  Root named
    ``HumanoidRoot`` at the sacroiliac.
    """
    segs = BVH_SEGMENTS
    names = ["HumanoidRoot" if i == 0 else sk.SEGMENTS[i][3] for i in segs]
    # frame that carries the orientation: the twist child if any
    carrier = {i: i for i in segs}
    for i, s in enumerate(sk.SEGMENTS):
        if s[3] is None:
            carrier[sk.PARENTS[i]] = i
    pos_in = {i: k for k, i in enumerate(segs)}

    def bvh_parent(i):
        p = sk.PARENTS[i]
        while p >= 0 and p not in pos_in:
            p = sk.PARENTS[p]
        return pos_in[p] if p >= 0 else -1
    parents = [bvh_parent(i) for i in segs]
    F = len(poses)
    X = np.zeros((F, len(segs), 3))
    W = np.zeros((F, len(segs), 3, 3))
    for f, p in enumerate(poses):
        kin = sk.forward_kinematics(skel, p)
        X[f] = kin.o[list(segs)]
        W[f] = kin.R[[carrier[i] for i in segs]]
    X0 = skel.rest_origins[list(segs)]
    W0 = skel.rest_W[[carrier[i] for i in segs]]
    ends = {}
    for si, e in skel.end_offsets.items():
        ends[pos_in[si]] = skel.rest_origins[si] + skel.rest_W[si] @ e
    return hanim_from_world(names, parents, X, W, X0, W0, end_sites=ends)


#: the sized model of a tracked take, for the next takes of the same actor (``--body-model``)
BODY_MODEL_FILE = "body_model.json"


def _rounded(v, digits=3):
    """A float for JSON: rounded, None for NaN (JSON has no NaN)."""
    return round(float(v), digits) if np.isfinite(v) else None


def json_safe(obj: Any) -> Any:
    """``obj`` (dicts, lists, tuples, numbers, strings, None) with every float that is not
    finite made None: strict JSON has no NaN or Infinity (Python's ``json`` would write
    them, and browsers' and most languages' parsers refuse the file)."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    return obj


def confidence_report(state: TakeResult, digits: int = 3) -> dict[str, Any]:
    """report.json's confidence entries of a take: ``joint_confidence`` (per frame, joint
    name -> value), ``joint_confidence_mean`` (per joint over the take), ``cone_confidence``
    (per frame, cone name -> value; None for a frame without one).  Values rounded."""
    names = state.body.names if state.body is not None else ()
    C = np.array(state.joint_confidence, float).reshape(-1, len(TRC_JOINTS))
    with np.errstate(invalid="ignore"):
        mean = np.nanmean(C, axis=0) if len(C) and np.isfinite(C).any() else np.full(len(TRC_JOINTS), np.nan)
    return {
        "joint_confidence": [{n: _rounded(v, digits) for n, v in zip(TRC_JOINTS, row)} for row in C],
        "joint_confidence_mean": {n: _rounded(v, digits) for n, v in zip(TRC_JOINTS, mean)},
        "cone_confidence": [None if c is None or len(c) != len(names) else
                            {n: _rounded(v, digits) for n, v in zip(names, c)} for c in state.cone_confidence],
    }


def write_take_outputs(state: TakeResult, out_dir: str | os.PathLike, fps: float, cameras: Sequence[Camera],
                       resolution: Iterable[int], extra_report: Mapping[str, Any] | None = None,
                       frame_offset: int = 0) -> dict[str, Any]:
    """Write take.trc, take.bvh, report.json, the joint confidence beside the TRC
    (``take_confidence.csv``, :func:`core.confidence.write_confidence_csv`) and the actor's
    body model (``BODY_MODEL_FILE``, :func:`core.sizing.save_body_model`) into ``out_dir``
    (each atomically)."""
    os.makedirs(out_dir, exist_ok=True)
    J = np.array(state.joints)
    write_trc(os.path.join(out_dir, "take.trc"), TRC_JOINTS, J, fps=fps, first_frame=1)
    write_confidence_csv(os.path.join(out_dir, CONFIDENCE_CSV), TRC_JOINTS,
                         np.array(state.joint_confidence, float).reshape(-1, len(TRC_JOINTS)), fps=fps,
                         first_frame=1)
    skel_b, root, local = bvh_arrays(state.skel, state.poses)
    write_bvh(os.path.join(out_dir, "take.bvh"), skel_b, root, local, fps=fps, scale=100.0)
    secs = np.array(state.seconds)
    report = {
        "frames": len(state.frames),
        "frame_indices": [int(f) for f in state.frames],
        "fps": fps,
        "cameras": [c.name for c in cameras],
        "n_cameras": len(cameras),
        "resolution": list(resolution),
        "seconds_total": float(secs.sum()),
        "seconds_per_frame": float(np.median(secs)) if len(secs) else None,
        "residual_px": [float(r) for r in state.residual_px],
        "near_fraction": [float(r) for r in state.near_fraction],
        "lost": [int(f) for f in state.lost],
        "coverage": [float(c) for c in state.coverage],
        "unexplained_outline_m": [_rounded(c) for c in state.unexplained_m],
        "max_penetration_m": float(max(state.penetration_m)) if state.penetration_m else 0.0,
        "extensions": state.extensions_report(),
        "init_joint_rms_m": state.init_rms_m,
        "segment_lengths_m": {k: float(v) for k, v in state.skel.lengths.items()},
        "body": state.body.to_dict(),
        "dof_names": list(sk.DOF_NAMES[:6]) + list(sk.DOF_NAMES[6:]),
        "pose_vectors": [[float(v) for v in p.as_vector()] for p in state.poses],
        "cpu_count": os.cpu_count(),
        "warnings": list(state.warnings),
        **confidence_report(state),
    }
    if state.rig is not None:
        report["rig_check"] = {k: v for k, v in state.rig.items() if k != "rotations"}
    if extra_report:
        report.update(extra_report)
    save_body_model(os.path.join(out_dir, BODY_MODEL_FILE), state.skel, state.body,
                    extra={"frames": report["frame_indices"][:1] + report["frame_indices"][-1:],
                           "cameras": report["cameras"]})
    atomic_write_text(os.path.join(out_dir, "report.json"), json.dumps(json_safe(report), indent=1, allow_nan=False))
    return report
