"""Backgrounds without plates: learnt from the camera's whole footage, and a lost first
frame is reported with its likely cause (core.pipeline.background_models, start_warning)."""
import numpy as np

from markerless_mocap.core import pipeline as pl
from markerless_mocap.core import skeleton as sk
from markerless_mocap.core.tracker import FrameResult


class _Footage:
    """A fake FrameSource that records the frames read."""

    def __init__(self, n, seed=0, known_length=True):
        self.n, self.read_ix = n, []
        self.frame_count = n if known_length else None
        self.rng = np.random.default_rng(seed)

    def read(self, i):
        assert 0 <= i < self.n
        self.read_ix.append(int(i))
        return self.rng.integers(0, 255, (12, 16, 3), dtype=np.uint8)


class _Plate(_Footage):
    pass


def test_without_a_plate_the_background_is_learnt_over_the_whole_footage():
    """Tracking frames 0-9 of a 300-frame video: the frames the background is learnt from
    span the video, so an actor who walks away later is not learnt as background."""
    src = [_Footage(300), _Footage(300, 1)]
    plate = _Plate(5, 2)
    bgs = pl.background_models([None, plate], src, range(0, 10), n_median=15)
    assert len(bgs) == 2 and all(b.size == (16, 12) for b in bgs)
    ix = src[0].read_ix
    assert len(ix) == 15 and min(ix) == 0 and max(ix) == 299
    assert src[1].read_ix == [] and plate.read_ix == list(range(5))       # camera 2: its plate
    # a source that does not know its length: the tracked range
    nc = _Footage(300, known_length=False)
    pl.background_models(None, [nc], range(20, 30))
    assert min(nc.read_ix) == 20 and max(nc.read_ix) == 29
    # ... given as a list (frames picked by hand, not a range)
    nl = _Footage(300, known_length=False)
    pl.background_models(None, [nl], [40, 12, 25])
    assert min(nl.read_ix) == 12 and max(nl.read_ix) == 40 and len(set(nl.read_ix)) == 15


def _res(lost):
    return FrameResult(pose=sk.Pose.rest(root_t=(0, 0, 1)), residual_px=42.0, near_fraction=0.12,
                       lost=lost, iterations=3, coverage=0.5)


def test_a_lost_first_frame_is_reported_with_its_likely_cause():
    assert pl.start_warning(7, _res(False), None) is None
    w = pl.start_warning(7, _res(True), None)
    assert w.startswith("frame 7: the first pose is flagged lost") and "42.0 px" in w and "12%" in w
    assert "no background plate" in w and "empty-room plate per camera" in w
    assert "no background plate" in pl.start_warning(7, _res(True), [None, None])
    w2 = pl.start_warning(7, _res(True), [None, object()])     # one camera has a plate
    assert "no background plate" not in w2 and "check the start" in w2
    assert pl.learnt_from_take(None) and pl.learnt_from_take([None]) and not pl.learnt_from_take([None, 1])


def test_report_values_that_are_not_finite_become_null():
    """A frame whose model had no visible sample has an infinite residual and unexplained
    outline: report.json must stay strict JSON (no NaN / Infinity tokens)."""
    import json
    rep = {"residual_px": [1.5, float("inf")], "unexplained_outline_m": [np.float64("nan"), 0.2],
           "nested": {"t": (np.float32(2.0), -np.inf), "name": "cam01", "n": 3, "ok": True, "none": None}}
    out = pl.json_safe(rep)
    text = json.dumps(out, allow_nan=False)
    assert json.loads(text) == {"residual_px": [1.5, None], "unexplained_outline_m": [None, 0.2],
                                "nested": {"t": [2.0, None], "name": "cam01", "n": 3, "ok": True, "none": None}}
