"""core.threads.one_blas_thread: BLAS on one thread inside the block, as before after it."""
import numpy as np
import pytest

from markerless_mocap.core import threads

threadpoolctl = pytest.importorskip("threadpoolctl")


def _blas_threads():
    return [p["num_threads"] for p in threadpoolctl.threadpool_info() if p["user_api"] == "blas"]


def test_one_blas_thread_inside_the_block_and_restored_after():
    np.ones((64, 64)) @ np.ones((64, 64))          # NumPy's BLAS loaded
    before = _blas_threads()
    assert before, "no BLAS library found in the process"
    with threads.one_blas_thread() as limited:
        assert limited is True
        assert _blas_threads() == [1] * len(before)
        a = np.arange(12.0).reshape(3, 4)
        np.testing.assert_allclose(a.T @ a, np.einsum("ij,ik->jk", a, a))
    assert _blas_threads() == before


def test_without_threadpoolctl_nothing_is_limited(monkeypatch):
    monkeypatch.setattr(threads, "threadpool_limits", None)
    before = _blas_threads()
    with threads.one_blas_thread() as limited:
        assert limited is False
        assert _blas_threads() == before
