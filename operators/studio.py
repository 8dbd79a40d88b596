"""Mocap > Rehearse: render a synthetic studio take through the scene's rig cameras.

Thin: reads the rig (``blender.cameras.read_rig``) and runs ``studio.take.take_steps``, which
builds the actor, room and lights in a scene of its own (the user's scene is left untouched),
renders each camera with Cycles and writes the take folder.  The work is bpy itself (scene
building and renders), so it cannot run in a worker thread: it runs as a step job
(``blender.jobs.StepJob``) on the main thread, one step per timer tick (the actor, the
cameras and room, each camera's render, each plate's render), with its progress in the
status bar; ESC between two steps stops it, removes the studio scene and the files written
so far.  Under ``bpy.app.background`` the same steps run blocking.
"""
import os

import bpy
from bpy.props import EnumProperty, FloatProperty, IntProperty, StringProperty

from ..blender.jobs import JobOperator, StepJob, poll_job_free
from ..core.errors import MocapInputError

_MOTIONS = (("arms", "Arms", "arm raises, a wave, an arm brushing the torso"),
            ("walk", "Walk", "3-4 steps forward"),
            ("kick", "Kick", "a fast front kick and a 90 degree turn"))


def _rig_cameras(scene):
    from ..blender.cameras import DEFAULT_COLLECTION, find_rig_objects, read_rig
    settings = getattr(scene, "mocap", None)
    coll = getattr(settings, "rig_collection", "") or DEFAULT_COLLECTION
    objs = find_rig_objects(scene, coll)
    if not objs:
        objs = sorted((o for o in scene.objects if o.type == "CAMERA"), key=lambda o: o.name)
    if not objs:
        raise MocapInputError(f"scene {scene.name!r} has no camera to rehearse with")
    return read_rig(objs, scene=scene)


class MOCAP_OT_rehearse(JobOperator, bpy.types.Operator):
    """Render a synthetic take (actor, motion, room) through the scene's cameras, with ground truth"""

    bl_idname = "mocap.rehearse"
    bl_label = "Rehearse (Studio Take)"
    bl_options = {"REGISTER"}

    directory: StringProperty(name="Folder", subtype="DIR_PATH", description="take folder to write")
    motion: EnumProperty(name="Motion", items=_MOTIONS, default="arms")
    frames: IntProperty(name="Frames", default=48, min=3, max=2000)
    fps: FloatProperty(name="FPS", default=30.0, min=1.0, max=240.0)
    seed: IntProperty(name="Seed", default=0, min=0)
    samples: IntProperty(name="Samples", default=0, min=0, max=4096, description="0 = studio default")
    height: FloatProperty(name="Actor Height", default=1.75, min=1.0, max=2.3, unit="LENGTH")
    girth: FloatProperty(name="Girth", default=1.0, min=0.6, max=1.6)

    @classmethod
    def poll(cls, context):
        return poll_job_free(cls, context)

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        from ..studio.actor import ActorParams
        from ..studio.take import take_steps
        if not self.directory:
            self.report({"ERROR"}, "choose a folder for the take")
            return {"CANCELLED"}
        try:
            cams = _rig_cameras(context.scene)
        except MocapInputError as ex:
            self.report({"ERROR"}, str(ex))
            return {"CANCELLED"}
        out_dir = os.path.abspath(bpy.path.abspath(self.directory))
        kw = dict(motion=self.motion, frames=self.frames, fps=self.fps, seed=self.seed,
                  actor=ActorParams(height=self.height, girth=self.girth, seed=self.seed),
                  rig=cams, samples=self.samples or None)
        job = StepJob(lambda job: take_steps(out_dir, **kw), label="Rehearse")
        job.out_dir = out_dir
        return self.run_job(context, job)

    def job_done(self, context, job):
        bad = self.job_ended_badly(job, "Rehearse", stopped=f"Rehearse stopped: the studio scene and the files "
                                                           f"written to {job.out_dir} were removed")
        if bad:
            return bad
        s = job.result
        self.report({"INFO"}, f"take written to {s['out_dir']} ({len(s['cameras'])} cameras, "
                              f"{s['frames']} frames, {s['seconds']['total']:.0f} s)")
        return {"FINISHED"}


CLASSES = (MOCAP_OT_rehearse,)
