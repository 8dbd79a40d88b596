"""mocap.import_rig / mocap.export_rig in background Blender (bpy module)."""
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")


from markerless_mocap.core import calib_io  # noqa: E402

DATA = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data", "calib")   # tests/data
POSE2SIM = os.path.join(DATA, "pose2sim_m.toml")
BROKEN = os.path.join(DATA, "broken_syntax.toml")
NO_ROT = os.path.join(DATA, "missing_rotation.toml")
ANIPOSE_MM = os.path.join(DATA, "anipose_mm.toml")
INTRI = os.path.join(DATA, "easymocap", "intri.yml")
EXTRI = os.path.join(DATA, "easymocap", "extri.yml")


def _rig_cameras():
    return sorted(o.name for o in bpy.data.objects if o.type == 'CAMERA')


def _snapshot():
    return sorted((o.name, o.type, tuple(round(v, 9) for row in o.matrix_world for v in row),
                   round(o.data.lens, 9) if o.type == 'CAMERA' else None)
                  for o in bpy.data.objects), len(bpy.data.cameras), len(bpy.data.collections)


def _project_all(cams, X):
    return {c.name: c.project(X) for c in cams}


def test_import_creates_cameras(scene):
    assert bpy.ops.mocap.import_rig(filepath=POSE2SIM) == {'FINISHED'}
    assert _rig_cameras() == ["cam01", "cam02"]
    coll = bpy.data.collections[scene.mocap.rig_collection]
    assert sorted(o.name for o in coll.objects) == ["cam01", "cam02"]
    assert scene.mocap.calibration_path == POSE2SIM
    # The Blender camera sees what the calibration's camera sees (camera centre).
    cams = calib_io.load_calibration(POSE2SIM)
    for c in cams:
        loc = np.array(bpy.data.objects[c.name].matrix_world.translation)
        assert np.allclose(loc, c.center, atol=1e-5)


def test_reimport_does_not_duplicate(scene):
    bpy.ops.mocap.import_rig(filepath=POSE2SIM)
    n_obj, n_cam, n_coll = len(bpy.data.objects), len(bpy.data.cameras), len(bpy.data.collections)
    bpy.data.objects["cam01"].location = (10.0, 0.0, 0.0)   # re-import restores it
    assert bpy.ops.mocap.import_rig(filepath=POSE2SIM) == {'FINISHED'}
    assert (len(bpy.data.objects), len(bpy.data.cameras), len(bpy.data.collections)) == \
        (n_obj, n_cam, n_coll)
    c = [c for c in calib_io.load_calibration(POSE2SIM) if c.name == "cam01"][0]
    assert np.allclose(np.array(bpy.data.objects["cam01"].matrix_world.translation), c.center,
                       atol=1e-5)


@pytest.mark.parametrize("bad", [BROKEN, NO_ROT, "/nonexistent/dir/rig.toml"])
def test_bad_file_reports_and_leaves_scene_unchanged(scene, bad):
    bpy.ops.mocap.import_rig(filepath=POSE2SIM)
    before = _snapshot()
    with pytest.raises(RuntimeError) as info:
        bpy.ops.mocap.import_rig(filepath=bad)
    assert os.path.basename(bad) in str(info.value)
    assert _snapshot() == before
    assert scene.mocap.calibration_path == POSE2SIM


def test_bad_file_on_empty_scene_creates_nothing(scene):
    with pytest.raises(RuntimeError, match="broken_syntax.toml"):
        bpy.ops.mocap.import_rig(filepath=BROKEN)
    assert len(bpy.data.objects) == 0 and len(bpy.data.collections) == 0


def test_export_import_round_trip(scene, tmp_path):
    bpy.ops.mocap.import_rig(filepath=ANIPOSE_MM)         # millimetres, auto-detected
    out = str(tmp_path / "rig.toml")
    assert bpy.ops.mocap.export_rig(filepath=out) == {'FINISHED'}
    a = calib_io.load_calibration(ANIPOSE_MM)
    b = calib_io.load_calibration(out)
    assert [c.name for c in b] == [c.name for c in a]
    X = np.random.default_rng(3).uniform(-1.0, 1.0, size=(20, 3)) + [0.0, 0.0, 1.0]
    pa, pb = _project_all(a, X), _project_all(b, X)
    for name in pa:
        assert np.abs(pa[name] - pb[name]).max() < 1e-6
    for ca, cb in zip(a, b):
        assert tuple(ca.size) == tuple(cb.size)
        assert np.allclose(ca.dist, cb.dist)
    # Re-importing the exported file updates the same objects.
    n = len(bpy.data.objects)
    assert bpy.ops.mocap.import_rig(filepath=out) == {'FINISHED'}
    assert len(bpy.data.objects) == n
    assert not [f for f in os.listdir(tmp_path) if f != "rig.toml"]   # atomic, no leftovers


def test_fisheye_rig_round_trip(scene, tmp_path):
    """An anipose fisheye camera imported into Blender and exported again keeps its lens
    model: the same pixels as the file's camera for points across its field."""
    FISH = os.path.join(DATA, "fisheye.toml")
    assert bpy.ops.mocap.import_rig(filepath=FISH) == {'FINISHED'}
    from markerless_mocap.blender import cameras as rc
    (back,) = rc.read_rig(scene)
    (ref,) = calib_io.load_calibration(FISH)
    assert back.fisheye and np.allclose(back.dist, ref.dist)
    out = str(tmp_path / "rig.toml")
    assert bpy.ops.mocap.export_rig(filepath=out) == {'FINISHED'}
    (exp,) = calib_io.load_calibration(out)
    X = np.array([[1.5, -0.9, 1.0], [0.2, 0.1, 2.0], [-2.0, 1.0, 0.8]])
    assert exp.fisheye and np.abs(exp.project(X) - ref.project(X)).max() < 1e-6


def test_a_second_scene_gets_its_own_rig_collection(scene):
    """Another scene of the file already has a "Mocap Rig": this scene's rig goes into its
    own collection (Blender names it "Mocap Rig.001"), which the scene remembers, so
    importing again (rig or footage) reuses it instead of adding collections, and the first
    scene's cameras are left alone."""
    first = scene
    assert bpy.ops.mocap.import_rig(filepath=POSE2SIM) == {'FINISHED'}
    loc = np.array(bpy.data.objects["cam01"].matrix_world.translation)
    second = bpy.data.scenes.new("Take 2")
    with bpy.context.temp_override(scene=second):
        assert bpy.ops.mocap.import_rig(filepath=ANIPOSE_MM) == {'FINISHED'}
        name = second.mocap.rig_collection
        assert name != first.mocap.rig_collection and name in [c.name for c in second.collection.children]
        n = len(bpy.data.collections)
        assert bpy.ops.mocap.import_rig(filepath=ANIPOSE_MM) == {'FINISHED'}
        assert len(bpy.data.collections) == n and second.mocap.rig_collection == name
    from markerless_mocap.blender.rig_io import rig_objects
    assert {o.name for o in rig_objects(second)}.isdisjoint(o.name for o in rig_objects(first))
    np.testing.assert_allclose(np.array(bpy.data.objects["cam01"].matrix_world.translation), loc)


def test_export_follows_a_camera_moved_in_blender(scene, tmp_path):
    bpy.ops.mocap.import_rig(filepath=POSE2SIM)
    obj = bpy.data.objects["cam02"]
    obj.location = (1.0, 2.0, 3.0)
    bpy.context.view_layer.update()
    out = str(tmp_path / "moved.toml")
    bpy.ops.mocap.export_rig(filepath=out)
    cam = [c for c in calib_io.load_calibration(out) if c.name == "cam02"][0]
    assert np.allclose(cam.center, [1.0, 2.0, 3.0], atol=1e-5)


def test_easymocap_pair_with_sibling_and_explicit(scene):
    # The sibling extri.yml is found from intri.yml; the size must be given.
    with pytest.raises(RuntimeError, match="image size"):
        bpy.ops.mocap.import_rig(filepath=INTRI)
    assert len(bpy.data.objects) == 0
    assert bpy.ops.mocap.import_rig(filepath=INTRI, image_width=1920,
                                    image_height=1080) == {'FINISHED'}
    assert _rig_cameras() == ["01", "02"]
    assert bpy.ops.mocap.import_rig(filepath=EXTRI, extra_filepath=INTRI, image_width=1920,
                                    image_height=1080) == {'FINISHED'}
    assert _rig_cameras() == ["01", "02"]


def test_units_option(scene):
    bpy.ops.mocap.import_rig(filepath=ANIPOSE_MM, units='MM')
    loc_mm = {o.name: np.array(o.matrix_world.translation) for o in bpy.data.objects}
    bpy.ops.mocap.import_rig(filepath=ANIPOSE_MM, units='AUTO')
    for o in bpy.data.objects:
        assert np.allclose(np.array(o.matrix_world.translation), loc_mm[o.name], atol=1e-6)
    assert max(np.linalg.norm(v) for v in loc_mm.values()) < 50.0   # metres in Blender


def test_polls(scene):
    assert bpy.ops.mocap.import_rig.poll()
    assert not bpy.ops.mocap.export_rig.poll()
    with pytest.raises(RuntimeError, match="Import a camera rig first"):
        bpy.ops.mocap.export_rig(filepath="/tmp/never_written.toml")
    assert not os.path.exists("/tmp/never_written.toml")
    bpy.ops.mocap.import_rig(filepath=POSE2SIM)
    assert bpy.ops.mocap.export_rig.poll()


def test_functions_raise_mocap_errors(scene, addon, tmp_path):
    from markerless_mocap.core.errors import MocapInputError
    from markerless_mocap.blender.rig_io import export_rig_file
    from markerless_mocap.blender.rig_io import import_rig_files
    with pytest.raises(MocapInputError, match="no rig camera"):
        export_rig_file(scene, tmp_path / "x.toml")
    with pytest.raises(MocapInputError, match="missing_rotation.toml"):
        import_rig_files(scene, NO_ROT)
    objs = import_rig_files(scene, POSE2SIM)
    assert [o.name for o in objs] == ["cam01", "cam02"]
    cams = export_rig_file(scene, tmp_path / "x.toml")
    assert [c.name for c in cams] == ["cam01", "cam02"]
