"""The rig checked and refined on the take's silhouettes (core.rig_refine, pipeline.check_rig)."""
import numpy as np
import pytest

from markerless_mocap.core import body as bd
from markerless_mocap.core import skeleton as sk
from markerless_mocap.core.camera import Camera, look_at_rotation
from markerless_mocap.core.joints import TRC_JOINTS
from markerless_mocap.core.pipeline import model_priors
from markerless_mocap.core.rig_refine import evident_shift, refine_rig, rig_agreement, rotate_camera


def _rig(n=4, w=480, h=640, f=700.0, radius=4.0):
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + 0.3
        eye = np.array([radius * np.cos(a), radius * np.sin(a), 1.6])
        R = look_at_rotation(eye, np.array([0.0, 0.0, 0.95]))
        K = np.array([[f, 0, w / 2 - 3.5], [0, f, h / 2 + 2.0], [0, 0, 1.0]])
        cams.append(Camera(f"cam{i + 1:02d}", K, np.zeros(5), R, -R @ eye, (w, h)))
    return cams


def _takes(cams, n_frames=4, seed=0):
    """Silhouettes of the cone body in a few poses (the true rig), and the first pose's joints."""
    rng = np.random.default_rng(seed)
    skel = sk.Skeleton.generic()
    body = bd.make_body(skel, 17)
    sils, joints = [], None
    for k in range(n_frames):
        pose = sk.Pose.rest(yaw=rng.uniform(-np.pi, np.pi))
        pose.angles = rng.normal(0.0, 0.25, pose.angles.shape)     # a varied pose
        sils.append(model_priors(skel, body, pose, cams))
        if k == 0:
            J = sk.joint_positions(skel, sk.forward_kinematics(skel, pose), TRC_JOINTS)
            joints = dict(zip(TRC_JOINTS, J))
    P = np.array(list(joints.values()))
    lo, hi = P.min(0) - 0.6, P.max(0) + 0.6
    lo[2], hi[2] = P[:, 2].min() - 0.15, P[:, 2].max() + 0.35
    return sils, (lo, hi)


def test_rotate_camera_moves_the_principal_ray_by_the_shift_and_keeps_the_centre():
    cam = _rig()[0]
    moved = rotate_camera(cam, (12.0, -7.0))
    assert np.allclose(moved.center, cam.center, atol=1e-12)
    X = cam.center + 3.0 * cam.R[2]                 # a point on the optical axis
    uv0, uv1 = cam.project(X[None])[0], moved.project(X[None])[0]
    assert np.allclose(uv1 - uv0, (12.0, -7.0), atol=0.05)
    assert np.allclose(moved.R @ moved.R.T, np.eye(3), atol=1e-12)


def test_a_true_rig_agrees_with_itself():
    cams = _rig()
    sils, region = _takes(cams)
    ag = rig_agreement(cams, sils, region, voxel=0.02)
    for a in ag:
        assert np.hypot(*evident_shift(a)) <= 1.0, a


def test_a_turned_camera_is_found_and_turned_back():
    """cam02 turned by 15 px at the image centre (1.2 degrees) after the silhouettes were
    'filmed': the check gains most agreement on it, the refinement brings it back within
    2.5 px (the search moves by whole and half pixels) and its agreement rises; the other
    cameras stay within 2.5 px of where they were."""
    true = _rig()
    sils, region = _takes(true)
    given = list(true)
    given[1] = rotate_camera(true[1], (14.0, -6.0))
    ag = rig_agreement(given, sils, region, voxel=0.02)
    gains = [a["iou_shifted"] - a["iou"] for a in ag]
    assert int(np.argmax(gains)) == 1           # cam04, facing cam02, sees its error too, less
    assert gains[0] < 0.02 and gains[2] < 0.02
    assert np.hypot(*(np.asarray(ag[1]["shift_px"]) - (-14.0, 6.0))) <= 4.0
    refined, rep = refine_rig(given, sils, region, voxel=0.02)
    X = true[1].center + 4.0 * true[1].R[2]
    err = refined[1].project(X[None])[0] - true[1].project(X[None])[0]
    assert np.hypot(*err) <= 2.5, err
    assert rep["cameras"][1]["iou_after"] > rep["cameras"][1]["iou_before"] + 0.02
    for i in (0, 2, 3):
        Xi = true[i].center + 4.0 * true[i].R[2]
        assert np.hypot(*(refined[i].project(Xi[None])[0] - true[i].project(Xi[None])[0])) <= 2.5


def test_agreement_needs_three_cameras():
    cams = _rig(2)
    with pytest.raises(ValueError):
        rig_agreement(cams, [[np.zeros((640, 480), bool)] * 2], (np.zeros(3), np.ones(3)))
