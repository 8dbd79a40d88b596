"""The one Levenberg-Marquardt solver (core.lm.least_squares_lm): known minima of seeded
nonlinear problems, the damping policy step by step, the hooks (the per-iteration redraw,
the trial proposal), the reuse of evaluations and the stopping rules."""
import numpy as np
import pytest

from markerless_mocap.core.lm import least_squares_lm


def _decay(t, y):
    """r(a, b, c) = a exp(-b t) + c - y, shapes (m,), J (m, 3)."""
    def fun(x, jac):
        a, b, c = x
        e = np.exp(-b * t)
        r = a * e + c - y
        return r, (np.stack([e, -a * t * e, np.ones_like(t)], 1) if jac else None)
    return fun


def test_recovers_the_known_minimum_of_a_seeded_exponential_fit():
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0, 4, 40))
    true = np.array([2.0, 1.3, 0.5])
    y = true[0] * np.exp(-true[1] * t) + true[2]
    x0 = true + rng.normal(0, 0.5, 3)
    x, info = least_squares_lm(_decay(t, y), x0, max_iter=100, ftol=1e-14, ftol_floor=1e-30)
    assert np.allclose(x, true, atol=1e-7), x
    assert info["cost"] < 1e-16 and info["status"] in ("converged", "no_decrease")
    assert len(info["cost_history"]) == info["iterations"] and np.all(np.diff(info["cost_history"]) < 0)
    assert np.array_equal(info["r"], _decay(t, y)(x, False)[0])
    # noisy data: the minimum is the Gauss-Newton fixed point (J^T r = 0)
    yn = y + rng.normal(0, 0.01, len(t))
    x, info = least_squares_lm(_decay(t, yn), x0, max_iter=100, ftol=1e-14)
    r, J = _decay(t, yn)(x, True)
    assert np.abs(J.T @ r).max() < 1e-9 and np.allclose(x, true, atol=0.05)


def test_rosenbrock_from_the_classic_start():
    def fun(x, jac):
        r = np.array([10 * (x[1] - x[0] ** 2), 1 - x[0]])
        return r, (np.array([[-20 * x[0], 10.0], [-1.0, 0.0]]) if jac else None)
    x, info = least_squares_lm(fun, [-1.2, 1.0], max_iter=200, xtol=1e-12)
    assert np.allclose(x, [1.0, 1.0], atol=1e-9) and info["cost"] < 1e-20


def test_damping_policy_step_by_step():
    """r = x - 3 (J = 1, so A = 1, d = 1): a trial step is -(x - 3) / (1 + lam).  The first
    two trials are refused (the residual returned for them is large): lam x4, x4; the
    third is accepted: lam / 3, but not below lam_min."""
    tried = []

    def fun(x, jac):
        if not jac:
            tried.append(float(x[0]))
        bad = not jac and len(tried) <= 2
        return np.array([1e3 if bad else x[0] - 3.0]), np.ones((1, 1))
    x, info = least_squares_lm(fun, [0.0], max_iter=2, max_trials=5, lam0=0.5, lam_up=4, lam_down=3,
                               lam_min=1.0)
    lams = [0.5, 2.0, 8.0]
    x1 = 0.0 + 3.0 / (1 + lams[-1])
    assert tried[:3] == pytest.approx([3.0 / (1 + lam) for lam in lams], rel=1e-15)
    # second iteration: lam = max(8 / 3, 1) then /3 again after its accepted step
    assert tried[3] == pytest.approx(x1 + (3.0 - x1) / (1 + 8 / 3), rel=1e-15)
    assert x[0] == tried[3] and info["lambda"] == pytest.approx(max(8 / 9, 1.0))
    assert info["iterations"] == 2 and info["status"] == "max_iter"


def test_damping_diagonal_shift_and_floor():
    """A column without information (J's second column 0): A + lam diag(A) is singular;
    diag_floor keeps it positive and that coordinate does not move; diag_shift adds."""
    def fun(x, jac):
        return np.array([x[0] - 1.0, 2 * x[0]]), np.array([[1.0, 0.0], [2.0, 0.0]])
    with pytest.raises(np.linalg.LinAlgError):
        least_squares_lm(fun, [0.0, 0.5], max_iter=1)
    for kw in ({"diag_floor": 1e-9}, {"diag_shift": 1e-9}):
        x, _ = least_squares_lm(fun, [0.0, 0.5], max_iter=30, **kw)
        assert x[1] == 0.5 and x[0] == pytest.approx(0.2, abs=1e-9)   # min of (x-1)^2 + 4 x^2


def test_infeasible_steps_skip_the_residuals_and_use_their_own_factor():
    calls = []

    def fun(x, jac):
        calls.append(jac)
        return np.array([x[0] - 3.0]), np.ones((1, 1))
    seen = []

    def propose(x, step):
        seen.append(float(step[0]))
        return None if len(seen) == 1 else x + step
    x, info = least_squares_lm(fun, [0.0], max_iter=1, lam0=1.0, lam_up=4, lam_up_infeasible=10,
                               propose=propose)
    assert seen == pytest.approx([3.0 / 2, 3.0 / 11]) and calls == [True, False]
    assert x[0] == pytest.approx(3.0 / 11) and info["lambda"] == pytest.approx(10 / 3)


def test_the_iteration_hook_redraws_subsets_and_trials_share_them():
    """The tracker's use: residuals on a random subset of points, redrawn by the hook at
    each iteration; a trial is compared on the residuals of the same subset; every
    iteration evaluates afresh.  The hook returning True stops the solver."""
    rng = np.random.default_rng(4)
    pts = rng.normal(size=(200, 2)) + [1.0, -2.0]
    draw = np.random.default_rng(1)
    state = {"subset": None, "draws": 0}
    log = []

    def hook(x):
        state["subset"] = draw.choice(len(pts), 20, replace=False)
        state["draws"] += 1
        return state["draws"] > 6

    def fun(x, jac):            # the point closest to every point of the subset: their mean
        log.append((state["draws"], jac))
        d = x - pts[state["subset"]]
        return d.ravel(), np.tile(np.eye(2), (len(d), 1))
    x, info = least_squares_lm(fun, [5.0, 5.0], max_iter=20, on_iteration=hook)
    assert info["status"] == "hook" and info["iterations"] == 6 and state["draws"] == 7
    starts = [k for k, jac in log if jac]
    assert starts == [1, 2, 3, 4, 5, 6]                      # one fresh evaluation per iteration
    assert [k for k, _ in log] == sorted(k for k, _ in log)   # trials after their own draw
    assert np.linalg.norm(x - pts.mean(0)) < 0.5


def test_without_a_hook_evaluations_are_reused():
    """No hook: fun is a function of x, so an accepted trial's Jacobian (here a lazy one)
    serves the next iteration, and a refused iteration is not re-evaluated: fun(x, True)
    runs once, the Jacobian is built once per iteration."""
    calls = {True: 0, False: 0}
    built = []

    def fun(x, jac):
        calls[jac] += 1

        def J():
            built.append(x.copy())
            return np.array([[1.0, 0.0], [0.0, 3 * x[1] ** 2]])
        return np.array([x[0] - 1.0, x[1] ** 3 - 8.0]), J
    x, info = least_squares_lm(fun, [0.0, 1.0], max_iter=50, xtol=1e-12)
    assert np.allclose(x, [1.0, 2.0]) and info["status"] == "converged"
    assert calls[True] == 1 and info["evaluations"] == 1 + calls[False]
    assert len(built) == info["iterations"] and np.array_equal(built[0], [0.0, 1.0])


def test_stopping_rules():
    def at_zero(x, jac):         # the minimum f = 0 at the start: no trial lowers it
        return np.array([x[0]]), np.ones((1, 1))
    x, info = least_squares_lm(at_zero, [0.0], max_iter=10, max_trials=3)
    assert info["status"] == "no_decrease" and info["evaluations"] == 4 and x[0] == 0.0
    x, info = least_squares_lm(at_zero, [0.0], max_iter=10, max_trials=1, stop_on_failure=False,
                               xtol=1e-9, xtol_rejected=True)
    assert info["status"] == "small_step" and info["evaluations"] == 2
    # one trial per iteration, going on with more damping until lam passes lam_max
    def refuse(x, jac):
        return np.array([x[0] - 1.0 if jac else 1e9]), np.ones((1, 1))
    x, info = least_squares_lm(refuse, [0.0], max_iter=50, max_trials=1, lam0=1.0, lam_up=10,
                               lam_max=1e3, stop_on_failure=False)
    assert info["status"] == "lam_max" and info["lambda"] == 1e4 and info["iterations"] == 4
    assert info["evaluations"] == 1 + 4                      # the point once, reused
    # ftol on accepted steps, max_iter
    t = np.linspace(0, 4, 30)
    fun = _decay(t, 2.0 * np.exp(-1.3 * t) + 0.5)
    _, loose = least_squares_lm(fun, [1.0, 1.0, 0.0], max_iter=100, ftol=0.99)   # < 99 %: stop
    _, tight = least_squares_lm(fun, [1.0, 1.0, 0.0], max_iter=100, ftol=1e-12)
    assert loose["status"] == "converged" and loose["iterations"] == 2
    assert tight["status"] == "no_decrease" and tight["iterations"] > 2
    _, capped = least_squares_lm(fun, [1.0, 1.0, 0.0], max_iter=2)
    assert capped["status"] == "max_iter" and capped["iterations"] == 2
    _, none = least_squares_lm(fun, [1.0, 1.0, 0.0], max_iter=0)
    assert none["iterations"] == 0 and none["cost"] is None and none["r"] is None
    # a residual that cannot be computed at the start stops; on a trial it refuses the step
    x, info = least_squares_lm(lambda x, jac: (None, None), [0.0], max_iter=5)
    assert info["status"] == "no_residual" and info["evaluations"] == 1

    def holes(x, jac):           # no residual beyond 2: trials 3 / 1.1 and 3 / 1.4 refused
        return (None if not jac and x[0] > 2.0 else np.array([x[0] - 3.0])), np.ones((1, 1))
    x, info = least_squares_lm(holes, [0.0], max_iter=1, lam0=0.1, lam_up=4)
    assert x[0] == pytest.approx(3 / 2.6) and info["evaluations"] == 4
    assert info["lambda"] == pytest.approx(1.6 / 3)
    with pytest.raises(ValueError, match="max_trials"):
        least_squares_lm(fun, [1.0, 1.0, 0.0], max_trials=0)


def test_custom_sqnorm():
    """sqnorm replaces r @ r in the comparisons (the triangulation's sum of squares).
    r = (x - 1, x - 3.2) from 0: the first trial (near 2.1) lowers r @ r, but not the
    cost 1000 (x - 1)^2, which refuses it and the next two; the fourth, damped with lam
    1e-3 x 4^3 (step 2.1 / 1.064 < 2), is accepted."""
    def fun(x, jac):
        return np.array([x[0] - 1.0, x[0] - 3.2]), np.ones((2, 1))
    _, plain = least_squares_lm(fun, [0.0], max_iter=1, lam0=1e-3)
    _, weighted = least_squares_lm(fun, [0.0], max_iter=1, lam0=1e-3,
                                   sqnorm=lambda r: 1000.0 * r[0] ** 2)
    assert plain["evaluations"] == 2 and plain["lambda"] == pytest.approx(1e-3 / 3)
    assert weighted["evaluations"] == 5 and weighted["lambda"] == pytest.approx(6.4e-2 / 3)
    assert weighted["cost_history"] == [1000.0] and weighted["cost"] == 1000.0 * weighted["r"][0] ** 2
