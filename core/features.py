"""Image features for the tracker (docs/method.md §5, §6): silhouettes, colour edges,
chamfer maps, bilinear reads, model-based oriented edges.

Conventions: images are uint8 ``(H, W, 3)`` **BGR**; pixel coordinates ``(u, v)``
with u = column, v = row, ``(0, 0)`` = centre of the top-left pixel; angles in
radians measured in the image from the +u axis towards +v (so, v pointing
down, a positive angle turns clockwise on screen); orientations of lines live in
``[0, pi)``.  Gradient magnitudes are in grey levels per pixel.

Background model (``BackgroundModel``)
--------------------------------------
Written in numpy: for every pixel a mixture of K (default 2, at most the number
of plate frames) isotropic Gaussians in BGR is fitted by a few EM iterations
over the empty-plate frames, with the standard deviation floored at
``sigma_floor`` grey levels (sensor noise + compression: a handful of plate
frames underestimates the variance).  ``foreground_probability`` is a proper
posterior:

    P(fg | I) = pi_fg U / (pi_fg U + (1 - pi_fg) p_bg(I)),   U = 1 / 256^3

(foreground colour uniform over the colour cube) with a **shadow-aware**
background density: each component k explains I either as itself,
N(I; mu_k, s_k^2), or (prior ``shadow_prior``) as a shadowed / lit version of
itself a * mu_k with the brightness a uniform in ``shadow_range`` = [0.4, 1.15]:
integrating a out (Laplace, exact for a inside the range) gives a 2-D Gaussian
on the chroma distortion |I - a* mu_k| (a* = I.mu_k / |mu_k|^2 clipped to the
range) times 1 / (|mu_k| (a_hi - a_lo)).  So a darker pixel of the same chroma
is background (shadow), a pixel of another chroma is foreground.

That alone takes an actor wearing a darker shade of the background colour (brown
trousers on a wooden floor) for shadow.  A cast shadow dims the background but keeps
its texture, the actor hides it, so (``shadow_texture=True``) the shadow hypothesis is
weighted per pixel by how well the image's local texture still matches the
background's (``shadow_plausibility``): the grey image is first divided by its
shading, the ratio I / B median-filtered over the window (a median keeps a shadow's
border sharp, so a window straddling the border still compares like with like); then
the normalised cross-correlation of that with the grey background B over a (2r+1)^2
window (r = ``texture_radius``) is mapped linearly from 0 at ``ncc_range[0]`` to 1 at
``ncc_range[1]``.  Where the dimmed background texture is too weak to measure against
noise (shading ratio times the window's standard deviation of B below
``texture_min_std`` grey levels, or below ``texture_noise_factor`` times the plate's own
grey-level noise, its temporal standard deviation over the plate frames) there is
nothing to compare and the weight stays 1:
there a dark actor of the background's chroma is still taken for shadow.

Denoising (``denoise``)
-----------------------
A camera's sensor noise is independent from pixel to pixel and frame to frame, so a
per-pixel test against the plate meets it at every pixel: at 12 grey levels a dark actor
against a grey floor is background here, foreground there.  With ``denoise="auto"`` (the
default) the model measures the plate's grey-level temporal noise when it is fitted
(``plate_noise``: the median over pixels of the standard deviation over the plate frames;
0 for the studio's still renders, 3.5 for a noisy camera after H.264, 9 without
compression) and smooths with a spatial sigma of ``noise / (2 sqrt(pi))`` px
(:func:`denoise_sigma`: what takes white noise down to about one grey level; none below
half a pixel, at most 2 px), edge-preserving: a bilateral filter whose colour sigma is
``DENOISE_COLOUR`` (5) times the noise, so an outline a few times the noise is kept sharp
where a Gaussian would spread the actor into his shadow.  It is applied to the plate
frames and every image the model is asked about, before the mixture, the probabilities
and the texture test; :func:`image_cues` (so :func:`compute_features`) also gives the
edges and grabCut the denoised image (``BackgroundModel.denoised``), :func:`silhouette`
called on its own does not.  A number instead of "auto" is that spatial sigma; 0 turns
it off.

Silhouette (``silhouette``)
---------------------------
Threshold P > 0.5, drop specks; then (``refine=True``) cv2.grabCut initialised
with a mask built from P: sure fg = P > 0.95 eroded by 1 px, probable fg =
P > 0.5, probable bg = P <= 0.5, sure bg = P < 0.05 and more than ``band``
pixels from the thresholded foreground.  GrabCut runs only inside the bounding
box of the foreground plus ``margin`` px, at half resolution when that box has
more than ``half_res_above`` pixels (the result is upsampled and the full-
resolution sure labels re-imposed).  One grabCut iteration by default (more
barely changed the result and cost time: docs/benchmarks.md).  GrabCut
fits its own colour GMMs for actor / background and decides the probable pixels
with a contrast-sensitive smoothness term.  Finally morphological clean-up:
opening 3x3, keep connected components of at least ``min_area`` pixels (default
0.05 % of the image, at least 20 px), fill holes smaller than ``min_area``.

Colour edges (``color_edges``)
------------------------------
Di Zenzo / multi-channel Canny: derivative-of-Gaussian filters (sigma, px;
sigma = 0 falls back to plain Sobel) on each channel, structure tensor
G = sum_c [[Ix Ix, Ix Iy], [Ix Iy, Iy Iy]] smoothed by a Gaussian of ``rho``
(default 0.5 px), edge strength sqrt(lambda_max), gradient direction from the
major eigenvector (an axis, so opposite gradients in two channels add instead
of cancelling), edge orientation = gradient direction + pi/2 in [0, pi);
non-maximum suppression along the gradient (4 sectors) and hysteresis
(8-connected), both by cv2.Canny fed with the synthetic gradient
sqrt(lambda_max) (cos, sin)(theta_g) (see ``_nms_hysteresis``).  Thresholds are
absolute by default (low 4, high 10 grey levels / px: a 25-level step in one
channel after sigma=1 smoothing peaks at 10) or, with ``relative=True``,
fractions of a robust maximum (the 99.5th percentile of the NMS maxima; e.g.
low=0.15, high=0.4).

Chamfer map (``chamfer_map``): min(DT(edges), max_dist) + min(DT(silhouette
boundary), max_dist), exact Euclidean (cv2.DIST_MASK_PRECISE).  Edges are points
(pixel centres); the silhouette boundary is the staircase between fg and bg
pixels, so its distance is the pixel-centre distance to the nearest pixel of the
other label minus 0.5.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .errors import MocapInputError

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

_LOG_U = -3.0 * np.log(256.0)  # uniform foreground colour density


def _as_bgr(img, what="image"):
    img = np.asarray(img)
    if img.ndim != 3 or img.shape[2] != 3:
        raise MocapInputError(f"{what}: expected a (H, W, 3) BGR image, got shape {img.shape}")
    return img


# --------------------------------------------------------------------------- background
def _temporal_noise(frames):
    """Grey-level temporal noise of still frames: the median over pixels of their standard
    deviation over the frames (0 for a single frame), each frame first scaled to the
    frames' mean brightness, so a light's flicker or an exposure change is not counted."""
    if len(frames) < 2:
        return 0.0
    G = np.stack([cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in frames]).astype(np.float32)
    means = G.mean(axis=(1, 2))
    G *= (means.mean() / np.maximum(means, 1e-3))[:, None, None]
    return float(np.median(G.std(axis=0, ddof=1)))


#: the residual grey-level noise the denoising aims at, and its largest spatial sigma (px)
DENOISE_TARGET, DENOISE_MAX_SIGMA = 1.0, 2.0
#: the bilateral filter's colour sigma, in units of the plate's grey-level noise: OpenCV
#: weighs the L1 colour difference, which for two pixels of one colour is on average
#: 3 x 0.8 x sqrt(2) x the channel noise (the grey noise / 0.67 for independent channels),
#: 5 x the grey noise; a colour step well above it (an actor's outline) is kept
DENOISE_COLOUR = 5.0


def denoise_sigma(noise: float) -> float:
    """The Gaussian (px) that takes white noise of std ``noise`` (grey levels) down to
    :data:`DENOISE_TARGET`: a Gaussian of sigma s divides white noise by 2 s sqrt(pi);
    0 below half a pixel (a clean camera), at most :data:`DENOISE_MAX_SIGMA`."""
    s = float(noise) / (2.0 * np.sqrt(np.pi) * DENOISE_TARGET)
    return 0.0 if s < 0.5 else min(s, DENOISE_MAX_SIGMA)


class BackgroundModel:
    """Per-pixel Gaussian mixture of the empty plate, shadow-aware (module docstring).

    Parameters: n_components K (2-3), sigma_floor (grey levels), shadow_range
    (brightness factors accepted as shadow / light change), shadow_prior, fg_prior
    (pi_fg), n_iter (EM iterations), min_weight: a component explaining less than
    this fraction of the plate frames is dropped (weight 0) -- so something that
    crossed the plate in one frame, or an actor when the model is learnt from the
    take itself, is not background.  shadow_texture, texture_radius (px),
    texture_min_std (grey levels), ncc_range, texture_noise_factor: the texture test that keeps a dark
    actor of the background's chroma from passing for shadow; denoise: "auto", or the
    spatial sigma (px) of the bilateral filter that smooths plates and images first, 0:
    none (module docstring).
    After ``fit``: ``means`` (K, H, W, 3) float32, ``sigmas`` (K, H, W) float32,
    ``weights`` (K, H, W) float32.
    """

    def __init__(self, n_components: int = 2, sigma_floor: float = 4.0, shadow_range: Sequence[float] = (0.4, 1.15),
                 shadow_prior: float = 0.5, fg_prior: float = 0.5, n_iter: int = 8, min_weight: float = 0.2,
                 shadow_texture: bool = True, texture_radius: int = 4, texture_min_std: float = 1.5,
                 ncc_range: Sequence[float] = (0.3, 0.7), texture_noise_factor: float = 1.5,
                 denoise: float | str = "auto") -> None:
        self.n_components = int(n_components)
        self.sigma_floor = float(sigma_floor)
        self.shadow_range = (float(shadow_range[0]), float(shadow_range[1]))
        self.shadow_prior = float(shadow_prior)
        self.fg_prior = float(fg_prior)
        self.n_iter = int(n_iter)
        self.min_weight = float(min_weight)
        self.shadow_texture = bool(shadow_texture)
        self.texture_radius = int(texture_radius)
        self.texture_min_std = float(texture_min_std)
        self.ncc_range = (float(ncc_range[0]), float(ncc_range[1]))
        self.texture_noise_factor = float(texture_noise_factor)
        if not (denoise == "auto" or float(denoise) >= 0):
            raise MocapInputError(f"background model: denoise {denoise!r}: give 'auto' or a sigma >= 0 (px)")
        self.denoise = denoise
        self.denoise_sigma = 0.0        #: px, the denoising's spatial sigma (set by fit; 0: none)
        self.plate_noise = 0.0          #: the plate's grey-level noise as filmed (before the denoising)
        self.grey_noise = 0.0
        self.learnt_from_take = False   #: set by core.pipeline.background_models: may hold the actor
        self.means = self.sigmas = self.weights = None
        self._cache = None

    @property
    def size(self) -> tuple[int, int] | None:
        return None if self.means is None else (self.means.shape[2], self.means.shape[1])

    def fit(self, frames: Iterable[np.ndarray]) -> BackgroundModel:
        """Learn the model from empty-plate frames: iterable of uint8 (H, W, 3) BGR."""
        frames = [_as_bgr(f, "background plate") for f in frames]
        if not frames:
            raise MocapInputError("background plate: no frames given")
        h, w = frames[0].shape[:2]
        for i, f in enumerate(frames):
            if f.shape[:2] != (h, w):
                raise MocapInputError(f"background plate frame {i} is {f.shape[1]}x{f.shape[0]},"
                                      f" frame 0 is {w}x{h}")
        T = len(frames)
        self.plate_noise = _temporal_noise(frames)
        self.denoise_sigma = (denoise_sigma(self.plate_noise) if self.denoise == "auto"
                              else float(self.denoise))
        frames = [self._smooth(f) for f in frames]
        K = max(1, min(self.n_components, T))
        X = np.stack([f.reshape(-1, 3) for f in frames], axis=1).astype(np.float32)  # (P,T,3)
        P = X.shape[0]
        means = np.empty((K, P, 3), np.float32)
        var = np.empty((K, P), np.float32)
        wts = np.empty((K, P), np.float32)
        floor2 = self.sigma_floor ** 2
        chunk = 65536
        for a in range(0, P, chunk):
            m, v, wt = self._em(X[a:a + chunk], K, floor2)
            means[:, a:a + chunk], var[:, a:a + chunk], wts[:, a:a + chunk] = m, v, wt
        self.means = means.reshape(K, h, w, 3)
        self.sigmas = np.sqrt(var).reshape(K, h, w)
        if K > 1 and self.min_weight > 0:
            best = wts.argmax(0)
            drop = wts < self.min_weight
            drop[best, np.arange(P)] = False
            wts[drop] = 0.0
            wts /= wts.sum(0, keepdims=True)
        self.weights = wts.reshape(K, h, w)
        # the plate's own grey-level noise after the denoising (the texture test only
        # trusts background texture clearly above it)
        self.grey_noise = _temporal_noise(frames) if self.denoise_sigma > 0 else self.plate_noise
        self._cache = None
        return self

    def denoised(self, img: np.ndarray) -> np.ndarray:
        """``img`` (uint8 BGR) as the model sees it: through its denoising filter, or itself
        when it has none (module docstring)."""
        return self._smooth(_as_bgr(img))

    def _smooth(self, img):
        """``img`` through the model's edge-preserving denoising (itself when there is none):
        a bilateral filter of spatial sigma ``denoise_sigma`` and colour sigma
        :data:`DENOISE_COLOUR` times the plate's noise."""
        if self.denoise_sigma <= 0:
            return img
        return cv2.bilateralFilter(img, -1, DENOISE_COLOUR * max(self.plate_noise, 1.0), self.denoise_sigma)

    def _em(self, X, K, floor2):
        """EM for an isotropic K-Gaussian mixture per pixel. X (P, T, 3)."""
        P, T, _ = X.shape
        med = np.median(X, axis=1)                                   # (P,3)
        mu = [med]
        dmin = ((X - med[:, None]) ** 2).sum(-1)                     # (P,T)
        for _ in range(1, K):                                        # farthest-point init
            j = np.argmax(dmin, axis=1)
            c = X[np.arange(P), j]
            mu.append(c)
            dmin = np.minimum(dmin, ((X - c[:, None]) ** 2).sum(-1))
        mu = np.stack(mu)                                            # (K,P,3)
        var = np.full((K, P), floor2, np.float32)
        wt = np.full((K, P), 1.0 / K, np.float32)
        if K == 1:
            d2 = ((X - mu[0][:, None]) ** 2).sum(-1)
            var[0] = np.maximum(d2.mean(1) / 3.0, floor2)
            return mu, var, wt
        # per-channel differences: the same arithmetic as summing a (K,P,T,3) array of
        # squared differences over its last axis (bit for bit), without building it
        Xc = [np.ascontiguousarray(X[..., c]) for c in range(3)]

        def sqdist(mu):
            """(K,P,T) |x - mu|^2."""
            d2 = Xc[0][None] - mu[:, :, 0, None]
            d2 *= d2
            for c in (1, 2):
                e = Xc[c][None] - mu[:, :, c, None]
                e *= e
                d2 += e
            return d2

        for _ in range(self.n_iter):
            d2 = sqdist(mu)
            logr = (np.log(wt)[..., None] - 1.5 * np.log(var)[..., None]
                    - d2 / (2.0 * var[..., None]))
            logr -= logr.max(0, keepdims=True)
            r = np.exp(logr)
            r /= r.sum(0, keepdims=True)
            nk = r.sum(2) + 1e-6                                     # (K,P)
            wt = (nk / T).astype(np.float32)
            mu = (np.einsum("kpt,ptc->kpc", r, X) / nk[..., None]).astype(np.float32)
            d2 = sqdist(mu)
            var = np.maximum((r * d2).sum(2) / (3.0 * nk), floor2).astype(np.float32)
            wt = np.maximum(wt, 1e-3)
            wt /= wt.sum(0, keepdims=True)
        return mu, var, wt

    def foreground_probability(self, img: np.ndarray, direct: bool = False,
                               denoised: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """P(actor | colour) per pixel: float32 (H, W) in [0, 1] (module docstring).
        ``denoised``: ``img`` is :meth:`denoised`'s output already.

        ``direct``: also return the same posterior with the background explaining a pixel
        only as itself, not as its shadow (``(p, p_direct)``): a pixel with a low ``p`` but
        a high ``p_direct`` is background only as a shadow, which a dark actor of the
        background's chroma also is."""
        if self.means is None:
            raise MocapInputError("background model used before fit()")
        img = _as_bgr(img)
        K, h, w, _ = self.means.shape
        if img.shape[:2] != (h, w):
            raise MocapInputError(f"image is {img.shape[1]}x{img.shape[0]}, the background "
                                  f"model is {w}x{h}")
        if self._cache is None:
            self._prepare()
        if not denoised:
            img = self._smooth(img)
        f = img.astype(np.float32)
        I0, I1, I2 = cv2.split(f)
        II = I0 * I0 + I1 * I1 + I2 * I2
        pbg = np.zeros((h, w), np.float32)
        pdir = np.zeros((h, w), np.float32) if direct else None
        lo, hi = self.shadow_range
        tex = self._plausibility(img) if self.shadow_texture else None
        for m0, m1, m2, mm, inv_mm, inv2v, c_dir, c_sh in self._cache:
            dot = I0 * m0
            dot += I1 * m1
            dot += I2 * m2
            d2 = II - 2.0 * dot + mm                   # |I - mu|^2
            a = dot * inv_mm
            np.clip(a, lo, hi, out=a)
            c2 = II - a * (2.0 * dot - a * mm)          # |I - a mu|^2
            np.maximum(d2, 0.0, out=d2)
            np.maximum(c2, 0.0, out=c2)
            d2 *= inv2v
            c2 *= inv2v
            dk = c_dir * cv2.exp(-d2)
            pbg += dk
            if direct:
                pdir += dk
            sh = c_sh * cv2.exp(-c2)
            if tex is not None:
                sh *= tex
            pbg += sh
        u = np.float32(self.fg_prior * np.exp(_LOG_U))
        pbg *= np.float32(1.0 - self.fg_prior)
        pbg += u
        if direct:
            pdir *= np.float32(1.0 - self.fg_prior)
            pdir += u
            return (u / pbg).astype(np.float32), (u / pdir).astype(np.float32)
        return (u / pbg).astype(np.float32)

    def brightness_ratio(self, img: np.ndarray) -> np.ndarray:
        """float32 (H, W): the grey level of ``img`` (as given: denoise it first) over the
        plate's (its dominant component), the plate's grey level floored at 1."""
        if self._cache is None:
            self._prepare()
        B = self._tex[2]
        g = cv2.cvtColor(_as_bgr(img), cv2.COLOR_BGR2GRAY).astype(np.float32)
        return g / np.maximum(B, 1.0)

    def shadow_plausibility(self, img: np.ndarray) -> np.ndarray:
        """float32 (H, W) in [0, 1]: does the background's texture survive in ``img``?

        1 = as in a shadow (texture kept, or too faint to tell), 0 = hidden (the actor).
        Shading-compensated normalised cross-correlation of the grey image with the grey
        background (dominant component) over (2r+1)^2 windows (module docstring)."""
        if self._cache is None:
            self._prepare()
        return self._plausibility(self._smooth(_as_bgr(img)))

    def _plausibility(self, img):
        mB, sB, B, r = self._tex
        g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32)
        out = np.ones(g.shape, np.float32)
        # only where the image differs from the plate does the weight matter: compute it in
        # the bounding box of those pixels (padded by the window), 1 elsewhere
        changed = cv2.morphologyEx((np.abs(g - B) > 10.0).astype(np.uint8), cv2.MORPH_OPEN, _K3)
        pts = cv2.findNonZero(changed)
        if pts is None:
            return out
        x, y, w, h = cv2.boundingRect(pts)
        pad = 3 * r + 2
        H, W = g.shape
        x0, y0, x1, y1 = max(0, x - pad), max(0, y - pad), min(W, x + w + pad), min(H, y + h + pad)
        out[y0:y1, x0:x1] = self._texture_weight(g[y0:y1, x0:x1], B[y0:y1, x0:x1], mB[y0:y1, x0:x1],
                                                 sB[y0:y1, x0:x1], r)
        return out

    def _texture_weight(self, g, B, mB, sB, r):
        k = (2 * r + 1,) * 2
        # undo the shading first: the brightness ratio I / B median-filtered (a median keeps
        # a shadow's border sharp), so a window straddling the border compares like with like
        q = np.clip(g / np.maximum(B, 1.0) * 128.0, 1, 255).astype(np.uint8)
        ratio = cv2.medianBlur(q, k[0]).astype(np.float32) / 128.0
        g = g / ratio
        mI = cv2.boxFilter(g, -1, k)
        vI = cv2.boxFilter(g * g, -1, k) - mI * mI
        cov = cv2.boxFilter(g * B, -1, k) - mI * mB
        ncc = cov / (np.sqrt(np.maximum(vI, 1e-2)) * np.maximum(sB, 1e-3))
        lo, hi = self.ncc_range
        out = np.clip((ncc - lo) / (hi - lo), 0.0, 1.0).astype(np.float32)
        faint = max(self.texture_min_std, self.texture_noise_factor * self.grey_noise)
        out[np.minimum(ratio, 1.0) * sB < faint] = 1.0
        return out

    def _prepare(self):
        """Per-component constants (float32 (H, W) planes) for foreground_probability."""
        lo, hi = self.shadow_range
        ps = self.shadow_prior
        cache = []
        for k in range(self.means.shape[0]):
            m0, m1, m2 = [np.ascontiguousarray(self.means[k, ..., c]) for c in range(3)]
            mm = m0 * m0 + m1 * m1 + m2 * m2
            var = self.sigmas[k].astype(np.float64) ** 2
            wk = self.weights[k].astype(np.float64)
            norm2 = 1.0 / (2.0 * np.pi * var)
            c_dir = wk * (1.0 - ps) * norm2 * np.sqrt(norm2)
            c_sh = wk * ps * norm2 / (np.maximum(np.sqrt(mm), 8.0) * (hi - lo))
            f32 = lambda x: np.ascontiguousarray(x, np.float32)
            cache.append((m0, m1, m2, f32(mm), f32(1.0 / (mm + 1.0)), f32(0.5 / var),
                          f32(c_dir), f32(c_sh)))
        # grey background (dominant component) and its window statistics, for the texture test
        best = np.argmax(self.weights, axis=0)
        mu = np.take_along_axis(self.means, best[None, ..., None], 0)[0]
        B = cv2.cvtColor(np.clip(mu, 0, 255).astype(np.uint8), cv2.COLOR_BGR2GRAY).astype(np.float32)
        r = self.texture_radius
        k = (2 * r + 1,) * 2
        mB = cv2.boxFilter(B, -1, k)
        sB = np.sqrt(np.maximum(cv2.boxFilter(B * B, -1, k) - mB * mB, 0.0)).astype(np.float32)
        self._tex = (mB, sB, B, r)
        self._cache = cache


# --------------------------------------------------------------------------- silhouette
def _remove_small(mask, min_area, fill_holes=True, attach=0, min_attached=8, prob=None,
                  min_prob=0.9, feet=0.15, down=(0.0, 1.0)):
    """Keep 8-connected components of ``mask`` >= min_area px; fill holes < min_area.

    attach : also keep smaller components (>= ``min_attached`` px) that come within
        ``attach`` px of a kept one -- a hand cut off the forearm by a low-contrast wrist
        -- instead of dropping them as noise.  Not in the lowest ``feet`` of the kept
        parts' height (there, such pieces are contact shadows by the feet), and with
        ``prob`` (float (H, W) foreground probability) only pieces averaging >= ``min_prob``.
    down : the actor's down in the image, (2,) unit (u, v) (``Camera.image_down``; the
        default is an upright camera's), or None (a camera looking straight down: no
        feet rule).
    """
    m = mask.astype(np.uint8)
    n, lab, stats, cen = cv2.connectedComponentsWithStats(m, connectivity=8)
    if n > 1:
        area = stats[:, cv2.CC_STAT_AREA]
        keep = area >= min_area
        keep[0] = False
        if attach > 0 and keep.any() and not keep[1:].all():
            d = 2 * int(attach) + 1
            near = cv2.dilate(keep[lab].astype(np.uint8),
                              cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (d, d))) > 0
            touching = np.unique(lab[near & (lab > 0)])
            touching = touching[(area[touching] >= min_attached) & ~keep[touching]]
            if down is not None:
                dn = np.asarray(down, float)
                x, y = stats[keep, cv2.CC_STAT_LEFT], stats[keep, cv2.CC_STAT_TOP]
                w, h = stats[keep, cv2.CC_STAT_WIDTH], stats[keep, cv2.CC_STAT_HEIGHT]
                corners = np.concatenate([x * dn[0] + y * dn[1], (x + w) * dn[0] + y * dn[1],
                                          x * dn[0] + (y + h) * dn[1], (x + w) * dn[0] + (y + h) * dn[1]])
                top, bottom = corners.min(), corners.max()
                touching = touching[cen[touching] @ dn < bottom - feet * (bottom - top)]
            if prob is not None and len(touching):
                mean_p = np.bincount(lab.ravel(), weights=np.asarray(prob, float).ravel(),
                                     minlength=n) / np.maximum(area, 1)
                touching = touching[mean_p[touching] >= min_prob]
            keep[touching] = True
        out = keep[lab]
    else:
        out = np.zeros(mask.shape, bool)
    if fill_holes and out.any():
        inv = (~out).astype(np.uint8)
        n, lab, stats, _ = cv2.connectedComponentsWithStats(inv, connectivity=4)
        if n > 1:
            H, W = mask.shape
            x, y = stats[:, cv2.CC_STAT_LEFT], stats[:, cv2.CC_STAT_TOP]
            bw, bh = stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT]
            touches = (x == 0) | (y == 0) | (x + bw == W) | (y + bh == H)
            hole = (stats[:, cv2.CC_STAT_AREA] < min_area) & ~touches
            hole[0] = False
            if hole.any():
                out |= hole[lab]
    return out


_K3 = cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3))


#: OpenCV RNG seed set before every grabCut call (the silhouette is a function of the image)
GRABCUT_SEED = 0


def _grabcut(crop, mask, scale, iterations):
    """cv2.grabCut of ``crop`` (uint8 (h, w, 3)) from the label ``mask`` (uint8 (h, w), GC_*),
    run at ``scale`` (<= 1: the crop resized by INTER_AREA, the labels by nearest) and
    brought back to (h, w): bool, or None when the labels leave grabCut nothing to decide
    (every pixel, or none, foreground)."""
    h, w = mask.shape
    if scale != 1.0:
        sw, sh = max(2, int(round(w * scale))), max(2, int(round(h * scale)))
        crop_s = cv2.resize(crop, (sw, sh), interpolation=cv2.INTER_AREA)
        mask_s = cv2.resize(mask, (sw, sh), interpolation=cv2.INTER_NEAREST)
    else:
        crop_s, mask_s = crop, mask.copy()
    is_fg = (mask_s == cv2.GC_FGD) | (mask_s == cv2.GC_PR_FGD)
    if is_fg.all() or not is_fg.any():
        return None
    bgm = np.zeros((1, 65), np.float64)
    fgm = np.zeros((1, 65), np.float64)
    # grabCut seeds its colour models with k-means++ drawn from OpenCV's RNG, which is
    # per thread and advances with every call: without a fixed seed the same image gave
    # another silhouette on its second call, or in another worker thread, and a take
    # tracked differently from run to run (by how much: docs/benchmarks.md)
    cv2.setRNGSeed(GRABCUT_SEED)
    cv2.grabCut(crop_s, mask_s, None, bgm, fgm, int(iterations), cv2.GC_INIT_WITH_MASK)
    res_s = ((mask_s == cv2.GC_FGD) | (mask_s == cv2.GC_PR_FGD)).astype(np.uint8) * 255
    if scale != 1.0:
        return cv2.resize(res_s, (w, h), interpolation=cv2.INTER_LINEAR) > 127
    return res_s > 0


def _clean_up_sizes(H, W, min_area, attach):
    """The clean-up's defaults for an (H, W) image: ``min_area`` 0.05% of the image (at
    least 20 px), ``attach`` 1.5% of its larger side (at least 3 px)."""
    if min_area is None:
        min_area = max(20, int(0.0005 * H * W))
    if attach is None:
        attach = max(3, int(round(0.015 * max(H, W))))
    return min_area, attach


def _clean_up_box(res, shape, box, min_area, attach, down, prob=None):
    """A silhouette decided in ``box`` = (y0, y1, x0, x1) (bool ``res`` of the box's size),
    cleaned up (opening 3x3, ``_remove_small``; padded by 1 px so that holes are told from
    the outside) and placed in an all-background (H, W) = ``shape`` image."""
    y0, y1, x0, x1 = box
    res = np.pad(res, 1)
    res = cv2.morphologyEx(res.astype(np.uint8), cv2.MORPH_OPEN, _K3).astype(bool)
    out = np.zeros(shape, bool)
    out[y0:y1, x0:x1] = _remove_small(res, min_area, attach=attach,
                                      prob=None if prob is None else np.pad(prob, 1), down=down)[1:-1, 1:-1]
    return out


def silhouette(img: np.ndarray, bg: BackgroundModel | None, refine: bool = True, threshold: float = 0.5,
               min_area: int | None = None, margin: int = 16, band: int = 8, half_res_above: int = 60000,
               iterations: int = 1, prob: ArrayLike | None = None, attach: int | None = None,
               down: ArrayLike | None = (0.0, 1.0)) -> np.ndarray:
    """Actor silhouette: bool (H, W).

    img: uint8 (H, W, 3) BGR; bg: fitted BackgroundModel (or None if ``prob`` is
    given: a precomputed float (H, W) foreground probability).  See the module
    docstring for the method; ``refine=False`` skips grabCut.  attach : pieces smaller
    than ``min_area`` are kept when they come within this many pixels of the actor
    (default 1.5% of the image's larger side; see ``_remove_small``): a forearm or a hand
    cut off by a low-contrast wrist or a shadowed gap is part of the actor, not noise,
    unless it lies by the feet (``down``: the actor's down in the image, see
    ``_remove_small``).
    """
    img = _as_bgr(img)
    if prob is None:
        if bg is None:
            raise MocapInputError("silhouette: needs a background model or a probability map")
        p = bg.foreground_probability(img)
    else:
        p = np.asarray(prob, np.float32)
        if p.shape != img.shape[:2]:
            raise MocapInputError(f"silhouette: probability map {p.shape} does not match "
                                  f"the image {img.shape[:2]}")
    H, W = p.shape
    min_area, attach = _clean_up_sizes(H, W, min_area, attach)
    fg = p > threshold
    fg = cv2.morphologyEx(fg.astype(np.uint8), cv2.MORPH_OPEN, _K3).astype(bool)
    fg = _remove_small(fg, min_area, fill_holes=False, attach=attach, prob=p, down=down)
    if not fg.any() or not refine:
        return _remove_small(fg, min_area, attach=attach, prob=p, down=down) if fg.any() else fg
    ys, xs = np.nonzero(fg)
    x0, x1 = max(0, xs.min() - margin), min(W, xs.max() + 1 + margin)
    y0, y1 = max(0, ys.min() - margin), min(H, ys.max() + 1 + margin)
    pc = p[y0:y1, x0:x1]
    fgc = fg[y0:y1, x0:x1].astype(np.uint8)
    near = cv2.dilate(fgc, cv2.getStructuringElement(cv2.MORPH_ELLIPSE,
                                                     (2 * band + 1, 2 * band + 1)))
    mask = np.where(pc > threshold, cv2.GC_PR_FGD, cv2.GC_PR_BGD).astype(np.uint8)
    sure_bg = (pc < 0.05) & (near == 0)
    sure_fg = cv2.erode(((pc > 0.95) & (fgc > 0)).astype(np.uint8), _K3) > 0
    mask[sure_bg] = cv2.GC_BGD
    mask[sure_fg] = cv2.GC_FGD
    crop = np.ascontiguousarray(img[y0:y1, x0:x1])
    area = (y1 - y0) * (x1 - x0)
    res = _grabcut(crop, mask, 0.5 if area > half_res_above else 1.0, iterations)
    if res is None:
        res = fgc > 0
    else:
        res |= sure_fg
        res &= ~sure_bg
    return _clean_up_box(res, (H, W), (y0, y1, x0, x1), min_area, attach, down, prob=pc)


def prior_silhouette(img: np.ndarray, prior: ArrayLike, prob: ArrayLike | None = None, band: int | None = None,
                     threshold: float = 0.5, max_px: int = 60000, iterations: int = 2, min_area: int | None = None,
                     attach: int | None = None, down: ArrayLike | None = (0.0, 1.0), sure: bool = False,
                     prob_direct: ArrayLike | None = None, shadow: ArrayLike | None = None) -> np.ndarray:
    """Actor silhouette from the model's expected projection, the background model and
    the image's colours: bool (H, W).

    With a plate, where the plate cannot tell (a dark actor taken for a shadow, sensor
    noise); without one, where a background learnt from a take in which the actor stays on
    his spot holds him.  ``prior``: bool (H, W), the body model's projection at the
    predicted pose (``rims.body_mask``).  GrabCut decides every pixel within ``band`` px
    of the prior (default a tenth of the square root of its area, at least 4 px, about
    3.5% of the actor's height in the image) with colour models of its own: probable
    foreground inside the prior and wherever ``prob`` (the background model's P(fg),
    optional) exceeds ``threshold``, probable background elsewhere in the band; beyond
    the band, sure background, except the pieces of P(fg) > ``threshold`` connected to the
    band (a limb that moved further than the prediction, where the background model does
    see the actor), which are decided like the band.  Without ``sure`` nothing is sure
    foreground, so a limb that moved from where the prior put it is not kept there.  ``sure`` (for a ``prob`` from
    an empty plate, which does not hold the actor): where P(fg) > 0.95 (eroded by a pixel)
    the pixel is sure foreground, and outside the prior where P(fg) < 0.05 sure background,
    as in :func:`silhouette` -- or, given ``prob_direct`` (``BackgroundModel.
    foreground_probability(direct=True)``), only where the plate explains the pixel as
    itself (P_direct < 0.05), not as its shadow; the prior then decides only where the plate
    cannot (a dark actor taken for a shadow, noise).  GrabCut runs on the band's bounding box
    resized to at most ``max_px`` pixels.  ``shadow``: None, or bool (H, W), pixels the
    cameras agree are a cast shadow on the floor (``core.floor_shadows``): sure background,
    inside the prior too (a limb the prediction put on its own shadow).  Then the clean-up
    of :func:`silhouette`.
    """
    img = _as_bgr(img)
    prior = np.asarray(prior, bool)
    H, W = prior.shape
    if img.shape[:2] != (H, W):
        raise MocapInputError(f"prior_silhouette: prior {prior.shape} does not match the image {img.shape[:2]}")
    min_area, attach = _clean_up_sizes(H, W, min_area, attach)
    area = int(prior.sum())
    if area == 0:
        return np.zeros((H, W), bool)
    if band is None:
        band = max(4, int(round(0.1 * np.sqrt(area))))
    band = int(band)
    near = cv2.dilate(prior.astype(np.uint8),
                      cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * band + 1, 2 * band + 1))) > 0
    fg = prior.copy()
    if prob is not None:
        # where the background model sees the actor (a limb that moved faster than the
        # prediction, off the prior's band), it is reached too: the pieces of P(fg) > threshold
        # connected to the band
        cand = cv2.morphologyEx((np.asarray(prob, np.float32) > threshold).astype(np.uint8),
                                cv2.MORPH_OPEN, _K3) > 0
        n, lab = cv2.connectedComponents((near | cand).astype(np.uint8), connectivity=8)
        hit = np.zeros(n, bool)
        hit[np.unique(lab[prior])] = True
        hit[0] = False
        near = hit[lab]
        fg |= near & cand
    ys, xs = np.nonzero(near)
    x0, x1 = max(0, xs.min() - 1), min(W, xs.max() + 2)
    y0, y1 = max(0, ys.min() - 1), min(H, ys.max() + 2)
    near, fg = near[y0:y1, x0:x1], fg[y0:y1, x0:x1]
    mask = np.where(fg, cv2.GC_PR_FGD, cv2.GC_PR_BGD).astype(np.uint8)
    mask[~near] = cv2.GC_BGD
    if sure and prob is not None:
        pc = np.asarray(prob, np.float32)[y0:y1, x0:x1]
        pb = pc if prob_direct is None else np.asarray(prob_direct, np.float32)[y0:y1, x0:x1]
        mask[near & (pb < 0.05) & ~prior[y0:y1, x0:x1]] = cv2.GC_BGD
        mask[cv2.erode((near & (pc > 0.95)).astype(np.uint8), _K3) > 0] = cv2.GC_FGD
    if shadow is not None:
        mask[np.asarray(shadow, bool)[y0:y1, x0:x1] & near] = cv2.GC_BGD
    crop = np.ascontiguousarray(img[y0:y1, x0:x1])
    s = min(1.0, np.sqrt(max_px / float(crop.shape[0] * crop.shape[1])))
    res = _grabcut(crop, mask, s, iterations) if (mask != cv2.GC_BGD).any() and (mask == cv2.GC_BGD).any() else None
    if res is None:
        res = fg
    else:
        res &= near
    return _clean_up_box(res, (H, W), (y0, y1, x0, x1), min_area, attach, down)


# --------------------------------------------------------------------------- colour edges
def _structure_tensor(img, sigma, rho):
    """Derivative-of-Gaussian filters (sigma) per channel, channel-summed
    tensor smoothed by rho.  Returns Jxx, Jxy, Jyy float32 (H, W), x = u, y = v."""
    f = img if img.dtype in (np.uint8, np.float32) else img.astype(np.float32)
    if sigma > 0:
        g, dg = _gauss_kernels(sigma)
        gx = cv2.sepFilter2D(f, cv2.CV_32F, dg, g, borderType=cv2.BORDER_REFLECT)
        gy = cv2.sepFilter2D(f, cv2.CV_32F, g, dg, borderType=cv2.BORDER_REFLECT)
    else:
        gx = cv2.Sobel(f, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
        gy = cv2.Sobel(f, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
    gxs = cv2.split(gx) if gx.ndim == 3 else [gx]
    gys = cv2.split(gy) if gy.ndim == 3 else [gy]
    Jxx = sum(a * a for a in gxs)
    Jxy = sum(a * b for a, b in zip(gxs, gys))
    Jyy = sum(b * b for b in gys)
    if rho > 0:
        g, _ = _gauss_kernels(rho)
        Jxx, Jxy, Jyy = [cv2.sepFilter2D(a, cv2.CV_32F, g, g, borderType=cv2.BORDER_REFLECT)
                         for a in (Jxx, Jxy, Jyy)]
    return Jxx, Jxy, Jyy


_KERNELS = {}


def _gauss_kernels(sigma):
    """Sampled 1-D Gaussian (sum 1) and its derivative (sum x * dg = -1 => the
    correlation with a unit ramp gives +1), radius ceil(3 sigma)."""
    key = round(float(sigma), 6)
    if key not in _KERNELS:
        r = max(1, int(np.ceil(3.0 * sigma)))
        x = np.arange(-r, r + 1, dtype=np.float64)
        g = np.exp(-0.5 * (x / sigma) ** 2)
        g /= g.sum()
        dg = x * g
        dg /= (dg * x).sum()     # correlation with x gives 1 (a derivative)
        _KERNELS[key] = (g.astype(np.float32).reshape(-1, 1),
                         dg.astype(np.float32).reshape(-1, 1))
    return _KERNELS[key]


def _tensor_strength_angle(Jxx, Jxy, Jyy):
    """sqrt(lambda_max) and the gradient-axis angle theta_g in (-pi/2, pi/2]."""
    half_tr = 0.5 * (Jxx + Jyy)
    d = 0.5 * (Jxx - Jyy)
    lam = half_tr + np.sqrt(d * d + Jxy * Jxy)
    s = np.sqrt(np.maximum(lam, 0.0))
    theta_g = 0.5 * np.arctan2(2.0 * Jxy, Jxx - Jyy)
    return s, theta_g


def _hysteresis(weak, strong):
    n, lab = cv2.connectedComponents(weak.astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros(weak.shape, bool)
    good = np.zeros(n, bool)
    good[lab[strong]] = True
    good[0] = False
    return good[lab]


def _nms_hysteresis(s, theta_g, lo, hi, mask=None):
    """Non-maximum suppression of the strength ``s`` along the gradient axis
    ``theta_g`` (4 sectors) and hysteresis (8-connected), both done by cv2.Canny
    fed with a synthetic gradient (s cos theta_g, s sin theta_g) scaled to int16:
    Canny's NMS only uses the gradient axis and the magnitudes, so the sign
    ambiguity of the tensor's eigenvector does not matter.  (Same output as a
    numpy 4-sector NMS + connected-component hysteresis, and faster: docs/benchmarks.md.)"""
    smax = float(s.max()) if s.size else 0.0
    S = min(256.0, 32000.0 / max(smax, 1e-6))
    dx = (s * np.cos(theta_g) * S).astype(np.int16)
    dy = (s * np.sin(theta_g) * S).astype(np.int16)
    if mask is not None:
        # keep the true neighbours of pixels on the mask border, drop the rest
        outside = cv2.dilate(mask.astype(np.uint8), _K3) == 0
        dx[outside] = 0
        dy[outside] = 0
    e = cv2.Canny(dx, dy, float(lo) * S, float(hi) * S, L2gradient=True) > 0
    if mask is not None:
        e &= mask
    return e


def edge_strength(img: ArrayLike, sigma: float = 1.0, rho: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The colour structure tensor's edge strength sqrt(lambda_max) and gradient-axis angle,
    and the edge tangent's orientation in [0, pi): what :func:`color_edges` computes before
    its thresholds and mask.  Returns (s, theta_g, orientation), float32 (H, W) each."""
    img = np.asarray(img)
    Jxx, Jxy, Jyy = _structure_tensor(img, sigma, rho)
    s, theta_g = _tensor_strength_angle(Jxx, Jxy, Jyy)
    orientation = theta_g + np.float32(np.pi / 2)          # in (0, pi]
    orientation[orientation >= np.pi] -= np.float32(np.pi)
    np.clip(orientation, 0.0, np.nextafter(np.float32(np.pi), np.float32(0)), out=orientation)
    return s, theta_g, orientation.astype(np.float32)


def color_edges(img: ArrayLike, sigma: float = 1.0, low: float = 4.0, high: float = 10.0,
                mask: ArrayLike | None = None, rho: float = 0.5, relative: bool = False,
                strength: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Colour Canny edges from the multi-channel structure tensor (module docstring).

    img: uint8 (H, W, 3) BGR (a (H, W) grey image also works); sigma: smoothing,
    px; low, high: hysteresis thresholds on sqrt(lambda_max) in grey levels / px,
    or fractions of the 99.5th percentile of the NMS maxima if ``relative``; mask: optional bool
    (H, W), edges only inside; strength: :func:`edge_strength` of the same image, sigma and
    rho, if already computed.  Returns (edges bool (H, W), orientation float32
    (H, W) in [0, pi): angle of the edge tangent from +u towards +v).
    """
    s, theta_g, orientation = strength if strength is not None else edge_strength(img, sigma, rho)
    mask = None if mask is None else np.asarray(mask, bool)
    if relative:
        maxima = _nms_hysteresis(s, theta_g, 1e-3, 1e-3, mask)
        vals = s[maxima]
        if vals.size == 0:
            return np.zeros(s.shape, bool), orientation
        ref = float(np.percentile(vals, 99.5))
        lo_t, hi_t = low * ref, high * ref
    else:
        lo_t, hi_t = float(low), float(high)
    edges = _nms_hysteresis(s, theta_g, lo_t, hi_t, mask)
    return edges, orientation


# --------------------------------------------------------------------------- chamfer
def _dt_to_zero(nonzero_mask, max_dist):
    """Distance from each pixel to the nearest False pixel of ``nonzero_mask``
    (exact L2), truncated at max_dist; max_dist everywhere if there is none."""
    if nonzero_mask.all():
        return np.full(nonzero_mask.shape, max_dist, np.float32)
    d = cv2.distanceTransform(nonzero_mask.astype(np.uint8), cv2.DIST_L2,
                              cv2.DIST_MASK_PRECISE)
    return np.minimum(d, np.float32(max_dist), out=d)


def silhouette_boundary_distance(sil: ArrayLike, max_dist: float = 50.0) -> np.ndarray:
    """Distance (px) from each pixel centre to the boundary of the silhouette
    (the staircase between fg and bg pixels), truncated at max_dist: float32 (H, W)."""
    sil = np.asarray(sil, bool)
    H, W = sil.shape
    out = np.full((H, W), max_dist, np.float32)
    if sil.all() or not sil.any():
        return out
    # only pixels within max_dist of the silhouette's box can be nearer than max_dist
    ys, xs = np.nonzero(sil.any(axis=1))[0], np.nonzero(sil.any(axis=0))[0]
    m = int(np.ceil(max_dist)) + 2
    y0, y1 = max(ys[0] - m, 0), min(ys[-1] + 1 + m, H)
    x0, x1 = max(xs[0] - m, 0), min(xs[-1] + 1 + m, W)
    crop = sil[y0:y1, x0:x1]
    d_in = cv2.distanceTransform(crop.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    if crop.all():   # box is the whole image and fully covered is excluded above
        d_out = np.zeros_like(d_in)
    else:
        d_out = cv2.distanceTransform((~crop).astype(np.uint8), cv2.DIST_L2,
                                      cv2.DIST_MASK_PRECISE)
    d = np.where(crop, d_in, d_out) - np.float32(0.5)
    out[y0:y1, x0:x1] = np.clip(d, 0.0, max_dist)
    return out


def chamfer_map(edges: ArrayLike | None, sil: ArrayLike | None, max_dist: float = 50.0) -> np.ndarray:
    """D = min(DT(edges), max_dist) + min(DT(boundary of sil), max_dist), float32 (H, W)
    in pixels (docs/method.md §6.1).  edges, sil: bool (H, W); either may be None (term omitted)."""
    out = None
    if edges is not None:
        edges = np.asarray(edges, bool)
        out = _dt_to_zero(~edges, max_dist)
    if sil is not None:
        b = silhouette_boundary_distance(sil, max_dist)
        out = b if out is None else out + b
    if out is None:
        raise MocapInputError("chamfer_map: neither edges nor silhouette given")
    return out.astype(np.float32)


# --------------------------------------------------------------------------- bilinear
def bilinear(m: ArrayLike, uv: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear read of a float map with its exact derivative.

    m: (H, W) array; uv: (N, 2) pixel coordinates (u = column, v = row, (0, 0) =
    centre of the top-left pixel).  Returns (values (N,) float64, grad (N, 2)
    float64 = d value / d (u, v)).  The derivative is the exact one of the
    piecewise-bilinear surface on the cell containing the point (a point exactly
    on a cell line uses the cell to its right / below, except on the last row /
    column).  Coordinates outside [0, W-1] x [0, H-1] are clamped to the border,
    and the derivative along a clamped coordinate is zero (exact derivative of
    the clamped read).
    """
    m = np.asarray(m)
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    H, W = m.shape
    u, v = uv[:, 0], uv[:, 1]
    uc = np.clip(u, 0.0, W - 1.0)
    vc = np.clip(v, 0.0, H - 1.0)
    u_in = (u >= 0.0) & (u <= W - 1.0)
    v_in = (v >= 0.0) & (v <= H - 1.0)
    i0 = np.minimum(np.floor(uc).astype(np.int64), max(W - 2, 0))
    j0 = np.minimum(np.floor(vc).astype(np.int64), max(H - 2, 0))
    i1 = np.minimum(i0 + 1, W - 1)
    j1 = np.minimum(j0 + 1, H - 1)
    fu = uc - i0
    fv = vc - j0
    m00 = m[j0, i0].astype(np.float64)
    m01 = m[j0, i1].astype(np.float64)
    m10 = m[j1, i0].astype(np.float64)
    m11 = m[j1, i1].astype(np.float64)
    top = m00 + fu * (m01 - m00)
    bot = m10 + fu * (m11 - m10)
    val = top + fv * (bot - top)
    du = (1.0 - fv) * (m01 - m00) + fv * (m11 - m10)
    dv = bot - top
    du = np.where(u_in & (W > 1), du, 0.0)
    dv = np.where(v_in & (H > 1), dv, 0.0)
    return val, np.stack([du, dv], axis=1)


# --------------------------------------------------------------------------- per frame
@dataclass
class FrameFeatures:
    """Features of one camera image.

    silhouette: bool (H, W); edges: bool (H, W); orientation: float32 (H, W) edge
    tangent angle in [0, pi); edge_points: (M, 2) float64 (u, v) of the edge pixels
    (row-major order); dmap: float32 (H, W) chamfer map (px); probability:
    float32 (H, W) foreground probability or None.
    """
    silhouette: np.ndarray
    edges: np.ndarray
    orientation: np.ndarray
    edge_points: np.ndarray
    dmap: np.ndarray
    probability: np.ndarray | None = None


@dataclass
class ImageCues:
    """What one camera image gives before its silhouette is known (:func:`image_cues`): the
    foreground probability ``prob`` (float32 (H, W) or None), with a plate also ``direct``
    (``BackgroundModel.foreground_probability(direct=True)``'s second map), and the edge
    strength (:func:`edge_strength`'s triple), and ``image``, the image they were computed
    on when the background model denoises it (``BackgroundModel.denoised``; None: the image
    as given), which the silhouette and the edges then use too.  Computing them does not
    need the body model's projection, so the tracker computes the next frame's while it fits
    this one."""
    prob: np.ndarray | None = None
    direct: np.ndarray | None = None
    strength: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    image: np.ndarray | None = None
    #: bool (H, W) or None: pixels the cameras agree are a cast shadow on the floor
    #: (``core.floor_shadows``): background, inside the model's projection too
    shadow: np.ndarray | None = None
    #: float32 (H, W) or None: with a plate, the image's grey level over the plate's
    #: (``BackgroundModel.brightness_ratio``): how much a shadow darkens the floor there
    ratio: np.ndarray | None = None


def image_cues(img: np.ndarray, bg: BackgroundModel | None, prior: bool = True, person_prob: ArrayLike | None = None,
               sigma: float = 1.0, rho: float = 0.5) -> ImageCues:
    """:class:`ImageCues` of one camera image, as :func:`compute_features` uses them: the
    foreground probability is the person segmenter's ``person_prob`` where no empty plate
    was given, else the background model's (with its direct-only map when ``prior``, the
    silhouette to be found around the model's projection, and a plate).  ``bg`` may be None
    with ``prior`` or ``person_prob``.  A background model that denoises (a noisy camera:
    ``BackgroundModel.denoise``) gives every cue from the denoised image, kept as the cues'
    ``image``."""
    img = _as_bgr(img)
    plate = bg is not None and not bg.learnt_from_take
    den = None
    if bg is not None and bg.denoise_sigma > 0:
        img = den = bg.denoised(img)
    prob = direct = ratio = None
    if person_prob is not None and not plate:
        prob = np.asarray(person_prob, np.float32)
        if prob.shape != img.shape[:2]:
            raise MocapInputError(f"compute_features: person probability {prob.shape} does not match "
                                  f"the image {img.shape[:2]}")
    elif bg is None and not prior:
        raise MocapInputError("compute_features: needs a background model or a silhouette")
    elif plate:             # with the direct map and the ratio (the prior's and the floor test's)
        prob, direct = bg.foreground_probability(img, direct=True, denoised=True)
        ratio = bg.brightness_ratio(img)
    elif bg is not None:
        prob = bg.foreground_probability(img, denoised=True)
    return ImageCues(prob, direct, edge_strength(img, sigma, rho), den, ratio=ratio)


def compute_features(img: np.ndarray, bg: BackgroundModel | None, edge_mask_dilate: int = 7, sigma: float = 1.0,
                     low: float = 4.0, high: float = 10.0, max_dist: float = 50.0, refine: bool = True,
                     sil: ArrayLike | None = None, down: ArrayLike | None = (0.0, 1.0),
                     prior: np.ndarray | None = None, person_prob: ArrayLike | None = None,
                     cues: ImageCues | None = None) -> FrameFeatures:
    """Silhouette, colour edges masked by the silhouette dilated by
    ``edge_mask_dilate`` px (0: no mask), and the chamfer map of one camera image.

    img: uint8 (H, W, 3) BGR; bg: fitted BackgroundModel (may be None if ``sil``,
    a bool (H, W) silhouette, or ``prior`` is given); down : the actor's down in the image
    (``Camera.image_down``), for the silhouette's clean-up; prior : None, or the body
    model's expected projection (bool (H, W)): the silhouette is then
    :func:`prior_silhouette`'s.  ``person_prob``: None, or a learned person segmenter's
    P(person) (float (H, W), ``core.detector``): where no empty plate was given (``bg`` None
    or learnt from the take, which holds an actor who stays on his spot), it is the
    foreground probability instead of the background model's, and its clear answers are
    sure labels as a plate's are; with a plate it is not used.  ``cues``: the image's
    :func:`image_cues` (same ``bg``, ``prior is not None``, ``person_prob`` and ``sigma``) if
    already computed.  Returns FrameFeatures.
    """
    img = _as_bgr(img)
    prob = None
    plate = bg is not None and not bg.learnt_from_take
    if sil is None:
        if cues is None:
            cues = image_cues(img, bg, prior=prior is not None, person_prob=person_prob, sigma=sigma)
        if cues.image is not None:            # a noisy camera: the denoised image throughout
            img = cues.image
        prob = cues.prob
        if person_prob is not None and not plate:
            if prior is not None:
                sil = prior_silhouette(img, prior, prob=prob, down=down, sure=True)
            else:
                sil = silhouette(img, None, refine=refine, prob=prob, down=down)
        elif prior is not None:
            sil = prior_silhouette(img, prior, prob=prob, down=down, sure=plate, prob_direct=cues.direct,
                                   shadow=cues.shadow)
        else:
            sil = silhouette(img, None, refine=refine, prob=prob, down=down)
    sil = np.asarray(sil, bool)
    mask = None
    if edge_mask_dilate and edge_mask_dilate > 0:
        r = int(edge_mask_dilate)
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        mask = cv2.dilate(sil.astype(np.uint8), k) > 0
    edges, ori = color_edges(img, sigma=sigma, low=low, high=high, mask=mask,
                             strength=None if cues is None else cues.strength)
    rows, cols = np.nonzero(edges)
    pts = np.stack([cols, rows], axis=1).astype(np.float64)
    dmap = chamfer_map(edges, sil, max_dist=max_dist)
    return FrameFeatures(sil, edges, ori, pts, dmap, prob)


# --------------------------------------------------------------------------- oriented edges
def oriented_kernel(length: float, angle: float, sigma_along: float | None = None, sigma_across: float = 2.0,
                    extent_along: float = 2.5, extent_across: float = 3.5,
                    ) -> tuple[np.ndarray, tuple[int, int], np.ndarray]:
    """Anisotropic Gaussian-derivative kernel for a segment of ``length`` px at
    ``angle`` (rad, direction t = (cos a, sin a) in (u, v)).

    The kernel is the derivative across the segment, along n = (-sin a, cos a), of a
    Gaussian with sigma_along (default length / 4, at least sigma_across) along t and
    sigma_across along n, truncated at extent_along * sigma_along and
    extent_across * sigma_across.  It is normalised so that correlating it with
    the ramp I(x) = x . n gives exactly 1: cv2.filter2D(img, -1, kernel) (a
    correlation, anchor at the centre) then returns the directional derivative
    dI/dn in grey levels / px (a step of height h across n peaks at
    h / (sqrt(2 pi) sigma_across)).

    Returns (kernel float32 (k, k), centre (c, c) index of the origin, normal n (2,)).
    """
    sa = float(sigma_across)
    sl = max(float(length) / 4.0 if sigma_along is None else float(sigma_along), sa)
    t = np.array([np.cos(angle), np.sin(angle)])
    n = np.array([-t[1], t[0]])
    ra, rc = extent_along * sl, extent_across * sa
    half = max(1, int(np.ceil(max(ra * abs(t[0]) + rc * abs(n[0]),
                                  ra * abs(t[1]) + rc * abs(n[1])))))
    xs = np.arange(-half, half + 1, dtype=np.float64)
    X, Y = np.meshgrid(xs, xs)                 # X = u offset (column), Y = v offset (row)
    along = X * t[0] + Y * t[1]
    across = X * n[0] + Y * n[1]
    inside = (np.abs(along) <= ra) & (np.abs(across) <= rc)
    g = np.exp(-0.5 * (along / sl) ** 2 - 0.5 * (across / sa) ** 2) * inside
    k = across * g
    k /= (k * across).sum()                    # exact on a discrete ramp along n
    return k.astype(np.float32), (half, half), n


def _shift(a, du, dv):
    """a sampled at (u + du, v + dv), bilinear, border replicated."""
    M = np.float32([[1, 0, du], [0, 1, dv]])
    return cv2.warpAffine(a, M, (a.shape[1], a.shape[0]),
                          flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REPLICATE)


def oriented_edges(img: np.ndarray, segments: ArrayLike, sigma_across: float = 2.0, angle_tol_deg: float = 20.0,
                   low: float = 1.5, high: float = 4.0, band: float | None = None, sigma_along: float | None = None,
                   return_strength: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Model-based oriented edges (docs/method.md §5.3, thesis §5.1.2.3).

    img: uint8 (H, W, 3) BGR; segments: (S, 2, 2) pixel coordinates [[u0, v0],
    [u1, v1]] of projected rim segments.  For each segment, on the pixels within
    ``band`` px (default max(4 sigma_across, 6)) of it and within its extent, the
    image is filtered with ``oriented_kernel`` (sigma_along = length / 4) on each
    channel; channels combine as sqrt(sum_c r_c^2) (= sqrt(n^T G n), the colour
    structure tensor along the normal); non-maximum suppression along n (bilinear
    neighbours at +-n), hysteresis (low, high in grey levels / px of dI/dn) inside
    the band; then an edge pixel is kept only if its local edge orientation
    (isotropic structure tensor at sigma_across) is within ``angle_tol_deg`` of
    the segment's.  Returns the union as bool (H, W) (and the max strength map
    float32 (H, W) if ``return_strength``).
    """
    img = _as_bgr(img)
    H, W = img.shape[:2]
    segs = np.asarray(segments, np.float64).reshape(-1, 2, 2)
    out = np.zeros((H, W), bool)
    strength = np.zeros((H, W), np.float32) if return_strength else None
    if band is None:
        band = max(4.0 * sigma_across, 6.0)
    tol = np.deg2rad(angle_tol_deg)
    f_all = img.astype(np.float32)
    for p0, p1 in segs:
        d = p1 - p0
        L = float(np.hypot(*d))
        if not np.isfinite(L) or L < 1.0:
            continue
        ang = float(np.arctan2(d[1], d[0]))
        kern, (c, _), n = oriented_kernel(L, ang, sigma_along, sigma_across)
        # region: the band around the segment, padded by the kernel half size
        lo_uv = np.floor(np.minimum(p0, p1) - band).astype(int)
        hi_uv = np.ceil(np.maximum(p0, p1) + band).astype(int) + 1
        bx0, by0 = max(lo_uv[0], 0), max(lo_uv[1], 0)
        bx1, by1 = min(hi_uv[0], W), min(hi_uv[1], H)
        if bx1 - bx0 < 2 or by1 - by0 < 2:
            continue
        px0, py0 = max(bx0 - c, 0), max(by0 - c, 0)
        px1, py1 = min(bx1 + c, W), min(by1 + c, H)
        patch = f_all[py0:py1, px0:px1]
        r = cv2.filter2D(patch, cv2.CV_32F, kern, borderType=cv2.BORDER_REPLICATE)
        s = np.sqrt(np.einsum("hwc,hwc->hw", r, r))
        # band mask in patch coordinates
        vv, uu = np.mgrid[py0:py1, px0:px1]
        t = d / L
        rel_u, rel_v = uu - p0[0], vv - p0[1]
        al = rel_u * t[0] + rel_v * t[1]
        ac = rel_u * n[0] + rel_v * n[1]
        inband = (al >= -1.0) & (al <= L + 1.0) & (np.abs(ac) <= band)
        inband &= (uu >= bx0) & (uu < bx1) & (vv >= by0) & (vv < by1)
        s_plus = _shift(s, n[0], n[1])
        s_minus = _shift(s, -n[0], -n[1])
        nms = inband & (s >= s_plus) & (s > s_minus)
        weak = nms & (s >= low)
        strong = weak & (s >= high)
        e = _hysteresis(weak, strong)
        if e.any():
            Jxx, Jxy, Jyy = _structure_tensor(patch, sigma_across, 0.0)
            _, theta_g = _tensor_strength_angle(Jxx, Jxy, Jyy)
            ori = theta_g + np.pi / 2
            diff = np.abs(((ori - ang) + np.pi / 2) % np.pi - np.pi / 2)
            e &= diff <= tol
        out[py0:py1, px0:px1] |= e
        if return_strength:
            sub = strength[py0:py1, px0:px1]
            np.maximum(sub, np.where(inband, s, 0.0).astype(np.float32), out=sub)
    return (out, strength) if return_strength else out
