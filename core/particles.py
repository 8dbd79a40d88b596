"""Particle filters for the hands, feet and head (docs/method.md §10, thesis §8).

* :class:`ParticleFilter3D` - a bootstrap filter on ``state = (x, y, z, size)`` (metres;
  ``size`` is the radius of the tracked blob) plus a velocity (3,) per particle.  Each
  particle carries its own motion model, *constant position* (random walk) or *constant
  velocity*; with ``motion="switching"`` a particle may change model once it has kept
  its model for ``min_switch_time`` seconds **and** its last likelihood was poor
  (below ``poor_fraction`` x a decaying maximum of the best likelihood); the switch happens with probability
  ``switch_prob`` per prediction.  A particle switching to constant velocity takes the
  filter's current velocity estimate (plus noise); one switching to constant position
  stops.  Estimate: weighted mean.  ESS = 1 / sum w^2 **(erratum: squared)**;
  systematic resampling when ESS < ``resample_fraction`` N (default N / 2).
* :func:`learn_histogram` / :func:`backprojection_integrals` / :func:`colour_likelihood` -
  the likelihood: product over cameras of the mean back-projected colour probability in
  each particle's projected patch (a square of the disc's area centred on the projected
  centre, radius ``fx * size / depth``), read in O(1) from an integral image.
* :func:`split_if_bimodal` - 2-component Gaussian mixture by weighted EM on the particle
  positions; if the means are further apart than a threshold, two half-size "protos".
* :class:`MultiTargetTracker` - the five targets (l_hand, r_hand, l_foot, r_foot, head),
  each one filter or two protos; a proto is dropped when its mean likelihood is far
  below its sibling's or when it sits on a target another filter already tracks.
* :func:`coupling_residual` - the proposed coupling to the body fit,
  ``sqrt(alpha) (O_f - E_f)`` and its Jacobian (Kinematics.point_jacobian).

Conventions: metres, seconds; images BGR uint8 (H, W, 3) -> HSV with OpenCV's ranges
(H in [0, 180), S, V in [0, 256)).
"""
from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from . import skeleton as sk
from .errors import FootageError

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .camera import Camera

__all__ = ["ParticleFilter3D", "systematic_resample", "learn_histogram", "backprojection_integrals",
           "colour_likelihood", "fit_gmm2", "split_if_bimodal", "MultiTargetTracker",
           "coupling_residual", "TARGETS"]

TARGETS = ("l_hand", "r_hand", "l_foot", "r_foot", "head")
CP, CV = 0, 1


def systematic_resample(w: ArrayLike, rng: np.random.Generator, m: int | None = None) -> np.ndarray:
    """Indices (m,) (default m = N) drawn by systematic resampling of weights w (N,) >= 0."""
    w = np.asarray(w, float)
    m = len(w) if m is None else int(m)
    c = np.cumsum(w / w.sum())
    c[-1] = 1.0
    pos = (rng.random() + np.arange(m)) / m
    return np.minimum(np.searchsorted(c, pos, side="left"), len(w) - 1)


class ParticleFilter3D:
    """Bootstrap particle filter on (position (3,) m, size m) with per-particle motion models.

    Parameters
    ----------
    n : number of particles N
    motion : "switching", "constant_position" or "constant_velocity"
    rng : numpy Generator (default seeded 0)
    pos_sigma : m / sqrt(s), random-walk position noise of the constant-position model
    vel_sigma : m/s / sqrt(s), velocity noise of the constant-velocity model
    cv_pos_sigma : m / sqrt(s), position noise of the constant-velocity model
    size_sigma : m / sqrt(s), random walk of the size; sizes kept in [min_size, max_size]
    min_switch_time : s, a particle keeps its model at least this long
    poor_fraction : a likelihood below poor_fraction x ``lik_ref`` is "poor"; lik_ref is a
        decaying maximum of the best particle likelihood (x ref_decay per update), so a
        whole cloud that lags behind its target becomes "poor" too
    switch_prob : probability of switching per prediction for an eligible particle
    switch_vel_sigma : m/s, spread of the velocity given to a particle switching to
        constant velocity (around the filter's velocity estimate)
    resample_fraction : resample when ESS < resample_fraction x N

    Attributes: X (N,4) states, V (N,3) velocities, mode (N,) 0 = constant position,
    1 = constant velocity, age (N,) s since the last switch, w (N,) normalised weights,
    lik (N,) last raw likelihoods, estimate (4,), velocity (3,), ess, resampled (bool,
    last update), lost (bool: all likelihoods were zero at the last update).
    """

    def __init__(self, n: int = 200, motion: str = "switching", rng: np.random.Generator | None = None,
                 pos_sigma: float = 0.25, vel_sigma: float = 3.0, cv_pos_sigma: float = 0.05,
                 size_sigma: float = 0.01, min_size: float = 0.01, max_size: float = 0.2,
                 min_switch_time: float = 0.1, poor_fraction: float = 0.3, switch_prob: float = 0.3,
                 switch_vel_sigma: float = 1.0, ref_decay: float = 0.9, resample_fraction: float = 0.5) -> None:
        if motion not in ("switching", "constant_position", "constant_velocity"):
            raise ValueError(f"motion must be switching / constant_position / constant_velocity, got {motion!r}")
        self.n = int(n)
        self.motion = motion
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.pos_sigma, self.vel_sigma, self.cv_pos_sigma = pos_sigma, vel_sigma, cv_pos_sigma
        self.size_sigma, self.min_size, self.max_size = size_sigma, min_size, max_size
        self.min_switch_time, self.poor_fraction, self.switch_prob = min_switch_time, poor_fraction, switch_prob
        self.switch_vel_sigma, self.ref_decay = switch_vel_sigma, ref_decay
        self.resample_fraction = resample_fraction
        self.lik_ref = 0.0
        self.X = np.zeros((self.n, 4))
        self.V = np.zeros((self.n, 3))
        self.mode = np.zeros(self.n, int)
        self.age = np.zeros(self.n)
        self.w = np.full(self.n, 1.0 / self.n)
        self.lik = np.ones(self.n)
        self.estimate = np.zeros(4)
        self.velocity = np.zeros(3)
        self.ess = float(self.n)
        self.resampled = False
        self.lost = False
        self._dt = None

    # ------------------------------------------------------------------ set up
    def init(self, position: ArrayLike, size: float, spread: float = 0.03, size_spread: float = 0.005,
             velocity: ArrayLike | None = None) -> ParticleFilter3D:
        """Scatter the particles around ``position`` (3,) m with ``size`` m (Gaussian spreads)."""
        rng = self.rng
        self.X[:, :3] = np.asarray(position, float) + rng.normal(size=(self.n, 3)) * spread
        self.X[:, 3] = np.clip(size + rng.normal(size=self.n) * size_spread, self.min_size, self.max_size)
        v = np.zeros(3) if velocity is None else np.asarray(velocity, float)
        self.V[:] = v
        if self.motion == "constant_velocity":
            self.mode[:] = CV
        elif self.motion == "constant_position":
            self.mode[:] = CP
        else:
            self.mode[:] = rng.integers(0, 2, self.n)
        self.age[:] = 0.0
        self.w[:] = 1.0 / self.n
        self.lik[:] = 1.0
        self.estimate = np.concatenate([np.asarray(position, float), [size]])
        self.velocity = v.copy()
        return self

    @classmethod
    def from_particles(cls, X: np.ndarray, V: np.ndarray, mode: np.ndarray, age: np.ndarray,
                       template: ParticleFilter3D, n: int | None = None,
                       idx: np.ndarray | None = None) -> ParticleFilter3D:
        """A filter sharing ``template``'s parameters with the given particles (resampled
        to ``n`` with indices ``idx`` if given)."""
        pf = cls.__new__(cls)
        pf.__dict__.update({k: v for k, v in template.__dict__.items()})
        if idx is None:
            idx = np.arange(len(X))
        pf.n = len(idx) if n is None else n
        pf.X, pf.V = X[idx].copy(), V[idx].copy()
        pf.mode, pf.age = mode[idx].copy(), age[idx].copy()
        pf.w = np.full(pf.n, 1.0 / pf.n)
        pf.lik = np.ones(pf.n)
        pf.estimate = pf.X.mean(0)
        pf.velocity = template.velocity.copy()
        pf.ess = float(pf.n)
        return pf

    # ------------------------------------------------------------------ filter
    def predict(self, dt: float) -> None:
        """Propagate every particle by its motion model over ``dt`` seconds."""
        dt = float(dt)
        rng = self.rng
        n = self.n
        sq = np.sqrt(max(dt, 0.0))
        if self.motion == "switching":
            elig = (self.age >= self.min_switch_time) & (self.lik < self.poor_fraction * self.lik_ref)
            sw = elig & (rng.random(n) < self.switch_prob)
            to_cv = sw & (self.mode == CP)
            to_cp = sw & (self.mode == CV)
            self.mode[to_cv] = CV
            self.V[to_cv] = self.velocity + rng.normal(size=(int(to_cv.sum()), 3)) * self.switch_vel_sigma
            self.mode[to_cp] = CP
            self.V[to_cp] = 0.0
            self.age[sw] = 0.0
        cv = self.mode == CV
        ncv = int(cv.sum())
        self.V[~cv] = 0.0
        if ncv:
            self.V[cv] += rng.normal(size=(ncv, 3)) * self.vel_sigma * sq
            self.X[cv, :3] += self.V[cv] * dt + rng.normal(size=(ncv, 3)) * self.cv_pos_sigma * sq
        if n - ncv:
            self.X[~cv, :3] += rng.normal(size=(n - ncv, 3)) * self.pos_sigma * sq
        self.X[:, 3] = np.clip(self.X[:, 3] + rng.normal(size=n) * self.size_sigma * sq,
                               self.min_size, self.max_size)
        self.age += dt
        self._dt = dt

    def update(self, likelihood_fn: Callable[[np.ndarray], ArrayLike]) -> np.ndarray:
        """Weight by ``likelihood_fn(X (N,4)) -> (N,) >= 0``, estimate, resample if needed.

        Returns the estimate (4,) = weighted mean state.  If every likelihood is zero the
        weights are left uniform and ``lost`` is set.
        """
        lik = np.asarray(likelihood_fn(self.X), float).reshape(self.n)
        if np.any(~np.isfinite(lik)) or np.any(lik < 0):
            raise ValueError("likelihood_fn must return finite non-negative values")
        self.lik = lik
        self.lik_ref = max(self.ref_decay * self.lik_ref, float(lik.max()) if lik.size else 0.0)
        w = self.w * lik
        s = w.sum()
        self.lost = not s > 0
        self.w = w / s if s > 0 else np.full(self.n, 1.0 / self.n)
        prev = self.estimate.copy()
        self.estimate = self.w @ self.X
        if self._dt:
            self.velocity = (self.estimate[:3] - prev[:3]) / self._dt
        self.ess = 1.0 / float(np.sum(self.w ** 2))
        self.resampled = self.ess < self.resample_fraction * self.n
        if self.resampled:
            self.resample()
        return self.estimate

    def resample(self, n: int | None = None) -> None:
        """Systematic resampling (optionally to a new size ``n``); weights become uniform."""
        n = self.n if n is None else int(n)
        idx = systematic_resample(self.w, self.rng, n)
        self.X, self.V, self.mode, self.age, self.lik = (a[idx].copy() for a in
                                                         (self.X, self.V, self.mode, self.age, self.lik))
        self.n = n
        self.w = np.full(n, 1.0 / n)

    @property
    def mean_likelihood(self) -> float:
        """Mean raw likelihood of the particles at the last update (proto comparison)."""
        return float(self.lik.mean())

    def covariance(self) -> np.ndarray:
        """Weighted covariance (3,3) of the particle positions, m^2."""
        d = self.X[:, :3] - self.w @ self.X[:, :3]
        return (self.w[:, None] * d).T @ d


# ----------------------------------------------------------------------------- colour

def learn_histogram(img_bgr: ArrayLike, mask: ArrayLike, bins: Sequence[int] = (16, 16), background: bool = True,
                    name: str = "image") -> np.ndarray:
    """Hue-saturation histogram of the pixels of ``mask`` (e.g. the projected hand cone).

    img_bgr (H,W,3) uint8, mask (H,W) bool/uint8.  Returns float32 (bins[0], bins[1]) with
    values in [0, 1]: with ``background`` the Bayes ratio
    ``P(c | target) / (P(c | target) + P(c | rest of the image))`` (a per-colour target
    probability), else the target histogram scaled to max 1.  Raises FootageError when
    the mask selects no pixel.
    """
    img = np.asarray(img_bgr)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise FootageError(f"{name}: expected a BGR uint8 image (H, W, 3), got {img.dtype} {img.shape}")
    m = (np.asarray(mask) > 0).astype(np.uint8)
    if m.shape != img.shape[:2]:
        raise FootageError(f"{name}: mask shape {m.shape} does not match image {img.shape[:2]}")
    if not m.any():
        raise FootageError(f"{name}: the target mask is empty (model projected outside the image?)")
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    rng_ = [0, 180, 0, 256]
    h_t = cv2.calcHist([hsv], [0, 1], m, list(bins), rng_)
    h_t /= max(float(h_t.sum()), 1.0)
    if background and (m == 0).any():
        h_b = cv2.calcHist([hsv], [0, 1], (1 - m).astype(np.uint8), list(bins), rng_)
        h_b /= max(float(h_b.sum()), 1.0)
        out = h_t / np.maximum(h_t + h_b, 1e-12)
    else:
        out = h_t / max(float(h_t.max()), 1e-12)
    return out.astype(np.float32)


def backprojection_integrals(images_hsv: Iterable[np.ndarray], histograms: Iterable[ArrayLike]) -> list[np.ndarray]:
    """Integral images (list of (H+1, W+1) float64, sum of probabilities in [0,1]) of the
    back-projection of every camera's HSV image (H,W,3) uint8 through its histogram.
    Compute once per frame, then evaluate :func:`colour_likelihood` with ``integrals=``."""
    out = []
    for img, h in zip(images_hsv, histograms):
        bp = cv2.calcBackProject([img], [0, 1], (np.asarray(h, np.float32) * 255.0), [0, 180, 0, 256], 1.0)
        out.append(cv2.integral(bp, sdepth=cv2.CV_64F) / 255.0)
    return out


def colour_likelihood(cameras: Iterable[Camera], images_hsv: Iterable[np.ndarray] | None,
                      histograms: Iterable[ArrayLike] | None, states: ArrayLike,
                      integrals: Iterable[np.ndarray] | None = None, floor: float = 1e-3,
                      min_radius: float = 1.0) -> np.ndarray:
    """Likelihood (N,) of particle states (N,4) = product over cameras of (floor + mean
    back-projected probability in the particle's projected patch).

    The patch is the square of the same area as the projected disc: centre
    ``cam.project(p)``, radius ``fx * size / depth`` px (at least ``min_radius``), half
    side ``sqrt(pi)/2`` radius, clipped to the image.  A particle behind a camera or whose
    patch is entirely outside the image gets ``floor`` for that camera.  Pass
    ``integrals`` (from :func:`backprojection_integrals`) to skip the back-projection.
    """
    X = np.asarray(states, float)
    if integrals is None:
        integrals = backprojection_integrals(images_hsv, histograms)
    out = np.ones(len(X))
    for cam, I in zip(cameras, integrals):
        Hh, Ww = I.shape[0] - 1, I.shape[1] - 1
        Xc = cam.to_camera(X[:, :3])
        z = Xc[:, 2]
        front = z > 1e-3
        uv = cam.project(X[:, :3])
        rad = np.maximum(cam.K[0, 0] * X[:, 3] / np.where(front, z, 1.0), min_radius)
        hs = 0.8862269254527580 * rad
        x0 = np.clip(np.floor(uv[:, 0] - hs + 0.5), 0, Ww).astype(int)
        x1 = np.clip(np.floor(uv[:, 0] + hs + 0.5), 0, Ww).astype(int)
        y0 = np.clip(np.floor(uv[:, 1] - hs + 0.5), 0, Hh).astype(int)
        y1 = np.clip(np.floor(uv[:, 1] + hs + 0.5), 0, Hh).astype(int)
        ok = front & (x1 > x0) & (y1 > y0) & np.isfinite(uv).all(1)
        x0, x1, y0, y1 = (np.where(ok, a, 0) for a in (x0, x1, y0, y1))
        s = I[y1, x1] - I[y0, x1] - I[y1, x0] + I[y0, x0]
        area = np.maximum((x1 - x0) * (y1 - y0), 1)
        out *= floor + np.where(ok, s / area, 0.0)
    return out


# ----------------------------------------------------------------------------- two modes

def fit_gmm2(P: ArrayLike, w: ArrayLike, iters: int = 30,
             reg: float = 1e-6) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Weighted EM for a 2-component Gaussian mixture (full covariances) on points P (N,d).

    Initialised by splitting along the principal axis of the weighted cloud.  Returns
    ``(means (2,d), covs (2,d,d), mix (2,), resp (N,2))``.
    """
    P = np.asarray(P, float)
    w = np.asarray(w, float) / np.sum(w)
    n, d = P.shape
    mu = w @ P
    C = ((P - mu) * w[:, None]).T @ (P - mu)
    evals, evecs = np.linalg.eigh(C)
    proj = (P - mu) @ evecs[:, -1]
    resp = np.stack([(proj < 0).astype(float), (proj >= 0).astype(float)], 1)
    eye = np.eye(d) * (reg + 1e-4 * max(evals[-1], 0.0))
    for _ in range(iters):
        rw = resp * w[:, None]
        nk = rw.sum(0) + 1e-300
        mix = nk / nk.sum()
        means = (rw.T @ P) / nk[:, None]
        covs = np.empty((2, d, d))
        logp = np.empty((n, 2))
        for k in range(2):
            dk = P - means[k]
            covs[k] = (rw[:, k, None] * dk).T @ dk / nk[k] + eye
            Ci = np.linalg.inv(covs[k])
            _, logdet = np.linalg.slogdet(covs[k])
            logp[:, k] = np.log(mix[k] + 1e-300) - 0.5 * (logdet + np.einsum("ni,ij,nj->n", dk, Ci, dk))
        m = logp.max(1, keepdims=True)
        resp = np.exp(logp - m)
        resp /= resp.sum(1, keepdims=True)
    return means, covs, mix, resp


def split_if_bimodal(pf: ParticleFilter3D, threshold: float, min_mix: float = 0.1) -> list[ParticleFilter3D] | None:
    """Split ``pf`` into two protos if its cloud is bimodal.

    Fits :func:`fit_gmm2` to the weighted particle positions; if the two means are more
    than ``threshold`` metres apart and both mixture weights exceed ``min_mix``, returns
    two new filters of N/2 particles each, drawn (systematically) from the particles
    weighted by each component's responsibility.  Otherwise returns None.
    """
    means, covs, mix, resp = fit_gmm2(pf.X[:, :3], pf.w)
    if np.linalg.norm(means[0] - means[1]) <= threshold or mix.min() < min_mix:
        return None
    half = max(pf.n // 2, 1)
    protos = []
    for k in range(2):
        wk = pf.w * resp[:, k]
        wk = wk / wk.sum()
        idx = systematic_resample(wk, pf.rng, half)
        q = ParticleFilter3D.from_particles(pf.X, pf.V, pf.mode, pf.age, pf, idx=idx)
        q.estimate = q.X.mean(0)
        protos.append(q)
    return protos


class MultiTargetTracker:
    """Filters for several targets (default :data:`TARGETS`), each one filter or two protos.

    Parameters
    ----------
    n : particles per target (a proto has n / 2)
    split_threshold : m, mean separation above which a cloud is split (EM on 2 Gaussians)
    drop_ratio : drop a proto whose mean likelihood < drop_ratio x its sibling's
    same_target_dist : m, drop a proto whose estimate is this close to another target's
    choose_ratio : the proto representing a target is the one closest to the target's
        prediction among those whose mean likelihood is >= choose_ratio x the best
    similar : groups of targets of identical appearance (their filters check for
        bimodality every step): default the two feet and the two hands
    filter_kw : keyword arguments for every :class:`ParticleFilter3D`
    """

    def __init__(self, targets: Iterable[str] = TARGETS, n: int = 200, rng: np.random.Generator | None = None,
                 split_threshold: float = 0.06, drop_ratio: float = 0.2, same_target_dist: float = 0.05,
                 choose_ratio: float = 0.02,
                 similar: Iterable[Iterable[str]] = (("l_foot", "r_foot"), ("l_hand", "r_hand")),
                 **filter_kw: Any) -> None:
        self.targets = tuple(targets)
        self.n = int(n)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.split_threshold, self.drop_ratio, self.same_target_dist = split_threshold, drop_ratio, same_target_dist
        self.choose_ratio = choose_ratio
        self.similar = {t for g in similar for t in g}
        self.filter_kw = filter_kw
        self.protos = {}
        self.events = []          #: (step, target, "split" / "drop-weak" / "drop-duplicate")
        self.step_count = 0
        self._pred = {}

    def init(self, target: str, position: ArrayLike, size: float, **kw: Any) -> ParticleFilter3D:
        pf = ParticleFilter3D(self.n, rng=self.rng, **self.filter_kw).init(position, size, **kw)
        self.protos[target] = [pf]
        return pf

    def _chosen(self, target):
        """The proto that represents ``target``: among the protos whose mean likelihood is
        at least choose_ratio x the best, the one closest to the target's prediction (last
        estimate + velocity dt): continuity decides between look-alike modes."""
        ps = self.protos[target]
        if len(ps) == 1:
            return ps[0]
        best = max(p.mean_likelihood for p in ps)
        cand = [p for p in ps if p.mean_likelihood >= self.choose_ratio * best]
        pred = self._pred.get(target)
        if pred is None:
            return max(cand, key=lambda p: p.mean_likelihood)
        return min(cand, key=lambda p: np.linalg.norm(p.estimate[:3] - pred))

    def estimate(self, target: str) -> np.ndarray:
        """Current estimate (4,) of ``target`` (weighted mean of its chosen proto)."""
        return self._chosen(target).estimate

    def estimates(self) -> dict[str, np.ndarray]:
        return {t: self.estimate(t) for t in self.protos}

    def step(self, dt: float, likelihood_fns: Mapping[str, Callable[[np.ndarray], ArrayLike]]) -> dict[str, np.ndarray]:
        """Predict, update, split and prune.  ``likelihood_fns``: dict target -> fn(states
        (N,4)) -> (N,).  Returns dict target -> estimate (4,)."""
        self.step_count += 1
        pred = {}
        for t in self.protos:
            p0 = self._chosen(t)         # uses the previous step's predictions
            pred[t] = p0.estimate[:3] + p0.velocity * dt
        self._pred = pred
        for t, ps in self.protos.items():
            for p in ps:
                p.predict(dt)
                p.update(likelihood_fns[t])
        for t in list(self.protos):
            ps = self.protos[t]
            if len(ps) == 1 and t in self.similar:
                sp = split_if_bimodal(ps[0], self.split_threshold)
                if sp is not None:
                    for q in sp:       # weight the new protos by their own likelihoods
                        q.lik = np.asarray(likelihood_fns[t](q.X), float)
                    self.protos[t] = sp
                    self.events.append((self.step_count, t, "split"))
        chosen = {t: self._chosen(t) for t in self.protos}
        for t in list(self.protos):
            if len(self.protos[t]) == 2:
                self._prune(t, chosen)
        return self.estimates()

    def _prune(self, t, chosen):
        ps = self.protos[t]
        others = [chosen[o].estimate[:3] for o in self.protos if o != t]
        keep = [p for p in ps
                if not any(np.linalg.norm(p.estimate[:3] - e) < self.same_target_dist for e in others)]
        if not keep:                     # both on other targets: keep the continuous one
            keep = [chosen[t]]
        if len(keep) < len(ps):
            self.events.append((self.step_count, t, "drop-duplicate"))
        if len(keep) == 2:
            m = [p.mean_likelihood for p in keep]
            lo = int(np.argmin(m))
            if m[lo] < self.drop_ratio * m[1 - lo]:
                keep.pop(lo)
                self.events.append((self.step_count, t, "drop-weak"))
        if len(keep) == 1:
            p = keep[0]
            p.resample(self.n)           # back to a full-size filter
            self.protos[t] = [p]
        else:
            self.protos[t] = keep


# ----------------------------------------------------------------------------- coupling

def coupling_residual(kin: sk.Kinematics, seg: int | str, local_point: ArrayLike, estimate: ArrayLike,
                      alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """Coupling of the body fit to a filter estimate: ``r = sqrt(alpha) (O_f - E_f)``.

    kin : core.skeleton.Kinematics; seg : segment index (or name) carrying the limb end;
    local_point (3,) the limb end in that segment's frame (m), e.g.
    ``skel.end_offsets[seg]``; estimate (3,) or (4,) the filter estimate (position used);
    alpha : weight (1/m^2 per residual unit squared).
    Returns ``(r (3,), J (3, 44))`` with ``J = sqrt(alpha) dO_f/dx``
    (= sqrt(alpha) [-[O_f]x I] J_H).
    """
    if isinstance(seg, str):
        seg = sk.SEG[seg]
    O = kin.o[seg] + kin.R[seg] @ np.asarray(local_point, float)
    a = np.sqrt(float(alpha))
    r = a * (O - np.asarray(estimate, float)[:3])
    J = a * kin.point_jacobian(O[None], np.array([seg]))[0]
    return r, J
