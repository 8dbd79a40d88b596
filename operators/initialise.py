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

from ..blender.initialise_job import SOURCES, apply_initialise, initialise_job
from ..blender.jobs import JobOperator, busy_message, job_scene, report_job_error
from ..blender.op_helpers import ensure_object_mode
from ..blender.take_inputs import track_ready
from ..core.errors import MocapInputError


class MOCAP_OT_initialise(JobOperator, bpy.types.Operator):
    """Initialise the body pose on one frame (from the posed armature, joint markers or a joints
    file), fitted to the images"""

    bl_idname = "mocap.initialise"
    bl_label = "Initialise Pose"
    bl_options = {'REGISTER', 'UNDO'}

    source: EnumProperty(name="From", items=SOURCES, default='ARMATURE')
    filepath: StringProperty(name="Joints File", subtype='FILE_PATH', default="")
    fit_images: BoolProperty(name="Fit to Images", default=True,
                             description="Refine the pose on the frame's images (hierarchical fit)")

    @classmethod
    def poll(cls, context):
        busy = busy_message()
        if busy:
            cls.poll_message_set(busy)
            return False
        scene = context.scene
        ok, why = track_ready(scene)
        if not ok and why not in ("Initialise the body pose first",):
            cls.poll_message_set(why)
            return False
        return True

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        scene = context.scene
        try:
            ensure_object_mode(context, ('OBJECT', 'POSE'))
            job = initialise_job(scene, scene.mocap.body_object, self.source, self.filepath, self.fit_images)
        except MocapInputError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        return self.run_job(context, job)

    def job_done(self, context, job):
        if job.cancelled:
            self.report({'INFO'}, "Initialise stopped: nothing changed")
            return {'CANCELLED'}
        if job.error is not None:
            report_job_error(self, job, "Initialise")
            return {'CANCELLED'}
        scene = job_scene(job, context)
        pose, info = job.result
        try:
            ensure_object_mode(context, ('OBJECT', 'POSE'))   # the artist may have left it meanwhile
            if scene is None:
                raise MocapInputError(f"initialise: scene {job.scene_name!r} was deleted")
            obj = apply_initialise(scene, job.inputs, pose, info)
        except MocapInputError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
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
