"""core.limb_filters: the hand / foot / head particle filters coupled to the fit.

Synthetic scene: three cameras look at a generic body; each frame's images are a grey
textured background with a skin-coloured disc painted at the true hand centres and a
dark one at the feet, a hair-coloured one at the head.  The true left hand moves away
from where the model predicts it; the filters must follow it and hand the fit a target
near the truth."""
import cv2
import numpy as np

from markerless_mocap.core import body as bd
from markerless_mocap.core import skeleton as sk
from markerless_mocap.core.camera import Camera
from markerless_mocap.core.limb_filters import LimbFilters, target_points
from markerless_mocap.core.particles import TARGETS
from markerless_mocap.core.tracker import Tracker, TrackerConfig

COLOURS = {"l_hand": (90, 140, 220), "r_hand": (90, 140, 220), "l_foot": (40, 40, 150),
           "r_foot": (40, 40, 150), "head": (30, 80, 120)}


def cameras(size=(400, 300)):
    out = []
    for i, a in enumerate((0.3, 2.4, 4.4)):
        eye = [3.5 * np.cos(a), 3.5 * np.sin(a), 1.6]
        out.append(Camera.look_at(f"cam{i + 1:02d}", eye, [0, 0, 0.9], size, fx=380.0))
    return out


def render(cams, centres, radii, rng):
    imgs, sils = [], []
    for c in cams:
        w, h = c.size
        img = np.full((h, w, 3), 150, np.uint8)
        img = cv2.add(img, rng.integers(0, 20, img.shape).astype(np.uint8))
        sil = np.zeros((h, w), np.uint8)
        order = sorted(centres, key=lambda t: -c.to_camera(centres[t][None])[0, 2])   # far first
        for t in order:
            uv = c.project(centres[t][None])[0]
            r = int(round(c.K[0, 0] * radii[t] / c.to_camera(centres[t][None])[0, 2]))
            cv2.circle(img, (int(round(uv[0])), int(round(uv[1]))), r, COLOURS[t], -1)
            cv2.circle(sil, (int(round(uv[0])), int(round(uv[1]))), r, 1, -1)
        imgs.append(img)
        sils.append(sil.astype(bool))
    return imgs, sils


def scene(pose, rng):
    """Generic body in ``pose``: (skel, body, cameras, target points, centres, radii,
    images, silhouettes) with the targets painted at their true centres."""
    skel = sk.Skeleton.generic()
    body = bd.make_body(skel, 17)
    cams = cameras()
    kin = sk.forward_kinematics(skel, pose)
    pts = target_points(body)
    centres = {t: kin.o[s] + kin.R[s] @ loc for t, (s, loc, _) in pts.items()}
    radii = {t: r for t, (_, _, r) in pts.items()}
    imgs, sils = render(cams, centres, radii, rng)
    return skel, body, cams, pts, centres, radii, imgs, sils


def test_filters_follow_a_hand_the_model_lags_and_pull_the_fit():
    rng = np.random.default_rng(4)
    pose = sk.Pose.rest(root_t=(0, 0, 0.93), yaw=0.2)
    pose.angles[sk.DOF["l_upper_arm.y"] - 6] = -0.9          # arms away from the body
    pose.angles[sk.DOF["r_upper_arm.y"] - 6] = 0.9
    skel, body, cams, pts, centres, radii, imgs, sils = scene(pose, rng)
    lf = LimbFilters(skel, body, cams, fps=30.0, n=200, seed=0).start(imgs, pose, sils=sils)
    assert set(lf.histograms) == {"hands", "feet", "head"}
    assert set(lf.mtt.protos) == set(TARGETS)
    # the true left hand moves 1.5 cm per frame along +x; the model stays where it was
    true = dict(centres)
    for _ in range(6):
        true["l_hand"] = true["l_hand"] + np.array([0.015, 0.0, 0.0])
        imgs, sils = render(cams, true, radii, rng)
        coupling = lf.step(imgs, pose, sils=sils)
    est = {t: e for t, (e, _) in lf.last.items()}
    assert np.linalg.norm(est["l_hand"][:3] - true["l_hand"]) < 0.03
    assert np.linalg.norm(est["head"][:3] - true["head"]) < 0.03
    assert coupling is not None
    segs, locs, targets, weights = coupling
    k = list(segs).index(pts["l_hand"][0])
    assert np.linalg.norm(targets[k] - true["l_hand"]) < 0.03 and weights[k] == lf.weight
    # the coupling term alone moves the model's hand to the filter's estimate
    t = Tracker(skel, body, TrackerConfig(collisions=False))
    fitted, _ = t.fit([], pose, prior_pose=pose, points=coupling)
    kin2 = sk.forward_kinematics(skel, fitted)
    s, loc, _ = pts["l_hand"]
    before = np.linalg.norm(centres["l_hand"] - true["l_hand"])
    after = np.linalg.norm(kin2.o[s] + kin2.R[s] @ loc - true["l_hand"])
    assert after < 0.5 * before


def test_far_estimates_are_not_used():
    """An estimate further than ``gate`` from the predicted model point is left out."""
    pose = sk.Pose.rest(root_t=(0, 0, 0.93))
    skel, body, cams, _, _, _, imgs, sils = scene(pose, np.random.default_rng(2))
    lf = LimbFilters(skel, body, cams, gate=0.0, seed=0).start(imgs, pose, sils=sils)
    assert lf.step(imgs, pose, sils=sils) is None
    assert all(not used for _, used in lf.last.values())
