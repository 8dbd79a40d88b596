"""The house rules of the package (issue 19): every module imports on its own, the module
import graph has no cycle, and the layers import downwards only.

The graph is ``tools/import_graph.py``'s: every import statement, at the top of a module and
inside its functions (an import inside a function is still a dependency, only a later one).
Pure Python, no bpy here (the fresh-import check starts its own interpreter, which imports
the Blender-side modules when bpy is there).
"""
import importlib.util
import json
import os
import subprocess
import sys
import textwrap

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _tool():
    spec = importlib.util.spec_from_file_location("import_graph", os.path.join(ROOT, "tools", "import_graph.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def tool():
    return _tool()


@pytest.fixture(scope="module")
def graph(tool):
    return tool.graph()


# ------------------------------------------------------------------ importing on its own
_FRESH_IMPORTS = textwrap.dedent("""
    import importlib, json, sys, traceback
    sys.path.insert(0, ROOT)
    import _pkgalias
    _pkgalias.install()
    try:
        import bpy  # noqa: F401
        have_bpy = True
    except ImportError:
        have_bpy = False
    BLENDER = {"bpy", "mathutils", "bmesh", "bpy_extras", "addon_utils"}
    out = {"have_bpy": have_bpy, "failed": {}, "skipped": [], "imported": []}
    for name in MODULES:
        for m in [m for m in sys.modules if m.startswith(_pkgalias.NAME + ".")]:
            del sys.modules[m]
        try:
            if name == "":
                sys.modules.pop(_pkgalias.NAME, None)
                _pkgalias.load_addon()            # the add-on's __init__: registration only
            else:
                importlib.import_module(_pkgalias.NAME + "." + name)
            out["imported"].append(name)
        except ModuleNotFoundError as e:
            if not have_bpy and e.name in BLENDER:
                out["skipped"].append(name)
            else:
                out["failed"][name] = traceback.format_exc()
        except Exception:
            out["failed"][name] = traceback.format_exc()
        finally:
            if name == "":
                sys.modules.pop(_pkgalias.NAME, None)
                _pkgalias.install()
    print("RESULT " + json.dumps(out))
""")


def test_every_module_imports_on_its_own(tool):
    """Each module of core/, blender/, operators/, panels/, headless/ and studio/ (and the
    add-on's ``__init__``) imports in an interpreter where no other module of the package
    was imported before it: one interpreter, the package's modules dropped from
    ``sys.modules`` before each.  An import that works only after some other module was
    imported first (a cycle entered from the wrong side) fails here.  Without bpy the
    Blender-side modules are skipped; both test environments have bpy."""
    modules = sorted(tool.modules()) + [""]
    code = f"ROOT = {ROOT!r}\nMODULES = {modules!r}\n" + _FRESH_IMPORTS
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
                          cwd=ROOT)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert proc.returncode == 0 and lines, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = json.loads(lines[-1][len("RESULT "):])
    assert not out["failed"], "\n".join(f"{m or '__init__'}:\n{tb}" for m, tb in out["failed"].items())
    assert len(out["imported"]) + len(out["skipped"]) == len(modules)
    if out["have_bpy"]:
        assert not out["skipped"]
    assert {"core.tracker", "core.pipeline", "core.autoinit"} <= set(out["imported"])


# ------------------------------------------------------------------ no cycle
def test_import_graph_has_no_cycle(tool, graph):
    edges, _ = graph
    for pkg in tool.PACKAGES:                     # the graph sees every sub-package
        assert any(m.startswith(pkg + ".") for m in edges), pkg
    assert "core.tracker" in edges["core.pipeline"]
    comps = tool.cycles(edges)
    assert comps == [], "import cycles (tools/import_graph.py prints the lines): " + "; ".join(
        " <-> ".join(c) for c in comps)


def test_graph_sees_imports_inside_functions(tool, tmp_path):
    """The graph's reading of imports: relative levels, ``from . import module`` and an
    import inside a function, which closes a cycle as much as a top-level one; not an
    import under ``if TYPE_CHECKING:``, which never runs."""
    core = tmp_path / "core"
    core.mkdir()
    (core / "__init__.py").write_text("")
    (core / "a.py").write_text("from . import b\nfrom .c import thing\n")
    (core / "b.py").write_text("import numpy\n\ndef f():\n    from .a import g\n    return g\n")
    (core / "c.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .a import T\nthing = 1\n")
    blender = tmp_path / "blender"
    blender.mkdir()
    (blender / "x.py").write_text("import bpy\nfrom ..core import c\nfrom ..core.a import g\n")
    edges, external = tool.graph(str(tmp_path), ("core", "blender"))
    assert set(edges["core.a"]) == {"core.b", "core.c"}
    assert edges["core.b"] == {"core.a": [(4, True)]}
    assert set(edges["blender.x"]) == {"core.c", "core.a"}
    assert set(external["blender.x"]) == {"bpy"} and set(external["core.b"]) == {"numpy"}
    assert tool.cycles(edges) == [["core.a", "core.b"]]
    assert edges["core.c"] == {}                       # a type-checking import never runs


# ------------------------------------------------------------------ the layer rule
#: modules that exist only inside Blender (or bpy as a module): never imported by core/
BLENDER_ONLY = {"bpy", "mathutils", "bmesh", "bpy_extras", "addon_utils", "gpu", "blf", "bl_math",
                "idprop", "aud"}

#: per layer, the sub-packages its modules may not import (a layer never imports itself here:
#: see SAME_LAYER)
FORBIDDEN = {
    "core": {"blender", "operators", "panels", "headless", "studio"},
    "blender": {"operators", "panels", "headless"},
    # operators run jobs on blender/ and core/ (operators/studio.py on studio/ too)
    "operators": {"panels", "headless"},
    # panels draw; they name operators by their bl_idname strings
    "panels": {"operators", "headless", "studio"},
}
#: layers whose modules may not import one another (one file per job / panel)
SAME_LAYER = {"operators", "panels"}

#: issue 19: being moved.  Today's imports against the rule, (importer, imported): the test
#: fails on any other violation, and on an exception here that no longer occurs (then delete
#: its line).  They are code of one operator / panel module that others use, to go to blender/.
KNOWN_EXCEPTIONS = {
    # issue 19: being moved -- operator_button and OP_RETARGET of panels/main.py, used by
    # panels/retarget.py
    ("panels.retarget", "panels.main"),
}


def _violations(edges, external):
    bad = set()
    for mod, targets in edges.items():
        layer = mod.split(".")[0]
        for target in targets:
            if target == "<root>":
                bad.add((mod, target))          # the add-on's __init__ registers: nobody imports it
                continue
            other = target.split(".")[0]
            if other in FORBIDDEN.get(layer, ()):
                bad.add((mod, target))
            elif layer == other and layer in SAME_LAYER and target != layer:
                bad.add((mod, target))
        if layer == "core":
            bad |= {(mod, name) for name in external[mod] if name in BLENDER_ONLY}
    return bad


def test_layers_import_downwards(graph):
    """core/ imports no Blender module and nothing of the other sub-packages; blender/ no
    operators/, panels/ or headless/; operators/ and panels/ no module of their own layer
    or of each other's (they share code through blender/ and core/).  Every import counts,
    inside functions too."""
    bad = _violations(*graph)
    new = sorted(bad - KNOWN_EXCEPTIONS)
    gone = sorted(KNOWN_EXCEPTIONS - bad)
    assert not new, "imports against the layer rule: " + ", ".join(f"{a} -> {b}" for a, b in new)
    assert not gone, ("known exceptions that no longer occur (delete them from KNOWN_EXCEPTIONS): "
                      + ", ".join(f"{a} -> {b}" for a, b in gone))


def test_only_relative_imports(tool, graph):
    """The package imports itself relatively only: installed, it is ``bl_ext.<repo>.<id>``,
    not ``markerless_mocap`` (the tests' alias, ``_pkgalias``)."""
    _, external = graph
    own = {"markerless_mocap", "bl_ext", "_pkgalias", "cli"} | set(tool.PACKAGES)
    bad = sorted((m, name) for m, names in external.items() for name in names if name in own)
    assert not bad, bad


def test_layer_rule_catches_what_it_should(tool, tmp_path):
    """The rule on a made-up package: each kind of violation is reported."""
    for pkg, files in {"core": {"a.py": "import bpy\nfrom ..blender import b\n", "ok.py": "import numpy\n"},
                       "blender": {"b.py": "def f():\n    from ..operators import op\n"},
                       "operators": {"op.py": "from . import op2\nfrom ..core import ok\n", "op2.py": ""},
                       "panels": {"p.py": "from ..operators.op import X\nfrom .. import props\n"}}.items():
        (tmp_path / pkg).mkdir()
        for name, text in files.items():
            (tmp_path / pkg / name).write_text(text)
    edges, external = tool.graph(str(tmp_path), ("core", "blender", "operators", "panels"))
    assert _violations(edges, external) == {
        ("core.a", "bpy"), ("core.a", "blender.b"), ("blender.b", "operators.op"),
        ("operators.op", "operators.op2"), ("panels.p", "operators.op"), ("panels.p", "<root>")}
