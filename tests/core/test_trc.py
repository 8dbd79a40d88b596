import numpy as np

from markerless_mocap.core import trc


def test_trc_round_trip_with_missing(tmp_path):
    rng = np.random.default_rng(0)
    P = rng.normal(size=(7, 3, 3))
    P[2, 1] = np.nan
    p = tmp_path / "a.trc"
    trc.write_trc(str(p), ["a", "b", "c"], P, fps=25, first_frame=1)
    d = trc.read_trc(str(p))
    assert d["names"] == ["a", "b", "c"]
    assert d["fps"] == 25
    assert list(d["frames"]) == list(range(1, 8))
    np.testing.assert_allclose(d["positions"], P, atol=1e-6)
    assert np.isnan(d["positions"][2, 1]).all()
