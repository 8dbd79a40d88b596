"""The fit's linear algebra on one BLAS thread.

The tracker's least-squares problems are small (a few thousand residuals by 44 DOFs, a
44 x 44 solve), and while a frame is fitted another thread reads and prepares the next one
(``core.pipeline.track_loop``). NumPy's multithreaded BLAS (OpenBLAS) then spends more
time waking and synchronising its threads for ``J.T @ J`` than computing it, and takes the
core the read-ahead needs: on the shipped take the LM spent 0.81 s outside its cost
evaluations with two BLAS threads against 0.07 s with one (docs/benchmarks.md,
2026-12-20). :func:`one_blas_thread` sets the BLAS libraries loaded in the process to one
thread for a block, with threadpoolctl, which finds them whatever NumPy was built with
(OpenBLAS, MKL, BLIS; Blender's own NumPy included), and restores them after.
"""
from __future__ import annotations

import contextlib
from collections.abc import Iterator

try:
    from threadpoolctl import threadpool_limits
except ImportError:           # not installed: BLAS keeps its threads
    threadpool_limits = None


@contextlib.contextmanager
def one_blas_thread() -> Iterator[bool]:
    """Context: every BLAS library of the process on one thread inside the block (the
    setting is process-wide: other threads' BLAS calls too). Yields True when the limit
    was set, False when threadpoolctl is missing."""
    if threadpool_limits is None:
        yield False
        return
    with threadpool_limits(limits=1, user_api="blas"):
        yield True
