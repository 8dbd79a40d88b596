"""Packaging: build the extension zip users download for this machine's platform (with its
wheels: SciPy for Python 3.11 and 3.13, OpenCV, the person detector's mediapipe and its needs
for 3.11), install it into bpy through Blender's own extension installer
(``bpy.ops.extensions.package_install_files``), enable it, and run the pipeline (import rig
-> import footage -> build body -> initialise -> track) through the *installed* package's
operators (``bl_ext.user_default.markerless_mocap``) on the tiny take; then the installed
``core.detector``: available on 3.11, where one detection runs on the demo take's first frame
of cam01, unavailable on 3.13.

Run under each test environment (bpy 4.5 on Python 3.11, bpy 5.3 on Python 3.13: ``make
test``), the same zip is installed by each Blender, whose installer keeps the wheels of its
own Python: the test checks it installs exactly those ``build_extension.installs_on`` names
(on 3.13 no cp311 wheel, so no mediapipe, but the detector's pure-Python / abi3 helpers).

The install runs in a child process that sees no site-packages but bpy and NumPy (``python
-S`` and a folder of links to those two, NumPy being what Blender bundles), so SciPy,
OpenCV and mediapipe can only come from the wheels the zip carries. Its Blender user
resources point at a temporary folder (``BLENDER_USER_RESOURCES``), so the user's own
extensions are never touched and the installed package is the only ``markerless_mocap`` in
that process.

The wheels are downloaded into ``./wheels`` by ``tools/build_extension.py`` the first time
(about 190 MB for linux-x64, pip's cache helps after that); the build itself takes seconds.
About 25 s on either Python here (2 cores).
"""
import importlib.util
import json
import os
import platform
import subprocess
import sys
import sysconfig
import textwrap
import zipfile

import pytest

pytest.importorskip("bpy")

from test_operators_body import tiny_take  # noqa: E402  (shared tiny take, rendered once)

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PKG = "bl_ext.user_default.markerless_mocap"
#: the platform zip (built once for the module, ~16 s) and a Blender run of the installed
#: extension (~20 s)
pytestmark = pytest.mark.slow

CHILD = textwrap.dedent('''
    import json, os, sys
    zip_path, take, out, site, video = sys.argv[1:6]
    sys.path.insert(0, site)          # bpy and NumPy only: SciPy and OpenCV must come from the zip
    res = {"steps": []}
    try:
        import bpy
        assert "markerless_mocap" not in sys.modules
        r = bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                                    enable_on_install=True)
        res["install"] = sorted(r)
        cls = bpy.types.MOCAP_OT_track
        res["track_module"] = cls.__module__
        res["has_scene_settings"] = hasattr(bpy.types.Scene, "mocap")
        res["installed_dir"] = os.path.dirname(sys.modules["{pkg}"].__file__)
        import cv2, numpy, scipy
        res["modules"] = {m.__name__: [m.__version__, m.__file__] for m in (scipy, cv2, numpy)}
        res["operators"] = sorted(n for n in dir(bpy.types) if n.startswith("MOCAP_OT_"))
        bpy.ops.wm.read_homefile(use_empty=True)
        scene = bpy.context.scene
        init = os.path.join(take, "gt", "init_joints.json")
        res["steps"].append(sorted(bpy.ops.mocap.import_rig(filepath=os.path.join(take, "calib.toml"))))
        res["steps"].append(sorted(bpy.ops.mocap.import_footage(directory=os.path.join(take, "videos"))))
        res["steps"].append(sorted(bpy.ops.mocap.build_body(proportions='FILE', filepath=init)))
        res["steps"].append(sorted(bpy.ops.mocap.initialise(source='FILE', filepath=init)))
        res["steps"].append(sorted(bpy.ops.mocap.track()))
        obj = scene.mocap.body_object
        act = obj.animation_data.action
        res["tracked_frames"] = scene.mocap.tracked_frames
        res["action"] = act.name
        res["action_frames"] = list(act["mocap_frames"])
        res["frame_start"] = scene.frame_start
        res["cones"] = len([c for c in obj.children if "mocap_cone" in c])
        # the person detector: mediapipe and its needs from the zip on Python 3.11, absent on 3.13
        import glob, importlib, time
        det = importlib.import_module("{pkg}.core.detector")
        res["detector_available"] = det.available()
        res["detector_reason"] = det.unavailable_reason()
        res["local_dists"] = sorted(os.path.basename(p).split("-")[0].lower().replace("_", "-")
                                    for p in glob.glob(os.path.join(os.environ["BLENDER_USER_RESOURCES"],
                                                       "extensions", ".local", "lib", "python*",
                                                       "site-packages", "*.dist-info")))
        if det.available():
            import google.protobuf, matplotlib, mediapipe, PIL
            res["detector_modules"] = {m.__name__: m.__file__ for m in (mediapipe, google.protobuf, matplotlib, PIL)}
            cap = cv2.VideoCapture(video)
            ok, img = cap.read()
            cap.release()
            assert ok, video
            t = time.perf_counter()
            with det.PersonDetector(video=False) as d:
                found = d.detect(img)
            res["detection"] = {"seconds": time.perf_counter() - t, "image": list(img.shape),
                                "keypoints": None if found.keypoints is None else list(found.keypoints.shape),
                                "mask": list(found.mask.shape)}
        import addon_utils
        addon_utils.disable("{pkg}")
        res["unregistered"] = not hasattr(bpy.types, "MOCAP_OT_track")
    except Exception as e:
        import traceback
        res["error"] = traceback.format_exc()
    with open(out, "w") as f:
        json.dump(res, f)
    sys.stdout.flush()
    os._exit(0)      # bpy module: never run its static destructors
''').replace("{pkg}", PKG)


def _build_tool():
    spec = importlib.util.spec_from_file_location(
        "build_extension", os.path.join(ROOT, "tools", "build_extension.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def this_platform():
    """This machine as a Blender platform name (``linux-x64``, ...), or None."""
    system = {"Linux": "linux", "Windows": "windows", "Darwin": "macos"}.get(platform.system())
    machine = {"x86_64": "x64", "AMD64": "x64", "arm64": "arm64", "aarch64": "arm64"}.get(platform.machine())
    return f"{system}-{machine}" if system and machine else None


def bpy_only_site(tmp_path):
    """A folder holding links to bpy and NumPy (and their dist-info / bundled libraries) of
    this environment's site-packages, nothing else."""
    purelib = sysconfig.get_paths()["purelib"]
    site = tmp_path / "site"
    site.mkdir()
    for name in os.listdir(purelib):
        if name.split("-")[0].split(".")[0].lower() in ("bpy", "numpy"):
            os.symlink(os.path.join(purelib, name), site / name)
    return site


@pytest.fixture(scope="module")
def platform_zip(tmp_path_factory):
    tool = _build_tool()
    plat = this_platform()
    if plat not in tool.read_manifest()["platforms"]:
        pytest.skip(f"no extension zip is built for this platform ({plat})")
    if tool.find_blender_ext() is None:
        pytest.skip("Blender's blender_ext.py not found in the bpy package")
    log = []
    zips = tool.build(out_dir=str(tmp_path_factory.mktemp("dist")), platforms=[plat], log=log.append)
    assert [os.path.basename(z) for z in zips] == [f"markerless_mocap-0.1.0-{plat.replace('-', '_')}.zip"]
    return zips[0]


def test_platform_zip_carries_both_pythons_wheels(platform_zip):
    tool = _build_tool()
    plat = this_platform()
    wheels = sorted(os.path.basename(w) for w in tool.wheels_for(tool.read_manifest(), [plat]))
    assert tool.zip_wheels(platform_zip) == wheels
    assert {tool._wheel_python(w) for w in wheels if w.startswith("scipy-")} == {"3.11", "3.13"}
    # the person detector for Python 3.11 (Blender 4.2-5.0) only: mediapipe 0.10.14 has no cp313
    assert [tool._wheel_python(w) for w in wheels if w.startswith("mediapipe-")] == ["3.11"]
    assert not any(tool.installs_on(w, "3.13") for w in wheels if w.startswith("mediapipe-"))
    assert os.path.getsize(platform_zip) < tool.MAX_ZIP_MB * 1e6
    with zipfile.ZipFile(platform_zip) as zf:
        manifest = zf.read("blender_manifest.toml").decode()
    generated = tool.tomllib.loads(manifest)["build"]["generated"]
    assert generated["platforms"] == [plat] and sorted(os.path.basename(w) for w in generated["wheels"]) == wheels


def test_installed_extension_runs_the_pipeline(platform_zip, tmp_path):
    take = tiny_take()
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    out = tmp_path / "result.json"
    user = tmp_path / "user"
    user.mkdir()
    site = bpy_only_site(tmp_path)
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(user))
    env.pop("PYTHONPATH", None)
    video = os.path.join(ROOT, "data", "demo_take", "videos", "cam01.mp4")
    r = subprocess.run([sys.executable, "-S", str(script), platform_zip, take, str(out), str(site), video],
                       capture_output=True, text=True, timeout=300, env=env, cwd=str(tmp_path))
    assert out.exists(), r.stderr[-3000:] + r.stdout[-3000:]
    res = json.loads(out.read_text())
    assert "error" not in res, res["error"]
    assert res["install"] == ["FINISHED"]
    assert res["track_module"] == PKG + ".operators.track"
    assert res["installed_dir"].startswith(str(user))          # the installed copy, not the repo
    assert res["has_scene_settings"]
    for op in ("MOCAP_OT_import_rig", "MOCAP_OT_import_footage", "MOCAP_OT_build_body",
               "MOCAP_OT_initialise", "MOCAP_OT_track", "MOCAP_OT_export_rig"):
        assert op in res["operators"]
    # SciPy and OpenCV from the wheels Blender's installer picked for this Python; NumPy Blender's
    tool = _build_tool()
    py = "{}.{}".format(*sys.version_info[:2])
    installed = [w for w in tool.platform_wheels(tool.read_manifest(), this_platform())
                 if tool.installs_on(w, py)]
    want = dict(tool._wheel_project(w) for w in installed)
    mods = res["modules"]
    assert mods["scipy"][0] == want["scipy"] and mods["scipy"][1].startswith(str(user))
    assert want["opencv-python-headless"].startswith(mods["cv2"][0]) and mods["cv2"][1].startswith(str(user))
    assert mods["numpy"][1].startswith(str(site))
    # Blender's installer took exactly the wheels build_extension.installs_on predicts for this
    # Python: on 3.11 mediapipe and all it needs, on 3.13 no cp311 wheel (no mediapipe,
    # matplotlib, Pillow...), only the pure-Python / abi3 ones, which the add-on never imports there
    assert res["local_dists"] == sorted(want), (res["local_dists"], sorted(want))
    if py == "3.11":
        assert "mediapipe" in want and res["detector_available"], res["detector_reason"]
        for name, path in res["detector_modules"].items():
            assert path.startswith(str(user)), (name, path)
        d = res["detection"]
        # the demo take's first frame of cam01 shows the actor: the shipped model finds him
        assert d["mask"] == d["image"][:2] and d["keypoints"] == [33, 3], d
    else:
        assert "mediapipe" not in want and not res["detector_available"]
        assert "mediapipe" in res["detector_reason"] and "detection" not in res
    assert res["steps"] == [["FINISHED"]] * 5
    n = json.loads(open(os.path.join(take, "take.json")).read())["frames"]
    assert res["tracked_frames"] == n
    assert res["action_frames"] == list(range(res["frame_start"], res["frame_start"] + n))
    assert res["cones"] == 17
    assert res["unregistered"]
