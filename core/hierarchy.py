"""The DOF groups of the hierarchical fit (thesis fig 5.29-5.30): the root only, then the
trunk and the limb roots, then the next joints down the chain, then every DOF.

Boolean masks over the 44 DOF of ``core.skeleton`` (6 of the root, 38 joint angles).  The tracker
fits its first frame and recovers a lost one through :data:`HIERARCHY` (core.tracker);
the orientation search fits each yaw the same way (core.orientation).
"""
import numpy as np

from . import skeleton as sk


def _dof_mask(segments):
    m = np.zeros(sk.N_DOF, bool)
    for k, (s, _) in enumerate(sk.ANGLE_DOFS):
        if sk.SEGMENT_NAMES[s] in segments:
            m[sk.N_ROOT + k] = True
    return m


ROOT_ONLY = np.r_[np.ones(6, bool), np.zeros(sk.N_ANGLES, bool)]
LEVEL1 = ROOT_ONLY | _dof_mask({"abdomen", "thorax", "l_thigh", "r_thigh", "l_upper_arm", "r_upper_arm",
                                 "l_clavicle", "r_clavicle", "neck"})
LEVEL2 = LEVEL1 | _dof_mask({"l_shin", "r_shin", "l_forearm", "r_forearm", "l_thigh_twist", "r_thigh_twist",
                              "l_upper_arm_twist", "r_upper_arm_twist", "head"})
ALL = np.ones(sk.N_DOF, bool)
HIERARCHY = (ROOT_ONLY, LEVEL1, LEVEL2, ALL)
