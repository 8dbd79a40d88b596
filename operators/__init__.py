"""Blender operators, one file per job, thin: they call ``core`` / ``blender`` helpers.

Each module exposes ``CLASSES`` (registered in order by the add-on's ``__init__``).
Operators report user errors with ``self.report({'ERROR'}, msg)`` and return
``{'CANCELLED'}`` without having changed the scene.
"""
