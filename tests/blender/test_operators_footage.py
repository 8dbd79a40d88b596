"""mocap.import_footage (tiny mp4s written by OpenCV), footage matching, and the panels'
draw code against a recording stub layout, in background Blender (bpy module)."""

import cv2
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")


from markerless_mocap.core import calib_io  # noqa: E402
from markerless_mocap.core.camera import Camera  # noqa: E402
from markerless_mocap.core.errors import FootageError  # noqa: E402

W, H = 64, 48


def _write_rig(path, names=("camA", "camB")):
    cams = [Camera.look_at(n, eye=(4.0 * np.cos(a), 4.0 * np.sin(a), 1.5), target=(0, 0, 1),
                           size=(W, H), fx=60.0)
            for n, a in zip(names, np.linspace(0.0, np.pi, len(names)))]
    calib_io.save_toml(cams, str(path))
    return str(path)


def _write_mp4(path, n, fps=25.0, size=(W, H)):
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    assert w.isOpened()
    for i in range(n):
        w.write(np.full((size[1], size[0], 3), (i * 37) % 256, np.uint8))
    w.release()
    return str(path)


@pytest.fixture
def rig(scene, tmp_path):
    assert bpy.ops.mocap.import_rig(filepath=_write_rig(tmp_path / "rig.toml")) == {'FINISHED'}
    return scene


def _state(scene):
    objs = [o for o in bpy.data.objects if o.type == 'CAMERA']
    return (len(bpy.data.movieclips), scene.render.fps, scene.frame_end,
            sorted((o.name, o.mocap.footage_path, len(o.data.background_images)) for o in objs))


# ------------------------------------------------------------------ operator
def test_import_by_name_sets_clips_and_timing(rig, tmp_path):
    take = tmp_path / "take"
    take.mkdir()
    # Sorted order (a_camB, b_camA) disagrees with the rig order: matching must use names.
    _write_mp4(take / "a_camB.mp4", 6)
    _write_mp4(take / "b_camA.mp4", 6)
    assert bpy.ops.mocap.import_footage(directory=str(take)) == {'FINISHED'}
    scene = rig
    a, b = bpy.data.objects["camA"], bpy.data.objects["camB"]
    assert a.mocap.footage_path == str(take / "b_camA.mp4")
    assert b.mocap.footage_path == str(take / "a_camB.mp4")
    assert a.mocap.footage_frames == 6
    assert scene.render.fps == 25 and abs(scene.render.fps_base - 1.0) < 1e-6
    assert scene.frame_end - scene.frame_start + 1 == 6
    assert scene.mocap.footage_frames == 6 and scene.mocap.footage_fps == pytest.approx(25.0)
    for o in (a, b):
        assert o.data.show_background_images
        bg = o.data.background_images[0]
        assert bg.source == 'MOVIE_CLIP' and bg.clip is not None
        assert bpy.path.abspath(bg.clip.filepath) == o.mocap.footage_path
        assert bg.clip.frame_duration == 6
    # Re-import: clips and background images are reused, not duplicated.
    assert bpy.ops.mocap.import_footage(directory=str(take)) == {'FINISHED'}
    assert len(bpy.data.movieclips) == 2
    assert all(len(o.data.background_images) == 1 for o in (a, b))


def test_mismatched_frame_counts_name_the_camera_and_change_nothing(rig, tmp_path):
    take = tmp_path / "take"
    take.mkdir()
    _write_mp4(take / "camA.mp4", 6)
    _write_mp4(take / "camB.mp4", 4)
    before = _state(rig)
    with pytest.raises(RuntimeError) as info:
        bpy.ops.mocap.import_footage(directory=str(take))
    assert "camB" in str(info.value) and "frames" in str(info.value) and "Frame Offset" in str(info.value)
    assert _state(rig) == before
    bpy.data.objects["camA"].mocap.frame_offset = 2       # camA started 2 frames early: accepted
    assert bpy.ops.mocap.import_footage(directory=str(take)) == {'FINISHED'}
    assert rig.frame_end - rig.frame_start + 1 == 4


def test_footage_a_few_frames_shorter_sets_the_common_range(rig, tmp_path):
    """camB stopped 1 frame before camA (of 12): imported, the scene range is the 11 frames
    both have, the report says so; each camera keeps its own length for the tracker."""
    from markerless_mocap.operators.import_footage import import_footage, footage_paths
    take = tmp_path / "take"
    take.mkdir()
    _write_mp4(take / "camA.mp4", 12)
    _write_mp4(take / "camB.mp4", 11)
    _, _, _, notes = import_footage(rig, footage_paths(str(take)))
    assert len(notes) == 1 and "camA 12, camB 11" in notes[0] and "11 frames every camera has" in notes[0]
    assert rig.frame_end - rig.frame_start + 1 == 11
    assert bpy.data.objects["camA"].mocap.footage_frames == 12
    assert bpy.data.objects["camB"].mocap.footage_frames == 11


def test_mismatched_fps_is_an_error(rig, tmp_path):
    take = tmp_path / "take"
    take.mkdir()
    _write_mp4(take / "camA.mp4", 5, fps=25.0)
    _write_mp4(take / "camB.mp4", 5, fps=30.0)
    before = _state(rig)
    with pytest.raises(RuntimeError, match="fps"):
        bpy.ops.mocap.import_footage(directory=str(take))
    assert _state(rig) == before


def test_wrong_image_size_is_an_error(rig, tmp_path):
    take = tmp_path / "take"
    take.mkdir()
    _write_mp4(take / "camA.mp4", 5)
    _write_mp4(take / "camB.mp4", 5, size=(48, 64))         # portrait footage, landscape camera
    with pytest.raises(RuntimeError, match="camB.*rotated"):
        bpy.ops.mocap.import_footage(directory=str(take))
    assert len(bpy.data.movieclips) == 0


def test_a_proxy_at_half_resolution_fits_its_camera(rig, tmp_path):
    """camB's footage is the calibrated picture at half resolution: the camera object is
    updated to the footage's size (same view: K scaled as cv2.resize does), the other
    camera is untouched, and the report says what was done."""
    from markerless_mocap.blender import cameras as rc
    from markerless_mocap.operators.import_footage import import_footage, footage_paths
    before = {c.name: c for c in rc.read_rig(rig)}
    take = tmp_path / "take"
    take.mkdir()
    _write_mp4(take / "camA.mp4", 5)
    _write_mp4(take / "camB.mp4", 5, size=(W // 2, H // 2))
    _, _, _, notes = import_footage(rig, footage_paths(str(take)))
    assert len(notes) == 1 and "camB" in notes[0] and "scaled by 0.5" in notes[0]
    after = {c.name: c for c in rc.read_rig(rig)}
    assert after["camA"].size == (W, H) and np.allclose(after["camA"].K, before["camA"].K)
    assert after["camB"].size == (W // 2, H // 2)
    np.testing.assert_allclose(after["camB"].K, before["camB"].resized((W // 2, H // 2)).K, atol=1e-4)
    np.testing.assert_allclose(after["camB"].R, before["camB"].R, atol=1e-6)
    assert bpy.data.objects["camB"].mocap.footage_path == str(take / "camB.mp4")


def test_selected_files_and_sorted_order_fallback(rig, tmp_path):
    take = tmp_path / "take"
    take.mkdir()
    _write_mp4(take / "left.mp4", 5)
    _write_mp4(take / "right.mp4", 5)
    _write_mp4(take / "unused.mp4", 5)
    files = [{"name": "right.mp4"}, {"name": "left.mp4"}]
    assert bpy.ops.mocap.import_footage(directory=str(take), files=files) == {'FINISHED'}
    # No camera name in the file names: sorted order -> rig order.
    assert bpy.data.objects["camA"].mocap.footage_path == str(take / "left.mp4")
    assert bpy.data.objects["camB"].mocap.footage_path == str(take / "right.mp4")


def test_too_many_unnamed_files_is_an_error(rig, tmp_path):
    take = tmp_path / "take"
    take.mkdir()
    for n in ("x.mp4", "y.mp4", "z.mp4"):
        _write_mp4(take / n, 3)
    with pytest.raises(RuntimeError, match="camA"):
        bpy.ops.mocap.import_footage(directory=str(take))


def test_image_sequence_folders(rig, tmp_path):
    take = tmp_path / "take"
    for cam in ("camA", "camB"):
        d = take / cam
        d.mkdir(parents=True)
        for i in range(4):
            cv2.imwrite(str(d / "frame_{:04d}.png".format(i + 1)),
                        np.full((H, W, 3), 40 * i, np.uint8))
    assert bpy.ops.mocap.import_footage(directory=str(take), sequence_fps=24.0) == {'FINISHED'}
    a = bpy.data.objects["camA"]
    assert a.mocap.footage_path == str(take / "camA")
    clip = a.data.background_images[0].clip
    assert clip.source == 'SEQUENCE' and clip.frame_duration == 4
    assert rig.render.fps == 24 and rig.frame_end - rig.frame_start + 1 == 4


def test_an_image_sequence_with_a_video_takes_the_video_s_fps(rig, tmp_path):
    """One camera's footage a 25 fps video, the other's an image sequence (no rate of its
    own): the sequence plays at the video's rate, the dialog's sequence fps is not used."""
    take = tmp_path / "take"
    (take / "camB").mkdir(parents=True)
    _write_mp4(take / "camA.mp4", 4, fps=25.0)
    for i in range(4):
        cv2.imwrite(str(take / "camB" / "frame_{:04d}.png".format(i + 1)), np.full((H, W, 3), 40 * i, np.uint8))
    assert bpy.ops.mocap.import_footage(directory=str(take), sequence_fps=24.0) == {'FINISHED'}
    assert rig.render.fps == 25 and rig.mocap.footage_fps == pytest.approx(25.0)


def test_frame_offset_drives_the_clip(rig, tmp_path):
    take = tmp_path / "take"
    take.mkdir()
    _write_mp4(take / "camA.mp4", 5)
    _write_mp4(take / "camB.mp4", 5)
    bpy.ops.mocap.import_footage(directory=str(take))
    b = bpy.data.objects["camB"]
    b.mocap.frame_offset = 3
    assert b.data.background_images[0].clip.frame_offset == 3


def test_poll_without_rig(scene):
    assert not bpy.ops.mocap.import_footage.poll()
    with pytest.raises(RuntimeError, match="Import a camera rig first"):
        bpy.ops.mocap.import_footage(directory="/tmp")


# ------------------------------------------------------------------ matching (pure)
def test_match_footage_rules(addon):
    from markerless_mocap.blender.footage import match_footage
    m, how = match_footage(["cam1", "cam10"], ["/t/cam10.mp4", "/t/take_cam1.mp4"])
    assert how == "name" and m == {"cam1": "/t/take_cam1.mp4", "cam10": "/t/cam10.mp4"}
    m, how = match_footage(["c2", "c10"], ["/t/v10.mp4", "/t/v2.mp4"])
    assert how == "order" and m == {"c2": "/t/v2.mp4", "c10": "/t/v10.mp4"}   # natural order
    with pytest.raises(FootageError, match="'b'"):
        match_footage(["a", "b"], ["/t/a.mp4"])
    with pytest.raises(FootageError, match="import a camera rig"):
        match_footage([], ["/t/a.mp4"])


def test_empty_folder_is_an_error(addon, tmp_path):
    from markerless_mocap.blender.footage import list_footage
    with pytest.raises(FootageError, match="no video file"):
        list_footage(tmp_path)
    with pytest.raises(FootageError, match="does not exist"):
        list_footage(tmp_path / "missing")


# ------------------------------------------------------------------ panels
class StubLayout:
    """Records the calls a panel's draw() makes; checks ``prop`` names exist."""

    def __init__(self, log):
        self.log = log
        self.enabled = True
        self.active = True
        self.alert = False
        self.use_property_split = False
        self.use_property_decorate = False

    def _child(self, *a, **k):
        return StubLayout(self.log)

    row = column = box = split = column_flow = grid_flow = _child

    def label(self, text="", icon='NONE', **k):
        self.log.append(("label", text))

    def operator(self, idname, text="", icon='NONE', **k):
        assert hasattr(bpy.types, "MOCAP_OT_" + idname.split(".")[1]), idname
        self.log.append(("operator", idname))
        return type("OpProps", (), {})()

    def prop(self, data, name, **k):
        if name.startswith('["'):                    # a custom property
            assert name[2:-2] in data.keys(), name
        else:
            assert name in data.bl_rna.properties, name
        self.log.append(("prop", name))

    def separator(self, **k):
        pass

    def progress(self, text="", factor=0.0, type='BAR', **k):
        assert 0.0 <= factor <= 1.0 and type in ('BAR', 'RING')
        self.log.append(("progress", text))


def _draw_all(addon, scene):
    from markerless_mocap.panels import main as panels
    log = []
    ctx = type("Ctx", (), {"scene": scene})()
    for cls in panels.CLASSES:
        assert cls.bl_category == "Mocap" and cls.bl_space_type == 'VIEW_3D'
        fake = type("P", (), {"layout": StubLayout(log)})()
        cls.draw(fake, ctx)
    return log


def test_panels_draw_empty_scene(scene, addon):
    log = _draw_all(addon, scene)
    labels = [t for kind, t in log if kind == "label"]
    assert "Import a camera rig first" in labels
    ops = [t for kind, t in log if kind == "operator"]
    assert "mocap.import_rig" in ops and "mocap.import_footage" in ops
    # Operators not registered (later steps) are drawn as greyed labels, not buttons.
    for idname, text in (("mocap.track", "Track"), ("mocap.build_body", "Build Body"),
                         ("mocap.export_motion", "Export Motion")):
        if hasattr(bpy.types, "MOCAP_OT_" + idname.split(".")[1]):
            assert idname in ops
        else:
            assert idname not in ops and text + " (not available)" in labels


def test_panels_draw_populated_scene(rig, addon, tmp_path):
    from markerless_mocap.panels import main as panels
    log = _draw_all(addon, rig)
    assert any(t == "2 cameras, {}x{}".format(W, H) for k, t in log if k == "label")
    assert any(t == "no footage for camA, camB" for k, t in log if k == "label")
    take = tmp_path / "take"
    take.mkdir()
    _write_mp4(take / "camA.mp4", 5)
    _write_mp4(take / "camB.mp4", 5)
    bpy.ops.mocap.import_footage(directory=str(take))
    rig.mocap.tracked_frames = 5
    rig.mocap.last_residual = 1.25
    rig.mocap.lost_frames = "3-4"
    log = _draw_all(addon, rig)
    labels = [t for k, t in log if k == "label"]
    assert "2 cameras, 5 frames at 25 fps" in labels
    assert "5 frames tracked, residual 1.25 px" in labels
    assert "Lost: 3-4" in labels
    assert ("prop", "frame_offset") in log and ("prop", "model_variant") in log
    assert panels.operator_class_name("mocap.import_rig") == "MOCAP_OT_import_rig"
    assert panels.operator_available("mocap.import_rig")
    assert not panels.operator_available("mocap.no_such_operator")


def test_plates_in_the_ui(rig, addon, tmp_path):
    """Import Footage fills each camera's Plate field from the studio layout; the field is what
    Track reads, Use Plates off reads none, a missing plate names its camera; the Footage and
    Track panels draw the plate fields and the silhouette switches, and Track's job carries them."""
    from markerless_mocap.blender.rig_io import rig_objects
    from markerless_mocap.blender.take_inputs import read_inputs
    take = tmp_path / "take"
    (take / "videos").mkdir(parents=True)
    (take / "plates").mkdir()
    for n in ("camA", "camB"):
        _write_mp4(take / "videos" / f"{n}.mp4", 5)
    _write_mp4(take / "plates" / "camA.mp4", 3)          # camB has no plate
    assert bpy.ops.mocap.import_footage(directory=str(take / "videos")) == {'FINISHED'}
    a, b = rig_objects(rig)
    assert a.mocap.plate_path == str(take / "plates" / "camA.mp4") and b.mocap.plate_path == ""
    assert read_inputs(rig).plates == [str(take / "plates" / "camA.mp4"), None]
    other = _write_mp4(tmp_path / "other_plate.mp4", 3)
    b.mocap.plate_path = other
    assert read_inputs(rig).plates[1] == other
    rig.mocap.use_plates = False
    assert read_inputs(rig).plates == [None, None]
    rig.mocap.use_plates = True
    b.mocap.plate_path = str(tmp_path / "gone.mp4")
    with pytest.raises(FootageError, match="camB"):
        read_inputs(rig)
    log = _draw_all(addon, rig)
    props = [t for k, t in log if k == "prop"]
    assert props.count("plate_path") == 2 and "use_plates" in props
    assert "use_model_prior" in props and "segmenter" in props and "use_floor_test" in props
