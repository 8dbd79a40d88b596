"""Load the repository as the package ``markerless_mocap`` whatever its folder is called.

The add-on only uses relative imports (an installed extension is ``bl_ext.<repo>.<id>``).
For tests we register a bare package object pointing at the repository root, so
``markerless_mocap.core`` imports without running ``__init__.py`` (which needs bpy).
"""
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
import _pkgalias  # noqa: E402

_pkgalias.install()


import pytest  # noqa: E402


@pytest.fixture(scope="module")
def addon():
    """The add-on registered for one test module, always unregistered afterwards: the bpy
    module deadlocks at exit while add-on classes stay registered."""
    mod = _pkgalias.load_addon()
    if not mod.MOCAP_FH_calibration.is_registered:
        mod.register()
    try:
        yield mod
    finally:
        mod.unregister()


@pytest.fixture
def scene(addon):
    """An empty Blender scene with the add-on registered."""
    import bpy
    bpy.ops.wm.read_homefile(use_empty=True)
    return bpy.context.scene
