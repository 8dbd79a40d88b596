"""Sidebar panels (3D View > Sidebar > Mocap).  Draw only: no data changes in ``draw()``.

Each module exposes ``CLASSES`` (registered in order, parents before children).
"""
