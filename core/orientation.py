"""The orientation search: a model in the generic A-pose fitted at several yaws, root
first, then down the hierarchy (thesis §5.4, docs/method.md §8.4), and the re-initialisation of a
lost track with it.

* :func:`orientation_search`: the A-pose (:func:`a_pose`) placed at a root position for
  each yaw, fitted with the root, then the first level of the hierarchy free
  (core.hierarchy); the best ``keep`` fitted through the whole hierarchy.  Score
  (:func:`score_fit`) = fraction of the silhouette outline explained by the model
  (coverage) + fraction of visible model samples near an image contour.
* :func:`reinitialise`: a lost track re-found: root from the visual hull
  (core.visual_hull), yaw searched around the last good heading.

Both take a ``core.tracker.Tracker`` (its ``fit`` / ``evaluate``); the automatic start
(core.autoinit) finds the actor with the same search, and ``Tracker.reinitialise`` calls
:func:`reinitialise` after a run of lost frames.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from . import skeleton as sk
from .errors import MocapInputError
from .hierarchy import HIERARCHY, LEVEL1, ROOT_ONLY
from .visual_hull import visual_hull

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .cost import CameraObs
    from .tracker import Tracker

#: A-pose joint angles (radians) of the generic start
A_POSE = {"l_upper_arm.y": -0.7, "r_upper_arm.y": 0.7, "l_thigh.y": -0.06, "r_thigh.y": 0.06,
          "l_forearm.x": 0.1, "r_forearm.x": 0.1}


def a_pose(skel: sk.Skeleton, root_xy: Sequence[float] | np.ndarray, floor: float, yaw: float) -> sk.Pose:
    """Generic A-pose standing on ``floor`` at ``root_xy``, facing ``yaw`` (0 = +y)."""
    L = skel.lengths
    z = floor + L["thigh"] + L["shin"] + L["ankle_height"]
    p = sk.Pose.rest(root_t=(root_xy[0], root_xy[1], z), yaw=yaw)
    for n, v in A_POSE.items():
        p.angles[sk.DOF[n] - sk.N_ROOT] = v
    return p


def heading(pose: sk.Pose) -> float:
    """Yaw (radians, 0 = facing +y, counter-clockwise about z) of a pose's pelvis."""
    f = pose.root_R[:, 1]
    return float(np.arctan2(-f[0], f[1]))


def score_fit(tracker: Tracker, obs: Sequence[CameraObs], pose: sk.Pose) -> tuple[float, float, float, float]:
    """(score, median residual px, near fraction, coverage): score = coverage + near fraction."""
    med, frac, cov, _ = tracker.evaluate(obs, pose)
    return cov + frac, med, frac, cov


def _hier_fit(tracker, obs, pose, levels, iters):
    for free in levels:
        pose, _ = tracker.fit(obs, pose, free=free, iters=iters, prior_pose=pose)
    return pose


def orientation_search(tracker: Tracker, obs: Sequence[CameraObs], root_xy: Sequence[float] | np.ndarray,
                       floor: float, yaws: Sequence[float] | np.ndarray, keep: int = 2, iters: int = 6,
                       start_angles: ArrayLike | None = None, progress: Callable[[float, str], object] | None = None,
                       ) -> list[tuple[float, float, float, float, float, sk.Pose]]:
    """Fit the model at each yaw (root, then first hierarchy level), then the ``keep``
    best through the whole hierarchy.  Returns list of (score, med, frac, cov, yaw, pose),
    best first (the first ``keep`` entries are the fully fitted ones).  ``progress``:
    optional callable(fraction in [0, 1], message) before each fit (it may raise to stop
    the search there)."""
    progress = progress or (lambda f, m: None)
    n_fits = max(1, len(yaws) + min(keep, len(yaws)))
    cand = []
    for i, yaw in enumerate(yaws):
        progress(i / n_fits, f"facing {np.degrees(yaw):.0f} deg")
        p = a_pose(tracker.skel, root_xy, floor, yaw)
        if start_angles is not None:
            p.angles = np.array(start_angles, float)
        p = _hier_fit(tracker, obs, p, (ROOT_ONLY, LEVEL1), iters)
        cand.append(score_fit(tracker, obs, p) + (float(yaw), p))
    cand.sort(key=lambda c: -c[0])
    full = []
    for i, c in enumerate(cand[:keep]):
        progress((len(yaws) + i) / n_fits, f"full fit facing {np.degrees(c[4]):.0f} deg")
        p = _hier_fit(tracker, obs, c[-1], HIERARCHY[1:], iters)
        full.append(score_fit(tracker, obs, p) + (c[4], p))
    full.sort(key=lambda c: -c[0])
    return full + cand[keep:]


def reinitialise(tracker: Tracker, obs: Sequence[CameraObs], last_good_pose: sk.Pose,
                 yaw_offsets_deg: ArrayLike = (0, 45, -45, 90, -90, 180), keep: int = 2,
                 try_generic: bool = True) -> sk.Pose:
    """Recover a lost track: root re-found from the visual hull (else the last good
    root), yaw searched around the last good heading, joint angles started from the last
    good pose and (``try_generic``) from the generic A-pose, hierarchical fit.  Returns the best Pose
    (the tracker's sizes are kept; its history is reset to that pose)."""
    try:
        hull = visual_hull([ob.cam for ob in obs], [ob.sil for ob in obs])
        root_xy = hull["root_xy"]
    except MocapInputError:
        root_xy = last_good_pose.root_t[:2]
    yaw0 = heading(last_good_pose)
    yaws = yaw0 + np.radians(np.asarray(yaw_offsets_deg, float))
    floor = last_good_pose.root_t[2] - (tracker.skel.lengths["thigh"] + tracker.skel.lengths["shin"]
                                        + tracker.skel.lengths["ankle_height"])
    best = None
    for start in (last_good_pose.angles, None) if try_generic else (last_good_pose.angles,):
        res = orientation_search(tracker, obs, root_xy, floor, yaws, keep=keep,
                                 iters=tracker.cfg.init_iter, start_angles=start)
        if best is None or res[0][0] > best[0]:
            best = res[0]
    tracker.history = [best[-1]]
    return best[-1]
