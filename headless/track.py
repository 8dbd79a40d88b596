"""Track a take headless and write take.blend, take.bvh, take.trc (with the per-joint
confidence beside it, take_confidence.csv), report.json and a visual report, report.html
(the model's contours over every camera on the first, middle and last frames).

``cli.py track --calib FILE --video PATH [--video PATH ...] [--plate PATH ...]
[--fps F] [--frames A:B] [--init-joints FILE | --init auto] [--body-model FILE] [--model 17|24] --out DIR``

DIR also receives ``body_model.json``, the actor's sized model: give it as
``--body-model`` to the next takes of the same actor, and they start with his lengths and
cones instead of sizing a generic model again (with ``--init auto`` the model is only
found, oriented and posed; with ``--init-joints`` the pose is fitted to the joints with
the model's lengths).

Videos (and plates) are in the order of the cameras in the calibration file, one per
camera, or given as ``NAME=PATH`` with the camera's name: then the cameras given no video
are left out of the take, said as a warning (a Qualisys rig's marker-only cameras).
Footage lengths may differ by a few frames (the
take is the frames every camera has, said as a warning); cameras that started recording at
different times are aligned with ``--offset NAME=K`` (camera NAME's frame K is the take's
frame 0).  Footage whose image size is not the calibration's
is fitted when it is the same picture at another resolution (the intrinsics scaled) or a
few pixels cropped or padded at its right / bottom edge (codecs pad 1080 to 1088); what
was done is printed as a warning and kept in ``report.json``, anything else is refused.
A plate at another resolution than its footage (same picture) is resized on reading.  Frames are 0-based video frame indices,
``A:B`` half-open.  Everything is checked before anything is written; the outputs are
written into a temporary folder and moved into DIR at the end, so a failure leaves no
half-written output (and an existing DIR's other files untouched).
"""
import dataclasses
import os
import shutil
import sys
import time

import numpy as np

from ..core.calib_io import load_calibration
from ..core.confidence import CSV_FILE as CONFIDENCE_CSV
from ..core.errors import FootageError, MocapInputError
from ..core.fileio import commit_folder, make_temp_dir
from ..core.pipeline import (WORK_ACTOR_PX, actor_heights_px, load_init_joints, pixel_scale, save_init_joints,
                             track_frames, working_cameras, write_take_outputs)
from ..core.sizing import load_body_model
from ..core.tracker import config_from_switches
from ..core.video import (align_footage, fit_cameras_to_footage, open_footage, open_plate, parse_frame_range,
                          take_fps)

HELP = "track a take (calibration + videos) and write .blend, BVH, TRC and a report"
NEEDS_ADDON = True


def add_arguments(p):
    p.add_argument("--calib", required=True, action="append", metavar="FILE",
                   help="calibration (Pose2Sim/anipose TOML, EasyMocap yml pair: give both, Qualisys .qca.txt)")
    p.add_argument("--video", action="append", required=True, metavar="[NAME=]PATH",
                   help="footage per camera, in calibration order or NAME=PATH (cameras given none "
                        "are then left out)")
    p.add_argument("--plate", action="append", default=None, metavar="[NAME=]PATH",
                   help="empty-room plate per camera (optional; else the background is learnt from the take)")
    p.add_argument("--offset", action="append", default=None, metavar="NAME=K",
                   help="camera NAME started recording K frames before the take: its frame K is the "
                        "take's frame 0 (repeat per camera; others 0).  Footage lengths may then differ")
    p.add_argument("--fps", type=float, default=None, metavar="F",
                   help="the take's frame rate: image sequences have none (else 30 is assumed, with a "
                        "warning), and a video's own is overridden (high-speed footage written at 30)")
    p.add_argument("--frames", default=None, metavar="A:B",
                   help="0-based half-open range of take frames (those every camera has)")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--init-joints", metavar="FILE", help='JSON {"frame": 0, "units": "m", "joints": {...}}')
    g.add_argument("--init", choices=("auto", "detect"),
                   help="auto: automatic initialisation from the silhouettes (an A-pose or any standing "
                        "pose the visual hull shows), else (when the silhouettes give no start and the "
                        "detector can run) from the detector's joints as detect does; detect: the first "
                        "frame's joints from the learned person detector in every camera, triangulated "
                        "(any pose; needs the mediapipe package), written to start_joints.json")
    p.add_argument("--model", type=int, choices=(17, 24), default=17, help="body model (primitives)")
    p.add_argument("--body-model", metavar="FILE", default=None,
                   help="this actor's sized model (body_model.json of an earlier take): its segment "
                        "lengths and cones are used as they are (--model and silhouette sizing do not apply)")
    p.add_argument("--units", choices=("auto", "m", "mm"), default="auto")
    p.add_argument("--no-blend", action="store_true", help="skip writing take.blend")
    p.add_argument("--no-report", action="store_true",
                   help="skip the visual report (report.html: the model over every camera on the first, "
                        "middle and last frames, residual and confidence plots)")
    p.add_argument("--oriented-edges", action="store_true",
                   help="refine every frame on model-based oriented edges (more accurate, slower)")
    p.add_argument("--no-collisions", action="store_true", help="no repulsion between cones in the fit")
    p.add_argument("--no-sizing", action="store_true", help="keep the generic cone girths (no silhouette sizing)")
    p.add_argument("--particle-filters", action="store_true",
                   help="colour particle filters on hands, feet and head pull the model's limb ends")
    p.add_argument("--no-mirror-hypotheses", action="store_true",
                   help="do not try each arm swung / elbow bent the other way after each frame's fit")
    p.add_argument("--no-straighten", action="store_true",
                   help="do not try an arm or elbow folded far (past 30 degrees, no mirror within its "
                        "bounds) nearly straight after each frame's fit")
    p.add_argument("--no-reinit", action="store_true",
                   help="do not re-initialise from the visual hull after 3 lost frames in a row")
    p.add_argument("--work-actor-px", type=int, default=None, metavar="PX",
                   help="track footage in which a 1.75 m actor at the rig's centre looks taller than PX "
                        "pixels on frames resized so that he is PX tall: faster, less accurate (default "
                        f"{WORK_ACTOR_PX}: full resolution)")
    p.add_argument("--segmenter", choices=("auto", "on", "off"), default="auto",
                   help="a learned person segmenter's mask as the silhouettes' foreground probability "
                        "where no plate is given (auto: when the mediapipe package is importable and no "
                        "--plate is given; on: required; off: the background learnt from the take)")
    p.add_argument("--refine-rig", choices=("auto", "check", "on", "off"), default="auto",
                   help="check the calibration on the take's silhouettes before tracking (each camera's "
                        "silhouettes against the other cameras' visual hull) and turn cameras that disagree "
                        "about their centres (auto: when a camera is off by more than 1%% of the actor's "
                        "height in its images; check: measure and warn only; on: always; off: the "
                        "calibration as given). A refined rig is written to calib_refined.toml")
    p.add_argument("--model-prior", choices=("on", "off"), default="on",
                   help="find the silhouettes around the body model's predicted projection (a colour "
                        "segmentation in a band around it, the plate deciding where it can) instead of from "
                        "the background model alone (off: the plate alone; default on)")
    p.add_argument("--floor-test", choices=("on", "off"), default="on",
                   help="where a plate explains a pixel only as a shadow, ask the other cameras whether its "
                        "floor point is lit (a dark actor in shade) or in shadow too (a cast shadow); needs "
                        "plates and the calibration's floor at z = 0, Z up (default on; report.json says "
                        "whether it ran)")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--quiet", action="store_true")


def _footage_arg(values, cameras, what, leave_out=False, left_out=()):
    """``(paths, cameras, note)`` from ``--video`` / ``--plate`` items: all paths in the
    calibration's camera order, or all ``NAME=PATH``.  By order the counts must agree.  By
    name, with ``leave_out`` (the videos), the cameras given none are left out of
    ``cameras`` and ``note`` names them (a Qualisys rig's marker-only cameras have no video);
    else every camera needs one.  ``left_out``: names of cameras already left out (named in
    the error for footage given to one)."""
    if values is None:
        return None, cameras, None
    named = [v for v in values if "=" in v and not os.path.exists(v)]
    if named and len(named) != len(values):
        raise MocapInputError(f"--{what}: give all as NAME=PATH or none")
    names = [c.name for c in cameras]
    if named:
        d = {}
        for v in values:
            k, path = v.split("=", 1)
            if k in left_out:
                raise FootageError(f"--{what} {v}: camera {k!r} has no --video, it is left out of the take")
            if k not in names:
                raise FootageError(f"--{what} {v}: no camera named {k!r} in the calibration ({', '.join(names)})")
            d[k] = path
        missing = [n for n in names if n not in d]
        if missing and leave_out:
            kept = [c for c in cameras if c.name in d]
            note = (f"camera(s) {', '.join(missing)} left out of the take: no --{what} NAME=PATH for them "
                    f"(tracking with {', '.join(c.name for c in kept)})")
            return [d[c.name] for c in kept], kept, note
        if missing:
            raise FootageError(f"--{what}: no footage for camera(s) {', '.join(missing)}")
        return [d[n] for n in names], cameras, None
    if len(values) != len(cameras):
        stems = {os.path.splitext(os.path.basename(v.rstrip("/\\")))[0]: v for v in values}
        ex = next((f"{n}={stems[n]}" for n in names if n in stems), f"{names[0]}=PATH")
        raise FootageError(f"--{what}: {len(values)} given for {len(cameras)} cameras ({', '.join(names)}): "
                           f"{', '.join(values)}.  Paths are matched to the cameras in calibration order: "
                           f"give one per camera, or give each as NAME=PATH (--{what} {ex})"
                           + ("; the cameras given none are then left out" if leave_out else ""))
    return list(values), cameras, None


def _offsets_arg(values, cameras, left_out=()):
    """Per-camera frame offsets (camera order) from ``--offset NAME=K`` items (None: none given);
    ``left_out`` as in :func:`_footage_arg`."""
    if not values:
        return None
    names = [c.name for c in cameras]
    off = dict.fromkeys(names, 0)
    for v in values:
        k, sep, n = v.partition("=")
        if sep and k in left_out:
            raise MocapInputError(f"--offset {v}: camera {k!r} has no --video, it is left out of the take")
        if not sep or k not in off:
            raise MocapInputError(f"--offset {v}: expected NAME=K with NAME one of {', '.join(names)}")
        try:
            off[k] = int(n)
        except ValueError:
            raise MocapInputError(f"--offset {v}: K must be a whole number of frames") from None
        if off[k] < 0:
            raise MocapInputError(f"--offset {v}: K counts the frames camera {k} recorded before the take "
                                  f"(0 or more: give the later cameras 0)")
    return [off[n] for n in names]


def _config(args):
    return config_from_switches(oriented_edges=getattr(args, "oriented_edges", False),
                                collisions=not getattr(args, "no_collisions", False),
                                sizing=not getattr(args, "no_sizing", False),
                                particle_filters=getattr(args, "particle_filters", False),
                                mirror_hypotheses=not getattr(args, "no_mirror_hypotheses", False),
                                straighten=not getattr(args, "no_straighten", False),
                                reinit=not getattr(args, "no_reinit", False))


START_JOINTS = "start_joints.json"
REFINED_CALIB = "calib_refined.toml"


def _rig_outcome(rig, cameras, out_dir):
    """After ``--refine-rig``: the full-resolution cameras turned as the working ones were
    (and written to ``calib_refined.toml`` in ``out_dir``), and what to tell the user."""
    from ..core.calib_io import save_toml
    from ..core.pipeline import rotate_rig
    if "agreement" not in rig:          # skipped (report.json says why)
        return cameras, None
    ag = ", ".join(f"{a['camera']} {np.hypot(*a['shift_px']):.1f} px" for a in rig["agreement"])
    if rig.get("refined"):
        cameras = rotate_rig(cameras, rig["rotations"])
        save_toml(cameras, os.path.join(out_dir, REFINED_CALIB))
        moved = ", ".join(f"{c['camera']} {c['rotation_deg']:.2f} deg" for c in rig["cameras"])
        return cameras, (f"the calibration disagreed with the take's silhouettes (shift per camera, tracked "
                         f"pixels: {ag}; threshold {rig['threshold_px']:.1f}): the cameras were turned about "
                         f"their centres ({moved}) and tracked so; the refined rig is {REFINED_CALIB} "
                         f"(--refine-rig off keeps the calibration as given)")
    if rig["off"]:
        return cameras, (f"the calibration disagrees with the take's silhouettes (shift per camera, tracked "
                         f"pixels: {ag}): --refine-rig auto or on would turn the cameras that are off")
    return cameras, None


def _detect_start(cameras, sources, frames, report):
    """``--init detect``: the first frame's joints from the person detector in every camera
    (``core.detector.detect_start``, as Blender's Detect Start Pose), checked like an init
    joints file; what it saw goes to ``report["detector_start"]``."""
    from ..core import detector
    if not detector.available():
        raise MocapInputError(f"--init detect: {detector.unavailable_reason()}; give --init-joints or --init auto")
    f0 = frames[0]
    images = [s.read(f0) for s in sources]
    try:
        joints, report["detector_start"] = detector.detect_start(cameras, images, f0)
    except MocapInputError as e:
        raise MocapInputError(f"--init detect: {e}: give --init-joints (joints clicked in two views and "
                              f"triangulated)") from e
    return joints


def publish(tmp, out):
    """Move every entry of the finished folder ``tmp`` into ``out`` (created), each by one
    rename, replacing what a previous run of the take left there (a folder such as
    ``report/`` through ``core.fileio.commit_folder``: renamed aside, then removed), so a
    re-run into the same ``--out`` neither fails at the end (losing the take's work) nor
    mixes two runs."""
    os.makedirs(out, exist_ok=True)
    for name in os.listdir(tmp):
        src, dst = os.path.join(tmp, name), os.path.join(out, name)
        if os.path.isdir(dst) and not os.path.islink(dst):
            commit_folder(src, dst)
        else:
            os.replace(src, dst)


def run(args):
    calib = args.calib
    if len(calib) > 2:
        raise MocapInputError("--calib: one file, or two for an EasyMocap intri/extri pair")
    rig = load_calibration(calib[0], extra=calib[1] if len(calib) > 1 else None, units=args.units)
    videos, cameras, left_out_note = _footage_arg(args.video, rig, "video", leave_out=True)
    dropped = [c.name for c in rig if c.name not in {k.name for k in cameras}]
    offsets = _offsets_arg(getattr(args, "offset", None), cameras, dropped)
    fps_arg = getattr(args, "fps", None)
    sources = open_footage(videos, cameras, check_size=False, same_length=False, fps=None,
                           fps_tolerance=float("inf") if fps_arg else 1e-3)
    # sizes unknown in the calibration (EasyMocap) come from the footage; footage at another
    # resolution, or a few pixels cropped / padded, is fitted and said (fit_camera_to_footage);
    # lengths that differ a little, or by the given offsets, are aligned (align_footage)
    try:
        fps, fps_notes = take_fps([c.name for c in cameras], sources, fps_arg, how="give --fps")
        cameras, size_notes = fit_cameras_to_footage(cameras, sources)
        sources, length_note = align_footage([c.name for c in cameras], sources, offsets,
                                             how="give --offset NAME=K for each camera that started early")
    except MocapInputError:
        for s in sources:
            s.close()
        raise
    size_notes = (([left_out_note] if left_out_note else []) + fps_notes + size_notes
                  + ([length_note] if length_note else []))
    plates = None
    if args.plate:
        pl, _, _ = _footage_arg(args.plate, cameras, "plate", left_out=dropped)
        plates = []
        try:
            for cam, path in zip(cameras, pl):
                src, note = open_plate(path, cam)
                plates.append(src)
                size_notes += [note] if note else []
        except MocapInputError:
            for s in sources + plates:
                s.close()
            raise
    for note in size_notes:
        print(f"warning: {note}", file=sys.stderr, flush=True)
    frames = parse_frame_range(args.frames, sources[0].frame_count)
    work = WORK_ACTOR_PX if getattr(args, "work_actor_px", None) is None else int(args.work_actor_px)
    if work < 0:
        raise MocapInputError(f"--work-actor-px {work}: give a positive number of pixels, or 0 for full resolution")
    work_cams = working_cameras(cameras, work)[0]
    init_report = {"working_resolution": [list(c.size) for c in work_cams],
                   "frame_offsets": dict(zip([c.name for c in cameras], offsets or [0] * len(cameras))),
                   "actor_height_px": actor_heights_px(cameras), "pixel_scale": pixel_scale(work_cams)}
    actor = None
    config = _config(args)
    if getattr(args, "body_model", None):
        actor = load_body_model(args.body_model)
        config = dataclasses.replace(config, size_from_silhouettes=False)
        init_report["body_model_file"] = os.path.abspath(args.body_model)
    prior = getattr(args, "model_prior", "on") == "on"
    init_report["model_prior"] = prior
    segmenter = getattr(args, "segmenter", "auto")
    floor = getattr(args, "floor_test", "on") == "on"
    start_joints = None
    if args.init == "detect":
        start_joints = _detect_start(cameras, sources, frames, init_report)
    if args.init == "auto":
        from ..core.autoinit import auto_track_frames
        tracked = auto_track_frames(cameras, sources, frames, plates=plates, model=args.model,
                                    config=config, report=init_report, work_actor_px=work, actor_model=actor,
                                    model_prior=prior, segmenter=segmenter, floor_shadows=floor,
                                    refine_rig=getattr(args, "refine_rig", "off"))
    else:
        joints = start_joints if start_joints is not None else load_init_joints(args.init_joints, cameras)[1]
        skel, body = actor if actor is not None else (None, None)
        tracked = track_frames(cameras, sources, frames, joints, plates=plates, model=args.model,
                               config=config, work_actor_px=work, skel=skel, body=body, model_prior=prior,
                               segmenter=segmenter, refine_rig=getattr(args, "refine_rig", "off"),
                               floor_shadows=floor)

    out = os.path.abspath(args.out)
    parent = os.path.dirname(out)
    os.makedirs(parent, exist_ok=True)
    tmp = make_temp_dir(parent, ".track-")
    try:
        t0 = time.perf_counter()
        state = None
        for state, fi, res, _ in tracked:
            if not args.quiet:
                flag = " LOST" if res.lost else ""
                print(f"frame {fi}: residual {res.residual_px:.2f} px, {res.seconds:.2f} s{flag}",
                      flush=True)
        wall = time.perf_counter() - t0
        rig_note = None
        if state.rig is not None:
            cameras, rig_note = _rig_outcome(state.rig, cameras, tmp)
            if rig_note:
                size_notes.append(rig_note)
                print(f"warning: {rig_note}", file=sys.stderr, flush=True)
        report = write_take_outputs(state, tmp, fps, cameras, cameras[0].size,
                                    extra_report={**init_report, "wall_seconds": wall,
                                                  "warnings": size_notes + list(state.warnings),
                                                  "calibration": os.path.abspath(calib[0]),
                                                  "videos": [os.path.abspath(v) for v in videos]})
        if start_joints is not None:
            save_init_joints(os.path.join(tmp, START_JOINTS), frames[0], start_joints)
        if not args.no_blend:
            from ..blender.scene import write_take_blend
            write_take_blend(os.path.join(tmp, "take.blend"), cameras, videos, state, fps)
        if not getattr(args, "no_report", False):
            from .visual_report import write_visual_report
            write_visual_report(tmp, cameras, lambda i, f: sources[i].read(f),
                                title=f"Markerless Mocap: {os.path.basename(out)}",
                                gt=getattr(args, "ground_truth", None))
        publish(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        for s in sources:
            s.close()
    print(f"tracked {report['frames']} frames from {len(cameras)} cameras in {report['seconds_total']:.1f} s "
          f"({report['seconds_per_frame']:.2f} s/frame), lost: {report['lost'] or 'none'}")
    for w in report["warnings"][len(size_notes):]:       # the size notes were said at the start
        print(f"warning: {w}", file=sys.stderr)
    if "auto_init" in init_report:
        from ..core.autoinit import describe_start
        text, _ = describe_start(init_report["auto_init"])
        print(f"automatic start on frame {frames[0]}: {text}")
    names = ("take.bvh", "take.trc", CONFIDENCE_CSV, "report.json", "body_model.json")
    if state.rig is not None and state.rig.get("refined"):
        names += (REFINED_CALIB,)
    if start_joints is not None:
        names += (START_JOINTS,)
    if not getattr(args, "no_report", False):
        names += ("report.html",)
    if not args.no_blend:
        names = ("take.blend",) + names
    print(f"wrote {', '.join(os.path.join(out, n) for n in names)}", file=sys.stdout)
    return 0
