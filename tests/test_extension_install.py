"""Packaging: build the extension zip (without wheels: the test venv has SciPy and OpenCV),
install it into bpy through Blender's extension system, enable it, and run the pipeline
(import rig -> import footage -> build body -> initialise -> track) through the *installed*
package's operators (``bl_ext.user_default.markerless_mocap``) on the tiny take.

The install runs in a child process whose Blender user resources point at a temporary
folder (``BLENDER_USER_RESOURCES``), so the user's own extensions are never touched and the
installed package is the only ``markerless_mocap`` in that process.
"""
import json
import os
import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("bpy")

from test_operators_body import tiny_take  # noqa: E402  (shared tiny take, rendered once)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = "bl_ext.user_default.markerless_mocap"

CHILD = textwrap.dedent('''
    import json, os, sys
    import bpy
    zip_path, take, out = sys.argv[1:4]
    res = {"steps": []}
    try:
        assert "markerless_mocap" not in sys.modules
        r = bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                                    enable_on_install=True)
        res["install"] = sorted(r)
        cls = bpy.types.MOCAP_OT_track
        res["track_module"] = cls.__module__
        res["has_scene_settings"] = hasattr(bpy.types.Scene, "mocap")
        res["installed_dir"] = os.path.dirname(sys.modules["{pkg}"].__file__)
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


def test_installed_extension_runs_the_pipeline(tmp_path):
    take = tiny_take()
    dist = tmp_path / "dist"
    r = subprocess.run([sys.executable, os.path.join(ROOT, "tools", "build_extension.py"), "--no-wheels",
                        "--out-dir", str(dist)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr + r.stdout
    zips = sorted(dist.glob("*.zip"))
    assert len(zips) == 1 and zips[0].name.endswith("-nowheels.zip")
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    out = tmp_path / "result.json"
    user = tmp_path / "user"
    user.mkdir()
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(user))
    env.pop("PYTHONPATH", None)
    r = subprocess.run([sys.executable, str(script), str(zips[0]), take, str(out)], capture_output=True,
                       text=True, timeout=240, env=env, cwd=str(tmp_path))
    assert out.exists(), r.stderr[-3000:] + r.stdout[-3000:]
    res = json.loads(out.read_text())
    assert "error" not in res, res["error"]
    assert res["install"] == ["FINISHED"]
    assert res["track_module"] == PKG + ".operators.track"
    assert res["installed_dir"].startswith(str(user))          # the installed copy, not the repo
    assert res["has_scene_settings"]
    assert res["steps"] == [["FINISHED"]] * 5
    n = json.loads(open(os.path.join(take, "take.json")).read())["frames"]
    assert res["tracked_frames"] == n
    assert res["action_frames"] == list(range(res["frame_start"], res["frame_start"] + n))
    assert res["cones"] == 17
    assert res["unregistered"]
