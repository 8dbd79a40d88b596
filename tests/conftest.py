"""Load the repository as the package ``markerless_mocap`` whatever its folder is called.

The add-on only uses relative imports (an installed extension is ``bl_ext.<repo>.<id>``).
For tests we register a bare package object pointing at the repository root, so
``markerless_mocap.core`` imports without running ``__init__.py`` (which needs bpy).

The tests are arranged by layer (:data:`LAYERS`):

* ``tests/core``: the engine (NumPy, SciPy, OpenCV; no bpy, no whole-take tracking), and the
  documentation's cross-references: ``make test-quick`` runs them, without the ``slow`` ones;
* ``tests/blender``: whatever imports bpy or registers the add-on (operators, panels,
  exports, retargeting, the studio's renders, the extension install, registration);
* ``tests/e2e``: takes tracked end to end (the command line, batch, automatic start, the
  read-ahead on the demo take).

Test data: ``data/demo_take`` at the repository root, calibration files in ``tests/data``.
Test files import helpers from each other across the layers (``from test_operators_body
import cached_take``): the three folders are put on ``sys.path`` here, so a file runs on its
own as well as in the whole suite.  Tests taking more than about 10 s are marked ``slow``.
"""
import os
import sys

TESTS = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(TESTS)
#: the folders of tests/ holding test files, one per layer
LAYERS = ("core", "blender", "e2e")
sys.path.insert(0, ROOT)
for _layer in LAYERS:
    if os.path.join(TESTS, _layer) not in sys.path:
        sys.path.append(os.path.join(TESTS, _layer))
import _pkgalias  # noqa: E402

_pkgalias.install()


import pytest  # noqa: E402


@pytest.fixture(scope="module")
def addon():
    """The add-on registered for one test module, always unregistered afterwards: the bpy
    module deadlocks at exit while add-on classes stay registered."""
    mod = _pkgalias.load_addon()
    if not mod.MOCAP_FH_calibration.is_registered:
        mod.register()
    try:
        yield mod
    finally:
        mod.unregister()


@pytest.fixture
def scene(addon):
    """An empty Blender scene with the add-on registered."""
    import bpy
    bpy.ops.wm.read_homefile(use_empty=True)
    return bpy.context.scene


# ------------------------------------------------------------------ the second environment
#: What ``make test`` also runs on bpy 5.3 / Python 3.13 / NumPy 2 (Blender 5.1-5.3), after
#: the whole suite on bpy 4.5 / Python 3.11 / NumPy 1.26 (Blender 4.2-5.0): ``pytest -m
#: both_pythons``.  Entries are test file names (without their layer folder), or
#: ``file::test`` for single tests (every parametrisation).  Chosen to keep the second run at a few minutes:
#:
#: * the Blender-facing files, since the Blender API is what changes between 4.5 and 5.x
#:   (layered actions, video output, the sequencer): every operator, panel, export and
#:   retarget file, the extension install (the zip's cp313 wheels) and registration; of
#:   the studio's scene renders (ten Cycles renders of clothes and lights, 36 s) three;
#: * the core files doing the NumPy / SciPy / OpenCV arithmetic that NumPy 2 could change
#:   (type promotion, scalar reprs, copy semantics, removed aliases), seconds each, and the
#:   Qualisys rig tests of the command line (NumPy 2 scalar reprs broke their file writer).
#:
#: Left to 3.11 only: the end-to-end tracking of whole takes (test_track_cli,
#: test_working_resolution, test_noisy_take, test_fisheye_take, most of test_autoinit: about
#: 9 minutes), whose arithmetic the core files cover.  ``tests/blender/test_register.py``
#: checks that every test file using bpy is listed here.
BOTH_PYTHONS = {
    # Blender-facing
    "test_blender_camera.py", "test_bvh.py", "test_clean_ops.py", "test_export_anim.py",
    "test_extension_install.py", "test_jobs.py", "test_operators_auto_init.py", "test_operators_body.py",
    "test_operators_body_model.py", "test_operators_detect_start.py", "test_operators_footage.py",
    "test_operators_rig.py", "test_operators_track.py", "test_operators_retarget.py", "test_operators_batch.py",
    "test_register.py", "test_retarget.py",
    "test_studio.py",
    "test_studio_film.py",
    "test_studio_scene.py::test_dim_lighting_mean_level",
    "test_studio_scene.py::test_distractors_move_in_the_take_not_in_the_plates",
    "test_studio_scene.py::test_condition_keywords_and_bad_switches",
    "test_autoinit.py::test_visual_hull", "test_autoinit.py::test_joint_limit_excess",
    "test_autoinit.py::test_hull_floor_ignores_stray_voxels_under_the_feet",
    "test_autoinit.py::test_auto_start_without_plates_names_the_missing_plate",
    # core arithmetic, seconds each
    "test_calib_io.py", "test_camera.py", "test_cleanup.py", "test_collisions.py", "test_layers.py",
    "test_confidence.py", "test_cost.py", "test_evaluate.py", "test_lost_test.py", "test_features.py",
    "test_kinematics.py",
    "test_limb_filters.py", "test_lm.py", "test_model_prior.py", "test_particles.py", "test_threads.py", "test_fileio.py",
    "test_pipeline_backgrounds.py", "test_rig_refine.py", "test_detector.py", "test_sizing.py", "test_trc.py",
    "test_triangulate.py",
    "test_video.py",
    # the documentation's cross-references (plain text, a fraction of a second)
    "test_docs.py",
    "test_fisheye_take.py::test_warp_maps_send_each_fisheye_pixel_to_its_ray_in_the_render",
    "test_working_resolution.py::test_rig_centre_and_actor_height",
    "test_working_resolution.py::test_working_cameras_scale_only_cameras_that_show_the_actor_too_tall",
    "test_working_resolution.py::test_scaled_source_resizes_frames",
    "test_track_cli.py::test_qca_footage_by_order_for_fewer_videos_than_cameras_names_cameras_and_videos",
    "test_track_cli.py::test_qca_named_footage_leaves_out_the_cameras_without_video",
    "test_track_cli.py::test_qca_rig_with_a_marker_only_camera_tracks_with_the_named_videos",
}


def both_pythons(path_name, test_name):
    """Whether test ``test_name`` (its function name) of file ``path_name`` (its name, without
    the folder) is in :data:`BOTH_PYTHONS`."""
    return path_name in BOTH_PYTHONS or f"{path_name}::{test_name}" in BOTH_PYTHONS


def pytest_configure(config):
    config.addinivalue_line("markers", "both_pythons: also run on bpy 5.3 / Python 3.13 / NumPy 2 "
                                       "by `make test` (tests/conftest.py: BOTH_PYTHONS)")
    config.addinivalue_line("markers", "slow: takes more than about 10 s on the 2-core machine "
                                       "(left out by `make test-quick`)")


def pytest_collection_modifyitems(config, items):
    for item in items:
        name = getattr(item, "originalname", None) or item.name.split("[")[0]
        if both_pythons(item.path.name, name):
            item.add_marker(pytest.mark.both_pythons)
