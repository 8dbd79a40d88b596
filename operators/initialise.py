"""Initialise: the body's pose on one frame, before tracking (``mocap.initialise``).

Thin: ``blender.initialise_job.initialise_job`` reads the start pose (posed armature, joint
markers or a joints file: see that module) and the frame's footage on the main thread;
the image fit runs in the job's worker thread (``blender.jobs``: progress in the status
bar, ESC or the panel's Stop button cancel it and nothing changes), and
``blender.initialise_job.apply_initialise`` keys the pose and stores it for Track.  Under
``bpy.app.background`` the same job runs blocking.
"""
import bpy
from bpy.props import BoolProperty, EnumProperty, StringProperty

from ..blender.initialise_job import SOURCES, InitialiseOperator


class MOCAP_OT_initialise(InitialiseOperator, bpy.types.Operator):
    """Initialise the body pose on one frame (from the posed armature, joint markers or a joints
    file), fitted to the images"""

    bl_idname = "mocap.initialise"
    bl_label = "Initialise Pose"
    bl_options = {'REGISTER', 'UNDO'}
    job_what = "Initialise"

    source: EnumProperty(name="From", items=SOURCES, default='ARMATURE')
    filepath: StringProperty(name="Joints File", subtype='FILE_PATH', default="")
    fit_images: BoolProperty(name="Fit to Images", default=True,
                             description="Refine the pose on the frame's images (hierarchical fit)")

    def job_arguments(self):
        return dict(source=self.source, filepath=self.filepath, fit_images=self.fit_images)

    def job_applied(self, scene, obj, info, job):
        msg = f"Initialised {obj.name} on frame {job.inputs.frame}"
        if info["joint_rms_m"] is not None:
            msg += f", joints fitted to {1000 * info['joint_rms_m']:.0f} mm rms"
        if info["residual_px"] is not None:
            msg += f", image residual {info['residual_px']:.2f} px"
        self.report({'WARNING'} if info["lost"] else {'INFO'},
                    msg + (" (the fit looks lost: check the pose)" if info["lost"] else ""))
        return {'FINISHED'}


CLASSES = (
    MOCAP_OT_initialise,
)
