"""Particle filters for the hands, feet and head, coupled to the body fit (docs/method.md §10,
thesis §8).

:class:`LimbFilters` runs one :class:`core.particles.MultiTargetTracker` over the five
targets of :data:`core.particles.TARGETS`.  Each target is the centre of its cone (the
hand, foot and head cones of the body model), a point fixed in that cone's segment.

* **Appearance** is learnt on the first frame, from the fitted pose: per camera, the
  hue-saturation histogram of the pixels inside the target's projected disc and inside
  the silhouette, as a Bayes ratio against the rest of the image
  (:func:`core.particles.learn_histogram`).  Cameras that see less than half of the
  cone's rim (occluded, e.g. a hand behind the torso) do not learn; they take the mean
  histogram of the cameras that did.  The two hands share one appearance, as do the two
  feet (the same skin, the same shoes), so each frame back-projects three histograms per
  camera, not five.
* **Every frame**, before the fit, the filters predict (constant position / constant
  velocity switching, ``dt`` = 1 / fps) and weigh their particles by the colour
  likelihood in every camera, times the fraction of the patch inside each camera's
  silhouette, times a Gaussian of ``reach`` m around the model's predicted limb end (the
  filters refine the model's hands and feet; without it a hand filter drifts onto the
  face, the other skin-coloured blob); look-alike targets that cross split into two protos
  (EM on two Gaussians) and the continuous one is kept.
* **Coupling**: a confident estimate E_t (a single proto whose particles spread less than
  ``max_spread`` m and whose mean likelihood is at least ``min_likelihood`` times the
  first frame's) adds the residual ``w (O_t - E_t)`` to the fit, O_t being the model's
  cone centre; ``w`` is ``weight`` per metre (``ChamferCost.set_point_targets``).  An
  estimate further than ``gate`` m from the predicted model point is not used: the
  filters help a limb that slid off its contours, they must not drag a well-placed one
  across the body.

Conventions: metres, seconds; images uint8 BGR (H, W, 3).
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

import cv2
import numpy as np

from . import skeleton as sk
from .particles import (TARGETS, MultiTargetTracker, backprojection_integrals, colour_likelihood,
                        learn_histogram)

if TYPE_CHECKING:
    from .body import Body
    from .camera import Camera

#: targets that look alike share one appearance model
APPEARANCE = {"l_hand": "hands", "r_hand": "hands", "l_foot": "feet", "r_foot": "feet", "head": "head"}


def target_points(body: Body, names: Iterable[str] = TARGETS) -> dict[str, tuple[int, np.ndarray, float]]:
    """For each target name: (segment index, centre of its cone in the segment frame (3,) m,
    mean radius at mid-height m).  The cone frame is a translated copy of its segment's."""
    out = {}
    for n in names:
        c = body.index(n)
        h = float(body.h[c])
        local = body.offset[c] + np.array([0.0, 0.0, 0.5 * h])
        radius = 0.5 * float(body.a[c] + body.b[c]) * (1.0 + float(body.k[c]) * 0.5 * h)
        out[n] = (int(body.seg[c]), local, radius)
    return out


def _disc_mask(shape, centre, radius):
    m = np.zeros(shape, np.uint8)
    if np.all(np.isfinite(centre)):
        cv2.circle(m, (int(round(centre[0])), int(round(centre[1]))), max(1, int(round(radius))), 1, -1)
    return m.astype(bool)


class LimbFilters:
    """Hands, feet and head particle filters coupled to the fit (module docstring)."""

    def __init__(self, skel: sk.Skeleton, body: Body, cameras: Iterable[Camera], fps: float | None = 30.0,
                 n: int = 150, weight: float = 15.0, max_spread: float = 0.08, min_likelihood: float = 0.2,
                 gate: float = 0.25, reach: float = 0.12, seed: int | None = 0) -> None:
        self.skel, self.cameras = skel, list(cameras)
        self.dt = 1.0 / float(fps or 30.0)
        self.weight, self.max_spread = float(weight), float(max_spread)
        self.min_likelihood, self.gate = float(min_likelihood), float(gate)
        self.reach = float(reach)
        self.points = target_points(body)
        self.cone = {t: body.index(t) for t in TARGETS}
        self.mtt = MultiTargetTracker(TARGETS, n=n, rng=np.random.default_rng(seed))
        self.histograms = {}      #: appearance group -> list (per camera) of (16, 16) float32
        self.ref_likelihood = {}
        self.last = {}            #: target -> (estimate (4,), used in the fit: bool)

    # ------------------------------------------------------------------ first frame
    def start(self, images: Sequence[np.ndarray], pose: sk.Pose,
              projected: Sequence[tuple[np.ndarray, np.ndarray]] | None = None,
              sils: Sequence[np.ndarray | None] | None = None) -> LimbFilters:
        """Learn appearances and place the filters from the first frame's fitted ``pose``.

        images: list (per camera) of BGR images; projected: per camera ``(uv, visible)``
        of the rim samples (``Evaluation.projected``) to skip occluded views; sils: per
        camera bool silhouettes (optional, to keep background out of the histograms)."""
        kin = sk.forward_kinematics(self.skel, pose)
        centres = self._model_points(kin)
        masks = {}                # (appearance group, camera) -> pixels of its targets
        for t in TARGETS:
            radius = self.points[t][2]
            for ci, (cam, img) in enumerate(zip(self.cameras, images)):
                if projected is not None:
                    vis = projected[ci][1]                 # (C, 2, N) rim-sample visibility
                    if vis[self.cone[t]].mean() < 0.5:
                        continue
                uv = cam.project(centres[t][None])[0]
                depth = cam.to_camera(centres[t][None])[0, 2]
                if not depth > 1e-3:
                    continue
                mask = _disc_mask(img.shape[:2], uv, cam.K[0, 0] * radius / depth)
                if sils is not None and sils[ci] is not None and (mask & sils[ci]).sum() >= 4:
                    mask &= sils[ci]
                if mask.sum() < 4:
                    continue
                key = (APPEARANCE[t], ci)
                masks[key] = masks[key] | mask if key in masks else mask
        for g in set(APPEARANCE.values()):
            per_cam = [learn_histogram(img, masks[(g, ci)], name=f"camera {self.cameras[ci].name}")
                       if (g, ci) in masks else None for ci, img in enumerate(images)]
            seen = [h for h in per_cam if h is not None]
            if not seen:
                continue
            mean = np.mean(seen, axis=0).astype(np.float32)
            self.histograms[g] = [mean if h is None else h for h in per_cam]
        hsv = [cv2.cvtColor(im, cv2.COLOR_BGR2HSV) for im in images]
        lik = self._likelihood_fn(hsv, sils, centres)
        for t in TARGETS:
            if APPEARANCE[t] not in self.histograms:
                continue
            self.mtt.init(t, centres[t], self.points[t][2])
            x = np.concatenate([centres[t], [self.points[t][2]]])[None]
            self.ref_likelihood[t] = float(lik(x, t)[0])
        return self

    def _likelihood_fn(self, hsv, sils, model):
        """fn(states (N, 4), target) -> (N,): colour x silhouette x reach (module docstring)."""
        integ = self._integrals(hsv)
        sil_int = None
        if sils is not None and all(s is not None for s in sils):
            sil_int = [cv2.integral(s.astype(np.uint8), sdepth=cv2.CV_64F) for s in sils]

        def likelihood(X, t):
            lik = colour_likelihood(self.cameras, hsv, None, X, integrals=integ[APPEARANCE[t]])
            if sil_int is not None:           # the target is part of the actor in every view
                lik = lik * colour_likelihood(self.cameras, None, None, X, integrals=sil_int, floor=0.1)
            # within reach of the predicted limb end: the filters refine the model, they do
            # not wander off to another skin-coloured or shoe-coloured blob
            d2 = ((X[:, :3] - model[t]) ** 2).sum(1)
            return lik * np.exp(-0.5 * d2 / self.reach ** 2)
        return likelihood

    def _model_points(self, kin):
        return {t: kin.o[s] + kin.R[s] @ loc for t, (s, loc, _) in self.points.items()}

    def _integrals(self, hsv):
        return {g: backprojection_integrals(hsv, hs) for g, hs in self.histograms.items()}

    # ------------------------------------------------------------------ every frame
    def step(self, images: Sequence[np.ndarray], predicted_pose: sk.Pose,
             sils: Sequence[np.ndarray | None] | None = None,
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """Advance the filters on this frame's images (and silhouettes, optional: the
        likelihood then also asks for the patch to be inside every camera's silhouette,
        and the particles stay within ``reach`` m of the predicted model point); returns
        the coupling targets for the fit, ``(segments (T,), local points (T, 3), estimates (T, 3), weights (T,))`` with
        only the confident estimates near the predicted model (module docstring)."""
        if not self.mtt.protos:
            return None
        hsv = [cv2.cvtColor(im, cv2.COLOR_BGR2HSV) for im in images]
        kin = sk.forward_kinematics(self.skel, predicted_pose)
        model = self._model_points(kin)
        likelihood = self._likelihood_fn(hsv, sils, model)
        fns = {t: (lambda X, t=t: likelihood(X, t)) for t in self.mtt.protos}
        est = self.mtt.step(self.dt, fns)
        segs, locs, targets, weights = [], [], [], []
        self.last = {}
        for t, e in est.items():
            pf = self.mtt._chosen(t)
            spread = float(np.sqrt(np.trace(pf.covariance())))
            ok = (len(self.mtt.protos[t]) == 1 and spread < self.max_spread and not pf.lost
                  and pf.mean_likelihood >= self.min_likelihood * self.ref_likelihood.get(t, 0.0)
                  and np.linalg.norm(e[:3] - model[t]) < self.gate)
            self.last[t] = (np.array(e), bool(ok))
            if ok:
                s, loc, _ = self.points[t]
                segs.append(s)
                locs.append(loc)
                targets.append(e[:3])
                weights.append(self.weight)
        if not segs:
            return None
        return np.array(segs), np.array(locs), np.array(targets), np.array(weights)
