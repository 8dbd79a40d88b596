"""Export the tracked motion of a .blend as BVH (H-Anim), FBX and / or TRC.

``cli.py export --blend take.blend --bvh out.bvh [--fbx out.fbx --preset unity|unreal] [--trc out.trc]``

The body is the tracked armature (``scene.mocap.body_object``, else the object flagged
``mocap_body``, or ``--object NAME``) with its current action (``--action NAME`` to pick
another, e.g. the cleaned one).  Frame rate and range are the scene's fps and the action's
range.  Every file is written atomically.
"""
import os

from ..core.errors import MocapInputError

HELP = "export the tracked motion of a .blend (BVH, FBX, TRC)"
NEEDS_ADDON = True


def add_arguments(p):
    p.add_argument("--blend", required=True, metavar="take.blend")
    p.add_argument("--bvh", metavar="out.bvh", help="H-Anim BVH (or --bvh-hierarchy armature)")
    p.add_argument("--bvh-hierarchy", choices=("hanim", "armature"), default="hanim")
    p.add_argument("--bvh-scale", type=float, default=100.0, help="length scale from metres (100: centimetres)")
    p.add_argument("--fbx", metavar="out.fbx")
    p.add_argument("--preset", choices=("unity", "unreal"), default="unity")
    p.add_argument("--trc", metavar="out.trc")
    p.add_argument("--object", default=None, help="armature object name")
    p.add_argument("--action", default=None, help="action to export (default: the armature's current one)")


def open_blend(path):
    import bpy
    if not os.path.isfile(path):
        raise MocapInputError(f"--blend {path}: no such file")
    bpy.ops.wm.open_mainfile(filepath=os.path.abspath(path))
    return bpy.context.scene


def body_object(scene, path, name=None, action=None):
    import bpy

    from ..blender import anim_export as ax
    if name:
        obj = scene.objects.get(name)
        if not ax.is_mocap_body(obj):
            raise MocapInputError(f"{path}: no tracked mocap armature named {name!r}")
    else:
        obj = ax.find_body(scene)
        if obj is None:
            raise MocapInputError(f"{path}: no tracked mocap armature in scene {scene.name!r}")
    if action:
        act = bpy.data.actions.get(action)
        if act is None:
            raise MocapInputError(f"{path}: no action named {action!r} "
                                  f"(have: {', '.join(a.name for a in bpy.data.actions)})")
        ad = obj.animation_data or obj.animation_data_create()
        ad.action = act
        if hasattr(ad, "action_suitable_slots") and ad.action_slot is None and len(ad.action_suitable_slots):
            ad.action_slot = ad.action_suitable_slots[0]
    ax.require_body(obj, path)
    return obj


def run(args):
    from ..blender import anim_export as ax
    if not (args.bvh or args.fbx or args.trc):
        raise MocapInputError("nothing to export: give --bvh, --fbx and / or --trc")
    scene = open_blend(args.blend)
    obj = body_object(scene, args.blend, args.object, args.action)
    out = ax.export_motion(obj, bvh=args.bvh, fbx=args.fbx, trc=args.trc, preset=args.preset,
                           bvh_hierarchy=args.bvh_hierarchy, bvh_scale=args.bvh_scale)
    act = obj.animation_data.action
    for k, v in out.items():
        print(f"export: {k.upper()} {v['path']}" + (f" ({v['frames']} frames)" if "frames" in v else ""))
    print(f"export: {obj.name} action {act.name!r}, {len(ax.action_frames(act))} frames at "
          f"{ax.scene_fps(scene):g} fps")
    return 0
