"""3D View > Sidebar > Mocap: one sub-panel per step of the pipeline.  Draw only.

Each step shows whether it is ready and why not ("3 cameras, 800x600", "no footage for
cam02"), its current figures, and its operator buttons.  An operator whose class is not
registered (a step not implemented in this version) is shown as a greyed label instead of
a button: :func:`operator_available` checks ``bpy.types`` for the registered class
(``mocap.track`` -> ``MOCAP_OT_track``), which is exact, unlike ``hasattr(bpy.ops...)``.

The status functions (``*_status(scene) -> (ready, text)``) are plain functions so tests
and other panels can use them.  While a long job runs (Track, Initialise, Automatic Start,
Rehearse: ``blender.jobs.active_job``) the main panel shows its progress and a Stop button.
"""
import bpy

from ..core import detector
from ..blender import body_io
from ..blender import footage as bfootage
from ..blender import rig_check
from ..blender.jobs import active_job
from ..blender.rig_io import rig_objects

# Operators of the steps, by bl_idname (added by their own modules; drawn when registered).
OP_IMPORT_RIG = "mocap.import_rig"
OP_EXPORT_RIG = "mocap.export_rig"
OP_IMPORT_FOOTAGE = "mocap.import_footage"
OP_BUILD_BODY = "mocap.build_body"
OP_LOAD_BODY_MODEL = "mocap.load_body_model"
OP_SAVE_BODY_MODEL = "mocap.save_body_model"
OP_MARK_BODY_ASSET = "mocap.mark_body_asset"
OP_INITIALISE = "mocap.initialise"
OP_AUTO_INIT = "mocap.auto_initialise"
OP_DETECT_START = "mocap.detect_start"
OP_TRACK = "mocap.track"
OP_APPLY_REFINED_RIG = "mocap.apply_refined_rig"
OP_CLEAN = "mocap.clean"
OP_RETARGET = "mocap.retarget"
OP_EXPORT_MOTION = "mocap.export_motion"
OP_REHEARSE = "mocap.rehearse"
OP_STOP_JOB = "mocap.stop_job"


def operator_class_name(idname):
    """``"mocap.track"`` -> ``"MOCAP_OT_track"`` (the name Blender registers it under)."""
    module, _, name = idname.partition(".")
    return "{}_OT_{}".format(module.upper(), name)


def operator_available(idname):
    return hasattr(bpy.types, operator_class_name(idname))


def operator_button(layout, idname, text, icon='NONE'):
    """A button for ``idname``, or a greyed label when that operator is not registered."""
    if operator_available(idname):
        return layout.operator(idname, text=text, icon=icon)
    row = layout.row()
    row.enabled = False
    row.label(text=text + " (not available)", icon='BLANK1')
    return None


def _settings(scene):
    return getattr(scene, "mocap", None)


def rig_status(scene):
    """``(ready, text)``: e.g. ``(True, "3 cameras, 800x600")``."""
    objs = rig_objects(scene)
    if not objs:
        return False, "Import a camera rig first"
    sizes = []
    for o in objs:
        s = o.data.get("mocap_size")
        if s is not None:
            sizes.append((int(s[0]), int(s[1])))
    if not sizes:
        size = ""
    elif len(set(sizes)) == 1:
        size = ", {}x{}".format(*sizes[0])
    else:
        size = ", mixed image sizes"
    return True, "{} camera{}{}".format(len(objs), "" if len(objs) == 1 else "s", size)


def footage_status(scene):
    return bfootage.footage_status(scene, rig_objects(scene))


def body_status(scene):
    m = _settings(scene)
    if m is None:
        return False, "Add-on settings missing"
    ok, why = footage_status(scene)
    if not ok:
        return False, why
    if m.body_object is None:
        return False, "Build the {}-primitive body".format(m.model_variant)
    return True, "{} ({}-primitive model)".format(m.body_object.name, m.model_variant)


def initialise_status(scene):
    ok, why = body_status(scene)
    if not ok:
        return False, why
    if not _settings(scene).initialised:
        return False, "Initialise the pose on the first frame"
    return True, "Pose initialised"


def track_status(scene):
    ok, why = initialise_status(scene)
    m = _settings(scene)
    if m is not None and m.tracked_frames > 0:
        text = "{} frames tracked".format(m.tracked_frames)
        if m.last_residual >= 0.0:
            text += ", residual {:.2f} px".format(m.last_residual)
        return True, text
    if not ok:
        return False, why
    return False, "Not tracked yet"


def export_status(scene):
    m = _settings(scene)
    if m is None or m.tracked_frames <= 0:
        return False, "Track the take first"
    if m.lost_frames:
        return True, "Lost frames: " + m.lost_frames
    return True, "{} frames ready".format(m.tracked_frames)


def draw_running_job(layout):
    """The running job's progress bar and its Stop button (``blender.jobs.active_job``);
    a step job (Rehearse: renders on the main thread, input is held between its steps) is
    stopped with Esc.  Returns whether a job runs."""
    job = active_job()
    if job is None:
        return False
    box = layout.box()
    box.progress(factor=float(job.fraction), type='BAR',
                 text=f"{job.label}: {job.text}" if job.text else job.label)
    if job.threaded:
        operator_button(box, OP_STOP_JOB, "Stop", icon='CANCEL')
    else:
        box.label(text="Press Esc to stop", icon='CANCEL')
    return True


def _status_line(layout, ready, text):
    row = layout.row()
    row.alert = not ready
    row.label(text=text, icon='CHECKMARK' if ready else 'ERROR')


class _MocapPanel:
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Mocap"


class MOCAP_PT_main(_MocapPanel, bpy.types.Panel):
    bl_idname = "MOCAP_PT_main"
    bl_label = "Markerless Mocap"

    def draw(self, context):
        layout = self.layout
        scene = context.scene
        draw_running_job(layout)
        steps = (("Rig", rig_status), ("Footage", footage_status), ("Body", body_status),
                 ("Initialise", initialise_status), ("Track", track_status))
        col = layout.column(align=True)
        for name, fn in steps:
            ready, _text = fn(scene)
            col.label(text=name, icon='CHECKMARK' if ready else 'DOT')
        operator_button(layout, OP_REHEARSE, "Rehearsal Studio...", icon='SCENE')


class _MocapStepPanel(_MocapPanel):
    bl_parent_id = "MOCAP_PT_main"


class MOCAP_PT_rig(_MocapStepPanel, bpy.types.Panel):
    bl_idname = "MOCAP_PT_rig"
    bl_label = "Camera Rig"

    def draw(self, context):
        layout = self.layout
        scene = context.scene
        _status_line(layout, *rig_status(scene))
        row = layout.row(align=True)
        operator_button(row, OP_IMPORT_RIG, "Import", icon='IMPORT')
        operator_button(row, OP_EXPORT_RIG, "Export", icon='EXPORT')
        m = _settings(scene)
        if m is not None and m.calibration_path:
            layout.label(text=bpy.path.basename(m.calibration_path), icon='FILE')


class MOCAP_PT_footage(_MocapStepPanel, bpy.types.Panel):
    bl_idname = "MOCAP_PT_footage"
    bl_label = "Footage"

    def draw(self, context):
        layout = self.layout
        scene = context.scene
        _status_line(layout, *footage_status(scene))
        operator_button(layout, OP_IMPORT_FOOTAGE, "Import Footage", icon='FILE_MOVIE')
        objs = rig_objects(scene)
        if objs and getattr(objs[0], "mocap", None) is not None:
            col = layout.column(align=True)
            for o in objs:
                row = col.row(align=True)
                row.label(text=bfootage.camera_name(o), icon='CAMERA_DATA')
                row.prop(o.mocap, "frame_offset", text="Offset")
                col.prop(o.mocap, "plate_path", text="Plate")
            m = _settings(scene)
            if m is not None:
                layout.prop(m, "use_plates")


class MOCAP_PT_body(_MocapStepPanel, bpy.types.Panel):
    bl_idname = "MOCAP_PT_body"
    bl_label = "Body"

    def draw(self, context):
        layout = self.layout
        scene = context.scene
        _status_line(layout, *body_status(scene))
        m = _settings(scene)
        if m is not None:
            layout.prop(m, "model_variant")
        operator_button(layout, OP_BUILD_BODY, "Build Body", icon='ARMATURE_DATA')
        row = layout.row(align=True)
        operator_button(row, OP_LOAD_BODY_MODEL, "Load Model", icon='IMPORT')
        operator_button(row, OP_SAVE_BODY_MODEL, "Save Model", icon='EXPORT')
        operator_button(layout, OP_MARK_BODY_ASSET, "Mark as Asset", icon='ASSET_MANAGER')
        obj = m.body_object if m is not None else None
        if body_io.is_body(obj):
            if body_io.KEEP_SIZES in obj:
                layout.prop(obj, f'["{body_io.KEEP_SIZES}"]', text="Keep Cone Sizes")
            else:
                layout.label(text="Cones sized on the first tracked frame", icon='INFO')


class MOCAP_PT_initialise(_MocapStepPanel, bpy.types.Panel):
    bl_idname = "MOCAP_PT_initialise"
    bl_label = "Initialise"

    def draw(self, context):
        layout = self.layout
        _status_line(layout, *initialise_status(context.scene))
        operator_button(layout, OP_INITIALISE, "Initialise Pose", icon='POSE_HLT')
        op = operator_button(layout, OP_AUTO_INIT, "Automatic Start", icon='AUTO')
        m = _settings(context.scene)
        if op is not None and m is not None and body_io.is_body(m.body_object):
            op = operator_button(layout, OP_AUTO_INIT, "Automatic Start, This Body", icon='AUTO')
            if op is not None:
                op.use_body = True
        operator_button(layout, OP_DETECT_START, "Detect Start Pose", icon='OUTLINER_OB_ARMATURE')
        if not detector.available():
            row = layout.row()
            row.enabled = False
            row.label(text="Detector unavailable: needs the mediapipe package (Python 3.11)", icon='INFO')


class MOCAP_PT_track(_MocapStepPanel, bpy.types.Panel):
    bl_idname = "MOCAP_PT_track"
    bl_label = "Track"

    def draw(self, context):
        layout = self.layout
        scene = context.scene
        _status_line(layout, *track_status(scene))
        m = _settings(scene)
        if m is not None:
            layout.prop(m, "frame_range_source")
            layout.prop(m, "work_actor_px")
            layout.prop(m, "refine_rig")
            col = layout.column(heading="Silhouettes", align=True)
            col.prop(m, "use_model_prior")
            col.prop(m, "use_floor_test")
            col.prop(m, "segmenter", text="Segmenter")
            lines = rig_check.summary_lines(scene)
            if lines:
                col = layout.column(align=True)
                for text, alert in lines:
                    row = col.row()
                    row.alert = alert
                    row.label(text=text, icon='ERROR' if alert else 'CAMERA_DATA')
                if rig_check.can_apply(rig_check.load(scene)):
                    operator_button(col, OP_APPLY_REFINED_RIG, "Apply Refined Rig", icon='CHECKMARK')
            col = layout.column(heading="Robustness", align=True)
            col.prop(m, "use_collisions")
            col.prop(m, "use_oriented_edges")
            col.prop(m, "use_particle_filters")
            col.prop(m, "use_limb_flips")
            col.prop(m, "use_straighten")
            col.prop(m, "use_reinit")
            col.prop(m, "use_sizing")
            if m.footage_frames:
                layout.label(text="Footage: {} frames".format(m.footage_frames))
            if m.lost_frames:
                row = layout.row()
                row.alert = True
                row.label(text="Lost: " + m.lost_frames, icon='ERROR')
        operator_button(layout, OP_TRACK, "Track", icon='TRACKING')


class MOCAP_PT_output(_MocapStepPanel, bpy.types.Panel):
    bl_idname = "MOCAP_PT_output"
    bl_label = "Clean / Retarget / Export"

    def draw(self, context):
        layout = self.layout
        _status_line(layout, *export_status(context.scene))
        col = layout.column(align=True)
        operator_button(col, OP_CLEAN, "Clean Up", icon='BRUSH_DATA')
        operator_button(col, OP_RETARGET, "Retarget", icon='ARMATURE_DATA')
        operator_button(col, OP_EXPORT_MOTION, "Export Motion", icon='EXPORT')


CLASSES = (
    MOCAP_PT_main,
    MOCAP_PT_rig,
    MOCAP_PT_footage,
    MOCAP_PT_body,
    MOCAP_PT_initialise,
    MOCAP_PT_track,
    MOCAP_PT_output,
)
