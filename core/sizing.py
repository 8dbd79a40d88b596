"""Sizing the model to the actor (docs/method.md §4.3, §5.4, §8.2, §8.3; thesis §5.5).

Three pieces:

* :func:`fit_skeleton_multi` -- segment lengths **and** poses fitted jointly to 3-D
  joint centres of several frames (thesis §5.5.2), under the chain's constraints,
  left/right symmetric lengths by default.
* Cone sizing (thesis §5.5.3-5.5.4).  First a robust silhouette-width stage
  (:func:`silhouette_width_sizing`): every visible rim sample looks along its projected
  normal for the silhouette boundary; the ratio of the measured to the model half
  width, median per cone over cameras and frames, scales the cone's semi-axes.  Then
  the colour-variance refinement (:class:`ColourCost`, thesis eq 5.7-5.9): along the
  projected normal of every retained rim sample, ``n_normal`` colours are read
  (bilinear) inside and outside the rim; the residuals are the deviations of each
  side's colours from that side's mean along the same normal (the thesis's form when
  neither the actor's nor the background's colour model is given), so the cost is
  the sum of the inside and outside colour variances.  Minimised over the cone size
  parameters (a, b, taper) of all cones at once, over several frames; alternated
  with pose fits (:func:`size_body`, the thesis's "bundle adjustment").
* :func:`save_body_model` / :func:`load_body_model`: the sized model (segment
  lengths + cones) as JSON, reused for every take of the same actor.

Sizing Jacobian (docs/method.md §4.3, thesis §4.4.3, re-derived).  In the cone frame the rim condition
is ``g = (X - c)^T n = a b (1 + k c3) - b c1 cos(theta) - a c2 sin(theta) = 0``
(``X . n = a b`` on the whole surface), so for mu in (a, b, k)::

    g_a = b (1 + k c3) - c2 sin(theta),   g_b = a (1 + k c3) - c1 cos(theta),   g_k = a b c3
    theta_mu = -g_mu / g_theta,            g_theta = b c1 sin(theta) - a c2 cos(theta)

(eq 4.50-4.52 are the same expressions).  A rim sample at fixed height z,
``X = (a w cos, b w sin, z)`` with ``w = 1 + k z``, then moves by
``dX/dmu = dX/dmu|_theta + X_theta theta_mu``.  Checked against central finite
differences in tests/core/test_sizing.py.

Conventions fixed here (open in the thesis): the size parameters optimised are
``(a, b, taper)`` per cone with the height ``h`` fixed by the skeleton
(``k = (taper - 1) / h``); left/right cones share their parameters (``symmetric``);
visibility, the retained samples and the normal directions are frozen during one
linearisation (they are piecewise constant), exactly like the visibility in
core/cost.py; images are BGR, read as float colours 0..255.
"""
from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from . import body as bd
from . import rims as rm
from . import skeleton as sk
from .cost import visible_rim_samples
from .errors import MocapInputError
from .features import bilinear
from .fileio import atomic_write_text, read_json
from .joint_fit import fit_pose_to_joints, fit_skeleton_to_joints
from .lm import least_squares_lm

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .camera import Camera
    from .cost import CameraObs
    from .tracker import Tracker

# ============================================================================ skeleton from joints

#: length parameters fitted by :func:`fit_skeleton_multi` (symmetric: one per L/R pair)
LENGTH_PARAMS = ("thigh", "shin", "upper_arm", "forearm", "hip_width", "shoulder_width",
                 "spine", "clavicle_drop", "neck")
_SPINE_KEYS = ("abdomen_offset", "abdomen", "thorax")


def lengths_from_params(p: Iterable[float], base: Mapping[str, float]) -> dict[str, float]:
    """Full skeleton length dict from the fitted parameter vector ``p`` (len(LENGTH_PARAMS),).

    ``spine`` is the pelvis-origin -> neck-base distance, shared among abdomen_offset,
    abdomen and thorax in the generic ratios.  The lengths the joints do not measure
    (head, hands, feet, ankle height) scale with the leg + spine length.
    """
    g = sk.generic_lengths()
    L = dict(base)
    d = dict(zip(LENGTH_PARAMS, p))
    gs = sum(g[k] for k in _SPINE_KEYS)
    for k in _SPINE_KEYS:
        L[k] = g[k] * d["spine"] / gs
    for k in ("thigh", "shin", "upper_arm", "forearm", "hip_width", "shoulder_width",
              "clavicle_drop", "neck"):
        L[k] = d[k]
    s = (d["thigh"] + d["shin"] + d["spine"]) / (g["thigh"] + g["shin"] + gs)
    for k in ("head", "hand", "foot", "foot_drop", "ankle_height", "clavicle_inset"):
        L[k] = g[k] * s
    return L


def params_from_lengths(L: Mapping[str, float]) -> np.ndarray:
    """Inverse of :func:`lengths_from_params` (the ``spine`` sum and the measured keys)."""
    d = dict(L)
    d["spine"] = sum(L[k] for k in _SPINE_KEYS)
    return np.array([d[k] for k in LENGTH_PARAMS], float)


def _joint_residuals(skel, poses, xs, frames, names):
    """Stack (model joint - target) for all frames: returns (r, per-frame (kin, segs))."""
    segs = np.array([sk.JOINT_SEGMENT[n] for n in names])
    r, kins = [], []
    for pose, x, J in zip(poses, xs, frames):
        kin = sk.forward_kinematics(skel, pose, x)
        r.append((kin.o[segs] - np.array([J[n] for n in names])).ravel())
        kins.append(kin)
    return np.concatenate(r), kins, segs


def fit_skeleton_multi(joint_frames: Sequence[Mapping[str, ArrayLike]], skel0: sk.Skeleton | None = None,
                       iters: int = 25, prior_angles: float = 1e-3, prior_lengths: float = 1e-2,
                       ) -> tuple[sk.Skeleton, list[sk.Pose], float]:
    """Fit segment lengths and per-frame poses jointly to 3-D joint centres.

    joint_frames : list of F dicts joint name -> (3,) metres (triangulated markers or
        any 3-D joint estimate; the joints of ``skeleton.JOINT_SEGMENT`` are used, each
        frame must hold the same names).
    skel0 : starting skeleton (default: core.joint_fit.fit_skeleton_to_joints on frame 0).

    Levenberg-Marquardt over ``[lengths (9), x_1 (44), ..., x_F (44)]``: analytic pose
    Jacobian (chain), central-difference length Jacobian (cheap: 23 segments); weak
    priors keep joint angles and unmeasured lengths put.  Left and right share their
    lengths (symmetric).  :func:`core.lm.least_squares_lm` with 6 trials per iteration:
    damping 1e-3, /3 (at least 1e-9) after an accepted step, x5 after a rejected one, x10
    after one making a length <= 0; ``diag(A) + 1e-12``; stops when an accepted step
    lowers the cost by less than 1e-10 (relative).  Returns (Skeleton, list of Pose, rms
    metres).
    """
    if not joint_frames:
        raise MocapInputError("fit_skeleton_multi: no joint frames")
    names = [n for n in joint_frames[0] if n in sk.JOINT_SEGMENT]
    for f, J in enumerate(joint_frames):
        miss = [n for n in names if n not in J]
        if miss:
            raise MocapInputError(f"joint frame {f} lacks {', '.join(miss)}")
    skel = skel0 or fit_skeleton_to_joints(joint_frames[0])
    base = dict(skel.lengths)
    p = params_from_lengths(base)
    p_prior = p.copy()
    poses = [fit_pose_to_joints(skel, J)[0] for J in joint_frames]
    F, D, P = len(joint_frames), sk.N_DOF, len(p)
    nj = len(names) * 3

    def full(pv, xs):
        s = sk.Skeleton.from_lengths(lengths_from_params(pv, base))
        r, kins, segs = _joint_residuals(s, poses, xs, joint_frames, names)
        pri = [prior_lengths * (pv - p_prior)] + [prior_angles * x[6:] for x in xs]
        return np.concatenate([r] + pri), s, kins, segs

    def split(z):                # [lengths (P), x_1 (D), ..., x_F (D)] -> (p, [x_f])
        return z[:P], [z[P + f * D:P + (f + 1) * D] for f in range(F)]

    def jacobian(pv, xs, r, kins, segs):
        J = np.zeros((len(r), P + F * D))
        # pose blocks (analytic)
        for f, kin in enumerate(kins):
            Jp = kin.point_jacobian(kin.o[segs], segs).reshape(-1, D)
            J[f * nj:(f + 1) * nj, P + f * D:P + (f + 1) * D] = Jp
        # length block (central differences)
        for i in range(P):
            e = np.zeros(P)
            e[i] = 1e-5
            rp = full(pv + e, xs)[0]
            rmn = full(pv - e, xs)[0]
            J[:, i] = (rp - rmn) / 2e-5
        # prior rows for the angles
        row = F * nj + P
        for f in range(F):
            J[row:row + sk.N_ANGLES, P + f * D + 6:P + (f + 1) * D] = prior_angles * np.eye(sk.N_ANGLES)
            row += sk.N_ANGLES
        return J

    def fun(z, jac):             # the Jacobian lazily: built only at accepted points
        pv, xs = split(z)
        r, _, kins, segs = full(pv, xs)
        return r, (lambda: jacobian(pv, xs, r, kins, segs))

    def propose(z, step):        # lengths stay positive
        zt = z + step
        return None if np.any(zt[:P] <= 0) else zt

    z0 = np.concatenate([p] + [np.zeros(D)] * F)
    z, _ = least_squares_lm(fun, z0, max_iter=iters, max_trials=6, lam0=1e-3, lam_up=5,
                            lam_up_infeasible=10, lam_down=3, lam_min=1e-9, diag_shift=1e-12,
                            ftol=1e-10, ftol_floor=1e-12, propose=propose)
    p, xs = split(z)
    poses = [pose.apply(x) for pose, x in zip(poses, xs)]
    skel = sk.Skeleton.from_lengths(lengths_from_params(p, base))
    res, _, _ = _joint_residuals(skel, poses, [np.zeros(D)] * F, joint_frames, names)
    rms = float(np.sqrt(np.mean(res.reshape(-1, 3) ** 2) * 3))
    return skel, poses, rms


# ============================================================================ model <-> file

def save_body_model(path: str | os.PathLike, skel: sk.Skeleton, body: bd.Body,
                    extra: dict[str, Any] | None = None) -> None:
    """Write the sized model (segment lengths + cones) as JSON, atomically."""
    d = {"format": "markerless_mocap.body_model", "version": 1,
         "segment_lengths_m": {k: float(v) for k, v in skel.lengths.items()},
         "body": body.to_dict()}
    if extra:
        d["extra"] = extra
    atomic_write_text(path, json.dumps(d, indent=1))


def load_body_model(path: str | os.PathLike) -> tuple[sk.Skeleton, bd.Body]:
    """Read a file written by :func:`save_body_model` -> (Skeleton, Body)."""
    d = read_json(path, "body model")
    if not isinstance(d, dict) or d.get("format") != "markerless_mocap.body_model":
        raise MocapInputError(f"{path} is not a body model file (format markerless_mocap.body_model)")
    try:
        lengths = {k: float(v) for k, v in d["segment_lengths_m"].items()}
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise MocapInputError(f"body model {path}: malformed ({e})") from e
    bad = [k for k, v in lengths.items() if not (np.isfinite(v) and 0.0 <= v < 3.0)]
    if bad:
        raise MocapInputError(f"body model {path}: segment length(s) {', '.join(bad)} not in [0, 3) m")
    try:
        skel = sk.Skeleton.from_lengths(lengths)
        body = bd.Body.from_dict(d["body"])
    except (KeyError, TypeError, ValueError) as e:
        raise MocapInputError(f"body model {path}: malformed ({e})") from e
    sizes = np.stack([body.a, body.b, body.h, body.taper])
    bad = [n for n, ok in zip(body.names, (np.isfinite(sizes) & (sizes > 0)).all(0)) if not ok]
    if bad:
        raise MocapInputError(f"body model {path}: cone(s) {', '.join(bad)} need finite a, b, h, taper > 0")
    return skel, body


# ============================================================================ sizing Jacobian

def rim_size_jacobian(R: np.ndarray, o: np.ndarray, a: np.ndarray, b: np.ndarray, k: np.ndarray, h: np.ndarray,
                      C: np.ndarray, n: int = 8) -> tuple[rm.Rims, np.ndarray]:
    """Rim samples and their derivative with respect to the cone sizes (a, b, k).

    R (C,3,3), o (C,3), a, b, k, h (C,) cones; C (3,) camera centre.
    Returns (Rims, dP (C, 2, N, 3, 3)) with ``dP[..., :, m]`` = d P_world / d mu_m,
    mu = (a, b, k), at fixed sample height z (heights depend on h only).
    Invalid rims get zero derivatives.
    """
    rim = rm.compute_rims(R, o, a, b, k, h, C, n=n)
    c = np.einsum("cji,cj->ci", R, C[None, :] - o)                 # camera in cone frame
    th = rim.theta
    ct, st = np.cos(th), np.sin(th)
    a_, b_, k_ = a[:, None], b[:, None], k[:, None]
    c1, c2, c3 = c[:, 0:1], c[:, 1:2], c[:, 2:3]
    g_a = b_ * (1 + k_ * c3) - c2 * st
    g_b = a_ * (1 + k_ * c3) - c1 * ct
    g_k = np.broadcast_to(a_ * b_ * c3, th.shape)
    g_t = b_ * c1 * st - a_ * c2 * ct
    gs = np.where(rim.valid, g_t, 1.0)
    th_mu = -np.stack([g_a, g_b, g_k], axis=-1) / gs[..., None]   # (C, 2, 3)
    z = rim.z                                                       # (C, N)
    w = 1 + k[:, None] * z
    Cn, N = len(a), z.shape[1]
    # explicit derivative at fixed theta, cone frame: (C, 2, N, 3 coords, 3 params)
    dX = np.zeros((Cn, 2, N, 3, 3))
    dX[..., 0, 0] = w[:, None, :] * ct[:, :, None]                           # dx/da
    dX[..., 1, 1] = w[:, None, :] * st[:, :, None]                           # dy/db
    dX[..., 0, 2] = a[:, None, None] * z[:, None, :] * ct[:, :, None]        # dx/dk
    dX[..., 1, 2] = b[:, None, None] * z[:, None, :] * st[:, :, None]        # dy/dk
    dXw = np.einsum("cij,cknjm->cknim", R, dX)
    dP = dXw + rim.Xtheta_w[..., None] * th_mu[:, :, None, None, :]
    dP = np.where(rim.valid[:, :, None, None, None], dP, 0.0)
    return rim, dP


# ============================================================================ sample selection

@dataclass
class SizingConfig:
    n_samples: int = 8            #: samples per rim
    n_normal: int = 6             #: colour reads per side of a normal
    step_px: float = 1.5          #: spacing of the reads along the normal (px)
    end_on_deg: float = 30.0      #: ignore cones whose axis is within this angle of the line of sight
    min_sep_px: float = 6.0       #: ignore samples this close to another cone's projected contour
    width_search_px: float = 25.0  #: silhouette-boundary search range along the normal (px)
    max_scale_step: float = 0.6   #: silhouette stage: at most this relative change per cone
    w_prior: float = 40.0         #: colour stage: weight of the prior pulling sizes to the start (per m)
    iters: int = 8                #: LM iterations per colour stage
    symmetric: bool = True
    blur_sigma: float = 1.0


def _sym_groups(names, symmetric):
    """Parameter groups: list of lists of cone indices sharing their sizes."""
    idx = {n: i for i, n in enumerate(names)}
    groups, seen = [], set()
    for n in names:
        if n in seen:
            continue
        g = [idx[n]]
        seen.add(n)
        if symmetric and n[:2] in ("l_", "r_"):
            other = ("r_" if n[:2] == "l_" else "l_") + n[2:]
            if other in idx:
                g.append(idx[other])
                seen.add(other)
        groups.append(g)
    return groups


def rim_normals(cam: Camera, P: np.ndarray, axis_pts: np.ndarray,
                P_other_end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit image normals (M, 2) of projected rim samples, pointing away from the cone axis.

    P (M, 3) rim samples, axis_pts (M, 3) the cone-axis point at the same height,
    P_other_end (M, 3) another point of the same generator line (its tangent).
    """
    u = cam.project(P)
    ua = cam.project(axis_pts)
    ut = cam.project(P_other_end) - u
    t = ut / np.maximum(np.linalg.norm(ut, axis=1, keepdims=True), 1e-9)
    nrm = np.stack([-t[:, 1], t[:, 0]], axis=1)
    s = np.sign(((u - ua) * nrm).sum(1))
    s[s == 0] = 1.0
    return nrm * s[:, None], np.linalg.norm(u - ua, axis=1)


@dataclass
class SampleSet:
    """Frozen selection for one camera at one frame."""
    cam_index: int
    cone: np.ndarray              #: (M,) cone index of each retained sample
    flat: np.ndarray              #: (M,) flat index into the (C, 2, N) rim sample array
    normals: np.ndarray           #: (M, 2) outward unit image normals
    half_width: np.ndarray        #: (M,) projected distance rim -> axis (px)


def select_samples(skel: sk.Skeleton, body: bd.Body, pose: sk.Pose, obs: Sequence[CameraObs],
                   cfg: SizingConfig) -> list[SampleSet]:
    """Retained rim samples of every camera of one frame: visible, cone not end-on, away
    from other cones' projected contours, inside the image.  Returns list of SampleSet."""
    kin = sk.forward_kinematics(skel, pose)
    R, o = body.world_frames(kin)
    N = cfg.n_samples
    C = len(body)
    out = []
    for ci, ob in enumerate(obs):
        cam = ob.cam
        rim, P, vis = visible_rim_samples(R, o, body, cam, N)
        W, H = cam.size
        # end-on cones
        mid = o + R[:, :, 2] * (body.h / 2)[:, None]
        ray = mid - cam.center
        ray /= np.linalg.norm(ray, axis=1, keepdims=True)
        cosang = np.abs((ray * R[:, :, 2]).sum(1))
        side_on = cosang < np.cos(np.radians(cfg.end_on_deg))
        cone = np.repeat(np.arange(C), 2 * N)
        keep = vis & side_on[cone]
        uv = np.full((len(P), 2), np.nan)
        front = cam.to_camera(P)[:, 2] > 0.05
        uv[front] = cam.project(P[front])
        inside = np.zeros(len(P), bool)
        inside[front] = ((uv[front, 0] >= 2) & (uv[front, 0] <= W - 3) & (uv[front, 1] >= 2)
                         & (uv[front, 1] <= H - 3))
        keep &= inside
        idx = np.nonzero(keep)[0]
        if len(idx) == 0:
            continue
        # separation from other cones' contours (all valid, visible projected samples + segments)
        allv = np.nonzero(vis & inside)[0]
        Q = uv[allv]
        qc = cone[allv]
        # densify along each rim
        Pr = rim.P.reshape(C * 2, N, 3)
        dens = []
        for cr in range(C * 2):
            if not rim.valid.reshape(-1)[cr]:
                continue
            ends = Pr[cr, [0, -1]]
            if np.any(cam.to_camera(ends)[:, 2] <= 0.05):
                continue
            e = cam.project(ends)
            tt = np.linspace(0, 1, 3 * N)[:, None]
            dens.append((e[0] * (1 - tt) + e[1] * tt, np.full(3 * N, cr // 2)))
        if dens:
            Q = np.concatenate([Q] + [d[0] for d in dens])
            qc = np.concatenate([qc] + [d[1] for d in dens])
        d2 = ((uv[idx][:, None, :] - Q[None]) ** 2).sum(-1)
        d2[cone[idx][:, None] == qc[None]] = np.inf
        far = d2.min(1) > cfg.min_sep_px ** 2 if len(Q) else np.ones(len(idx), bool)
        idx = idx[far]
        if len(idx) == 0:
            continue
        cc = cone[idx]
        rr = (idx // N) % 2
        nn = idx % N
        z = rim.z[cc, nn]
        axis = o[cc] + R[cc, :, 2] * z[:, None]
        other = rim.P[cc, rr, np.where(nn < N // 2, N - 1, 0)]
        nrm, hw = rim_normals(cam, P[idx], axis, other)
        out.append(SampleSet(ci, cc, idx, nrm, hw))
    return out


# ============================================================================ silhouette widths

def silhouette_width_sizing(skel: sk.Skeleton, body: bd.Body, frames: Iterable[tuple[sk.Pose, Sequence[CameraObs]]],
                            cfg: SizingConfig | None = None) -> tuple[bd.Body, dict[str, tuple[float, int]]]:
    """First sizing stage: scale each cone's semi-axes so the projected model widths
    match the silhouette widths.

    frames : list of (pose, obs list of CameraObs with ``sil``).  For every retained
    sample the silhouette boundary is searched along the outward normal within
    ``width_search_px``: the transition nearest to the model rim gives the measured
    half width; ratio = measured / model half width.  Per parameter group the median
    ratio (at least 4 samples) scales a and b (clipped to ``1 +- max_scale_step``).
    Returns (new Body, dict cone name -> (scale, n samples)).
    """
    cfg = cfg or SizingConfig()
    ratios = [[] for _ in range(len(body))]
    ts = np.arange(-cfg.width_search_px, cfg.width_search_px + 0.01, 0.5)
    for pose, obs in frames:
        kin = sk.forward_kinematics(skel, pose)
        R, o = body.world_frames(kin)
        for ss in select_samples(skel, body, pose, obs, cfg):
            ob = obs[ss.cam_index]
            if ob.sil is None:
                continue
            cam = ob.cam
            rim = rm.compute_rims(R, o, body.a, body.b, body.k, body.h, cam.center, n=cfg.n_samples)
            P = rim.P.reshape(-1, 3)[ss.flat]
            u = cam.project(P)
            pts = u[:, None, :] + ts[None, :, None] * ss.normals[:, None, :]    # (M, T, 2)
            Hh, Ww = ob.sil.shape
            ui = np.clip(np.rint(pts[..., 0]).astype(int), 0, Ww - 1)
            vi = np.clip(np.rint(pts[..., 1]).astype(int), 0, Hh - 1)
            s = ob.sil[vi, ui]                                                  # (M, T)
            trans = s[:, :-1] & ~s[:, 1:]                                       # inside -> outside
            tmid = (ts[:-1] + ts[1:]) / 2
            for m in range(len(P)):
                cand = tmid[trans[m]]
                # the boundary must not be beyond the cone axis
                cand = cand[cand > -0.9 * ss.half_width[m]]
                if len(cand) == 0:
                    continue
                d = cand[np.argmin(np.abs(cand))]
                hw = ss.half_width[m]
                if hw < 1.5:
                    continue
                ratios[ss.cone[m]].append((hw + d) / hw)
    out = body.copy()
    info = {}
    for g in _sym_groups(body.names, cfg.symmetric):
        vals = np.concatenate([np.asarray(ratios[i]) for i in g]) if g else np.zeros(0)
        if len(vals) < 4:
            for i in g:
                info[body.names[i]] = (1.0, int(len(vals)))
            continue
        sc = float(np.clip(np.median(vals), 1 - cfg.max_scale_step, 1 + cfg.max_scale_step))
        for i in g:
            out.a[i] *= sc
            out.b[i] *= sc
            info[body.names[i]] = (sc, int(len(vals)))
    return out, info


# ============================================================================ colour cost

def _blur(img, sigma):
    import cv2
    f = np.asarray(img, np.float32)
    if sigma > 0:
        f = cv2.GaussianBlur(f, (0, 0), sigma)
    return f


class ColourCost:
    """Colour-variance cost over the cone sizes for several frames (thesis eq 5.9).

    frames : list of (pose, obs list, images list (H, W, 3) BGR) -- poses held fixed.
    The parameter vector ``q`` (G, 3) holds per group (a, b, taper); group membership
    from :func:`_sym_groups`.  :meth:`freeze` selects the samples and normals at the
    current sizes; :meth:`__call__` returns residuals (colour units) and the Jacobian
    d r / d q.flatten().
    """

    def __init__(self, skel: sk.Skeleton, body: bd.Body,
                 frames: Iterable[tuple[sk.Pose, Sequence[CameraObs], Iterable[np.ndarray]]],
                 cfg: SizingConfig | None = None) -> None:
        self.cfg = cfg or SizingConfig()
        self.skel, self.body0 = skel, body
        self.groups = _sym_groups(body.names, self.cfg.symmetric)
        self.frames = [(pose, obs, [_blur(im, self.cfg.blur_sigma) for im in imgs])
                       for pose, obs, imgs in frames]
        self.frozen = None
        self.q0 = self.params(body)

    def params(self, body: bd.Body) -> np.ndarray:
        return np.array([[body.a[g[0]], body.b[g[0]], body.taper[g[0]]] for g in self.groups])

    def body_for(self, q: ArrayLike) -> bd.Body:
        b = self.body0.copy()
        q = np.asarray(q, float).reshape(-1, 3)
        for gi, g in enumerate(self.groups):
            for i in g:
                b.a[i], b.b[i] = q[gi, 0], q[gi, 1]
                b.k[i] = (q[gi, 2] - 1) / b.h[i]
        return b

    def freeze(self, q: ArrayLike) -> int:
        body = self.body_for(q)
        self.frozen = [select_samples(self.skel, body, pose, obs, self.cfg)
                       for pose, obs, _ in self.frames]
        return sum(len(s.flat) for sets in self.frozen for s in sets)

    def __call__(self, q: ArrayLike, jac: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        cfg = self.cfg
        body = self.body_for(q)
        G = len(self.groups)
        grp = np.zeros(len(body), int)
        for gi, g in enumerate(self.groups):
            grp[g] = gi
        offs = (np.arange(cfg.n_normal) + 0.5) * cfg.step_px
        rs, Js = [], []
        for (pose, obs, imgs), sets in zip(self.frames, self.frozen):
            kin = sk.forward_kinematics(self.skel, pose)
            R, o = body.world_frames(kin)
            for ss in sets:
                cam = obs[ss.cam_index].cam
                img = imgs[ss.cam_index]
                rim, dP = rim_size_jacobian(R, o, body.a, body.b, body.k, body.h, cam.center,
                                            n=cfg.n_samples)
                P = rim.P.reshape(-1, 3)[ss.flat]
                dPm = dP.reshape(-1, 3, 3)[ss.flat]                    # (M, 3 xyz, 3 mu)
                uv, Juv = cam.project_jacobian(P)
                duv = np.einsum("mij,mjk->mik", Juv, dPm)              # (M, 2, 3 mu)
                # mu = (a, b, k) -> (a, b, taper): dk/dtaper = 1/h
                duv[:, :, 2] /= body.h[ss.cone][:, None]
                M = len(P)
                wgt = 1.0 / np.sqrt(max(M, 1))
                for sign in (-1.0, 1.0):                                # inside, outside
                    pts = uv[:, None, :] + sign * offs[None, :, None] * ss.normals[:, None, :]
                    vals = np.empty((M, cfg.n_normal, 3))
                    grads = np.empty((M, cfg.n_normal, 3, 2))
                    for ch in range(3):
                        v, gr = bilinear(img[:, :, ch], pts.reshape(-1, 2))
                        vals[:, :, ch] = v.reshape(M, -1)
                        grads[:, :, ch] = gr.reshape(M, -1, 2)
                    mu = vals.mean(1, keepdims=True)
                    rs.append((wgt * (vals - mu)).ravel())
                    if jac:
                        # points move with uv (normals frozen): d val = grad . duv
                        dv = np.einsum("mjcx,mxk->mjck", grads, duv)    # (M, Nn, 3, 3mu)
                        dv = dv - dv.mean(1, keepdims=True)
                        Jl = np.zeros((M, cfg.n_normal, 3, G, 3))
                        Jl[np.arange(M), :, :, grp[ss.cone], :] = dv
                        Js.append(wgt * Jl.reshape(-1, G * 3))
        # prior towards the starting sizes (a, b in metres; taper unitless, x0.1 m)
        qd = (np.asarray(q, float).reshape(-1, 3) - self.q0) * np.array([1.0, 1.0, 0.1])
        rs.append(cfg.w_prior * qd.ravel())
        if jac:
            Js.append(cfg.w_prior * np.diag(np.tile([1.0, 1.0, 0.1], G)))
        r = np.concatenate(rs)
        return (r, np.concatenate(Js, 0)) if jac else (r, None)


def colour_sizing(skel: sk.Skeleton, body: bd.Body,
                  frames: Iterable[tuple[sk.Pose, Sequence[CameraObs], Iterable[np.ndarray]]],
                  cfg: SizingConfig | None = None) -> tuple[bd.Body, dict[str, Any]]:
    """Minimise :class:`ColourCost` over (a, b, taper) of every group by LM (samples
    re-selected each iteration: :func:`core.lm.least_squares_lm`'s ``on_iteration``, which
    stops when none is left).  6 trials per iteration, damping 1e-2, /3 (at least 1e-6)
    after an accepted step, x4 after a rejected or unphysical one (semi-axes < 5 mm, taper
    outside [0.3, 1.6]); diagonal floored at 1e-9 of its largest entry; stops when no trial
    lowers the cost.  Returns (Body, info dict)."""
    cfg = cfg or SizingConfig()
    cost = ColourCost(skel, body, frames, cfg)

    def no_samples(q):
        return cost.freeze(q.reshape(-1, 3)) == 0

    def propose(q, step):
        qt = q + step
        qt3 = qt.reshape(-1, 3)
        # keep sizes physical: semi-axes >= 5 mm, taper in [0.3, 1.6]
        if np.any(qt3[:, :2] < 0.005) or np.any(qt3[:, 2] < 0.3) or np.any(qt3[:, 2] > 1.6):
            return None
        return qt

    q, info = least_squares_lm(cost, cost.q0.ravel(), max_iter=cfg.iters, max_trials=6, lam0=1e-2,
                               lam_up=4, lam_down=3, lam_min=1e-6, diag_floor=1e-9, propose=propose,
                               on_iteration=no_samples)
    return cost.body_for(q), {"cost_history": info["cost_history"], "groups": len(cost.groups)}


def size_body(tracker: Tracker, frames: Sequence[tuple[sk.Pose, Sequence[CameraObs], Sequence[np.ndarray | None]]],
              rounds: int = 2, cfg: SizingConfig | None = None,
              colour: bool = True) -> tuple[bd.Body, list[sk.Pose], dict[str, Any]]:
    """Alternate pose fits and size fits (thesis §5.5.4), then freeze the sizes.

    tracker : core.tracker.Tracker (its ``body`` is replaced by the sized one);
    frames : list of (pose, obs, images).  Each round: silhouette-width stage (first
    round), colour stage, then every frame's pose refitted with the new body.
    Returns (Body, list of poses, info).
    """
    cfg = cfg or SizingConfig()
    body = tracker.body
    poses = [p for p, _, _ in frames]
    info = {}
    for rnd in range(rounds):
        fr = [(p, ob, im) for p, (_, ob, im) in zip(poses, frames)]
        body, info["silhouette_scales"] = silhouette_width_sizing(
            tracker.skel, body, [(p, ob) for p, ob, _ in fr], cfg)
        if colour and any(im is not None for _, _, ims in fr for im in ims):
            body, ci = colour_sizing(tracker.skel, body, fr, cfg)
            info.setdefault("colour", []).append(ci)
        tracker.body = body
        poses = [tracker.fit(ob, p, prior_pose=p)[0] for p, (_, ob, _) in zip(poses, frames)]
    info["rounds"] = rounds
    return body, poses, info
