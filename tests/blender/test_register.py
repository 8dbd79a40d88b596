"""The add-on registers and unregisters cleanly, twice in a row (bpy in background).

Note: with bpy as a Python module the process deadlocks at exit if classes are left
registered (bpy 4.5.4), so every test here leaves the add-on unregistered.
"""
import os

import pytest

bpy = pytest.importorskip("bpy")

import _pkgalias  # noqa: E402  (tests/conftest.py puts the repo on sys.path)


def _mocap_types():
    return sorted(n for n in dir(bpy.types) if n.startswith("MOCAP_"))


def _menu_funcs(menu):
    return list(getattr(menu.draw, "_draw_funcs", []))


def test_register_unregister_twice():
    addon = _pkgalias.load_addon()
    # No leftovers from other tests: start clean (a previous test may have registered).
    if hasattr(bpy.types.Scene, "mocap") and hasattr(bpy.types, "MOCAP_OT_import_rig"):
        addon.unregister()
    assert _mocap_types() == []
    try:
        _cycle(addon)
    finally:
        if addon.MOCAP_FH_calibration.is_registered:
            addon.unregister()


def _cycle(addon):
    for _ in range(2):
        addon.register()
        names = _mocap_types()
        for expected in ("MOCAP_OT_import_rig", "MOCAP_OT_export_rig", "MOCAP_OT_import_footage",
                         "MOCAP_OT_rehearse", "MOCAP_PT_main", "MOCAP_PT_rig",
                         "MOCAP_FH_calibration"):
            assert expected in names
        for cls in addon.props.CLASSES:
            assert cls.is_registered, cls
        # Every class of every listed module is registered.
        for mod in addon.OPERATOR_MODULES + addon.PANEL_MODULES:
            for cls in mod.CLASSES:
                assert cls.is_registered, cls
        assert hasattr(bpy.types.Scene, "mocap") and hasattr(bpy.types.Object, "mocap")
        assert bpy.context.scene.mocap.model_variant == '17'
        assert addon._menu_import in _menu_funcs(bpy.types.TOPBAR_MT_file_import)
        assert addon._menu_export in _menu_funcs(bpy.types.TOPBAR_MT_file_export)
        assert hasattr(bpy.ops.mocap, "import_rig")
        addon.unregister()
        assert _mocap_types() == []
        assert not hasattr(bpy.types.Scene, "mocap")
        assert not hasattr(bpy.types.Object, "mocap")
        assert addon._menu_import not in _menu_funcs(bpy.types.TOPBAR_MT_file_import)
        assert addon._menu_export not in _menu_funcs(bpy.types.TOPBAR_MT_file_export)
        for cls in addon._all_classes():
            assert not cls.is_registered, cls


def test_no_tooltip_cites_the_cli():
    """The extension zip has no cli.py: no operator, panel or property tooltip may send the
    user to it."""
    addon = _pkgalias.load_addon()
    addon.register()
    try:
        texts = []
        for cls in addon._all_classes():
            texts.append((cls.__name__, cls.__doc__ or ""))
            idname = getattr(cls, "bl_idname", "")
            if issubclass(cls, bpy.types.Operator):
                mod, _, name = idname.partition(".")
                rna = getattr(getattr(bpy.ops, mod), name).get_rna_type()
            else:
                rna = getattr(cls, "bl_rna", None)
            if rna is not None:
                texts.append((cls.__name__, rna.description))
                texts += [(f"{cls.__name__}.{p.identifier}", p.description) for p in rna.properties]
        assert len(texts) > 100
        bad = [name for name, text in texts if "cli.py" in text]
        assert not bad, bad
    finally:
        addon.unregister()


def test_file_handler_declares_calibration_drop():
    addon = _pkgalias.load_addon()
    fh = addon.MOCAP_FH_calibration
    assert fh.bl_import_operator == "mocap.import_rig"
    assert set(fh.bl_file_extensions.split(";")) >= {".toml", ".yml", ".txt"}

    class _Area:
        def __init__(self, t):
            self.type = t

    class _Ctx:
        def __init__(self, area):
            self.area = area
    assert fh.poll_drop(_Ctx(_Area('VIEW_3D')))
    assert not fh.poll_drop(_Ctx(_Area('IMAGE_EDITOR')))
    assert not fh.poll_drop(_Ctx(None))


def test_operator_modules_is_one_tuple():
    addon = _pkgalias.load_addon()
    assert isinstance(addon.OPERATOR_MODULES, tuple)
    ids = [c.bl_idname for m in addon.OPERATOR_MODULES for c in m.CLASSES]
    assert len(ids) == len(set(ids))


# ------------------------------------------------------------------ packaging
def _build_tool():
    import importlib.util
    import os
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    spec = importlib.util.spec_from_file_location(
        "build_extension", os.path.join(root, "tools", "build_extension.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _pins(name):
    """``{project: version}`` of a requirements file's ``==`` pins (normalised names)."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    pins = {}
    for line in open(os.path.join(root, name)):
        line = line.split("#")[0].strip()
        if "==" in line:
            project, version = line.split("==")
            pins[project.strip().lower().replace("_", "-")] = version.strip()
    return pins


def test_manifest_lists_both_pythons_wheels_for_every_platform():
    tool = _build_tool()
    m = tool.read_manifest()
    assert m["schema_version"] == "1.0.0" and m["id"] == "markerless_mocap"
    assert m["type"] == "add-on" and m["blender_version_min"] == "4.2.0"
    assert "blender_version_max" not in m
    assert m["license"] == ["SPDX:GPL-3.0-or-later"]
    assert "files" in m["permissions"]
    assert sorted(m["platforms"]) == sorted(tool.PLATFORM_TAGS)
    for w in m["wheels"]:
        assert w.startswith("./wheels/") and w.endswith(".whl")
        py, abi, _plat = tool._wheel_tags(w)
        assert (py, abi) in (("cp311", "cp311"), ("cp313", "cp313"), ("py3", "none"), ("py2.py3", "none")) \
            or (abi == "abi3" and py.startswith("cp3")), w
        assert tool._wheel_platforms(w), w
    # per platform's zip: SciPy per Python (Blender 4.2-5.0: 3.11, 5.1-5.3: 3.13), one abi3
    # OpenCV and one pure-Python threadpoolctl for both, and the person detector's wheels
    # (requirements-detector.txt) for 3.11
    detector = {(p, v, "3.11") for p, v in _pins("requirements-detector.txt").items()}
    expected = {("scipy", "1.15.3", "3.11"), ("scipy", "1.16.3", "3.13"),
                ("opencv-python-headless", "4.11.0.86", "3.11"),
                ("threadpoolctl", _pins("requirements-dev.txt")["threadpoolctl"], "3.11")} | detector
    have = {p: {tool._wheel_project(w) + (tool._wheel_python(w),) for w in tool.platform_wheels(m, p)}
            for p in m["platforms"]}
    assert have == {p: expected for p in tool.PLATFORM_TAGS}
    # no zip gives one Python two wheels of a project; mediapipe installs on 3.11 only
    per = tool.check_one_wheel_per_project(m)
    for p in m["platforms"]:
        names = {py: {tool._wheel_project(w)[0] for w in ws} for py, ws in per[p].items()}
        assert "mediapipe" in names["3.11"] and "matplotlib" in names["3.11"]
        assert "threadpoolctl" in names["3.11"] and "threadpoolctl" in names["3.13"], p
        assert names["3.13"].isdisjoint({"mediapipe", "matplotlib", "pillow", "contourpy", "kiwisolver",
                                         "fonttools"}), (p, names["3.13"])
    # macOS x64 takes mediapipe's x86_64 wheel, arm64 its universal2 one; protobuf's universal2
    # serves both
    mp = {p: [os.path.basename(w) for w in tool.platform_wheels(m, p) if w.split("/")[-1].startswith(("mediapipe-", "protobuf-"))]
          for p in ("macos-arm64", "macos-x64")}
    assert mp["macos-arm64"] == ["mediapipe-0.10.14-cp311-cp311-macosx_11_0_universal2.whl",
                                 "protobuf-4.25.9-cp37-abi3-macosx_10_9_universal2.whl"]
    assert mp["macos-x64"] == ["protobuf-4.25.9-cp37-abi3-macosx_10_9_universal2.whl",
                               "mediapipe-0.10.14-cp311-cp311-macosx_11_0_x86_64.whl"]
    text = open(os.path.join(tool.ROOT, tool.MANIFEST)).read()
    stripped = tool.strip_wheels(text)
    m2 = tool.tomllib.loads(stripped)
    assert "wheels" not in m2 and "platforms" not in m2
    assert m2["build"] == m["build"] and m2["id"] == m["id"]
    m3 = tool.tomllib.loads(tool.restrict_platforms(text, ["macos-arm64", "linux-x64"]))
    assert m3["platforms"] == ["linux-x64", "macos-arm64"]                 # the manifest's order
    assert m3["wheels"] == tool.wheels_for(m, m3["platforms"]) and m3["build"] == m["build"]
    n = {p: len(tool.platform_wheels(m, p)) for p in m3["platforms"]}
    pure = [w for w in m["wheels"] if w.endswith("-none-any.whl")]
    assert len(m3["wheels"]) == sum(n.values()) - len(pure)               # the pure ones once
    m4 = tool.tomllib.loads(tool.restrict_platforms(text, ["macos-x64"]))
    assert m4["wheels"] == tool.platform_wheels(m, "macos-x64")


def test_wheel_rules_follow_blenders_installer():
    """build_extension's model of Blender's wheel filter (bl_pkg's
    _extensions_wheel_filter_for_this_system): which Python takes which wheel, and where a
    macOS universal2 wheel goes."""
    tool = _build_tool()
    ok = tool.installs_on
    assert ok("a-1-cp311-cp311-win_amd64.whl", "3.11") and not ok("a-1-cp311-cp311-win_amd64.whl", "3.13")
    assert ok("a-1-cp313-cp313-win_amd64.whl", "3.13") and not ok("a-1-cp313-cp313-win_amd64.whl", "3.11")
    assert ok("a-1-cp37-abi3-win_amd64.whl", "3.11") and ok("a-1-cp37-abi3-win_amd64.whl", "3.13")
    assert not ok("a-1-cp312-abi3-win_amd64.whl", "3.11")
    for pure in ("a-1-py3-none-any.whl", "a-1-py2.py3-none-any.whl"):
        assert ok(pure, "3.11") and ok(pure, "3.13") and tool._wheel_python(pure) == "3.11"
        assert tool._wheel_platforms(pure) == tuple(tool.PLATFORM_TAGS)
    assert tool._wheel_platforms("a-1-cp311-cp311-macosx_11_0_universal2.whl") == ("macos-arm64", "macos-x64")
    m = {"wheels": ["./wheels/a-1-cp311-cp311-macosx_11_0_universal2.whl",
                    "./wheels/a-1-cp311-cp311-macosx_11_0_x86_64.whl",
                    "./wheels/b-1-cp313-cp313-macosx_11_0_universal2.whl",
                    "./wheels/c-1-py3-none-any.whl"],
         "platforms": ["macos-arm64", "macos-x64"]}
    assert [w.split("/")[-1] for w in tool.platform_wheels(m, "macos-x64")] == [
        "a-1-cp311-cp311-macosx_11_0_x86_64.whl", "b-1-cp313-cp313-macosx_11_0_universal2.whl",
        "c-1-py3-none-any.whl"]
    assert [w.split("/")[-1] for w in tool.platform_wheels(m, "macos-arm64")] == [
        "a-1-cp311-cp311-macosx_11_0_universal2.whl", "b-1-cp313-cp313-macosx_11_0_universal2.whl",
        "c-1-py3-none-any.whl"]
    tool.check_one_wheel_per_project(m)
    m["wheels"].append("./wheels/c-2-py3-none-any.whl")
    with pytest.raises(tool.BuildError, match="two c wheels"):
        tool.check_one_wheel_per_project(m)


def test_requirements_pin_what_the_extension_bundles():
    """The two test environments run what the zips carry for their Python: SciPy / OpenCV,
    and on 3.11 the person detector's wheels (requirements-detector.txt)."""
    tool = _build_tool()
    m = tool.read_manifest()
    detector = _pins("requirements-detector.txt")
    for pins, py in ((dict(_pins("requirements-dev.txt"), **detector), "3.11"),
                     (_pins("requirements-313.txt"), "3.13")):
        bundled = {tool._wheel_project(w) for w in m["wheels"] if tool.installs_on(w, py)}
        for project, version in bundled:
            if py == "3.13" and project in detector:
                continue      # the detector's pure-Python / abi3 helpers, never imported on 3.13
            assert pins.get(project) == version, (py, project, version)
        assert not any(n.startswith("opencv-contrib") for n in pins), py
    assert {tool._wheel_project(w)[0] for w in m["wheels"] if tool.installs_on(w, "3.11")} >= set(detector)


def test_build_without_wheels_validates(tmp_path):
    import zipfile
    tool = _build_tool()
    if tool.find_blender_ext() is None:
        pytest.skip("Blender's blender_ext.py not found in the bpy package")
    log = []
    zips = tool.build(out_dir=str(tmp_path), no_wheels=True, log=log.append)
    assert [os.path.basename(z) for z in zips] == ["markerless_mocap-0.1.0-nowheels.zip"]
    assert any("Success" in line for line in log)      # `validate` output
    names = zipfile.ZipFile(zips[0]).namelist()
    for need in ("__init__.py", "blender_manifest.toml", "core/camera.py",
                 "operators/import_rig.py", "panels/main.py", "blender/props.py"):
        assert need in names
    for name in names:
        assert not name.startswith(("tests/", "tools/", "bench/", "docs/", ".git", "wheels/"))
        assert name not in ("cli.py", "_pkgalias.py", "Makefile") and "__pycache__" not in name


def test_menus_draw_registered_operators():
    addon = _pkgalias.load_addon()
    addon.register()
    try:
        seen = []

        class _Layout:
            def operator(self, idname, text=""):
                assert hasattr(bpy.types, "MOCAP_OT_" + idname.split(".")[1]), idname
                seen.append(idname)
        menu = type("M", (), {"layout": _Layout()})()
        addon._menu_import(menu, None)
        addon._menu_export(menu, None)
        assert seen == ["mocap.import_rig", "mocap.import_footage", "mocap.export_rig", "mocap.export_motion"]
    finally:
        addon.unregister()


def test_every_blender_test_runs_on_both_pythons():
    """A test file using bpy is in tests/conftest.py's BOTH_PYTHONS (whole, or some of its
    tests), so `make test` runs it on bpy 5.3 too; every entry names a real test.  Entries
    are file names without their layer folder (tests/core, tests/blender, tests/e2e), so no
    two test files may share a name."""
    import glob
    import re
    from conftest import BOTH_PYTHONS, LAYERS
    tests = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    paths = sorted(glob.glob(os.path.join(tests, "**", "test_*.py"), recursive=True))
    assert paths and all(os.path.relpath(os.path.dirname(p), tests) in LAYERS for p in paths), paths
    files = {os.path.basename(p): open(p).read() for p in paths}
    assert len(files) == len(paths), "two test files share a name"
    listed = {e.split("::")[0] for e in BOTH_PYTHONS}
    for name, text in files.items():
        if re.search(r"^\s*(import bpy|bpy = pytest.importorskip|pytest.importorskip\(\"bpy\"\))", text, re.M):
            assert name in listed, name
    for e in BOTH_PYTHONS:
        name, _, test = e.partition("::")
        assert name in files, e
        if test:
            assert re.search(rf"^def {re.escape(test)}\(", files[name], re.M), e


def test_layers_import_downwards_only():
    """operators/ never import another operator module (shared code lives in blender/);
    panels/ and headless/ never import operators/ (they name operators by bl_idname or call
    them through bpy.ops); blender/ and studio/ import neither operators/ nor panels/; core/
    imports no bpy and nothing above it.  Relative imports only."""
    import ast
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    up = {"operators": {"operators", "panels"}, "panels": {"operators"}, "headless": {"operators", "panels"},
          "blender": {"operators", "panels", "headless"}, "studio": {"operators", "panels", "headless"},
          "core": {"operators", "panels", "headless", "blender", "studio"}}
    bad = []
    for layer, forbidden in up.items():
        for name in sorted(os.listdir(os.path.join(root, layer))):
            if not name.endswith(".py"):
                continue
            path = f"{layer}/{name}"
            for node in ast.walk(ast.parse(open(os.path.join(root, layer, name)).read())):
                if isinstance(node, ast.Import):
                    mods = [a.name for a in node.names]
                    if layer == "core" and any(m.split(".")[0] in ("bpy", "mathutils", "bpy_extras") for m in mods):
                        bad.append((path, mods))
                    continue
                if not isinstance(node, ast.ImportFrom):
                    continue
                if node.level == 0:
                    if node.module.split(".")[0] == "markerless_mocap" or (
                            layer == "core" and node.module.split(".")[0] in ("bpy", "mathutils", "bpy_extras")):
                        bad.append((path, node.module))
                    continue
                if node.level == 1:     # the same package: an operator module importing another
                    if layer == "operators":
                        bad.append((path, "." + (node.module or ",".join(a.name for a in node.names))))
                    continue
                top = (node.module or "").split(".")[0]
                targets = {top} if top else {a.name for a in node.names}
                if targets & forbidden:
                    bad.append((path, "." * node.level + (node.module or ",".join(a.name for a in node.names))))
    assert bad == []
