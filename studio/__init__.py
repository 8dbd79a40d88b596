"""The rehearsal studio (bpy): a synthetic rigged actor, motions, a room and Cycles renders that
produce multi-camera takes with exact ground truth (see :mod:`.take` for the folder layout)."""
