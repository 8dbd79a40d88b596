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
