"""README screenshots: the tracked cone model rendered by Blender (Workbench) through rig
cameras, composited over the footage frame.

    python tools/screenshot.py out/take.blend --frames 0,20 --cameras cam01,cam02 --out docs/img

Workbench renders the cone meshes (solid, transparent film) through the calibrated
Blender camera; the render is alpha-composited over the camera's footage frame (the
Movie Clip the camera shows as background).  Headless: no display needed.
"""
import argparse
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("blend")
    ap.add_argument("--frames", default="0")
    ap.add_argument("--cameras", default=None, help="comma-separated camera names (default: all)")
    ap.add_argument("--out", default=os.path.join(ROOT, "docs", "img"))
    a = ap.parse_args(argv)
    import bpy
    import cv2
    import numpy as np

    import _pkgalias
    addon = _pkgalias.load_addon()
    addon.register()       # object.mocap (footage path, offset)
    try:
        return _shots(a, bpy, cv2, np)
    finally:
        addon.unregister()  # the bpy module hangs at exit while classes stay registered


def _shots(a, bpy, cv2, np):
    from markerless_mocap.core.video import FrameSource

    bpy.ops.wm.open_mainfile(filepath=os.path.abspath(a.blend))
    scene = bpy.context.scene
    cams = [o for o in scene.objects if o.type == "CAMERA" and getattr(o, "data", None) is not None]
    if a.cameras:
        want = a.cameras.split(",")
        cams = [o for o in cams if o.data.get("mocap_name", o.name) in want or o.name in want]
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.film_transparent = True
    scene.display.shading.light = "STUDIO"
    scene.display.shading.color_type = "SINGLE"
    scene.display.shading.single_color = (0.1, 0.9, 0.2)
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGBA"
    for o in scene.objects:
        if o.get("mocap_cone"):
            o.hide_render = False
            o.display_type = "SOLID"
    os.makedirs(a.out, exist_ok=True)
    written = []
    for f in (int(v) for v in a.frames.split(",")):
        for cam in cams:
            name = cam.data.get("mocap_name", cam.name)
            size = cam.data.get("mocap_size")
            if size:
                scene.render.resolution_x, scene.render.resolution_y = int(size[0]), int(size[1])
            scene.render.resolution_percentage = 100
            scene.camera = cam
            scene.frame_set(scene.frame_start + f)
            tmp = os.path.join(a.out, f".render_{name}_{f}.png")
            scene.render.filepath = tmp
            bpy.ops.render.render(write_still=True)
            over = cv2.imread(tmp, cv2.IMREAD_UNCHANGED)
            os.remove(tmp)
            path = cam.mocap.footage_path
            with FrameSource(path) as src:
                img = src.read(f + int(cam.mocap.frame_offset))
            alpha = over[..., 3:4].astype(np.float32) / 255.0 * 0.6
            comp = (img * (1 - alpha) + over[..., :3] * alpha).astype(np.uint8)
            dst = os.path.join(a.out, f"workbench_{name}_{f:04d}.png")
            cv2.imwrite(dst, comp)
            written.append(dst)
    for w in written:
        print(w)
    return 0


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    os._exit(code)
