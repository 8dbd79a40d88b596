"""The tracker reads and prepares the next frame while it fits this one
(core.pipeline.track_loop, frame_cues): the cues computed ahead are the ones observe would
compute, a frame that cannot be read is reported after the frames before it are kept, and
the images are read in frame order, one frame ahead at most."""
import os

import numpy as np
import pytest

from markerless_mocap.core import pipeline as pl
from markerless_mocap.core.calib_io import load_calibration
from markerless_mocap.core.errors import FootageError
from markerless_mocap.core.tracker import Tracker
from markerless_mocap.core.video import FrameSource, open_footage

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TAKE = os.path.join(ROOT, "data", "demo_take")
CAMS = ("cam01", "cam02", "cam03", "cam05")
#: each test reads (and the last tracks) frames of the 800x600 demo take: 10-18 s apiece
pytestmark = pytest.mark.slow


def _take():
    cams = {c.name: c for c in load_calibration(os.path.join(TAKE, "calib.toml"))}
    cams = [cams[n] for n in CAMS]
    src = open_footage([os.path.join(TAKE, "videos", f"{n}.mp4") for n in CAMS], cams)
    plates = [FrameSource(os.path.join(TAKE, "plates", f"{n}.mp4")) for n in CAMS]
    return cams, src, plates


@pytest.mark.parametrize("with_prior", [True, False])
def test_cues_computed_ahead_give_the_same_features(with_prior):
    cams, src, plates = _take()
    bgs = pl.background_models(plates, src, range(3))
    images = [s.read(2) for s in src]
    skel, body, pose0, _ = pl.take_start(init_joints=pl.load_init_joints(
        os.path.join(TAKE, "gt", "init_joints.json"), cams)[1])
    priors = pl.model_priors(skel, body, pose0, cams) if with_prior else None
    direct = pl.observe(images, cams, bgs, priors=priors)
    ahead = pl.observe(images, cams, bgs, priors=priors,
                       cues=pl.frame_cues(images, bgs, prior=with_prior))
    for a, b in zip(direct, ahead):
        np.testing.assert_array_equal(a.sil, b.sil)
        np.testing.assert_array_equal(a.dmap, b.dmap)
        np.testing.assert_array_equal(a.edge_points, b.edge_points)
        np.testing.assert_array_equal(a.contour_points, b.contour_points)
    assert sum(int(o.sil.sum()) for o in ahead) > 1000


def test_a_frame_that_cannot_be_read_comes_after_the_frames_before_it():
    cams, src, plates = _take()
    _, joints = pl.load_init_joints(os.path.join(TAKE, "gt", "init_joints.json"), cams)
    reads = []

    def read_images(f):
        reads.append(f)
        if f == 2:
            raise FootageError(f"frame {f}: camera cam03 could not be decoded")
        return [s.read(f) for s in src]

    skel, body, pose0, _ = pl.take_start(init_joints=joints)
    start = pl.prepare_take(cams, src, range(4), skel, pose0, plates=plates, init_joints=joints)
    tracker = Tracker(skel, body, start.config)
    state = pl.TakeResult(skel=skel, body=body, config=start.config)
    got = []
    with pytest.raises(FootageError, match="frame 2: camera cam03"):
        for st, f, res, J in pl.track_loop(tracker, state, range(4), read_images, cams, start.bgs, pose0,
                                           plates=plates, init_joints=joints):
            got.append(f)
            # in order, this frame read, the next one at most (read on another thread)
            assert reads == list(range(len(reads))) and f + 1 <= len(reads) <= f + 2
    assert got == [0, 1] and state.frames == [0, 1] and reads == [0, 1, 2]
