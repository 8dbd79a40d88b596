"""The rig check of the last Track (``core.pipeline.check_rig``) kept on the scene, what the
Track panel shows of it, and Apply Refined Rig (``mocap.apply_refined_rig``).

Before its first frame Track checks the calibration on the take's silhouettes (the Track
panel's *Refine Rig*, as the command line's ``--refine-rig``: ``auto`` refines when a camera
is evidently off, ``check`` measures only, ``on`` always refines, ``off`` skips).  A refined
rig is what the take is tracked with, as on the command line, but the camera objects are
not moved: the calibration is the artist's (the command line writes ``calib_refined.toml``
beside it and never overwrites the calibration file).  :func:`store` keeps the check on the
scene (``scene.mocap.rig_check``, JSON: the per-camera shifts, the rotations found and each
camera's orientation and centre they were found on); the panel draws :func:`summary_lines`; the
artist applies the rotations to the camera objects with :func:`apply_refined_rig`, one
undoable step, refused when a camera was moved since the check.
"""
import json

import numpy as np

from ..core.errors import MocapInputError
from ..core.pipeline import rotate_rig
from . import cameras as rig_cameras
from .rig_io import rig_objects

#: a camera turned by more than this (radians, any axis) since the check no longer matches it
MOVED_TOL_RAD = 1e-6
#: ... or moved by more than this (metres)
MOVED_TOL_M = 1e-6


def record(rig, cameras):
    """The JSON-able record of ``check_rig``'s report ``rig`` on ``cameras`` (the rig as
    read from the scene, full resolution): the report without its arrays, the rotations
    by camera name and each camera's world -> camera rotation and centre they apply to."""
    rec = {k: v for k, v in rig.items() if k != "rotations"}
    if rig.get("refined"):
        rec["rotations"] = {c.name: np.asarray(R, float).tolist() for c, R in zip(cameras, rig["rotations"])}
        rec["before"] = {c.name: {"R": np.asarray(c.R, float).tolist(), "center": np.asarray(c.center, float).tolist()}
                         for c in cameras}
        rec["applied"] = False
    return rec


def store(scene, rig, cameras):
    """Keep ``rig`` (``check_rig``'s report, or None: cleared) on ``scene``."""
    scene.mocap.rig_check = "" if rig is None else json.dumps(record(rig, cameras))


def load(scene):
    """The stored record (dict), or None."""
    m = getattr(scene, "mocap", None)
    text = m.rig_check if m is not None else ""
    return json.loads(text) if text else None


def shifts_text(rec):
    """``"cam01 1.0 px, cam02 0.0 px"``: each camera's evident shift at the check (working pixels)."""
    return ", ".join(f"{a['camera']} {np.hypot(*a['shift_px']):.1f} px" for a in rec.get("agreement", ()))


def turned_text(rec):
    """``"cam01 0.12 deg, ..."``: each camera's rotation of a refined rig."""
    return ", ".join(f"{c['camera']} {c['rotation_deg']:.2f} deg" for c in rec.get("cameras", ()))


def can_apply(rec):
    return bool(rec and rec.get("refined") and rec.get("rotations") and not rec.get("applied"))


def report_text(rec):
    """``(level, text)`` for Track's report of its rig check (level 'INFO' / 'WARNING'), or None."""
    if rec is None:
        return None
    if "skipped" in rec:
        return 'INFO', f"Rig check skipped: {rec['skipped']}"
    if rec.get("refined"):
        return 'INFO', (f"Rig refined before tracking (shift per camera: {shifts_text(rec)}; threshold "
                        f"{rec['threshold_px']:.1f} px): tracked with the cameras turned about their centres "
                        f"({turned_text(rec)}); the camera objects are unchanged: Apply Refined Rig turns them")
    if rec.get("off"):
        return 'WARNING', (f"The calibration disagrees with the take's silhouettes (shift per camera: "
                           f"{shifts_text(rec)}; threshold {rec['threshold_px']:.1f} px): Refine Rig Auto or On "
                           f"would turn the cameras that are off")
    return 'INFO', f"Rig check: the cameras agree (shift per camera: {shifts_text(rec)})"


def summary_lines(scene):
    """``[(text, alert)]``: what the Track panel shows of the last rig check (empty: none)."""
    rec = load(scene)
    if rec is None:
        return []
    if "skipped" in rec:
        return [("Rig check skipped (no plate, no segmenter)", False)]
    if rec.get("refined"):
        head = "Rig refined for tracking" + (" (applied)" if rec.get("applied") else "")
        return [(head, False)] + [(f"  {c['camera']}: {c['rotation_deg']:.2f} deg", False)
                                  for c in rec.get("cameras", ())]
    worst = max((float(np.hypot(*a["shift_px"])) for a in rec.get("agreement", ())), default=0.0)
    if rec.get("off"):
        return [(f"Rig off by {worst:.1f} px (over {rec['threshold_px']:.1f}): not refined", True)]
    return [(f"Rig agrees (within {worst:.1f} px)", False)]


def apply_refined_rig(scene):
    """Turn the scene's rig camera objects by the stored rotations (about their centres).
    Returns ``[(camera name, degrees)]``.  Raises MocapInputError when there is nothing to
    apply, or when a camera is missing or was moved since the check (nothing changed)."""
    rec = load(scene)
    if not can_apply(rec):
        raise MocapInputError("apply refined rig: no refined rig to apply (Track with Refine Rig Auto or On)")
    objs = rig_objects(scene)
    cams = rig_cameras.read_rig(objs, scene=scene)
    rot, before = rec["rotations"], rec["before"]
    for cam in cams:
        if cam.name not in rot:
            raise MocapInputError(f"apply refined rig: camera {cam.name} was not in the checked rig: track again")
        dR = np.asarray(before[cam.name]["R"]) @ cam.R.T
        angle = np.arccos(np.clip((np.trace(dR) - 1) / 2, -1.0, 1.0))
        shift = np.linalg.norm(np.asarray(before[cam.name]["center"]) - cam.center)
        if angle > MOVED_TOL_RAD or shift > MOVED_TOL_M:
            raise MocapInputError(f"apply refined rig: camera {cam.name} was moved since the rig check: track again "
                                  f"to check the rig as it is now")
    missing = [n for n in rot if n not in {c.name for c in cams}]
    if missing:
        raise MocapInputError(f"apply refined rig: camera(s) {', '.join(missing)} of the checked rig are gone")
    new = rotate_rig(cams, [rot[c.name] for c in cams])
    for obj, cam in zip(objs, new):
        rig_cameras.set_camera_pose(obj, cam)
    rec["applied"] = True
    scene.mocap.rig_check = json.dumps(rec)
    deg = {c["camera"]: c["rotation_deg"] for c in rec.get("cameras", ())}
    return [(c.name, float(deg.get(c.name, 0.0))) for c in cams]
