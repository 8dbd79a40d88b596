"""Make the repository importable as ``markerless_mocap`` (tests, cli.py, bench).

Registers a package object whose ``__path__`` is this folder, so submodules such as
``markerless_mocap.core.camera`` import with their relative imports intact, without
executing ``__init__.py`` (which registers Blender classes).  Inside Blender, an
installed extension is imported by Blender itself as ``bl_ext.<repo>.<id>``; this
module is not used there.
"""
import os
import sys
import types

NAME = "markerless_mocap"
ROOT = os.path.dirname(os.path.abspath(__file__))


def install(name=NAME):
    """Register the alias package (idempotent) and return it."""
    mod = sys.modules.get(name)
    if mod is None:
        mod = types.ModuleType(name)
        mod.__path__ = [ROOT]
        mod.__file__ = os.path.join(ROOT, "__init__.py")
        mod.__package__ = name
        sys.modules[name] = mod
    return mod


def load_addon(name=NAME):
    """Import the real add-on ``__init__`` (needs bpy) under ``name`` and return it."""
    import importlib.util
    mod = sys.modules.get(name)
    if mod is not None and hasattr(mod, "register"):
        return mod
    sys.modules.pop(name, None)
    spec = importlib.util.spec_from_file_location(
        name, os.path.join(ROOT, "__init__.py"), submodule_search_locations=[ROOT])
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod
