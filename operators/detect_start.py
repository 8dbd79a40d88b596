"""Detect Start Pose: the body's first pose from the learned person detector
(``mocap.detect_start``), the button for ``--init detect``.

Thin: ``blender.initialise_job.initialise_job`` with the ``DETECT`` source reads the body and
the footage on the main thread; in the job's worker thread (``blender.jobs``: progress in
the status bar, ESC or the panel's Stop button cancel it and nothing changes) the detector
runs on every camera's full-resolution image of the current frame, its keypoints are
triangulated (``core.detector.detect_start``), the pose is fitted to those joints and (Fit
to Images) to the frame's images, as Initialise Pose does from a joints file;
``blender.initialise_job.apply_initialise`` keys it and keeps the joints for Track.  Nothing
is written outside the .blend unless a joints file is given (Save Joints: an init-joints
JSON, e.g. for Build Body from it).  Under ``bpy.app.background`` the same job runs
blocking.  Where the detector cannot run (no mediapipe: Python 3.13) the poll says why.
"""
import os

import bpy
from bpy.props import BoolProperty, StringProperty

from ..blender.initialise_job import apply_initialise, initialise_job
from ..blender.jobs import JobOperator, busy_message, job_scene, report_job_error
from ..blender.op_helpers import ensure_object_mode
from ..blender.take_inputs import track_ready
from ..core import detector
from ..core.errors import MocapInputError
from ..core.pipeline import save_init_joints


class MOCAP_OT_detect_start(JobOperator, bpy.types.Operator):
    """Pose the body on the current frame from the learned person detector's joints in every
    camera, triangulated, then fitted to the images"""

    bl_idname = "mocap.detect_start"
    bl_label = "Detect Start Pose"
    bl_options = {'REGISTER', 'UNDO'}

    fit_images: BoolProperty(name="Fit to Images", default=True,
                             description="Refine the pose on the frame's images (hierarchical fit)")
    filepath: StringProperty(name="Save Joints", subtype='FILE_PATH', default="",
                             description="Also write the detected joints to this init-joints JSON file "
                                         "(empty: nothing is written)")

    @classmethod
    def poll(cls, context):
        busy = busy_message()
        if busy:
            cls.poll_message_set(busy)
            return False
        if not detector.available():
            cls.poll_message_set(detector.unavailable_reason())
            return False
        ok, why = track_ready(context.scene)
        if not ok and why != "Initialise the body pose first":
            cls.poll_message_set(why)
            return False
        return True

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        scene = context.scene
        try:
            ensure_object_mode(context, ('OBJECT', 'POSE'))
            job = initialise_job(scene, scene.mocap.body_object, 'DETECT', fit_images=self.fit_images,
                                 label="Detect Start Pose")
        except MocapInputError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        return self.run_job(context, job)

    def job_done(self, context, job):
        if job.cancelled:
            self.report({'INFO'}, "Detect start pose stopped: nothing changed")
            return {'CANCELLED'}
        if job.error is not None:
            report_job_error(self, job, "Detect start pose")
            return {'CANCELLED'}
        scene = job_scene(job, context)
        pose, info = job.result
        try:
            ensure_object_mode(context, ('OBJECT', 'POSE'))
            if scene is None:
                raise MocapInputError(f"detect start pose: scene {job.scene_name!r} was deleted")
            obj = apply_initialise(scene, job.inputs, pose, info)
            saved = ""
            if self.filepath:
                path = os.path.abspath(bpy.path.abspath(self.filepath))
                save_init_joints(path, job.inputs.frame - scene.frame_start, info["joints"])
                saved = f"; joints written to {path}"
        except (MocapInputError, OSError) as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        for line in detector.describe_start(info["detector"]):
            self.report({'INFO'}, f"Detector on frame {job.inputs.frame}: {line}")
        msg = (f"Started {obj.name} on frame {job.inputs.frame} from the detector "
               f"({len(info['detector']['cameras_with_person'])} of {len(job.inputs.inputs.cameras)} cameras saw "
               f"the actor), joints fitted to {1000 * info['joint_rms_m']:.0f} mm rms")
        if info["residual_px"] is not None:
            msg += f", image residual {info['residual_px']:.2f} px"
        self.report({'WARNING'} if info["lost"] else {'INFO'},
                    msg + saved + (" (the fit looks lost: check the pose)" if info["lost"] else ""))
        return {'FINISHED'}


CLASSES = (
    MOCAP_OT_detect_start,
)
