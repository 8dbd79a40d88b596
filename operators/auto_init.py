"""Automatic Start: find, orient, pose and size the actor on the current frame from the
silhouettes alone (``mocap.auto_initialise``), the button for ``--init auto``.

Thin: ``blender.auto_start_job.auto_start_job`` reads the rig, the footage and (Use Body
Sizes) the scene's body on the main thread; the search runs in the job's worker thread
(``blender.jobs``: progress in the status bar, ESC or the panel's Stop button cancel it and
nothing changes), and ``blender.auto_start_job.apply_auto_start`` builds the new body
armature from it.  Under ``bpy.app.background`` the same job runs blocking.  See
``blender/auto_start_job.py`` for what it does.
"""
import bpy
from bpy.props import BoolProperty

from ..blender.auto_start_job import apply_auto_start, auto_start_job
from ..blender.jobs import JobOperator, job_scene, poll_job_free
from ..blender.op_helpers import build_in_object_mode, ensure_object_mode, replace_body_property
from ..blender.take_inputs import footage_ready
from ..core.autoinit import describe_start


class MOCAP_OT_auto_initialise(JobOperator, bpy.types.Operator):
    """Find, orient, pose and size the actor on the current frame from the silhouettes alone
    (the actor standing in an A- or T-pose); builds a new body armature"""

    bl_idname = "mocap.auto_initialise"
    bl_label = "Automatic Start"
    bl_options = {'REGISTER', 'UNDO'}

    replace: replace_body_property()
    use_body: BoolProperty(name="Use Body Sizes", default=False,
                           description="Find, orient and pose the scene's body as it is (this actor's "
                                       "loaded body model) instead of sizing a generic model")

    @classmethod
    def poll(cls, context):
        return poll_job_free(cls, context, footage_ready, need_settings=True)

    def execute(self, context):
        def make():
            ensure_object_mode(context)
            return auto_start_job(context.scene, replace=self.replace, use_body=self.use_body)
        return self.start_job(context, make)

    def job_done(self, context, job):
        bad = self.job_ended_badly(job, "Automatic start")
        if bad:
            return bad
        scene = job_scene(job, context)
        if scene is None:
            self.report({'ERROR'}, f"automatic start: scene {job.scene_name!r} was deleted")
            return {'CANCELLED'}
        rep = job.result[3]
        obj, kept = build_in_object_mode(self, context, lambda: apply_auto_start(scene, job.inputs, *job.result))
        if obj is None:
            return {'CANCELLED'}
        text, confident = describe_start(rep)
        msg = f"Automatic start on frame {job.inputs.frame}: {obj.name}, {text}"
        self.report({'INFO'} if confident else {'WARNING'}, msg + kept)
        return {'FINISHED'}


CLASSES = (
    MOCAP_OT_auto_initialise,
)
