"""F-curves of an action, written and read in bulk, with the legacy ``action.fcurves``
(Blender 4.2, 4.3) and with layered actions / channel bags (4.4+, 5.x) (bpy side).

Writes go through ``keyframe_points.add`` + ``foreach_set`` (:func:`write_curve`), never one
``keyframe_insert`` per channel per frame.  Used by the armature's keying
(``blender.armature``), the exports and cleanup (``blender.anim_export``,
``blender.clean``), the retargeting (``blender.retarget``) and the studio's motions;
``blender.anim_export`` imports every name of this module too, where callers found them
first.
"""
import bpy
import numpy as np


def action_fcurves(action, obj=None):
    """All F-curves of ``action`` (legacy or layered; for a layered action the channel bag of
    ``obj``'s slot if it has one, else the first channel bag)."""
    if action is None:
        return []
    layers = getattr(action, "layers", None)
    if layers is not None and len(layers):
        slot = None
        if obj is not None and obj.animation_data is not None and obj.animation_data.action == action:
            slot = obj.animation_data.action_slot
        for layer in layers:
            for strip in layer.strips:
                bags = list(strip.channelbags)
                if slot is not None:
                    for b in bags:
                        if b.slot == slot:
                            return list(b.fcurves)
                if bags:
                    return list(bags[0].fcurves)
        return []
    return list(action.fcurves)


def ensure_fcurves(action, obj):
    """The container of ``obj``'s F-curves in ``action``: the action itself before 4.4 (legacy
    ``action.fcurves`` / ``action.groups``), the channel bag of ``obj``'s slot (created with its
    layer / keyframe strip when missing) for layered actions.  Both have ``.fcurves`` and
    ``.groups``.  ``action`` must be assigned to ``obj``.

    (``blender.armature._channelbag_fcurves`` calls ``anim_utils.action_ensure_channelbag_for_slot``,
    which bpy 4.5 does not have; this does the same with the 4.4+ API.)
    """
    if bpy.app.version >= (4, 4, 0) and hasattr(action, "layers"):
        ad = obj.animation_data
        if ad is None or ad.action != action:
            raise ValueError(f"action {action.name!r} is not assigned to {obj.name!r}")
        slot = ad.action_slot
        if slot is None:
            slot = action.slots.new(id_type="OBJECT", name=obj.name)
            ad.action_slot = slot
        layer = action.layers[0] if len(action.layers) else action.layers.new("Layer")
        strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type="KEYFRAME")
        return strip.channelbag(slot, ensure=True)
    return action


def new_action(obj, name):
    """A new action (fake user) assigned to ``obj``; the previous action is kept with a fake
    user too, never overwritten.  Returns (new action, container for :func:`write_curve`)."""
    ad = obj.animation_data or obj.animation_data_create()
    old = ad.action
    if old is not None:
        old.use_fake_user = True
    act = bpy.data.actions.new(name)
    act.use_fake_user = True
    ad.action = act
    return act, ensure_fcurves(act, obj)


def write_curve(bag, data_path, index, frames, values, group=None, interpolation="LINEAR"):
    """One F-curve written in bulk (``keyframe_points.add`` + ``foreach_set``).

    bag: from :func:`ensure_fcurves` / :func:`new_action`; frames, values (n,); the keys get
    ``interpolation`` (LINEAR by default: the curve between keys is the straight line, which is
    what key reduction's tolerance is computed for).  Returns the F-curve.
    """
    fc = bag.fcurves.new(data_path, index=index)
    if group:
        grp = bag.groups.get(group) if hasattr(bag.groups, "get") else None
        fc.group = grp or bag.groups.new(group)
    n = len(frames)
    fc.keyframe_points.add(n)
    co = np.empty(2 * n, dtype=np.float32)
    co[0::2] = frames
    co[1::2] = values
    fc.keyframe_points.foreach_set("co", co)
    code = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items[interpolation].value
    fc.keyframe_points.foreach_set("interpolation", [code] * n)
    fc.update()
    return fc


def fcurve_table(action, obj=None):
    """``{(data_path, index): FCurve}``."""
    return {(fc.data_path, fc.array_index): fc for fc in action_fcurves(action, obj)}


def action_frames(action):
    """Integer frames ``start..end`` (inclusive) of the action's frame range, (F,) int."""
    a, b = action.frame_range
    return np.arange(int(round(a)), int(round(b)) + 1)


def evaluate(fc, frames):
    """Values (F,) of an F-curve at ``frames`` (fast path when keys sit on exactly those frames)."""
    n = len(fc.keyframe_points)
    if n == len(frames):
        co = np.empty(2 * n, np.float32)
        fc.keyframe_points.foreach_get("co", co)
        if np.array_equal(co[0::2], np.asarray(frames, np.float32)):
            return co[1::2].astype(float)
    return np.array([fc.evaluate(float(f)) for f in frames], float)
