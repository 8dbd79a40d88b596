#!/usr/bin/env python3
"""The add-on's module import graph, from every import statement (top-level and inside
functions; not those under ``if TYPE_CHECKING:``, which only name types for annotations
and never run), read with ``ast`` without importing anything.

    python tools/import_graph.py            # the cycles (strongly connected components)
    python tools/import_graph.py --edges    # and every edge, with the line of its import

Modules are named relative to the package (``core.tracker``, ``blender.armature``).  An
edge goes to the module an import binds: ``from ..core import camera`` to
``core.camera`` (a module), ``from ..core.camera import Camera`` to ``core.camera``,
``from . import x`` in a package's ``__init__`` to ``<package>.x``.  Imports of anything
outside the package (``bpy``, ``numpy``) are kept apart, by their top-level name.
``tests/blender/test_layers.py`` checks the graph has no cycle and keeps the layer rule.
"""
import ast
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: The sub-packages whose modules make the graph (the root ``__init__.py`` registers only).
PACKAGES = ("core", "blender", "operators", "panels", "headless", "studio")


def modules(root=ROOT, packages=PACKAGES):
    """``{module: path}`` of every ``.py`` file of ``packages`` (a package's ``__init__`` is
    the package's own name)."""
    found = {}
    for pkg in packages:
        for dirpath, dirnames, filenames in os.walk(os.path.join(root, pkg)):
            dirnames[:] = sorted(d for d in dirnames if d != "__pycache__")
            rel = os.path.relpath(dirpath, root).replace(os.sep, ".")
            for name in sorted(filenames):
                if name.endswith(".py"):
                    mod = rel if name == "__init__.py" else f"{rel}.{name[:-3]}"
                    found[mod] = os.path.join(dirpath, name)
    return found


def _base(module, is_package, level):
    """The package a relative import of ``level`` dots in ``module`` starts from ('' for the
    root package, None when it climbs out of the package)."""
    parts = module.split(".")
    if not is_package:
        parts = parts[:-1]
    if level - 1 > len(parts):
        return None
    return ".".join(parts[:len(parts) - (level - 1)])


def _join(base, name):
    return ".".join(p for p in (base, name) if p)


def _type_checking_only(node):
    """``if TYPE_CHECKING:`` (or ``typing.TYPE_CHECKING``) without an else branch."""
    if not isinstance(node, ast.If) or node.orelse:
        return False
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def imports(module, path, known):
    """``[(target, lineno, inside_function)]`` of the imports in ``path`` (module
    ``module``): targets of the package as module names of ``known``, others as
    ``'ext:<top-level name>'``."""
    tree = ast.parse(open(path, encoding="utf-8").read(), path)
    is_package = os.path.basename(path) == "__init__.py"
    found = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            if _type_checking_only(child):
                continue                  # annotations' names: never imported at run time
            inside = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                       ast.Lambda))
            if isinstance(child, ast.Import):
                for alias in child.names:
                    found.append(("ext:" + alias.name.split(".")[0], child.lineno, in_function))
            elif isinstance(child, ast.ImportFrom):
                if child.level == 0:
                    found.append(("ext:" + child.module.split(".")[0], child.lineno, in_function))
                    continue
                base = _base(module, is_package, child.level)
                if base is None:
                    found.append(("ext:<outside>", child.lineno, in_function))
                    continue
                start = _join(base, child.module or "")
                for alias in child.names:
                    sub = _join(start, alias.name)
                    target = sub if sub in known else start
                    found.append((target or "<root>", child.lineno, in_function))
            visit(child, inside)

    visit(tree, False)
    return found


def graph(root=ROOT, packages=PACKAGES):
    """``(edges, external)``: ``edges[m]`` the package modules ``m`` imports, ``external[m]``
    the outside top-level names; each a ``{target: [(lineno, inside_function)]}``."""
    mods = modules(root, packages)
    edges, external = {}, {}
    for mod, path in mods.items():
        edges[mod], external[mod] = {}, {}
        for target, line, inside in imports(mod, path, mods):
            if target.startswith("ext:"):
                external[mod].setdefault(target[4:], []).append((line, inside))
            elif target != mod:
                edges[mod].setdefault(target, []).append((line, inside))
    return edges, external


def cycles(edges):
    """The strongly connected components of more than one module (Tarjan's algorithm), and
    the modules importing themselves, each a sorted list, sorted."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []
    counter = [0]

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in edges.get(v, ()):
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            strong(v)
    return sorted(out)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    edges, _external = graph()
    comps = cycles(edges)
    for comp in comps:
        print("cycle:", ", ".join(comp))
        members = set(comp)
        for mod in comp:
            for target, sites in sorted(edges[mod].items()):
                if target in members:
                    where = ", ".join(f"{line}{' (in a function)' if inside else ''}"
                                      for line, inside in sorted(set(sites)))
                    print(f"    {mod} -> {target}  line {where}")
    if "--edges" in argv:
        for mod in sorted(edges):
            for target, sites in sorted(edges[mod].items()):
                print(f"{mod} -> {target}  " + ", ".join(
                    f"{line}{' (in a function)' if inside else ''}" for line, inside in sorted(set(sites))))
    if not comps:
        print("no cycles")
    return 1 if comps else 0


if __name__ == "__main__":
    sys.exit(main())
