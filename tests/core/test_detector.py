"""The learned person detector as an optional cue (core.detector): keypoints triangulated
into a first frame's joints, left / right swaps undone, the person mask as a silhouette
where no plate was given."""
import os

import numpy as np
import pytest

from markerless_mocap.core import detector
from markerless_mocap.core.calib_io import load_calibration
from markerless_mocap.core.features import compute_features
from markerless_mocap.core.trc import read_trc

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TAKE = os.path.join(ROOT, "data", "demo_take")
needs_detector = pytest.mark.skipif(not detector.available(), reason="mediapipe is not importable")


def _truth():
    cams = load_calibration(os.path.join(TAKE, "calib.toml"))
    gt = read_trc(os.path.join(TAKE, "gt", "joints.trc"))
    J = dict(zip(gt["names"], gt["positions"][0]))
    return cams, J


def _landmarks(cam, J, rng, noise=1.0):
    """MediaPipe-like (33, 3) landmarks of the true joints in ``cam`` (pixel noise), feet
    pointing the actor's forward (+y in the studio), ears either side of the skull base."""
    kp = np.zeros((33, 3))
    for n in detector.DIRECT:
        kp[detector.MP[n], :2] = cam.project(J[n][None])[0] + rng.normal(0, noise, 2)
        kp[detector.MP[n], 2] = 0.99
    for side, (heel, toe) in zip("lr", detector.FEET):
        a = J[f"{side}_ankle"]
        for lm, d in ((heel, -0.05), (toe, 0.15)):
            kp[lm, :2] = cam.project((a + [0.0, d, -0.05])[None])[0]
            kp[lm, 2] = 0.99
    for lm, dx in ((detector.MP["l_ear"], -0.07), (detector.MP["r_ear"], 0.07)):
        kp[lm, :2] = cam.project((J["skullbase"] + [dx, 0.0, 0.0])[None])[0]
        kp[lm, 2] = 0.99
    return kp


#: MediaPipe landmark pairs (left, right) of the arms, then of the legs and feet
ARM_PAIRS = ((11, 12), (13, 14), (15, 16))
LEG_PAIRS = ((23, 24), (25, 26), (27, 28), (29, 30), (31, 32))


def _swap(kp, pairs=ARM_PAIRS + LEG_PAIRS):
    out = kp.copy()
    for a, b in pairs:
        out[[a, b]] = kp[[b, a]]
    return out


def test_keypoints_triangulate_to_the_joints_and_a_wrong_camera_is_left_out():
    cams, J = _truth()
    rng = np.random.default_rng(0)
    kps = [_landmarks(c, J, rng) for c in cams]
    kps[2][detector.MP["l_wrist"], :2] += (150.0, -40.0)        # one camera sees the wrist elsewhere
    joints, info = detector.triangulate_detections(cams, kps)
    for n in detector.DIRECT:
        assert np.linalg.norm(joints[n] - J[n]) < 0.01, n
    assert cams[2].name not in info["l_wrist"]["cameras"]
    assert info["swapped"] == {"arms": [], "legs": []}
    assert abs(joints["skullbase"][2] - J["skullbase"][2]) < 0.01


def test_left_and_right_swapped_in_some_cameras_or_in_all_are_undone():
    """cam02 sees the actor from behind and swaps his sides (the others do not): undone.
    Every camera swapping them triangulates as well as none: the feet (heel -> toe
    forward) say which is his left."""
    cams, J = _truth()
    rng = np.random.default_rng(1)
    kps = [_landmarks(c, J, rng) for c in cams]
    one = list(kps)
    one[1] = _swap(kps[1])
    joints, info = detector.triangulate_detections(cams, one)
    assert info["swapped"]["arms"] == [cams[1].name] and info["swapped"]["legs"] == [cams[1].name]
    for n in detector.DIRECT:
        assert np.linalg.norm(joints[n] - J[n]) < 0.01, n
    joints, info = detector.triangulate_detections(cams, [_swap(k) for k in kps])
    for n in detector.DIRECT:
        assert np.linalg.norm(joints[n] - J[n]) < 0.01, n
    assert len(info["swapped"]["arms"]) == len(cams)


def test_arms_swapped_in_half_the_cameras_follow_the_hips():
    """Two of four cameras swap the arms only (the actor's back taken for his front above
    the waist): swapping those two and swapping the other two triangulate alike, with as
    many swaps; the arms are put on the side the hips give (the studio's arms take of
    another actor started 418 mm off, its arms crossed, before)."""
    cams, J = _truth()
    rng = np.random.default_rng(2)
    kps = [_landmarks(c, J, rng) for c in cams]
    kps[:2] = [_swap(k, ARM_PAIRS) for k in kps[:2]]
    for r in (0, 2):                                 # whichever half the search meets first
        joints, info = detector.triangulate_detections(cams[r:] + cams[:r], kps[r:] + kps[:r])
        for n in detector.DIRECT:                      # (the other side is 0.3-1.1 m away)
            assert np.linalg.norm(joints[n] - J[n]) < 0.02, n
        assert sorted(info["swapped"]["arms"]) == sorted(c.name for c in cams[:2])


def test_a_person_probability_is_the_silhouette_where_no_plate_was_given():
    img = np.full((120, 160, 3), 100, np.uint8)
    prob = np.zeros((120, 160), np.float32)
    prob[30:100, 60:100] = 0.97
    img[30:100, 60:100] = (40, 40, 200)
    f = compute_features(img, None, person_prob=prob)
    inside = f.silhouette[30:100, 60:100].mean()
    outside = f.silhouette.sum() - f.silhouette[30:100, 60:100].sum()
    assert inside > 0.95 and outside < 50
    with pytest.raises(Exception, match="does not match"):
        compute_features(img, None, person_prob=prob[:60])


@needs_detector
def test_the_detector_finds_the_studio_actor():
    """Frame 0 of the shipped take: a person in every camera, his mask within the plate's
    silhouette's by IoU 0.85, the first frame's joints within 8 cm of the truth (the
    detector's joints are anatomical guesses, the contour fit refines them)."""
    from markerless_mocap.core.features import BackgroundModel
    from markerless_mocap.core.video import FrameSource
    cams, J = _truth()
    images, plates = [], []
    for c in cams:
        with FrameSource(os.path.join(TAKE, "videos", f"{c.name}.mp4")) as s:
            images.append(s.read(0))
        with FrameSource(os.path.join(TAKE, "plates", f"{c.name}.mp4")) as s:
            plates.append(s.read(0))
    joints, info, kps = detector.detect_start_joints(cams, images)
    assert all(k is not None for k in kps)
    err = {n: float(np.linalg.norm(joints[n] - J[n])) for n in detector.DIRECT}
    assert max(err.values()) < 0.08, err
    for img, plate in zip(images, plates):
        bg = BackgroundModel().fit([plate])
        sil = compute_features(img, bg).silhouette
        with detector.PersonDetector(video=False) as d:
            m = d.detect(img).mask > 0.5
        assert (m & sil).sum() / (m | sil).sum() > 0.85
