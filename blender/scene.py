"""Assemble a tracked take as a .blend: rig cameras with footage, the keyed cone armature."""
import os

import bpy

from ..core.fileio import atomic_path
from ..core.video import open_footage
from . import armature, cameras as bl_cameras, footage


def populate_scene(scene, cams, videos, state, fps, replace=False):
    """Put cameras (+ footage backgrounds) and the keyed armature into ``scene``."""
    objs = bl_cameras.sync_rig(scene, cams)
    sources = open_footage(videos, cams)
    try:
        mapping = {c.name: v for c, v in zip(cams, videos)}
        footage.bind_footage(scene, objs, mapping, sources)
    finally:
        for s in sources:
            s.close()
    obj = armature.build_armature(scene, state.skel, state.body, replace=replace)
    scene_frames = [scene.frame_start + i for i in range(len(state.frames))]
    armature.key_poses(obj, state.skel, state.frames, state.poses, residuals=state.residual_px,
                       scene_frames=scene_frames, confidence=getattr(state, "joint_confidence", None))
    scene.frame_end = scene.frame_start + len(state.frames) - 1
    scene.render.fps = int(round(fps))
    scene["mocap_lost_frames"] = [int(f) for f in state.lost]
    return obj


def write_take_blend(path, cams, videos, state, fps):
    """Write a new .blend at ``path`` (atomically) holding the take."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.name = "Mocap Take"
    populate_scene(scene, cams, videos, state, fps)
    path = os.path.abspath(path)
    with atomic_path(path) as tmp:
        os.remove(tmp)     # saved over an existing file, Blender would leave it as a .blend1 backup
        bpy.ops.wm.save_as_mainfile(filepath=tmp, copy=True, compress=False)
