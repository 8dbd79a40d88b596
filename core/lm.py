"""One Levenberg-Marquardt solver for every least-squares fit of the package (issue 19).

:func:`least_squares_lm` minimises ``|r(x)|^2`` given a callable returning the residual
vector and its Jacobian.  Each fit keeps its own damping policy, stopping rules, step
bounds and per-iteration work, as parameters and hooks:

=================================  ======  ====  ========  =========  =======  ==============================
fit                                trials  lam0  up        down, min  damping  stops also when
=================================  ======  ====  ========  =========  =======  ==============================
core.cost.levenberg_marquardt      8       1e-3  x4        /3, 1e-7   floor    decrease < tol and step < 1e-3
core.joint_fit.fit_pose_to_joints  1       1e-3  x5        /3, --     +1e-9    step < 1e-7 (accepted or not)
core.sizing.fit_skeleton_multi     6       1e-3  x5 / x10  /3, 1e-9   +1e-12   decrease < 1e-10
core.sizing.colour_sizing          6       1e-2  x4        /3, 1e-6   floor    no samples left (hook)
core.autoinit.refine_lengths       5       1e-2  x4        /3, 1e-6   floor    --
core.triangulate.refine_point      1       1e-4  x10       /10, 1e-9  +1e-12   step < 1e-9, lam > 1e6
=================================  ======  ====  ========  =========  =======  ==============================

(up: after a rejected step / after an infeasible one; floor: ``diag_floor=1e-9``; +e:
``diag_shift=e``; decrease: relative, of an accepted step.)  The loops of several trials
stop when no trial of an iteration lowers the cost; the one-trial loops go on with more
damping.  The tracker's LM redraws its random image-point subsets at every
iteration (``on_iteration``), the lengths-from-images fit too; the colour sizing re-selects
its samples there and stops when none is left.  No SciPy: ``scipy.optimize.least_squares``
can neither compare a trial step on the residuals of the same subsets, nor redraw them
between iterations.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike


def _sqnorm(r):
    return float(r @ r)


def least_squares_lm(fun: Callable[[np.ndarray, bool],
                                   tuple[np.ndarray | None, np.ndarray | Callable[[], np.ndarray] | None]],
                     x0: ArrayLike, *, max_iter: int = 20, max_trials: int = 8, lam0: float = 1e-3,
                     lam_up: float = 4.0, lam_down: float = 3.0, lam_min: float = 0.0, lam_max: float = np.inf,
                     lam_up_infeasible: float | None = None, diag_shift: float = 0.0, diag_floor: float = 0.0,
                     ftol: float | None = None, ftol_floor: float = 0.0, xtol: float | None = None,
                     xtol_rejected: bool = False, stop_on_failure: bool = True,
                     propose: Callable[[np.ndarray, np.ndarray], np.ndarray | None] | None = None,
                     on_iteration: Callable[[np.ndarray], bool | None] | None = None,
                     sqnorm: Callable[[np.ndarray], float] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
    """Levenberg-Marquardt on ``f(x) = |r(x)|^2`` with Marquardt's diagonal scaling.

    Each iteration (at most ``max_iter``): ``on_iteration(x)``, if given (it may change what
    ``fun`` computes, e.g. redraw random subsets; returning True stops the solver before the
    iteration); then ``r, J = fun(x, True)`` at the current point (see reuse below),
    ``A = J^T J``, ``g = J^T r``, ``d = max(diag(A) + diag_shift, diag_floor * max(max(diag A
    + diag_shift), 1e-12))``; then up to ``max_trials`` trials::

        step = solve(A + lam * diag(d), -g)
        xt = x + step                      # or propose(x, step); None: infeasible
        infeasible:             lam *= lam_up_infeasible            (fun not called)
        sqnorm(fun(xt)[0]) < f(x):  x = xt; lam = max(lam / lam_down, lam_min); accepted
        else (or r is None):    lam *= lam_up; lam > lam_max stops the solver

    All trials of an iteration are compared with the same ``f(x)``: the residuals of one
    evaluation (the same subsets).  After an accepted step the solver stops when every
    test given holds: ``f(x) - f(xt) < ftol * max(f(x), ftol_floor)`` and
    ``max|step| < xtol``.  After an iteration without an accepted step it stops when
    ``stop_on_failure``; else (one-trial loops) it goes on from the same point with the
    larger damping, stopping when ``xtol_rejected`` and the rejected step's ``max|step| <
    xtol``.

    Without ``on_iteration``, ``fun`` must be a function of ``x`` alone, and the solver
    reuses evaluations: after an iteration without an accepted step, the point's; after an
    accepted step, the trial's when it returned a Jacobian (``fun`` may return one, or a
    lazy one, even for ``jac=False``).  With ``on_iteration`` every iteration evaluates.

    Parameters
    ----------
    fun : callable ``fun(x, jac) -> (r, J)``
        x : array, shape (n,); jac : bool.  r : array, shape (m,), or None when the
        residual cannot be computed there (then a trial is rejected, and at the start of
        an iteration the solver stops).  J : array, shape (m, n), d r / d x; or a
        callable without arguments returning it (built only if the solver needs it);
        or None when ``jac`` is False.  m may change between iterations (not between a
        point and its trials if ``sqnorm`` is to compare like with like).
    x0 : array-like, shape (n,)
        Start (copied).
    max_iter : int
        Iterations (each one Jacobian, up to ``max_trials`` residual evaluations).
    max_trials : int, >= 1
        Trial steps per iteration.
    lam0, lam_up, lam_down, lam_min, lam_max, lam_up_infeasible : float
        The damping policy: start, factor after a rejected step, divisor after an accepted
        one, its floor, the ceiling that stops the solver, the factor after an infeasible
        step (default ``lam_up``).
    diag_shift, diag_floor : float
        The damping's diagonal: ``diag(A) + diag_shift``, at least ``diag_floor`` times its
        largest entry (Marquardt's scaling kept positive for columns without information).
    ftol, ftol_floor, xtol, xtol_rejected, stop_on_failure :
        Stopping rules, as above (None: that test is not made).
    propose : callable ``propose(x, step) -> xt``, optional
        The trial point, shape (n,) (bounds, clipping), or None when it is infeasible.
        Default ``x + step``.
    on_iteration : callable ``on_iteration(x) -> bool``, optional
        Called at the start of every iteration; True stops.
    sqnorm : callable ``sqnorm(r) -> float``, optional
        The cost of a residual vector; default ``float(r @ r)``.

    Returns
    -------
    x : array, shape (n,)
        The last accepted point (x0 when none was).
    info : dict
        ``iterations`` (those that evaluated the Jacobian), ``evaluations`` (calls of
        ``fun``), ``cost_history`` (f(x) at the start of each such iteration), ``lambda``
        (final damping), ``cost`` and ``r`` (f and the residual at the returned x, from its
        last evaluation; None if never evaluated), ``status`` (why it stopped:
        "max_iter", "converged", "no_decrease", "small_step", "lam_max", "hook",
        "no_residual").
    """
    if max_trials < 1:
        raise ValueError("least_squares_lm: max_trials must be >= 1")
    sq = sqnorm or _sqnorm
    up_inf = lam_up if lam_up_infeasible is None else lam_up_infeasible
    x = np.array(x0, float)
    lam = lam0
    cur = None                 # (r, J, f) at x, reusable without on_iteration
    r_x = f_x = None           # the residual and cost at x, as last evaluated
    history, n_eval, n_iter = [], 0, 0
    status = "max_iter"
    for _ in range(max_iter):
        if on_iteration is not None:
            if on_iteration(x):
                status = "hook"
                break
            cur = None
        if cur is None:
            r, J = fun(x, True)
            n_eval += 1
            if r is None:
                status = "no_residual"
                break
            f0 = sq(r)
        else:
            r, J, f0 = cur
        r_x, f_x = r, f0
        if callable(J):
            J = J()
        n_iter += 1
        A = J.T @ J
        g = J.T @ r
        d = np.diag(A)
        if diag_shift:
            d = d + diag_shift
        if diag_floor:
            d = np.maximum(d, diag_floor * max(d.max(), 1e-12))
        accepted = False
        for _ in range(max_trials):
            step = np.linalg.solve(A + lam * np.diag(d), -g)
            xt = x + step if propose is None else propose(x, step)
            if xt is None:
                lam *= up_inf
                if lam > lam_max:
                    status = "lam_max"
                    break
                continue
            rt, Jt = fun(xt, False)
            n_eval += 1
            ft = None if rt is None else sq(rt)
            if ft is not None and ft < f0:
                accepted = True
                lam = max(lam / lam_down, lam_min)
                break
            lam *= lam_up
            if lam > lam_max:
                status = "lam_max"
                break
        history.append(f0)
        if status == "lam_max":
            break
        if not accepted:
            if stop_on_failure:
                status = "no_decrease"
                break
            if xtol_rejected and xtol is not None and np.abs(step).max() < xtol:
                status = "small_step"
                break
            cur = (r, J, f0)
            continue
        x, r_x, f_x = xt, rt, ft
        cur = None if Jt is None else (rt, Jt, ft)
        if ftol is not None or xtol is not None:
            if ((ftol is None or (f0 - ft) < ftol * max(f0, ftol_floor))
                    and (xtol is None or np.abs(step).max() < xtol)):
                status = "converged"
                break
    return x, {"iterations": n_iter, "evaluations": n_eval, "cost_history": history, "lambda": lam,
               "cost": f_x, "r": r_x, "status": status}
