"""What the operators that build a body armature share (``mocap.build_body``,
``mocap.load_body_model``, ``mocap.auto_initialise``): their ``replace`` option and their
``execute`` around the build (object mode, errors reported on the operator, which body was
kept); and object mode before a step reads or writes the body."""
import bpy
from bpy.props import BoolProperty

from ..core.errors import MocapInputError


def replace_body_property():
    """The ``replace`` option of the operators that build a body armature (the contract of
    :func:`build_in_object_mode`)."""
    return BoolProperty(name="Replace", default=False,
                        description="Replace the scene's body armature (else a new one is built "
                                    "and the old one kept)")


def ensure_object_mode(context, modes=('OBJECT',)):
    """Leave edit / paint modes for object mode unless ``context.mode`` is one of ``modes``."""
    if context.mode not in modes:
        bpy.ops.object.mode_set(mode='OBJECT')


def build_in_object_mode(op, context, build):
    """The shared ``execute`` of the operators that build a new body armature (``op.replace``
    says whether the scene's body is replaced): object mode, then ``build()``; a
    MocapInputError is reported on ``op``.  Returns ``(build()'s result, note)`` -- note
    says which body was kept, "" when none -- or ``(None, None)`` after an error."""
    old = context.scene.mocap.body_object
    try:
        ensure_object_mode(context)
        result = build()
    except MocapInputError as e:      # FootageError is one
        op.report({'ERROR'}, str(e))
        return None, None
    return result, (f" ({old.name} kept: tick Replace to rebuild it instead)"
                    if old is not None and not op.replace else "")
