"""Silhouettes found around the body model's projection (core.rims.body_mask,
core.features.prior_silhouette), for footage whose background model holds the actor."""
import cv2
import numpy as np

from markerless_mocap.core import body as bd
from markerless_mocap.core import skeleton as sk
from markerless_mocap.core.camera import Camera, look_at_rotation
from markerless_mocap.core.features import prior_silhouette
from markerless_mocap.core.pipeline import model_priors
from markerless_mocap.core.rims import body_mask, cone_surface_points


def _camera(w=320, h=240, eye=(0.0, -4.0, 1.0), target=(0.0, 0.0, 1.0), f=300.0):
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    R = look_at_rotation(eye, target)
    K = np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1.0]])
    return Camera("cam", K, np.zeros(5), R, -R @ eye, (w, h))


def test_body_mask_is_the_hull_of_the_cone_surface():
    """One tilted elliptical cone: every densely sampled surface point projects inside the
    mask (1 px slack for rounding), and the mask holds no pixel farther than 1.5 px from
    the dense points' hull."""
    cam = _camera()
    ang = 0.4
    R = np.array([[[1, 0, 0], [0, np.cos(ang), -np.sin(ang)], [0, np.sin(ang), np.cos(ang)]]], float)
    o = np.array([[0.1, 0.0, 0.6]])
    a, b, k, h = np.array([0.12]), np.array([0.07]), np.array([-0.8]), np.array([0.5])
    m = body_mask(cam, R, o, a, b, k, h)
    dense = cam.project(cone_surface_points(R, o, a, b, k, h, n_theta=256, n_z=32).reshape(-1, 3))
    grown = cv2.dilate(m.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    ij = np.round(dense).astype(int)
    assert grown[ij[:, 1], ij[:, 0]].all()
    hull = np.zeros_like(m, np.uint8)
    cv2.fillConvexPoly(hull, cv2.convexHull(np.round(dense).astype(np.int32)), 1)
    far = cv2.distanceTransform((1 - hull).astype(np.uint8), cv2.DIST_L2, 5)
    assert far[m].max() <= 1.5
    assert m.sum() > 500


def test_body_mask_leaves_out_a_cone_behind_the_camera():
    cam = _camera()
    R = np.eye(3)[None]
    o = np.array([[0.0, -4.5, 1.0]])            # behind the camera (which looks along +y)
    m = body_mask(cam, R, o, np.array([0.1]), np.array([0.1]), np.array([0.0]), np.array([0.3]))
    assert not m.any()


def _scene(shift=0, arm=True, seed=0):
    """A textured grey-green background with a red 'actor' (ellipse + an arm bar)."""
    rng = np.random.default_rng(seed)
    img = np.clip(rng.normal((90, 140, 90), 12, (240, 320, 3)), 0, 255).astype(np.uint8)
    truth = np.zeros((240, 320), np.uint8)
    cv2.ellipse(truth, (160 + shift, 120), (30, 80), 0, 0, 360, 1, -1)
    if arm:
        cv2.rectangle(truth, (190 + shift, 70), (260 + shift, 82), 1, -1)
    img[truth > 0] = np.clip(rng.normal((40, 40, 190), 12, (int(truth.sum()), 3)), 0, 255).astype(np.uint8)
    return img, truth > 0


def _iou(a, b):
    return (a & b).sum() / max(1, (a | b).sum())


def test_prior_silhouette_follows_the_image_not_the_prior():
    """The prior is the actor 6 px off and without its arm: the silhouette is the actor's
    (IoU > 0.85, the prior's own IoU < 0.8), the arm found where it lies within the band and
    not beyond it (the next test: unless the background model sees it)."""
    img, truth = _scene(shift=6)
    prior = np.zeros_like(truth, np.uint8)
    cv2.ellipse(prior, (160, 120), (30, 80), 0, 0, 360, 1, -1)
    cv2.rectangle(prior, (190, 70), (215, 82), 1, -1)
    prior = prior > 0
    sil = prior_silhouette(img, prior, band=12)
    assert _iou(prior, truth) < 0.8
    assert _iou(sil, truth) > 0.85
    assert sil[76, 216:226].mean() > 0.8            # the arm past the prior's end, in the band
    assert not sil[76, 232:260].any()               # beyond the band: sure background


def test_prior_silhouette_reaches_a_limb_the_background_model_sees():
    """An arm far outside the band is sure background from the prior alone; where the
    background model's P(fg) sees it (connected to the band), it is found."""
    img, truth = _scene()
    img[70:83, 190:300] = np.clip(np.random.default_rng(3).normal((40, 40, 190), 12, (13, 110, 3)),
                                  0, 255).astype(np.uint8)
    truth[70:83, 190:300] = True
    prior = np.zeros_like(truth, np.uint8)
    cv2.ellipse(prior, (160, 120), (30, 80), 0, 0, 360, 1, -1)
    prior = prior > 0
    alone = prior_silhouette(img, prior, band=8)
    assert alone[76, 250:300].mean() < 0.1
    prob = truth.astype(np.float32) * 0.9
    prob[150:160, 10:40] = 0.9                       # a speck far away: not connected, not kept
    seen = prior_silhouette(img, prior, prob=prob, band=8)
    assert seen[76, 250:300].mean() > 0.9
    assert not seen[150:160, 10:40].any()
    assert _iou(seen, truth) > 0.9


def test_model_priors_project_the_posed_body():
    cam = _camera(w=400, h=600, eye=(0.0, -4.5, 1.0), f=450.0)
    skel = sk.Skeleton.generic(1.75)
    body = bd.make_body(skel, 17)
    pose = sk.Pose.rest(root_t=(0, 0, 0.95))
    (m,) = model_priors(skel, body, pose, [cam])
    ys, xs = np.nonzero(m)
    px_height = ys.max() - ys.min()
    assert 0.8 * 450 * 1.75 / 4.5 < px_height < 1.1 * 450 * 1.75 / 4.5


def test_with_a_plate_the_plate_decides_where_it_can_and_the_prior_where_it_cannot():
    """``sure`` (P(fg) from an empty plate): the actor's left part has the background's
    colours, but the plate sees it (P = 0.99): colour alone drops it, the plate keeps it.
    A part the plate misses (P = 0.01 on the actor: a dark leg taken for a shadow) is kept
    where the prior puts it."""
    img, truth = _scene(arm=False)
    rng = np.random.default_rng(5)
    camo = truth.copy()
    camo[:, 150:] = False
    img[camo] = np.clip(rng.normal((90, 140, 90), 12, (int(camo.sum()), 3)), 0, 255).astype(np.uint8)
    prior = np.zeros_like(truth, np.uint8)
    cv2.ellipse(prior, (160, 120), (28, 78), 0, 0, 360, 1, -1)
    prior = prior > 0
    prob = np.where(truth, 0.99, 0.01).astype(np.float32)
    colour = prior_silhouette(img, prior, prob=prob, band=14)
    plate = prior_silhouette(img, prior, prob=prob, band=14, sure=True)
    assert colour[camo].mean() < 0.5                          # colour alone: background
    assert plate[camo].mean() > 0.95 and _iou(plate, truth) > 0.95
    missed = np.where(truth & (np.arange(truth.shape[0])[:, None] < 150), 0.99, 0.01).astype(np.float32)
    kept = prior_silhouette(img, prior, prob=missed, band=14, sure=True)
    lower = truth & prior & ~camo                             # the red part the plate misses
    lower[:150, :] = False
    assert kept[lower].mean() > 0.9


def test_with_a_plate_a_part_it_takes_for_a_shadow_is_not_sure_background():
    """The actor lies 6 px beside the prior, and the plate takes all of him for a shadow
    (P = 0.01) though not for the plate itself (P_direct = 0.99): the strip outside the prior
    is sure background by P alone, and left to the image's colours given P_direct."""
    img, truth = _scene(shift=6, arm=False)
    prior = np.zeros_like(truth, np.uint8)
    cv2.ellipse(prior, (160, 120), (30, 80), 0, 0, 360, 1, -1)
    prior = prior > 0
    prob = np.full(truth.shape, 0.01, np.float32)
    direct = np.where(truth, 0.99, 0.01).astype(np.float32)
    strip = truth & ~prior
    by_p = prior_silhouette(img, prior, prob=prob, band=12, sure=True)
    by_direct = prior_silhouette(img, prior, prob=prob, band=12, sure=True, prob_direct=direct)
    assert by_p[strip].mean() < 0.1
    assert by_direct[strip].mean() > 0.8 and _iou(by_direct, truth) > 0.9
