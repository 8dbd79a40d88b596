"""Joint names shared by the TRC, BVH and init-joint files (H-Anim names).

Definitions (identical in the tracker's chain and in the studio's ground truth):

* ``sacroiliac``: the pelvis origin, the mid-point of the two hip joint centres;
* ``l_hip`` ... ``r_wrist``: joint centres (rotation centres) of the limbs;
* ``vc7``: base of the neck (the neck segment's proximal joint);
* ``skullbase``: head-on-neck joint (the head segment's proximal joint).

``l_`` is the actor's own left.
"""

TRC_JOINTS = (
    "sacroiliac", "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle",
    "vc7", "skullbase", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow",
    "l_wrist", "r_wrist",
)

#: the 12 limb joints over which MPJPE is reported
LIMB_JOINTS = (
    "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle",
    "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist",
)

#: joints an init file must contain at least
REQUIRED_INIT_JOINTS = (
    "l_hip", "r_hip", "l_knee", "r_knee", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow",
)
