"""Re-photograph a studio take through another lens (numpy / OpenCV, no bpy).

The studio renders pinhole cameras.  To measure the tracker through a fisheye lens (or
any other ``core.camera.Camera`` at the same position and orientation), every pixel of
the new image is traced back to a ray (the new camera's inverse lens model) and the
pinhole render is sampled where that ray lands.  Rays outside the render's field of view
are black, in the footage and the plates alike, so they stay background.
"""
import dataclasses
import os

import cv2
import numpy as np

__all__ = ["fisheye_twin", "warp_maps", "rephotograph_take"]


def fisheye_twin(cam, dist=(0.12, -0.03, 0.008, -0.001), focal_scale=0.75):
    """The fisheye camera (``core.camera`` model, ``dist`` = k1..k4) at ``cam``'s pose and
    image size, focal lengths ``focal_scale`` times ``cam``'s, the principal point kept."""
    K = cam.K.copy()
    K[0, 0] *= focal_scale
    K[1, 1] *= focal_scale
    return dataclasses.replace(cam, K=K, dist=np.asarray(dist, float), fisheye=True)


def warp_maps(src_cam, dst_cam):
    """``(map_x, map_y)`` float32 (H, W) for ``cv2.remap``: where each pixel of ``dst_cam``'s
    image looks in ``src_cam``'s (a pinhole camera at the same pose: both see the same ray)."""
    w, h = dst_cam.size
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    ideal = dst_cam.undistort_points(np.column_stack([u.ravel(), v.ravel()]))
    K = dst_cam.K
    a = (ideal[:, 0] - K[0, 2]) / K[0, 0]
    b = (ideal[:, 1] - K[1, 2]) / K[1, 1]
    Ks = src_cam.K
    mx = Ks[0, 0] * a + Ks[0, 2]
    my = Ks[1, 1] * b + Ks[1, 2]
    return mx.reshape(h, w).astype(np.float32), my.reshape(h, w).astype(np.float32)


def _write_sequence(folder, frames):
    os.makedirs(folder, exist_ok=True)
    for i, img in enumerate(frames):
        cv2.imwrite(os.path.join(folder, f"f{i:04d}.png"), img)


def rephotograph_take(take, out, lens=fisheye_twin, frames=None, plate_frames=5):
    """Write ``out``: ``take``'s calibration with every camera replaced by ``lens(camera)``
    (``calib.toml``), its videos and plates re-photographed through those cameras as PNG
    sequences (``videos/<cam>/``, ``plates/<cam>/``; ``frames``: how many, default all),
    and its ground truth (``gt/``) copied.  Returns ``out``."""
    import shutil

    from ..core.calib_io import load_calibration, save_toml
    from ..core.video import FrameSource
    cams = load_calibration(os.path.join(take, "calib.toml"))
    if any(c.has_distortion for c in cams):
        raise ValueError(f"{take}: rephotograph_take needs the studio's distortion-free renders")
    new = [lens(c) for c in cams]
    os.makedirs(out, exist_ok=True)
    save_toml(new, os.path.join(out, "calib.toml"))
    shutil.copytree(os.path.join(take, "gt"), os.path.join(out, "gt"), dirs_exist_ok=True)
    for c, n in zip(cams, new):
        mx, my = warp_maps(c, n)
        for kind, count in (("videos", frames), ("plates", plate_frames)):
            src = FrameSource(os.path.join(take, kind, f"{c.name}.mp4"))
            try:
                m = src.frame_count if count is None else min(count, src.frame_count)
                _write_sequence(os.path.join(out, kind, c.name),
                                [cv2.remap(src.read(i), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
                                 for i in range(m)])
            finally:
                src.close()
    return out
