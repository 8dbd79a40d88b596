"""Import a calibration as Blender cameras and write the rig back as TOML.

``cli.py rig --calib FILE [--calib FILE2] [--units auto|m|mm] [--image-size WxH] --out RIG.toml``

Goes through the same functions as the UI operators (``mocap.import_rig`` then
``mocap.export_rig``: ``blender.rig_io``), so the written TOML is what the Blender rig holds.  An EasyMocap
``intri.yml`` / ``extri.yml`` pair is given as two ``--calib`` (or one: the sibling is
found automatically); EasyMocap does not store the image size, give ``--image-size``.
"""
import os

from ..core.errors import MocapInputError

HELP = "import a calibration into Blender cameras and write it back as TOML"
NEEDS_ADDON = True


def _image_size(text):
    if text is None:
        return None
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise MocapInputError(f"--image-size {text!r}: expected WIDTHxHEIGHT, e.g. 1920x1080") from None
    if w <= 0 or h <= 0:
        raise MocapInputError(f"--image-size {text!r}: width and height must be positive")
    return (w, h)


def add_arguments(parser):
    parser.add_argument("--calib", action="append", required=True, metavar="FILE",
                        help="calibration file (repeat for the second file of an "
                             "EasyMocap intri/extri pair)")
    parser.add_argument("--units", choices=("auto", "m", "mm"), default="auto",
                        help="length unit of the calibration's translations (default: auto)")
    parser.add_argument("--image-size", metavar="WxH", default=None,
                        help="image size for formats that do not store it (EasyMocap)")
    parser.add_argument("--out", required=True, metavar="RIG.toml",
                        help="TOML calibration to write (Pose2Sim / anipose)")


def run(args):
    import bpy

    from ..blender.rig_io import export_rig_file, import_rig_files

    if len(args.calib) > 2:
        raise MocapInputError(f"--calib given {len(args.calib)} times: one calibration file, "
                              f"or two for an EasyMocap intri/extri pair")
    extra = args.calib[1] if len(args.calib) == 2 else None
    scene = bpy.context.scene
    objs = import_rig_files(scene, args.calib[0], extra=extra, units=args.units,
                            image_size=_image_size(args.image_size))
    cams = export_rig_file(scene, args.out)
    print("rig: {} camera(s) [{}] from {} -> {}".format(
        len(objs), ", ".join(c.name for c in cams), " + ".join(args.calib),
        os.path.abspath(args.out)))
    return 0
