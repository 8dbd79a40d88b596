"""core.features: background model, silhouettes, colour edges, chamfer maps, bilinear
reads, model-based oriented edges.  All images are synthetic and seeded."""
import time

import cv2
import numpy as np
import pytest

from markerless_mocap.core import features as F
from markerless_mocap.core.errors import MocapInputError


def make_scene(H=240, W=320, seed=0, n_plates=5, noise=3.0):
    """Textured colour plate, a coloured ellipse 'actor' casting a darker shadow.

    Returns plates (list of uint8 BGR), image, actor mask, shadow mask."""
    rng = np.random.default_rng(seed)
    base = rng.uniform(60, 200, (H // 40 + 2, W // 40 + 2, 3)).astype(np.float32)
    plate = cv2.resize(base, (W, H), interpolation=cv2.INTER_CUBIC)
    plate += rng.normal(0, 6, (H, W, 3)).astype(np.float32)
    plate = cv2.GaussianBlur(plate, (0, 0), 1.0)
    plate = np.clip(plate, 20, 235)

    def noisy(img):
        return np.clip(img + rng.normal(0, noise, img.shape), 0, 255).astype(np.uint8)

    plates = [noisy(plate) for _ in range(n_plates)]
    vv, uu = np.mgrid[0:H, 0:W]
    cx, cy, a, b = W * 0.5, H * 0.45, W * 0.12, H * 0.3
    ell = ((uu - cx) / a) ** 2 + ((vv - cy) / b) ** 2 <= 1.0
    shadow = ((((uu - cx - a * 1.6) / (a * 1.5)) ** 2
               + ((vv - cy - b * 0.95) / (b * 0.25)) ** 2 <= 1.0) & ~ell)
    img = plate.copy()
    img[shadow] *= 0.55
    img[ell] = (40, 90, 210)
    img[ell] += rng.normal(0, 8, (int(ell.sum()), 3)).astype(np.float32)
    return plates, noisy(img), ell, shadow


@pytest.fixture(scope="module")
def scene():
    """The shadow model alone (no denoising: it would spread the actor a pixel into his
    shadow, 1.0% of the shadow's pixels here; test_denoising_follows_the_plate_noise)."""
    plates, img, ell, shadow = make_scene()
    bg = F.BackgroundModel(denoise=0).fit(plates)
    return plates, img, ell, shadow, bg


def iou(a, b):
    return (a & b).sum() / max(1, (a | b).sum())


# ------------------------------------------------------------------ background / silhouette
def test_probability_map_and_shadow(scene):
    plates, img, ell, shadow, bg = scene
    p = bg.foreground_probability(img)
    assert p.dtype == np.float32 and p.shape == ell.shape
    assert p.min() >= 0.0 and p.max() <= 1.0
    inner = cv2.erode(ell.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    assert np.mean(p[inner] > 0.5) > 0.99
    assert np.mean(p[shadow] > 0.5) < 0.01          # shadow = background
    rest = ~cv2.dilate((ell | shadow).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    assert np.mean(p[rest] > 0.5) < 0.002           # sensor noise = background
    # without the shadow hypothesis the same shadow is taken for the actor
    naive = F.BackgroundModel(shadow_prior=0.0).fit(plates).foreground_probability(img)
    assert np.mean(naive[shadow] > 0.5) > 0.9


def test_direct_probability_tells_a_shadow_from_the_plate_itself(scene):
    """``direct=True``: the same posterior with the background explaining a pixel only as
    itself: the shadow is background by ``p`` and not by ``p_direct``; the plate's own
    pixels are background by both; the returned ``p`` is the plain call's."""
    plates, img, ell, shadow, bg = scene
    p, p_direct = bg.foreground_probability(img, direct=True)
    assert np.array_equal(p, bg.foreground_probability(img))
    assert np.mean(p[shadow] > 0.5) < 0.01 and np.mean(p_direct[shadow] > 0.5) > 0.9
    rest = ~cv2.dilate((ell | shadow).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    assert np.mean(p_direct[rest] > 0.5) < 0.002
    assert np.all(p_direct >= p - 1e-6)


def test_dark_same_chroma_actor_is_not_shadow():
    """Brown trousers on a wooden floor: a patch that is the background's own colour at 0.55
    of its brightness but hides its texture is the actor; a shadow of the same darkness that
    keeps the texture is background.  Without the texture test both are taken for shadow."""
    rng = np.random.default_rng(3)
    H, W = 240, 320
    vv, uu = np.mgrid[0:H, 0:W]
    grain = 1.0 + 0.12 * np.sin(uu * 0.9 + 0.3 * np.sin(vv * 0.15))       # wood-like stripes
    floor = np.stack([120 * grain, 150 * grain, 190 * grain], -1).astype(np.float32)

    def noisy(img):
        return np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)
    plates = [noisy(floor) for _ in range(5)]
    leg = (np.abs(uu - 80) < 18) & (vv > 30) & (vv < 180)
    shadow = (np.abs(uu - 180) < 25) & (vv > 30) & (vv < 180)
    img = floor.copy()
    img[leg] = np.array([120, 150, 190], np.float32) * 0.55             # flat, floor-coloured
    img[shadow] *= 0.55                                                 # texture kept
    img = noisy(img)
    core = lambda m: cv2.erode(m.astype(np.uint8), np.ones((11, 11), np.uint8)) > 0
    p = F.BackgroundModel().fit(plates).foreground_probability(img)
    assert np.mean(p[core(leg)] > 0.5) > 0.95
    assert np.mean(p[core(shadow)] > 0.5) < 0.02
    sil = F.silhouette(img, F.BackgroundModel().fit(plates))
    assert iou(sil, leg) > 0.85
    old = F.BackgroundModel(shadow_texture=False).fit(plates).foreground_probability(img)
    assert np.mean(old[core(leg)] > 0.5) < 0.1
    # the texture weight itself: ~1 in the shadow and on the untouched floor, ~0 on the leg
    t = F.BackgroundModel().fit(plates).shadow_plausibility(img)
    assert t.dtype == np.float32 and t.shape == (H, W)
    assert np.median(t[core(shadow)]) > 0.9 and np.median(t[core(leg)]) < 0.1


def test_silhouette_iou_and_no_shadow(scene):
    _, img, ell, shadow, bg = scene
    for refine in (True, False):
        sil = F.silhouette(img, bg, refine=refine)
        assert sil.dtype == bool and sil.shape == ell.shape
        assert iou(sil, ell) > 0.95, refine
        assert (sil & shadow).sum() < 0.01 * shadow.sum(), refine


def test_silhouette_is_a_function_of_the_image():
    """The same image gives the same silhouette on every call and in any worker thread
    (grabCut draws its colour models' k-means++ start from OpenCV's per-thread RNG)."""
    from concurrent.futures import ThreadPoolExecutor
    plates, img, ell, _ = make_scene(seed=3)
    rng = np.random.default_rng(1)
    # a patchy, low-contrast actor: where grabCut's colour models start matters
    patches = cv2.resize(rng.uniform(40, 220, (8, 6, 3)).astype(np.float32), (img.shape[1], img.shape[0]),
                         interpolation=cv2.INTER_NEAREST)
    img = img.copy()
    img[ell] = np.clip(0.5 * img[ell] + 0.5 * patches[ell], 0, 255).astype(np.uint8)
    bg = F.BackgroundModel().fit(plates)
    first = F.silhouette(img, bg)
    again = [F.silhouette(img, bg) for _ in range(3)]
    with ThreadPoolExecutor(2) as pool:
        threaded = list(pool.map(lambda _: F.silhouette(img, bg), range(4)))
    for s in again + threaded:
        assert np.array_equal(s, first)


def test_silhouette_empty_plate_and_speck(scene):
    plates, _, _, _, bg = scene
    rng = np.random.default_rng(5)
    empty = np.clip(plates[0].astype(float) + rng.normal(0, 3, plates[0].shape), 0, 255)
    empty = empty.astype(np.uint8)
    assert not F.silhouette(empty, bg).any()
    speck = empty.copy()
    speck[50:53, 60:63] = (255, 0, 255)           # a 9-px speck is dropped
    assert not F.silhouette(speck, bg).any()


def test_silhouette_keeps_a_small_part_cut_off_near_the_actor(scene):
    """A hand separated from the forearm by a low-contrast wrist is a piece smaller than
    the speck threshold; next to the actor it is kept, the same piece far away is not."""
    plates, img, ell, _, bg = scene
    H, W = ell.shape
    xs = np.nonzero(ell[int(H * 0.45)])[0]
    x0 = xs.max() + 4                               # 3 px of background between
    y0 = int(H * 0.45) - 2
    near = np.zeros_like(ell)
    near[y0:y0 + 5, x0:x0 + 5] = True               # 25 px < min_area (38 px here)
    far = np.zeros_like(ell)
    far[10:15, 10:15] = True
    im = img.copy()
    im[near | far] = (40, 90, 210)
    for refine in (True, False):
        sil = F.silhouette(im, bg, refine=refine)
        assert sil[near].mean() > 0.8, refine
        assert not sil[far].any(), refine
        assert not F.silhouette(im, bg, refine=refine, attach=0)[near].any(), refine


def test_remove_small_attach():
    m = np.zeros((60, 80), bool)
    m[10:50, 10:30] = True                          # the actor
    m[20:24, 33:37] = True                          # 16 px, 3 px away: kept
    m[20:24, 60:64] = True                          # 16 px, 30 px away: dropped
    m[40, 34] = True                                # a 1-px speck, near: dropped
    m[46:50, 33:37] = True                          # by the feet (a contact shadow): dropped
    out = F._remove_small(m, 100, fill_holes=False, attach=4)
    assert out[10:50, 10:30].all() and out[20:24, 33:37].all()
    assert not out[20:24, 60:64].any() and not out[40, 34] and not out[46:50, 33:37].any()
    assert not F._remove_small(m, 100, fill_holes=False)[20:24, 33:37].any()
    prob = np.where(m, 1.0, 0.0)
    prob[20:24, 33:37] = 0.6                        # not confidently foreground: dropped
    assert not F._remove_small(m, 100, fill_holes=False, attach=4, prob=prob)[20:24, 33:37].any()


def test_remove_small_attach_follows_the_image_down():
    """The feet rule on a camera rolled 90 degrees (the actor lies along u, feet at the
    right) and on one looking straight down (no feet rule)."""
    m = np.zeros((60, 80), bool)
    m[10:30, 10:50] = True                          # the actor, head left, feet right
    m[33:37, 20:24] = True                          # a hand by the shoulder: kept
    m[33:37, 46:50] = True                          # by the feet: dropped
    out = F._remove_small(m, 100, fill_holes=False, attach=4, down=(1.0, 0.0))
    assert out[33:37, 20:24].all() and not out[33:37, 46:50].any()
    # the upright rule takes both pieces, below the actor in the image, for feet shadows
    up = F._remove_small(m, 100, fill_holes=False, attach=4)
    assert not up[33:37, 20:24].any() and not up[33:37, 46:50].any()
    top = F._remove_small(m, 100, fill_holes=False, attach=4, down=None)
    assert top[33:37, 20:24].all() and top[33:37, 46:50].all()


def test_background_mixture_two_modes():
    """A pixel block flickering between two colours on the plate is background in
    both states with K=2 while the colour half-way between is foreground; K=1
    (one wide Gaussian) gets the half-way colour wrong."""
    rng = np.random.default_rng(1)
    H, W = 40, 50
    plates = []
    for t in range(8):
        f = np.full((H, W, 3), 120.0) + rng.normal(0, 2, (H, W, 3))
        f[10:20, 10:20] = (200, 60, 60) if t % 2 else (60, 200, 60)
        f[10:20, 10:20] += rng.normal(0, 2, (10, 10, 3))
        plates.append(np.clip(f, 0, 255).astype(np.uint8))
    bg2 = F.BackgroundModel(n_components=2).fit(plates)
    bg1 = F.BackgroundModel(n_components=1).fit(plates)
    for state in ((200, 60, 60), (60, 200, 60)):
        img = plates[0].copy()
        img[10:20, 10:20] = state
        assert bg2.foreground_probability(img)[11:19, 11:19].max() < 0.05
    img = plates[0].copy()
    img[10:20, 10:20] = (130, 130, 60)
    assert bg2.foreground_probability(img)[11:19, 11:19].min() > 0.9
    assert bg1.foreground_probability(img)[11:19, 11:19].max() < 0.5
    assert bg2.means.shape == (2, H, W, 3) and bg2.sigmas.min() >= bg2.sigma_floor - 1e-4


def _em_reference(X, K, floor2, n_iter):
    """The per-pixel EM written plainly, with (K, P, T, 3) arrays of differences."""
    P, T, _ = X.shape
    med = np.median(X, axis=1)
    mu = [med]
    dmin = ((X - med[:, None]) ** 2).sum(-1)
    for _ in range(1, K):
        c = X[np.arange(P), np.argmax(dmin, axis=1)]
        mu.append(c)
        dmin = np.minimum(dmin, ((X - c[:, None]) ** 2).sum(-1))
    mu = np.stack(mu)
    var = np.full((K, P), floor2, np.float32)
    wt = np.full((K, P), 1.0 / K, np.float32)
    for _ in range(n_iter):
        d2 = ((X[None] - mu[:, :, None]) ** 2).sum(-1)
        logr = np.log(wt)[..., None] - 1.5 * np.log(var)[..., None] - d2 / (2.0 * var[..., None])
        logr -= logr.max(0, keepdims=True)
        r = np.exp(logr)
        r /= r.sum(0, keepdims=True)
        nk = r.sum(2) + 1e-6
        wt = (nk / T).astype(np.float32)
        mu = (np.einsum("kpt,ptc->kpc", r, X) / nk[..., None]).astype(np.float32)
        d2 = ((X[None] - mu[:, :, None]) ** 2).sum(-1)
        var = np.maximum((r * d2).sum(2) / (3.0 * nk), floor2).astype(np.float32)
        wt = np.maximum(wt, 1e-3)
        wt /= wt.sum(0, keepdims=True)
    return mu, var, wt


def test_background_em_matches_the_plain_formulation():
    """The EM's per-channel squared differences (no (K, P, T, 3) array) give the plain
    formulation's means, variances and weights bit for bit (seeded plates: two colour
    modes, noise), so the models and every figure measured with them are unchanged."""
    rng = np.random.default_rng(3)
    P, T = 500, 9
    base = rng.uniform(20, 235, (P, 1, 3))
    alt = rng.uniform(20, 235, (P, 1, 3))
    X = np.where(rng.random((P, T, 1)) < 0.3, alt, base) + rng.normal(0, 3, (P, T, 3))
    X = np.clip(X, 0, 255).astype(np.float32)
    for K in (2, 3):                 # (K = 1 has no EM: median and spread)
        bg = F.BackgroundModel(n_components=K)
        for got, want in zip(bg._em(X, K, 16.0), _em_reference(X, K, 16.0, bg.n_iter)):
            np.testing.assert_array_equal(got, want)


def test_background_transient_object_on_plate_is_not_background():
    """Something in 1 of 8 plate frames (or the actor, when learning from the take)
    is not background with the default min_weight; it is with min_weight=0."""
    rng = np.random.default_rng(8)
    H, W = 30, 40
    plates = []
    for t in range(8):
        f = np.full((H, W, 3), 110.0) + rng.normal(0, 2, (H, W, 3))
        if t == 3:
            f[5:15, 5:15] = (30, 60, 220)
        plates.append(np.clip(f, 0, 255).astype(np.uint8))
    img = plates[0].copy()
    img[5:15, 5:15] = (30, 60, 220)
    p = F.BackgroundModel().fit(plates).foreground_probability(img)
    assert p[6:14, 6:14].min() > 0.9 and p[20:, 20:].max() < 0.05
    p0 = F.BackgroundModel(min_weight=0.0).fit(plates).foreground_probability(img)
    assert p0[6:14, 6:14].max() < 0.5


def test_background_errors():
    bg = F.BackgroundModel()
    with pytest.raises(MocapInputError, match="before fit"):
        bg.foreground_probability(np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(MocapInputError, match="frame 1"):
        bg.fit([np.zeros((4, 4, 3), np.uint8), np.zeros((5, 4, 3), np.uint8)])
    bg.fit([np.zeros((4, 4, 3), np.uint8)])
    with pytest.raises(MocapInputError, match="4x4"):
        bg.foreground_probability(np.zeros((5, 4, 3), np.uint8))


# ------------------------------------------------------------------ colour edges
def smooth_step(H, W, angle, c0, c1, offset=(0.0, 0.0), width=0.6):
    """Colour step across the line through the image centre (+offset) with tangent
    at ``angle``: anti-aliased (tanh profile).  Returns image and signed distance."""
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float64)
    cu, cv = (W - 1) / 2 + offset[0], (H - 1) / 2 + offset[1]
    n = np.array([-np.sin(angle), np.cos(angle)])
    d = (uu - cu) * n[0] + (vv - cv) * n[1]
    t = 0.5 * (1 + np.tanh(d / width))[..., None]
    img = np.asarray(c0, float) * (1 - t) + np.asarray(c1, float) * t
    return np.clip(np.rint(img), 0, 255).astype(np.uint8), d


def test_edges_on_drawn_boundary():
    H, W = 160, 200
    rng = np.random.default_rng(2)
    img = np.full((H, W, 3), (90, 110, 100), np.float64)
    c, R = np.array([97.3, 81.6]), 47.0
    vv, uu = np.mgrid[0:H, 0:W]
    # anti-aliased disc by 4x4 supersampling
    ss = np.zeros((H, W))
    for dy in np.arange(4) / 4 - 0.375:
        for dx in np.arange(4) / 4 - 0.375:
            ss += ((uu + dx - c[0]) ** 2 + (vv + dy - c[1]) ** 2 <= R * R) / 16
    img = img * (1 - ss[..., None]) + np.array((30, 170, 220)) * ss[..., None]
    img = np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
    edges, ori = F.color_edges(img)
    r, cc = np.nonzero(edges)
    dist = np.abs(np.hypot(cc - c[0], r - c[1]) - R)
    assert dist.max() <= 1.0
    # recall: each boundary sample has an edge pixel within 1 px
    th = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    bpts = c + R * np.stack([np.cos(th), np.sin(th)], 1)
    ep = np.stack([cc, r], 1)
    dmin = np.sqrt(((bpts[:, None] - ep[None]) ** 2).sum(-1)).min(1)
    assert np.mean(dmin <= 1.0) > 0.97
    # orientation is the tangent: perpendicular to the radius
    radial = np.arctan2(r - c[1], cc - c[0])
    tang = (radial + np.pi / 2) % np.pi
    err = np.abs((ori[r, cc] - tang + np.pi / 2) % np.pi - np.pi / 2)
    assert np.degrees(err).max() < 6.0
    assert ori.dtype == np.float32 and ori.min() >= 0 and ori.max() < np.pi
    # mask: no edges outside it
    mask = np.zeros((H, W), bool)
    mask[:, : W // 2] = True
    em, _ = F.color_edges(img, mask=mask)
    assert em.any() and not em[~mask].any()
    # relative thresholds (fractions of a robust max strength) also find the circle
    er, _ = F.color_edges(img, low=0.15, high=0.4, relative=True)
    r2, c2 = np.nonzero(er)
    assert len(r2) > 200 and np.mean(np.abs(np.hypot(c2 - c[0], r2 - c[1]) - R) <= 1) > 0.9


@pytest.mark.parametrize("deg", [0, 17, 45, 72, 90, 120, 161])
def test_edge_orientation_at_angles(deg):
    a = np.radians(deg)
    img, d = smooth_step(101, 121, a, (40, 80, 120), (180, 140, 60))
    edges, ori = F.color_edges(img)
    border = np.zeros_like(edges)
    border[6:-6, 6:-6] = True
    r, c = np.nonzero(edges & border)
    assert len(r) > 60
    assert np.abs(d[r, c]).max() <= 1.0
    err = np.abs((ori[r, c] - a % np.pi + np.pi / 2) % np.pi - np.pi / 2)
    assert np.degrees(err).max() < 2.0, np.degrees(err).max()


def test_opposite_channel_gradients_do_not_cancel():
    """B goes up while R goes down across the edge: the grey level is constant,
    a summed-gradient detector sees nothing, the structure tensor sees the edge."""
    a = np.radians(30)
    img, d = smooth_step(101, 121, a, (60, 120, 190), (190, 120, 60))
    grey = img.astype(float).mean(2)
    assert np.ptp(grey) <= 1.0
    summed = img.astype(np.float32).sum(2)
    gx = cv2.Sobel(summed, cv2.CV_32F, 1, 0) / 8
    assert np.abs(gx).max() < 3.0
    edges, ori = F.color_edges(img)
    r, c = np.nonzero(edges[6:-6, 6:-6])
    r, c = r + 6, c + 6
    assert len(r) > 60 and np.abs(d[r, c]).max() <= 1.0
    err = np.abs((ori[r, c] - a + np.pi / 2) % np.pi - np.pi / 2)
    assert np.degrees(err).max() < 2.0


# ------------------------------------------------------------------ chamfer map
def test_chamfer_map_distances():
    H, W = 90, 110
    rng = np.random.default_rng(3)
    edges = np.zeros((H, W), bool)
    pts = np.stack([rng.integers(0, W, 12), rng.integers(0, H, 12)], 1)
    edges[pts[:, 1], pts[:, 0]] = True
    sil = np.zeros((H, W), bool)
    r0, r1, c0, c1 = 30, 60, 40, 80
    sil[r0:r1 + 1, c0:c1 + 1] = True
    vv, uu = np.mgrid[0:H, 0:W].astype(float)
    d_edges = np.sqrt(((np.stack([uu, vv], -1)[..., None, :] - pts) ** 2).sum(-1)).min(-1)
    # exact distance from pixel centres to the boundary of the box
    # [c0-0.5, c1+0.5] x [r0-0.5, r1+0.5]
    bx0, bx1, by0, by1 = c0 - 0.5, c1 + 0.5, r0 - 0.5, r1 + 0.5
    dx = np.maximum(np.maximum(bx0 - uu, uu - bx1), 0)
    dy = np.maximum(np.maximum(by0 - vv, vv - by1), 0)
    outside = np.hypot(dx, dy)
    inside = np.minimum.reduce([uu - bx0, bx1 - uu, vv - by0, by1 - vv])
    d_sil = np.where(sil, inside, outside)
    for md in (50.0, 12.0):
        dm = F.chamfer_map(edges, sil, max_dist=md)
        assert dm.dtype == np.float32 and dm.shape == (H, W)
        expect = np.minimum(d_edges, md) + np.minimum(d_sil, md)
        assert np.abs(dm - expect).max() <= 0.5
        only_e = F.chamfer_map(edges, None, max_dist=md)
        assert np.abs(only_e - np.minimum(d_edges, md)).max() < 1e-3
        assert only_e.max() <= md and dm.max() <= 2 * md
    # degenerate inputs: no edges, empty silhouette
    z = F.chamfer_map(np.zeros((H, W), bool), np.zeros((H, W), bool), max_dist=7.0)
    assert np.all(z == 14.0)


# ------------------------------------------------------------------ bilinear
def test_bilinear_exact_on_linear_map():
    H, W = 20, 30
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float64)
    m = 3.0 + 0.7 * uu - 1.3 * vv
    rng = np.random.default_rng(4)
    uv = np.stack([rng.uniform(0, W - 1, 200), rng.uniform(0, H - 1, 200)], 1)
    val, grad = F.bilinear(m, uv)
    assert np.allclose(val, 3.0 + 0.7 * uv[:, 0] - 1.3 * uv[:, 1], atol=1e-12)
    assert np.allclose(grad, [0.7, -1.3], atol=1e-12)
    ij = np.array([[0, 0], [5, 7], [W - 1, H - 1], [W - 1, 0]], float)
    assert np.allclose(F.bilinear(m, ij)[0], m[ij[:, 1].astype(int), ij[:, 0].astype(int)])


def test_bilinear_gradient_vs_fd_and_clamping():
    rng = np.random.default_rng(5)
    H, W = 25, 35
    m = rng.normal(size=(H, W)).astype(np.float32)
    u = rng.integers(0, W - 1, 300) + rng.uniform(0.1, 0.9, 300)
    v = rng.integers(0, H - 1, 300) + rng.uniform(0.1, 0.9, 300)
    uv = np.stack([u, v], 1)
    _, g = F.bilinear(m, uv)
    h = 1e-5
    for k in range(2):
        e = np.zeros(2)
        e[k] = h
        fd = (F.bilinear(m, uv + e)[0] - F.bilinear(m, uv - e)[0]) / (2 * h)
        assert np.allclose(g[:, k], fd, atol=1e-6)
    # outside: clamped value, zero derivative along the clamped axis
    out = np.array([[-3.0, 4.5], [W + 2.0, 4.5], [7.25, -1.0], [7.25, H + 5.0], [-1, -1]])
    val, g = F.bilinear(m, out)
    cl = np.array([[0, 4.5], [W - 1, 4.5], [7.25, 0], [7.25, H - 1], [0, 0]])
    assert np.allclose(val, F.bilinear(m, cl)[0])
    assert np.all(g[[0, 1, 4], 0] == 0) and np.all(g[[2, 3, 4], 1] == 0)
    # the non-clamped derivative is still right (FD along v at u clamped)
    fd = (F.bilinear(m, out[:1] + [0, h])[0] - F.bilinear(m, out[:1] - [0, h])[0]) / (2 * h)
    assert np.allclose(g[0, 1], fd, atol=1e-6)


# ------------------------------------------------------------------ compute_features
def test_compute_features(scene):
    _, img, ell, shadow, bg = scene
    ff = F.compute_features(img, bg, edge_mask_dilate=7)
    assert isinstance(ff, F.FrameFeatures)
    assert iou(ff.silhouette, ell) > 0.95
    near = cv2.dilate(ff.silhouette.astype(np.uint8),
                      cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (15, 15))) > 0
    assert ff.edges.any() and not ff.edges[~near].any()
    r, c = np.nonzero(ff.edges)
    assert ff.edge_points.shape == (len(r), 2)
    assert np.array_equal(ff.edge_points, np.stack([c, r], 1).astype(float))
    # on the actor's outline both terms of the chamfer map are ~0
    cnt, _ = cv2.findContours(ell.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    b = cnt[0][:, 0, :].astype(float)
    vals, _ = F.bilinear(ff.dmap, b)
    assert np.median(vals) < 1.5
    assert ff.dmap.dtype == np.float32
    # the edge map of the background texture is not used
    e_all, _ = F.color_edges(img)
    assert e_all.sum() > 1.5 * ff.edges.sum()


# ------------------------------------------------------------------ oriented edges
def test_oriented_kernel_normalised_ramp():
    k, (c, c2), n = F.oriented_kernel(40, np.radians(25), sigma_across=2.0)
    assert c == c2 and k.shape == (2 * c + 1, 2 * c + 1)
    ys, xs = np.mgrid[-c:c + 1, -c:c + 1]
    assert abs((k * (xs * n[0] + ys * n[1])).sum() - 1.0) < 1e-5
    assert abs(k.sum()) < 1e-5


def test_oriented_kernel_response():
    a = np.radians(35)
    H, W = 121, 121
    img, d = smooth_step(H, W, a, (50, 50, 50), (170, 170, 170), offset=(0.4, -0.3))
    grey = img[..., 0].astype(np.float32)
    ctr = (H // 2, W // 2)

    def resp(angle):
        k, _, _ = F.oriented_kernel(40, angle, sigma_across=2.0)
        return cv2.filter2D(grey, cv2.CV_32F, k, borderType=cv2.BORDER_REPLICATE)

    r = np.abs(resp(a))
    # strongest along a normal profile through the centre, on the edge
    n = np.array([-np.sin(a), np.cos(a)])
    ts = np.arange(-15, 16)
    pu = np.rint(ctr[1] + ts * n[0]).astype(int)
    pv = np.rint(ctr[0] + ts * n[1]).astype(int)
    prof = r[pv, pu]
    best = np.argmax(prof)
    assert abs(d[pv[best], pu[best]]) <= 1.0
    # a 120-level step peaks near 120 / (sqrt(2 pi) 2) = 24 grey levels / px
    assert 20 < prof.max() < 26
    # matching angle beats every other angle; perpendicular is much weaker
    on_edge = np.abs(d) < 0.7
    on_edge[:30] = on_edge[-30:] = False
    on_edge[:, :30] = on_edge[:, -30:] = False
    m_match = r[on_edge].mean()
    for dd in (10, 20, 45, 90):
        for sgn in (1, -1):
            other = np.abs(resp(a + sgn * np.radians(dd)))[on_edge].mean()
            assert other < m_match
    perp = np.abs(resp(a + np.pi / 2))[on_edge].mean()
    assert perp < 0.1 * m_match


def test_oriented_edges_drop_clutter():
    """An edge along the predicted segment is found; a perpendicular clutter edge
    crossing the same patch is not (color_edges finds both)."""
    H, W = 140, 160
    a = np.radians(20)
    img, d = smooth_step(H, W, a, (60, 90, 160), (150, 170, 60), offset=(0, 0))
    # clutter: a vertical-ish bright stripe crossing the edge (perpendicular to it)
    vv, uu = np.mgrid[0:H, 0:W].astype(float)
    ac = (uu - 90) * np.cos(a) + (vv - 70) * np.sin(a)
    img = img.astype(float)
    img[(ac > 0) & (ac < 6)] = (230, 230, 230)
    img = np.clip(img + np.random.default_rng(6).normal(0, 2, img.shape), 0, 255)
    img = img.astype(np.uint8)
    ctr = np.array([(W - 1) / 2, (H - 1) / 2])
    t = np.array([np.cos(a), np.sin(a)])
    nrm = np.array([-t[1], t[0]])
    seg = np.array([[ctr - 45 * t + 2.5 * nrm, ctr + 45 * t + 2.5 * nrm]])  # 2.5 px off
    e, s = F.oriented_edges(img, seg, return_strength=True)
    r, c = np.nonzero(e)
    assert len(r) > 60
    assert np.abs(d[r, c]).max() <= 1.0                 # only the true edge
    assert s.max() > 0 and e.dtype == bool and e.shape == (H, W)
    # standard edges do pick up the clutter inside the same band
    ce, _ = F.color_edges(img)
    r2, c2 = np.nonzero(ce)
    rel = np.stack([c2, r2], 1) - seg[0, 0]
    al, acr = rel @ t, rel @ nrm
    inband = (al > 0) & (al < 90) & (np.abs(acr) < 8)
    assert np.sum(inband & (np.abs(d[r2, c2]) > 2)) > 5
    # degenerate segments are ignored
    assert not F.oriented_edges(img, [[[5, 5], [5.2, 5]]]).any()


# ------------------------------------------------------------------ timings (printed)
def test_timings_800x600(capsys):
    """Prints the cost of each stage on an 800x600 frame (not asserted: the
    machine is shared); figures are quoted in the report."""
    plates, img, ell, shadow = make_scene(600, 800, seed=7, n_plates=4)
    bg = F.BackgroundModel().fit(plates)

    def best(f, n=5):
        f()
        ts = []
        for _ in range(n):
            t0 = time.perf_counter()
            out = f()
            ts.append(time.perf_counter() - t0)
        return 1e3 * min(ts), out

    t_p, _ = best(lambda: bg.foreground_probability(img))
    t_s, sil = best(lambda: F.silhouette(img, bg))
    t_e, (e, _) = best(lambda: F.color_edges(img))
    t_c, _ = best(lambda: F.chamfer_map(e, sil))
    t_f, _ = best(lambda: F.compute_features(img, bg))
    with capsys.disabled():
        print(f"\n800x600: probability {t_p:.1f} ms, silhouette {t_s:.1f} ms "
              f"(IoU {iou(sil, ell):.3f}), edges {t_e:.1f} ms, chamfer {t_c:.1f} ms, "
              f"compute_features {t_f:.1f} ms")
    assert iou(sil, ell) > 0.95


def test_denoising_follows_the_plate_noise():
    """``denoise="auto"``: the Gaussian follows the plate's measured temporal noise (none for
    still plates: the same model, bit for bit, as ``denoise=0``); on a camera with 12 grey
    levels of noise per channel, it makes the silhouette much closer to the actor."""
    assert F.denoise_sigma(0.0) == 0.0 and F.denoise_sigma(1.0) == 0.0          # under half a pixel
    assert F.denoise_sigma(3.5) == pytest.approx(3.5 / (2 * np.sqrt(np.pi)))
    assert F.denoise_sigma(100.0) == F.DENOISE_MAX_SIGMA
    with pytest.raises(MocapInputError, match="denoise"):
        F.BackgroundModel(denoise=-1)
    plates, img, ell, _ = make_scene(noise=0.0, seed=3)
    auto, off = F.BackgroundModel().fit(plates), F.BackgroundModel(denoise=0).fit(plates)
    assert auto.plate_noise == 0.0 and auto.denoise_sigma == 0.0
    flicker = [np.clip(plates[0] * g, 0, 255).astype(np.uint8) for g in (1.0, 1.02, 0.98, 1.01)]
    assert F.BackgroundModel().fit(flicker).plate_noise < 0.6        # a light's flicker is not noise
    assert np.array_equal(auto.foreground_probability(img), off.foreground_probability(img))
    plates, img, ell, shadow = make_scene(noise=12.0, n_plates=20, seed=3)
    auto, off = F.BackgroundModel().fit(plates), F.BackgroundModel(denoise=0).fit(plates)
    # grey = 0.114 B + 0.587 G + 0.299 R of independent channels: 12 * 0.668 = 8.0 grey levels
    assert auto.plate_noise == pytest.approx(8.0, rel=0.1) and auto.denoise_sigma == F.DENOISE_MAX_SIGMA
    assert off.denoise_sigma == 0.0 and auto.grey_noise < 0.5 * auto.plate_noise
    # pixels on the wrong side of P = 0.5 (grabCut cleans most of them up: both silhouettes
    # are good on this bright actor; a dark actor on a grey floor has no such margin)
    p_auto, p_off = auto.foreground_probability(img), off.foreground_probability(img)
    wrong = [int((p > 0.5)[~ell].sum() + (p <= 0.5)[ell].sum()) for p in (p_auto, p_off)]
    assert wrong[0] < 0.5 * wrong[1], wrong
    assert np.mean(p_auto[shadow] > 0.5) < np.mean(p_off[shadow] > 0.5)            # no actor spread into his shadow
    assert iou(F.silhouette(img, auto), ell) > 0.99
    # the cues, the silhouette and the edges all see the denoised image
    cues = F.image_cues(img, auto, prior=False)
    assert np.array_equal(cues.image, auto.denoised(img)) and F.image_cues(img, off, prior=False).image is None
    a, b = F.compute_features(img, auto, cues=cues), F.compute_features(img, auto)
    assert np.array_equal(a.silhouette, b.silhouette) and np.array_equal(a.edges, b.edges)
    noisy_edges = F.compute_features(img, off).edges.sum()
    assert a.edges.sum() < 0.5 * noisy_edges, (a.edges.sum(), noisy_edges)          # the noise's own edges gone
