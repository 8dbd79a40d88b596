import os
import shutil
import warnings

import numpy as np
import pytest

from markerless_mocap.core.calib_io import load_calibration, save_toml
from markerless_mocap.core.camera import Camera, look_at_rotation, rodrigues
from markerless_mocap.core.errors import CalibrationError

DATA = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data", "calib")   # tests/data


def p(*names):
    return os.path.join(DATA, *names)


def _looks_at(cam, target=(0.0, 0.0, 1.0), tol_px=2.0):
    """The hand-made rigs look at (0, 0, 1) from ~5 m: it must project on the principal point."""
    uv = cam.project(np.array([target]))[0]
    assert cam.in_front(np.array([target]))[0]
    assert np.hypot(uv[0] - cam.cx, uv[1] - cam.cy) < tol_px, (cam.name, uv)
    # world up (+z) is up in the image
    assert cam.project(np.array([[target[0], target[1], target[2] + 0.5]]))[0, 1] < uv[1] - 20


def test_pose2sim_toml_metres_4_distortions():
    cams = load_calibration(p("pose2sim_m.toml"))
    assert [c.name for c in cams] == ["cam01", "cam02"]
    a, b = cams
    assert a.size == (1920, 1080) and b.size == (1088, 1920)
    np.testing.assert_array_equal(a.K, [[1400.0, 0, 955.5], [0, 1402.0, 541.25], [0, 0, 1]])
    np.testing.assert_array_equal(a.dist, [-0.12, 0.05, 0.001, -0.0005, 0.0])
    np.testing.assert_allclose(a.R, rodrigues([1.555168, 0.777584, -0.689852]), atol=1e-12)
    np.testing.assert_array_equal(a.t, [0.0, 0.992877, 5.155017])
    np.testing.assert_allclose(a.center, [4.0, -3.0, 1.6], atol=1e-5)
    for c in cams:
        _looks_at(c)


def test_anipose_toml_millimetres_5_distortions_file_order():
    cams = load_calibration(p("anipose_mm.toml"))
    assert [c.name for c in cams] == ["B", "A"]  # file order, `name` key wins over table name
    ref = {c.name: c for c in load_calibration(p("pose2sim_m.toml"))}
    B, A = cams
    np.testing.assert_allclose(A.t, ref["cam01"].t, atol=1e-12)   # mm -> m (auto)
    np.testing.assert_allclose(B.t, ref["cam02"].t, atol=1e-12)
    np.testing.assert_array_equal(B.dist, [0.08, -0.02, 0.0, 0.0, 0.003])
    assert B.size == (1088, 1920)
    forced = load_calibration(p("anipose_mm.toml"), units="mm")
    np.testing.assert_allclose(forced[0].t, B.t, atol=1e-12)
    raw = load_calibration(p("anipose_mm.toml"), units="m")
    np.testing.assert_allclose(raw[0].t, B.t * 1000, atol=1e-9)
    metres_forced_mm = load_calibration(p("pose2sim_m.toml"), units="mm")
    np.testing.assert_allclose(metres_forced_mm[0].t, ref["cam01"].t / 1000, atol=1e-15)
    with pytest.raises(ValueError):
        load_calibration(p("pose2sim_m.toml"), units="cm")


@pytest.mark.parametrize("fname, words", [
    ("broken_syntax.toml", ["not a valid TOML"]),
    ("missing_rotation.toml", ["[cam_01]", "'rotation'"]),
    ("zero_focal.toml", ["focal length", "cam01"]),
    ("duplicate_names.toml", ["duplicate", "'cam'"]),
    ("no_such_file.toml", ["not found"]),
    ("qualisys_bad_rotation.qca.txt", ["not a rotation", "21001"]),
    ("qualisys_truncated.qca.txt", ["not a valid Qualisys XML"]),
])
def test_bad_files_raise_calibration_error_naming_the_file(fname, words):
    with pytest.raises(CalibrationError) as e:
        load_calibration(p(fname))
    msg = str(e.value)
    assert fname in msg
    for w in words:
        assert w in msg


def test_anipose_fisheye_camera(tmp_path):
    """``fisheye = true`` (anipose): OpenCV's fisheye model with k1..k4, kept on saving;
    5 distortions on a fisheye camera are refused, naming the camera."""
    import cv2
    from markerless_mocap.core.calib_io import save_toml
    (cam,) = load_calibration(p("fisheye.toml"))
    assert cam.fisheye and cam.dist.tolist() == [0.01, 0.0, 0.0, 0.0] and cam.size == (1920, 1080)
    X = np.array([[0.5, -0.3, 1.0], [2.0, 1.0, 0.5], [0.0, 0.0, 2.0]])
    ref, _ = cv2.fisheye.projectPoints(X.reshape(-1, 1, 3), cam.rvec, cam.t, cam.K, cam.dist)
    np.testing.assert_allclose(cam.project(X), ref.reshape(-1, 2), atol=1e-7)
    save_toml([cam], tmp_path / "back.toml")
    assert "fisheye = true" in (tmp_path / "back.toml").read_text()
    (back,) = load_calibration(tmp_path / "back.toml")
    assert back.isclose(cam) and back.fisheye
    bad = open(p("fisheye.toml")).read().replace("[ 0.01, 0.0, 0.0, 0.0]", "[ 0.01, 0.0, 0.0, 0.0, 0.0]")
    (tmp_path / "bad.toml").write_text(bad)
    with pytest.raises(CalibrationError, match=r"bad.toml.*fish.*4 fisheye"):
        load_calibration(tmp_path / "bad.toml")


def test_bad_distortion_count_and_bad_size(tmp_path):
    src = open(p("pose2sim_m.toml")).read()
    f = tmp_path / "d3.toml"
    f.write_text(src.replace("[ -0.12, 0.05, 0.001, -0.0005]", "[ -0.12, 0.05, 0.001]"))
    with pytest.raises(CalibrationError, match="4 or 5 distortions"):
        load_calibration(f)
    f.write_text(src.replace("[ 1920.0, 1080.0]", "[ 1920.0, 0.0]"))
    with pytest.raises(CalibrationError, match="bad image size"):
        load_calibration(f)
    f.write_text("[metadata]\nerror = 0.0\n")
    with pytest.raises(CalibrationError, match="no camera table"):
        load_calibration(f)


def test_easymocap_pair_from_either_file_and_explicit_extra(tmp_path):
    a = load_calibration(p("easymocap", "intri.yml"))
    b = load_calibration(p("easymocap", "extri.yml"))
    assert [c.name for c in a] == ["01", "02"]
    assert all(c.size is None for c in a)  # not stored: the footage supplies it
    for x, y in zip(a, b):
        assert x.isclose(y, atol=0, rtol=0)
    toml = load_calibration(p("pose2sim_m.toml"))
    np.testing.assert_allclose(a[0].K, toml[0].K)
    np.testing.assert_allclose(a[0].dist, [-0.12, 0.05, 0.001, -0.0005, 0.0])
    np.testing.assert_allclose(a[1].dist, [0.08, -0.02, 0.0, 0.0, 0.003])
    np.testing.assert_allclose(a[0].center, [4.0, -3.0, 1.6], atol=1e-9)
    np.testing.assert_allclose(a[0].R, toml[0].R, atol=1e-6)
    # explicit pair with unrelated names, and image_size
    shutil.copy(p("easymocap", "intri.yml"), tmp_path / "cams_K.yml")
    shutil.copy(p("easymocap", "extri.yml"), tmp_path / "poses.yml")
    c = load_calibration(tmp_path / "cams_K.yml", extra=tmp_path / "poses.yml", image_size=(1920, 1080))
    assert [x.size for x in c] == [(1920, 1080), (1920, 1080)]
    c = load_calibration(tmp_path / "cams_K.yml", extra=tmp_path / "poses.yml",
                         image_size={"02": (1088, 1920)})
    assert c[0].size is None and c[1].size == (1088, 1920)
    c = load_calibration(tmp_path / "cams_K.yml", extra=tmp_path / "poses.yml",
                         image_size=[(640, 480), (480, 640)])
    assert [x.size for x in c] == [(640, 480), (480, 640)]
    with pytest.raises(CalibrationError, match="3 sizes for 2 cameras"):
        load_calibration(tmp_path / "cams_K.yml", extra=tmp_path / "poses.yml",
                         image_size=[(640, 480)] * 3)
    # Rodrigues R_ only (no Rot_) gives the same rotation
    txt = (tmp_path / "poses.yml").read_text()
    import re
    no_rot = re.sub(r"Rot_0\d: !!opencv-matrix\n(   .*\n|       .*\n)+", "", txt)
    assert "Rot_" not in no_rot
    (tmp_path / "poses.yml").write_text(no_rot)
    d = load_calibration(tmp_path / "cams_K.yml", extra=tmp_path / "poses.yml")
    np.testing.assert_allclose(d[1].R, a[1].R, atol=1e-12)


def test_easymocap_errors(tmp_path):
    shutil.copy(p("easymocap", "intri.yml"), tmp_path / "intri.yml")
    with pytest.raises(CalibrationError, match="missing key 'Rot_01' or 'R_01'") as e:
        load_calibration(tmp_path / "intri.yml")  # no extri sibling
    assert "intri.yml" in str(e.value)
    ext = open(p("easymocap", "extri.yml")).read()
    (tmp_path / "extri.yml").write_text(ext.replace("T_02:", "X_02:"))
    with pytest.raises(CalibrationError, match="'T_02'"):
        load_calibration(tmp_path / "intri.yml")
    head = "Rot_02: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ "
    assert head in ext
    (tmp_path / "extri.yml").write_text(ext.replace(head, head + "3.0, "))  # 10 values for 3x3
    with pytest.raises(CalibrationError, match="'Rot_02' is not a valid matrix") as e:
        load_calibration(tmp_path / "intri.yml")
    assert "extri.yml" in str(e.value)
    (tmp_path / "extri.yml").write_text("%YAML:1.0\n---\nnames: [ unclosed\n")
    with pytest.raises(CalibrationError) as e:
        load_calibration(tmp_path / "extri.yml")
    assert "extri.yml" in str(e.value)


def test_easymocap_non_rotation(tmp_path):
    import cv2
    fs = cv2.FileStorage(str(tmp_path / "extri.yml"), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("names", cv2.FileNode_SEQ)
    fs.write("", "c")
    fs.endWriteStruct()
    fs.write("Rot_c", np.diag([1.0, 1.0, 2.0]))
    fs.write("T_c", np.zeros((3, 1)))
    fs.write("K_c", np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]))
    fs.release()
    with pytest.raises(CalibrationError, match="camera 'c': not a rotation matrix"):
        load_calibration(tmp_path / "extri.yml")


def _user_warnings(w):
    return [str(x.message) for x in w if issubclass(x.category, UserWarning)]


def test_qualisys_every_camera_window_and_axes():
    """Every active camera loads, whatever its model: the marker-only Oqus too (it has no
    <fov_video>: its window is its <fov_marker>)."""
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        cams = load_calibration(p("qualisys.qca.txt"))
    assert [c.name for c in cams] == ["21001", "30777", "21002"]   # file order
    assert _user_warnings(w) == []                                  # nothing skipped
    a, m, b = cams
    assert a.size == (1920, 1080) and b.size == (1280, 720) and m.size == (4096, 3072)
    np.testing.assert_allclose(a.K, [[1710.25, 0, 962.75], [0, 1712.5, 538.5], [0, 0, 1]])
    np.testing.assert_allclose(b.K, [[1600.0, 0, 645.0], [0, 1598.0, 355.0], [0, 0, 1]])
    np.testing.assert_allclose(m.K, [[2812.5, 0, 2048.0], [0, 2812.5, 1536.0], [0, 0, 1]])
    np.testing.assert_allclose(a.dist, [-0.045, 0.1396, 0.0006, -0.0004, 0.0])  # as stored
    np.testing.assert_allclose(a.center, [5.0, 1.0, 2.5], atol=1e-12)
    np.testing.assert_allclose(b.center, [-1.0, 4.5, 2.0], atol=1e-12)
    np.testing.assert_allclose(m.center, [-3.0, -2.0, 2.8], atol=1e-12)
    # the Oqus' Qualisys axes are the world's (z backwards = up): it looks straight down
    np.testing.assert_allclose(m.R, np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    assert m.in_front(np.array([[-3.0, -2.0, 0.0]]))[0]
    for c, eye in ((a, (5.0, 1.0, 2.5)), (b, (-1.0, 4.5, 2.0))):
        np.testing.assert_allclose(c.R, look_at_rotation(eye, (0, 0, 1.0)), atol=1e-8)
        np.testing.assert_allclose(c.R @ c.R.T, np.eye(3), atol=1e-12)
        _looks_at(c)


def test_qualisys_model_none_cameras_load():
    """Pose2Sim's converted files say model="none" for every camera: they are cameras."""
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        cams = load_calibration(p("qualisys_model_none.qca.txt"))
    assert _user_warnings(w) == []
    assert len(cams) == 3 and [c.name for c in cams] == ["21001", "30777", "21002"]
    ref = load_calibration(p("qualisys.qca.txt"))          # the same cameras, other models
    for c, r in zip(cams, ref):
        assert c.isclose(r, atol=1e-12), (c, r)


def test_qualisys_inactive_cameras_are_skipped_and_named(tmp_path):
    with pytest.warns(UserWarning) as w:
        cams = load_calibration(p("qualisys_inactive.qca.txt"))
    assert [c.name for c in cams] == ["21001", "30777"]
    msgs = _user_warnings(w)
    assert len(msgs) == 1
    assert "qualisys_inactive.qca.txt" in msgs[0] and "21002" in msgs[0] and "inactive" in msgs[0]
    assert "21001" not in msgs[0] and "30777" not in msgs[0]
    ref = {c.name: c for c in load_calibration(p("qualisys.qca.txt"))}
    for c in cams:
        assert c.isclose(ref[c.name], atol=1e-12)
    none_active = tmp_path / "none_active.qca.txt"
    none_active.write_text(open(p("qualisys.qca.txt")).read().replace('active="1"', 'active="0"'))
    with pytest.warns(UserWarning, match="skipped 3 inactive"):
        with pytest.raises(CalibrationError, match="none_active.qca.txt: no active camera"):
            load_calibration(none_active)


def test_save_toml_round_trip(tmp_path):
    cams = load_calibration(p("qualisys.qca.txt"))
    rng = np.random.default_rng(4)
    cams.append(Camera("weird \"name\" é", [[900.5, 0, 300.25], [0, 880.0, 200.0], [0, 0, 1]],
                       rng.normal(scale=0.01, size=5), rodrigues(rng.normal(size=3)),
                       rng.normal(size=3), (640, 400)))
    out = tmp_path / "sub" / "Calib.toml"
    save_toml(cams, out)
    assert sorted(os.listdir(out.parent)) == ["Calib.toml"]  # atomic: no temp file left
    back = load_calibration(out)
    assert len(back) == len(cams)
    for x, y in zip(cams, back):
        assert x.isclose(y, atol=1e-12, rtol=1e-12), (x, y)
    text = out.read_text()
    assert "[metadata]" in text and text.count("fisheye = false") == 4
    # translation is written in metres
    import tomllib
    d = tomllib.loads(text)
    np.testing.assert_allclose(d["cam_01"]["translation"], cams[0].t)
    assert len(d["cam_01"]["distortions"]) == 5


def test_save_toml_needs_size_and_unique_names(tmp_path):
    cams = load_calibration(p("easymocap", "intri.yml"))
    with pytest.raises(CalibrationError, match="no image size"):
        save_toml(cams, tmp_path / "x.toml")
    sized = [c.with_size((1920, 1080)) for c in cams]
    with pytest.raises(CalibrationError, match="duplicate"):
        save_toml([sized[0], sized[0]], tmp_path / "x.toml")
    assert not os.path.exists(tmp_path / "x.toml")
    save_toml(sized, tmp_path / "x.toml")
    for x, y in zip(sized, load_calibration(tmp_path / "x.toml")):
        assert x.isclose(y, atol=1e-12)
