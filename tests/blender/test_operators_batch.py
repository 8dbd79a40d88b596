"""The Batch section's operators (blender.batch): a manifest's takes and their status, a done
take imported from its take.blend, and a batch started in a background process (the batch's
own Python: this test environment's, which has bpy and dask[distributed])."""
import json
import os
import sys

import pytest

bpy = pytest.importorskip("bpy")

from markerless_mocap.core import batch as B  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DEMO = os.path.join(ROOT, "data", "demo_take")


def _manifest(tmp_path):
    vids = ", ".join(f'"{os.path.join(DEMO, "videos", c + ".mp4")}"' for c in ("cam01", "cam02", "cam03", "cam05"))
    path = tmp_path / "shoot.toml"
    path.write_text(f"""[defaults]
calib = "{os.path.join(DEMO, 'calib.toml')}"
videos = [{vids}]
init = "{os.path.join(DEMO, 'gt', 'init_joints.json')}"
frames = "0:2"
work_actor_px = 150
no_report = true

[[take]]
name = "done_take"

[[take]]
name = "broken"
videos = ["nowhere/cam01.mp4"{vids[vids.index(","):]}]
""")
    return str(path)


def _fake_done(scene, take):
    """The outputs of a finished take: a take.blend with an armature and a camera, the other
    required files, and report.json stamped with the take's fingerprint."""
    tmp = B.work_folder(take)
    arm = bpy.data.objects.new("Body", bpy.data.armatures.new("Body"))
    cam = bpy.data.objects.new("cam01", bpy.data.cameras.new("cam01"))
    for o in (arm, cam):
        scene.collection.objects.link(o)
    bpy.ops.wm.save_as_mainfile(filepath=os.path.join(tmp, "take.blend"), copy=True)
    for o in (arm, cam):
        bpy.data.objects.remove(o)
    for n in ("take.trc", "take.bvh"):
        open(os.path.join(tmp, n), "w").write("x")
    with open(os.path.join(tmp, "report.json"), "w") as f:
        json.dump({"frames": 2, "lost": [], "seconds_per_frame": 1.5}, f)
    B.stamp_report(tmp, take, B.take_inputs(take))
    B.commit_folder(tmp, take.out)


def test_batch_lists_imports_and_runs_in_the_background(scene, tmp_path):
    from markerless_mocap.blender import batch as bb
    m = scene.mocap
    assert not bpy.ops.mocap.batch_load.poll()                          # no manifest yet
    m.batch_manifest = _manifest(tmp_path)
    takes = B.load_manifest(m.batch_manifest)
    _fake_done(scene, takes[0])
    assert bpy.ops.mocap.batch_load() == {'FINISHED'}
    assert [(t.name, s) for t, s, _ in bb.rows()] == [("done_take", "done"), ("broken", "missing input")]
    # a done take comes in as a collection of its name
    assert bpy.ops.mocap.batch_import(take="done_take") == {'FINISHED'}
    coll = bpy.data.collections["done_take"]
    assert sorted(o.type for o in coll.objects) == ["ARMATURE", "CAMERA"]
    with pytest.raises(RuntimeError, match="not done"):
        bpy.ops.mocap.batch_import(take="broken")
    # the batch in the background: the done take skipped, the broken one reported
    m.batch_python = sys.executable
    m.batch_workers = 1
    assert bpy.ops.mocap.batch_start() == {'FINISHED'}
    assert bb.running() or bb.wait(0) is not None
    assert not bpy.ops.mocap.batch_start.poll()                         # one at a time
    code = bb.wait(timeout=240)
    log = open(bb.log_file()).read()
    assert code == 1, log
    assert "done_take: already done (same inputs and settings), skipped" in log
    assert "nowhere/cam01.mp4" in log and bb.state_text().startswith("Finished: some takes failed")
    summary = json.load(open(tmp_path / "shoot_summary.json"))
    assert {r["take"]: r["status"] for r in summary["takes"]} == {"done_take": "skipped", "broken": "failed"}
    assert not bpy.ops.mocap.batch_stop.poll()


def test_batch_python_and_manifest_errors(scene, tmp_path):
    from markerless_mocap.blender import batch as bb
    from markerless_mocap.core.errors import MocapInputError
    with pytest.raises(MocapInputError, match="is not a file"):
        bb.batch_python(str(tmp_path / "nope"))
    kind, exe = bb.batch_python(sys.executable)
    assert kind == "python" and exe == sys.executable
    cmd, env = bb.batch_command(str(tmp_path / "x.toml"), sys.executable, 3)
    assert cmd[:2] == [sys.executable, "-c"] and env == {}
    assert cmd[-5:] == [bb.ROOT, "batch", str(tmp_path / "x.toml"), "--workers", "3"]
    bad = tmp_path / "bad.toml"
    bad.write_text("[[take]]\nname = 'a'\n")
    scene.mocap.batch_manifest = str(bad)
    with pytest.raises(RuntimeError, match="no calib"):
        bpy.ops.mocap.batch_load()
    assert bb.rows() == [] and "no calib" in bb.load_error()
