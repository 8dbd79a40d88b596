"""The tracking engine: numpy, scipy and OpenCV only.

Nothing in this package imports ``bpy`` or ``mathutils``; it is tested with plain
pytest and can run outside Blender.  Conventions used throughout:

* lengths in metres, angles in radians (degrees only in file formats that say so);
* world frame = the calibration's world frame (Blender's world when imported);
* cameras follow OpenCV: ``X_cam = R @ X_world + t``, x right, y down, z forward;
* pixel coordinates (u, v) with (0, 0) at the centre of the top-left pixel.
"""
