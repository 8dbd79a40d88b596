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

from ..blender.initialise_job import InitialiseOperator
from ..core import detector
from ..core.pipeline import save_init_joints


class MOCAP_OT_detect_start(InitialiseOperator, bpy.types.Operator):
    """Pose the body on the current frame from the learned person detector's joints in every
    camera, triangulated, then fitted to the images"""

    bl_idname = "mocap.detect_start"
    bl_label = "Detect Start Pose"
    bl_options = {'REGISTER', 'UNDO'}
    job_what = "Detect start pose"

    fit_images: BoolProperty(name="Fit to Images", default=True,
                             description="Refine the pose on the frame's images (hierarchical fit)")
    filepath: StringProperty(name="Save Joints", subtype='FILE_PATH', default="",
                             description="Also write the detected joints to this init-joints JSON file "
                                         "(empty: nothing is written)")

    @classmethod
    def poll(cls, context):
        if not detector.available():
            cls.poll_message_set(detector.unavailable_reason())
            return False
        return super().poll(context)

    def job_arguments(self):
        return dict(source='DETECT', fit_images=self.fit_images)

    def job_applied(self, scene, obj, info, job):
        saved = ""
        if self.filepath:
            path = os.path.abspath(bpy.path.abspath(self.filepath))
            save_init_joints(path, job.inputs.frame - scene.frame_start, info["joints"])
            saved = f"; joints written to {path}"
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
