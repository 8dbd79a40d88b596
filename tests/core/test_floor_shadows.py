"""The floor test on cast shadows (core.floor_shadows): a dark leg the plate explains as
a shadow is given back to the actor by the other cameras; a shadow on the floor stays a
shadow, and is marked as one."""
import cv2
import numpy as np
import pytest

from markerless_mocap.core import pipeline as pl
from markerless_mocap.core.camera import Camera
from markerless_mocap.core.features import ImageCues, prior_silhouette
from markerless_mocap.core.floor_shadows import floor_points, floor_shadow_test

SIZE = (320, 240)
LEG = np.array([-0.6, 0.0])        # a vertical cylinder (a leg) standing on the floor here
SHADOW = np.array([0.6, 0.2])      # a disc of shadow on the floor here


def _cameras():
    return [Camera.look_at(f"cam{i}", eye, (0.0, 0.0, 0.5), SIZE, 260.0)
            for i, eye in enumerate([(0.3, -4.0, 1.8), (3.2, -2.6, 2.0), (-3.0, -2.8, 1.6)])]


def _hull(cam, pts):
    m = np.zeros(SIZE[::-1], np.uint8)
    uv = cam.project(pts).astype(np.int32)
    cv2.fillConvexPoly(m, cv2.convexHull(uv), 1)
    return m > 0


def _masks(cam):
    a = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a)], 1)
    disc = np.c_[SHADOW + 0.25 * ring, np.zeros(len(a))]
    leg = np.concatenate([np.c_[LEG + 0.08 * ring, np.full(len(a), z)] for z in (0.0, 0.9)])
    shadow = _hull(cam, disc)
    leg_m = _hull(cam, leg)
    return shadow & ~leg_m, leg_m


def _cues(cams, plates=(True, True, True)):
    """Both the leg and the floor shadow explained by the plate only as a shadow: the
    shadow-aware probability 0, the direct one 1; the rest of the floor as the plate."""
    out = []
    for cam, plate in zip(cams, plates):
        shadow, leg = _masks(cam)
        direct = (shadow | leg).astype(np.float32)
        out.append(ImageCues(prob=np.zeros(direct.shape, np.float32), direct=direct if plate else None))
    return out


def test_floor_points_meet_the_floor_where_the_pixel_looks():
    cam = _cameras()[0]
    X = np.array([[0.3, 0.4, 0.0], [-1.0, 1.5, 0.0]])
    P, ok = floor_points(cam, cam.project(X))
    assert ok.all()
    np.testing.assert_allclose(P, X, atol=1e-9)
    # a pixel above the horizon: its ray never meets the floor in front of the camera
    _, ok = floor_points(cam, cam.project(np.array([[0.0, 30.0, 10.0]])))
    assert not ok.any()


def test_the_leg_goes_back_to_the_actor_and_the_shadow_stays_a_shadow():
    cams = _cameras()
    cues = _cues(cams)
    out, rescued = floor_shadow_test(cues, cams)
    for cam, c, n in zip(cams, out, rescued):
        shadow, leg = _masks(cam)
        back = c.prob > 0.5
        assert back[leg].mean() > 0.9, cam.name
        assert not back[shadow].any(), cam.name
        assert n == int(back.sum())
        assert c.shadow[shadow].mean() > 0.9, cam.name
        # where the leg stands on the floor, its floor points are the leg's own in the other
        # cameras: its lowest few centimetres cannot be told from a shadow; the rest is no shadow
        ys = np.nonzero(leg)[0]
        above = leg.copy()
        above[ys.max() - int(0.1 * (ys.max() - ys.min())):] = False
        assert not c.shadow[above].any(), cam.name
        # the silhouette found around a prior that put the leg on its own shadow keeps the
        # leg and drops the shadow
        img = np.full(SIZE[::-1] + (3,), 120, np.uint8)
        img[shadow | leg] = 60
        sil = prior_silhouette(img, leg | shadow, prob=c.prob, sure=True, prob_direct=c.direct, shadow=c.shadow,
                               min_area=10)
        assert sil[leg].mean() > 0.8 and sil[shadow].mean() < 0.1, cam.name


def test_a_camera_without_a_plate_neither_changes_nor_votes():
    cams = _cameras()
    out, rescued = floor_shadow_test(_cues(cams, plates=(True, True, False)), cams)
    assert out[2].prob is not None and not (out[2].prob > 0.5).any() and rescued[2] == 0
    # two cameras with plates still test each other
    assert rescued[0] > 0 and rescued[1] > 0
    out, rescued = floor_shadow_test(_cues(cams, plates=(True, False, False)), cams)
    assert rescued == [0, 0, 0]


def test_the_test_runs_only_on_the_calibrations_floor():
    cams = _cameras()

    class Plate:
        learnt_from_take = False
    bgs = [Plate()] * 3
    feet = np.array([[0.0, 0.0, 0.05], [0.2, 0.0, 0.9]])
    assert pl.shadow_floor(cams, feet, bgs) == (0.0, "")
    z, why = pl.shadow_floor(cams, feet + [0, 0, 1.0], bgs)
    assert z is None and "z = 1.05" in why
    z, why = pl.shadow_floor(cams, feet, [Plate(), None, None])
    assert z is None and "two cameras" in why
    # without a start pose (the automatic start's first frame) the cameras alone decide
    assert pl.shadow_floor(cams, None, bgs) == (0.0, "")
    # a Y-up calibration of the same rig
    yup = [Camera.look_at(c.name, c.center[[0, 2, 1]] * [1, 1, -1], (0.0, 0.5, 0.0), SIZE, 260.0, up=(0, 1, 0))
           for c in cams]
    z, why = pl.shadow_floor(yup, None, bgs)
    assert z is None and "z = 0" in why
    with pytest.raises(ValueError, match="2 cameras' cues for 3 cameras"):
        floor_shadow_test(_cues(cams)[:2], cams)


def test_a_floor_point_darkened_otherwise_in_another_camera_is_no_shared_shadow():
    """The same floor point in the same shadow has the same brightness ratio to the plate
    in every camera; a leg over its own shadow has not (the ratio check)."""
    cams = _cameras()

    def with_ratios(r0):
        cues = _cues(cams)
        for i, (cam, c) in enumerate(zip(cams, cues)):
            shadow, leg = _masks(cam)
            c.ratio = np.ones(shadow.shape, np.float32)
            c.ratio[shadow] = r0 if i == 0 else 0.5
            c.ratio[leg] = 0.3
        return floor_shadow_test(cues, cams)[0]
    alike = with_ratios(0.5)
    for cam, c in zip(cams, alike):       # all but the disc's rim, whose 5 px means take in the floor
        assert c.shadow[_masks(cam)[0]].mean() > 0.8, cam.name
    otherwise = with_ratios(0.9)
    assert not otherwise[0].shadow[_masks(cams[0])[0]].any()   # cam0 darkens the disc otherwise than both others
    for cam, c in zip(cams[1:], otherwise[1:]):        # the other two still agree where both see it
        assert c.shadow[_masks(cam)[0]].mean() > 0.7, cam.name


def test_a_pixel_whose_floor_point_no_other_camera_sees_goes_to_the_actor():
    cams = _cameras()
    cues = _cues(cams)
    # in cam0, the pixels whose floor point neither other camera has in its image
    H, W = SIZE[1], SIZE[0]
    v, u = np.mgrid[0:H:4, 0:W:4]
    uv = np.stack([u.ravel(), v.ravel()], 1).astype(float)
    X, ok = floor_points(cams[0], uv)
    unseen = ok.copy()
    for cam in cams[1:]:
        p = cam.project(X)
        unseen &= ~(cam.in_front(X) & (p[:, 0] >= 0) & (p[:, 0] < W) & (p[:, 1] >= 0) & (p[:, 1] < H))
    assert unseen.any()
    cu, cv = uv[np.flatnonzero(unseen)[0]].astype(int)
    patch = np.zeros((H, W), bool)
    patch[cv:cv + 3, cu:cu + 3] = True
    patch &= ~(_masks(cams[0])[0] | _masks(cams[0])[1])
    cues[0].direct[patch] = 1.0
    out, _ = floor_shadow_test(cues, cams, unseen_is_actor=True)
    assert (out[0].prob[patch] > 0.5).mean() > 0.5
    out, _ = floor_shadow_test(cues, cams)
    assert not (out[0].prob[patch] > 0.5).any()


def test_no_shadow_is_marked_around_the_models_feet():
    """Where a foot stands on its shadow the other cameras see the foot at its floor
    points, which the test cannot tell from a shadow: given the model's predicted feet, no
    shadow is marked around them."""
    cams = _cameras()
    out, _ = floor_shadow_test(_cues(cams), cams)
    assert any(c.shadow[_masks(cam)[1]].any() for cam, c in zip(cams, out))   # the leg's lowest pixels
    feet = []
    for cam in cams:
        leg = _masks(cam)[1]
        ys = np.nonzero(leg)[0]
        f = leg.copy()
        f[:ys.max() - 4] = False                                                 # its lowest 5 rows
        feet.append(f)
    out, _ = floor_shadow_test(_cues(cams), cams, feet=feet)
    for cam, c in zip(cams, out):
        shadow, leg = _masks(cam)
        assert not c.shadow[leg].any(), cam.name
        assert c.shadow[shadow].mean() > 0.85, cam.name
        assert (c.prob > 0.5)[leg].mean() > 0.9, cam.name


def test_an_exposure_drift_is_no_shadow():
    """A camera whose exposure drifted from its plate's sees the whole floor darker than
    the plate, which the plate explains only as a shadow; the other cameras see that floor
    as their plates, but it is no actor: only pixels darker than the camera's exposure of
    the moment are tested."""
    cams = _cameras()
    cues = _cues(cams)
    for i, (cam, c) in enumerate(zip(cams, cues)):
        shadow, leg = _masks(cam)
        c.ratio = np.full(shadow.shape, 0.9 if i == 0 else 1.0, np.float32)   # cam0 drifted 10% darker
        c.ratio[shadow] *= 0.5
        c.ratio[leg] *= 0.3
    cues[0].direct[:] = 1.0                                  # all of cam0 "only as a shadow"
    out, _ = floor_shadow_test(cues, cams)
    shadow, leg = _masks(cams[0])
    back = out[0].prob > 0.5
    assert not back[~(shadow | leg)].any()                   # the drifted floor stays background
    assert back[leg].mean() > 0.9 and not back[shadow].any()
