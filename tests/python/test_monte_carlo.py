"""regret(), monte_carlo() / MonteCarloResult, and the shape of the paper's Fig. 1.

Expected values: numpy cumulative sums of the squared errors (eq. 4 and
eq. 16), numpy mean / std(ddof=1) over runs, a reproduction of single runs
from Python (LinearSystem.simulate with the documented per-run seed,
OnlinePredictor.predict_sequence, SteadyStateKalmanFilter.predict_sequence and
the eq. 4 sum), and for Fig. 1 the growth laws (log^2 against t^0.25, linear
against log^2) with a Student-t band from the standard error over the runs.
"""

from __future__ import annotations

import concurrent.futures
import math
import re

import numpy as np
import pytest
import support
from support import derive_seed  # run r's seed, as documented in monte_carlo.hpp

import onlinekf

# ---------------------------------------------------------------------------
# regret


def _regret_reference(Y, Yo, Yk, start):
    """R_k = sum_{t=start}^{k} ||y_t - y~_t||^2 - ||y_t - y^_t||^2 (eq. 4)."""
    Y, Yo, Yk = (np.asarray(a, dtype=float).reshape(len(a), -1) for a in (Y, Yo, Yk))
    inc = np.sum((Y - Yo) ** 2, axis=1) - np.sum((Y - Yk) ** 2, axis=1)
    return np.cumsum(inc[start:])


@pytest.mark.parametrize("m", [1, 3])
@pytest.mark.parametrize("start", [0, 1, 17, 49, 50])
def test_regret_matches_numpy_cumsum(m, start):
    rng = np.random.default_rng(100 + m)
    Y = rng.standard_normal((50, m))
    Yo = Y + 0.7 * rng.standard_normal((50, m))
    Yk = Y + 0.3 * rng.standard_normal((50, m))
    Yo[:start] = np.nan  # the warm-up rows may be NaN
    r = onlinekf.regret(Y, Yo, Yk, start=start)
    assert r.shape == (50 - start,) and r.dtype == np.float64
    ref = _regret_reference(Y, np.nan_to_num(Yo), Yk, start)
    # Same additions in the same order up to the grouping of the m terms.
    np.testing.assert_allclose(r, ref, rtol=1e-13, atol=1e-13 * np.abs(ref).max(initial=1.0))
    if m == 1:
        assert np.array_equal(onlinekf.regret(Y[:, 0], Yo[:, 0], Yk[:, 0], start), r, equal_nan=True)
        assert np.array_equal(onlinekf.regret(Y[:, 0].tolist(), Yo[:, 0].tolist(), Yk[:, 0].tolist(), start), r)
    assert np.array_equal(onlinekf.regret(np.asfortranarray(Y), np.asfortranarray(Yo), np.asfortranarray(Yk), start), r)


def test_regret_default_start_is_zero_and_perfect_predictor_has_zero_regret():
    rng = np.random.default_rng(1)
    Y = rng.standard_normal((20, 2))
    Yk = Y + rng.standard_normal((20, 2))
    assert np.array_equal(onlinekf.regret(Y, Yk, Yk), np.zeros(20))
    # Predicting y exactly beats the Kalman filter by its cumulative loss.
    np.testing.assert_allclose(onlinekf.regret(Y, Y, Yk), -np.cumsum(np.sum((Y - Yk) ** 2, axis=1)), rtol=1e-14)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("row", [5, 6, 19])
def test_regret_rejects_non_finite_online_prediction_at_or_after_start(bad, row):
    Y = np.arange(20.0)
    Yo = Y + 1.0
    Yo[:5] = np.nan
    Yo[row] = bad
    with pytest.raises(ValueError, match=rf"^Y_online\b.*\b{row}\b"):
        onlinekf.regret(Y, Yo, Y, start=5)


def test_regret_rejects_bad_arguments_naming_them():
    Y = np.zeros((10, 2))
    cases = [
        ((Y, np.zeros((9, 2)), Y), {}, "Y_online"),
        ((Y, Y, np.zeros((11, 2))), {}, "Y_kalman"),
        ((Y, np.zeros((10, 3)), Y), {}, "Y_online"),
        ((Y, Y, np.zeros((10, 1))), {}, "Y_kalman"),
        ((Y, Y, Y), {"start": 11}, "start"),
        ((Y, Y, Y), {"start": -1}, "start"),
        ((np.where(np.eye(10, 2) > 0, np.nan, 0.0), Y, Y), {}, "Y"),
        ((Y, Y, np.where(np.eye(10, 2) > 0, np.inf, 0.0)), {}, "Y_kalman"),
        ((np.zeros((10, 2, 1)), Y, Y), {}, "Y"),
        (([["a", "b"]] * 10, Y, Y), {}, "Y"),
        ((Y + 0j, Y, Y), {}, "Y"),
        ((Y, Y.astype(object), Y), {}, "Y_online"),
    ]
    for args, kwargs, name in cases:
        with pytest.raises(ValueError, match=rf"^{name}\b"):
            onlinekf.regret(*args, **kwargs)
    assert onlinekf.regret(Y, Y, Y, start=10).shape == (0,)


# ---------------------------------------------------------------------------
# monte_carlo

PREDICTORS = {
    "beta=2": {"beta": 2.0, "t_init": 20},
    "p=4": {"past_horizon": 4, "t_init": 20, "method": "square_root"},
    "default": {},  # beta = 2, T_init = ceil(4 ln 4) = 6
    "sm": {"beta": 1.0, "lam": 0.5, "t_init": 12, "method": "sherman_morrison"},
}


def _reproduce_run(system, n_steps, seed, run, settings):
    """One run from Python: simulate with the run's seed, score eq. (4) / (16)."""
    Y = system.simulate(n_steps, seed=derive_seed(seed, run))
    Yk = onlinekf.SteadyStateKalmanFilter(system).predict_sequence(Y)
    p = onlinekf.OnlinePredictor(system.m, **settings)
    Yo = p.predict_sequence(Y)
    t0 = p.t_init
    regret = onlinekf.regret(Y, Yo, Yk, start=t0)
    loss = np.cumsum(np.sum((Yk - Yo)[t0:] ** 2, axis=1))
    return t0, regret, loss, _regret_reference(Y, np.nan_to_num(Yo), Yk, t0)


# Base seed 47: runs 0..5 have derived seeds < 2^63, which simulate() accepts
# (see test_monte_carlo_accepts_the_full_uint64_seed_range for the rest).
REPRO_SEED, REPRO_RUNS = 47, 6


def test_monte_carlo_runs_are_reproducible_from_python():
    assert all(derive_seed(REPRO_SEED, r) < 2**63 for r in range(REPRO_RUNS))
    system = onlinekf.paper_system()
    res = onlinekf.monte_carlo(system, 300, REPRO_RUNS, PREDICTORS, seed=REPRO_SEED, threads=2)
    for name, settings in PREDICTORS.items():
        for r in range(REPRO_RUNS):
            t0, regret, loss, regret_np = _reproduce_run(system, 300, REPRO_SEED, r, settings)
            assert res.t_init[name] == t0
            # Same C++ arithmetic in the same order: bit-identical.
            assert np.array_equal(res.regret[name][r], regret), (name, r)
            np.testing.assert_allclose(res.square_loss[name][r], loss, rtol=1e-13)
            np.testing.assert_allclose(res.regret[name][r], regret_np, rtol=1e-12, atol=1e-12 * np.abs(regret_np).max())


def test_monte_carlo_shapes_and_metadata():
    res = onlinekf.monte_carlo(onlinekf.paper_system(), 100, 5, PREDICTORS, seed=3, threads=1)
    assert res.names == list(PREDICTORS)
    assert res.t_init == {"beta=2": 20, "p=4": 20, "default": 6, "sm": 12}
    assert (res.runs, res.n_steps, res.seed) == (5, 100, 3)
    for name in PREDICTORS:
        assert res.regret[name].shape == (5, 100 - res.t_init[name])
        assert res.square_loss[name].shape == (5, 100 - res.t_init[name])
        assert res.regret[name].dtype == np.float64
        assert np.array_equal(res.times(name), np.arange(res.t_init[name], 100))
        # Runs are different realisations.
        assert len({float(v) for v in res.regret[name][:, -1]}) == 5
        # Square loss is cumulative of non-negative terms.
        assert np.all(np.diff(res.square_loss[name], axis=1) >= 0)
    assert res.settings["p=4"] == {"past_horizon": 4, "t_init": 20, "method": "square_root"}
    # T_init beyond n_steps: nothing is scored.
    short = onlinekf.monte_carlo(onlinekf.paper_system(), 10, 2, {"a": {"t_init": 20}})
    assert short.regret["a"].shape == (2, 0)


def test_monte_carlo_is_bit_identical_across_threads_and_chunks():
    system = onlinekf.paper_system()
    kwargs = dict(n_steps=200, runs=45, predictors=PREDICTORS, seed=11)
    one = onlinekf.monte_carlo(system, threads=1, **kwargs)
    two = onlinekf.monte_carlo(system, threads=2, **kwargs)
    auto = onlinekf.monte_carlo(system, threads=None, **kwargs)
    calls = []
    chunked = onlinekf.monte_carlo(system, threads=2, progress=lambda done, total: calls.append((done, total)), **kwargs)
    for other in (two, auto, chunked):
        for name in PREDICTORS:
            assert np.array_equal(other.regret[name], one.regret[name])
            assert np.array_equal(other.square_loss[name], one.square_loss[name])
    # Progress: first (0, runs), then increasing, ending at runs; "about 20
    # chunks, of at least as many runs as worker threads".
    assert calls[0] == (0, 45) and calls[-1] == (45, 45)
    done = [d for d, _ in calls]
    assert all(b > a for a, b in zip(done, done[1:]))
    assert all(t == 45 for _, t in calls)
    assert 2 <= len(calls) - 1 <= 21
    assert all(b - a >= 2 for a, b in zip(done[:-2], done[1:-1]))


def test_monte_carlo_mean_std_and_table_match_numpy():
    system = onlinekf.paper_system()
    res = onlinekf.monte_carlo(system, 300, REPRO_RUNS, PREDICTORS, seed=REPRO_SEED)
    for name in PREDICTORS:
        np.testing.assert_allclose(res.mean(name), res.regret[name].mean(axis=0), rtol=1e-14, atol=1e-12)
        np.testing.assert_allclose(res.std(name), res.regret[name].std(axis=0, ddof=1), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(
            res.mean(name, "square_loss"), res.square_loss[name].mean(axis=0), rtol=1e-14, atol=1e-12
        )
    # table(): the value at t is the regret after y_0 ... y_{t-1}, computed
    # here from the Python reproduction of every run.
    reproduced = {
        name: np.array([_reproduce_run(system, 300, REPRO_SEED, r, s)[1] for r in range(REPRO_RUNS)])
        for name, s in PREDICTORS.items()
    }
    checkpoints = [6, 12, 20, 21, 50, 100, 300]
    rows = res.table(checkpoints)
    assert [t for t, _ in rows] == checkpoints
    for t, cells in rows:
        for name in PREDICTORS:
            t0 = res.t_init[name]
            if t < t0:
                assert name not in cells
            elif t == t0:
                assert cells[name] == (0.0, 0.0)
            else:
                column = reproduced[name][:, t - 1 - t0]
                mean, std = cells[name]
                assert mean == pytest.approx(column.mean(), rel=1e-12, abs=1e-9)
                assert std == pytest.approx(column.std(ddof=1), rel=1e-12, abs=1e-9)
    # Default checkpoints: 50, 100, 200, ... and n_steps.
    assert [t for t, _ in res.table()] == [50, 100, 200, 300]
    # format_table: "mean ± std" cells with one decimal, "-" where missing.
    lines = res.format_table([6, 50]).splitlines()
    assert lines[0].split() == ["t", *PREDICTORS]
    cells = re.split(r"\s{2,}", lines[1].strip())
    assert cells[0] == "6" and cells[1] == "-" and cells[3] == "0.0 ± 0.0"
    cells = re.split(r"\s{2,}", lines[2].strip())
    for cell, name in zip(cells[1:], PREDICTORS):
        mean, std = (float(x) for x in cell.split(" ± "))
        column = reproduced[name][:, 50 - 1 - res.t_init[name]]
        assert abs(mean - column.mean()) <= 0.05 + 1e-9
        assert abs(std - column.std(ddof=1)) <= 0.05 + 1e-9
    # One run: std is zero.
    single = onlinekf.monte_carlo(system, 50, 1, {"a": {"t_init": 20}})
    assert np.array_equal(single.std("a"), np.zeros(30))


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"n_steps": 0}, "n_steps"),
        ({"n_steps": 10.5}, "n_steps"),
        ({"n_steps": "100"}, "n_steps"),
        ({"runs": 0}, "runs"),
        ({"runs": -3}, "runs"),
        ({"runs": True}, "runs"),
        ({"runs": 2.5}, "runs"),
        ({"seed": -1}, "seed"),
        ({"seed": 2**64}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"threads": 0}, "threads"),
        ({"threads": -1}, "threads"),
        ({"threads": 2**32}, "threads"),
        ({"predictors": {}}, "predictors"),
        ({"predictors": [{"beta": 2.0}]}, "predictors"),
        ({"predictors": {"a": 3}}, "predictors"),
        ({"predictors": {1: {}}}, "predictors"),
        ({"predictors": {"a": {"gamma": 1.0}}}, "gamma"),
        ({"predictors": {"a": {"beta": -1.0}}}, "beta"),
        ({"predictors": {"a": {"beta": "two"}}}, "beta"),
        ({"predictors": {"a": {"lam": 0.0}}}, "lambda|lam"),
        ({"predictors": {"a": {"method": "qr"}}}, "method"),
        ({"predictors": {"a": {"t_init": 0}}}, "t_init"),
        ({"predictors": {"a": {"beta": 2.0, "t_init": 3}}}, "t_init"),
        ({"predictors": {"a": {"past_horizon": 0}}}, "past_horizon"),
        ({"predictors": {"a": {"past_horizon": 25, "t_init": 20}}}, "t_init|past_horizon"),
    ],
)
def test_monte_carlo_invalid_settings_raise_value_error(kwargs, pattern):
    args = {"n_steps": 30, "runs": 2, "predictors": {"a": {"t_init": 20}}, "seed": 0, "threads": 1}
    args.update(kwargs)
    with pytest.raises(ValueError, match=pattern):
        onlinekf.monte_carlo(onlinekf.paper_system(), **args)


def test_monte_carlo_rejects_a_system_without_a_kalman_filter():
    undetectable = onlinekf.LinearSystem(np.diag([2.0, 0.5]), [[0.0, 1.0]], np.eye(2), np.eye(1))
    with pytest.raises(ValueError):
        onlinekf.monte_carlo(undetectable, 30, 2, {"a": {"t_init": 20}})


@pytest.mark.parametrize("seed", [2**63 - 1, 2**63, 2**64 - 1])
def test_monte_carlo_accepts_the_full_uint64_seed_range(seed):
    """monte_carlo takes a seed in [0, 2^64 - 1] (MonteCarloOptions.seed is a
    std::uint64_t), so every such seed must run.  The per-run seeds derive_seed(seed, r) cover the whole uint64
    range too, so simulate() must accept them to reproduce a run."""
    res = onlinekf.monte_carlo(onlinekf.paper_system(), 30, 2, {"a": {"t_init": 20}}, seed=seed, threads=1)
    assert res.regret["a"].shape == (2, 10)
    assert res.seed == seed
    Y = onlinekf.paper_system().simulate(5, seed=seed)
    assert Y.shape == (5, 1)


# ---------------------------------------------------------------------------
# the typed specification: PredictorSpec, MonteCarloOptions, MonteCarloInputs


def test_monte_carlo_takes_predictor_specs_like_dicts():
    system = onlinekf.paper_system()
    specs = {
        "beta=2": onlinekf.PredictorSpec(beta=2.0, t_init=20),
        "p=4": onlinekf.PredictorSpec(past_horizon=4, t_init=20, method="square_root"),
        "f=2": onlinekf.PredictorSpec(kind=onlinekf.PredictorKind.multi_step, horizon=2, t_init=20),
    }
    dicts = {"beta=2": PREDICTORS["beta=2"], "p=4": PREDICTORS["p=4"], "f=2": {"horizon": 2, "t_init": 20}}
    a = onlinekf.monte_carlo(system, 120, 3, specs, seed=5, threads=1)
    b = onlinekf.monte_carlo(system, 120, 3, dicts, seed=5, threads=1)
    for name in specs:
        assert np.array_equal(a.regret[name], b.regret[name]) and a.t_init[name] == b.t_init[name]
    assert np.array_equal(a.regret_by_step["f=2"], b.regret_by_step["f=2"])
    assert a.kind == b.kind == {"beta=2": "one_step", "p=4": "one_step", "f=2": "multi_step"}
    assert a.settings["p=4"]["method"] == "square_root" and a.settings["f=2"]["horizon"] == 2
    spec = specs["f=2"]
    assert (spec.kind, spec.horizon, spec.t_init, spec.past_horizon, spec.method) == (
        onlinekf.PredictorKind.multi_step, 2, 20, None, "auto")
    assert "kind='multi_step'" in repr(spec) and "horizon=2" in repr(spec)


def test_the_core_runner_returns_one_series_per_spec():
    from onlinekf import _core

    options = onlinekf.MonteCarloOptions(n_steps=60, runs=4, seed=9, threads=2)
    assert (options.n_steps, options.runs, options.seed, options.first_run, options.threads) == (60, 4, 9, 0, 2)
    assert options.inputs.mode == onlinekf.InputMode.none and onlinekf.MonteCarloOptions().threads == 0
    series = _core.monte_carlo(onlinekf.paper_system(), [onlinekf.PredictorSpec(t_init=20)], options)
    ref = onlinekf.monte_carlo(onlinekf.paper_system(), 60, 4, {"a": {"t_init": 20}}, seed=9)
    assert len(series) == 1 and series[0].t_init == 20 and series[0].regret_by_step == []
    assert np.array_equal(series[0].regret, ref.regret["a"])
    assert np.array_equal(series[0].square_loss, ref.square_loss["a"])


@pytest.mark.parametrize(
    ("make", "pattern"),
    [
        (lambda: onlinekf.PredictorSpec(kind="two_step"), r"^kind must be 'one_step', 'multi_step', 'input' or 'aggregated'"),
        (lambda: onlinekf.PredictorSpec(method="qr"), r"^method must be"),
        (lambda: onlinekf.PredictorSpec(beta="two"), r"^beta must be a real number"),
        (lambda: onlinekf.PredictorSpec(t_init=-1), r"^t_init must be a non-negative integer"),
        (lambda: onlinekf.PredictorSpec(horizon=1.5), r"^horizon\b"),
        (lambda: onlinekf.PredictorSpec(betas=[1.0]), r"^betas is a setting of aggregated predictors only"),
        (lambda: onlinekf.PredictorSpec(kind="aggregated", betas="12"), r"^betas must be a real numeric array"),
        (lambda: onlinekf.PredictorSpec(kind="aggregated", betas=[1.0, "a"]), r"^betas must be a real numeric array"),
        (lambda: onlinekf.PredictorSpec(kind="aggregated", betas=[[1.0]]), r"^betas must be 1-D"),
        (lambda: onlinekf.MonteCarloOptions(runs=True), r"^runs\b"),
        (lambda: onlinekf.MonteCarloOptions(threads=0), r"^threads must be >= 1"),
        (lambda: onlinekf.MonteCarloOptions(seed=2**64), r"^seed must be at most"),
        (lambda: onlinekf.MonteCarloInputs(mode="sideways"), r"^inputs must be"),
        (lambda: onlinekf.MonteCarloInputs(excitation="a"), r"^excitation\b"),
        (lambda: onlinekf.MonteCarloInputs(feedback=[[np.nan, 0.0, 0.0]]), r"^feedback\b"),
    ],
)
def test_the_typed_specification_refuses_bad_values_naming_them(make, pattern):
    with pytest.raises(ValueError, match=pattern):
        make()


def test_monte_carlo_names_a_system_of_the_wrong_type():
    with pytest.raises(ValueError, match="^system must be an onlinekf.LinearSystem"):
        onlinekf.monte_carlo(np.eye(3), 30, 2, {"a": {"t_init": 20}})


# ---------------------------------------------------------------------------
# Fig. 1 of the paper: polylogarithmic vs t^0.25 vs linear regret
#
# Statistic (as in tests/cpp/test_paper_results.cpp): for each run the regret
# increments d_first = R_320 - R_160 and d_last = R_5120 - R_2560, four
# doublings later (R_t = regret after t observations, i.e. column t - 1 -
# T_init).  The growth laws predict E d_last / E d_first (support.py):
#   R_t = a + b (ln t)^2:  1.511     R_t = a + c t^0.25:  2     R_t = a + c t:  16
# With c the geometric mean of two of them, x_r = d_last - c d_first has a
# negative mean under the slower law and a positive one under the faster, so
# the sign of mean(x), with a margin of k standard errors, tells the laws
# apart: c = 1.738 separates polylog from t^0.25, c = 4.92 linear from
# polylog.  The runs are independent, se = sd(x) / sqrt(runs) is estimated
# from them, and k = support.t_margin(runs) is the upper 1e-6 quantile of
# Student's t with runs - 1 degrees of freedom (4.85 for 300 runs): the
# false-failure rate is 1e-6 per check.
#
# Measured when the test was written (paper_system, T_init = 20, lambda = 1,
# seed 1, 300 runs, n_steps 5120; mean(x) + 4.85 se for the polylog checks,
# mean(x) - 4.85 se for the linear one):
#   beta = 1:  d_first =  91.0, d_last =   90.4 (ratio 0.99), c = 1.738: x  -67.9, se  6.6 -> -35.7
#   beta = 2:  d_first = 128.2, d_last =  150.4 (ratio 1.17), c = 1.738: x  -72.5, se  8.2 -> -32.9
#   p = 4:     d_first = 345.8, d_last = 4639.4 (ratio 13.4), c = 4.92:  x 2939.1, se 54.4 -> 2675.4
# and the check refuses a too-slow horizon: beta = 0.5 (p = 4 by T = 2560)
# has ratio 7.2 and mean(x) - 4.85 se = 3324.8 > 0 against c = 1.738.

FIG1_STEPS = 5120
FIG1_RUNS = 300
FIG1_T_INIT = 20
FIG1_SEED = 1
FIG1_FIRST = (160, 320)
FIG1_LAST = (2560, 5120)


@pytest.fixture(scope="module")
def fig1_result():
    predictors = {
        "beta=1": {"beta": 1.0, "lam": 1.0, "t_init": FIG1_T_INIT},
        "beta=2": {"beta": 2.0, "lam": 1.0, "t_init": FIG1_T_INIT},
        "p=4": {"past_horizon": 4, "lam": 1.0, "t_init": FIG1_T_INIT},
    }
    return onlinekf.monte_carlo(onlinekf.paper_system(), FIG1_STEPS, FIG1_RUNS, predictors, seed=FIG1_SEED)


def _fig1_statistic(result, name, c):
    return support.increment_ratio_statistic(result.regret[name], FIG1_T_INIT, FIG1_FIRST, FIG1_LAST, c)


@pytest.mark.parametrize("name", ["beta=1", "beta=2"])
def test_fig1_log_horizon_regret_is_polylogarithmic_not_a_power(fig1_result, name):
    assert fig1_result.t_init[name] == FIG1_T_INIT
    rho_log = support.polylog_increment_ratio(FIG1_FIRST, FIG1_LAST)
    rho_pow = support.power_increment_ratio(FIG1_FIRST, FIG1_LAST, 0.25)
    assert (round(rho_log, 3), rho_pow) == (1.511, 2.0)
    mean, se, d_first, d_last = _fig1_statistic(fig1_result, name, math.sqrt(rho_log * rho_pow))
    assert d_first > 0  # the learner does pay regret over [160, 320]
    assert mean + support.t_margin(FIG1_RUNS) * se < 0, (name, mean, se, d_first, d_last)


def test_fig1_constant_horizon_regret_is_linear_not_polylogarithmic(fig1_result):
    rho_log = support.polylog_increment_ratio(FIG1_FIRST, FIG1_LAST)
    rho_lin = support.power_increment_ratio(FIG1_FIRST, FIG1_LAST, 1.0)
    assert rho_lin == 16.0
    mean, se, d_first, d_last = _fig1_statistic(fig1_result, "p=4", math.sqrt(rho_log * rho_lin))
    assert mean - support.t_margin(FIG1_RUNS) * se > 0, (mean, se, d_first, d_last)


# ---------------------------------------------------------------------------
# kind="aggregated": one AggregatedPredictor per run

AGGREGATED = {"kind": "aggregated", "betas": [0.5, 1.0, 2.0, 4.0], "t_init": 20}


def test_the_aggregated_kind_equals_a_python_loop_over_aggregated_predictor():
    system = onlinekf.paper_system()
    res = onlinekf.monte_carlo(system, 300, REPRO_RUNS, {"agg": AGGREGATED, "beta=2": PREDICTORS["beta=2"]},
                               seed=REPRO_SEED, threads=2)
    assert res.kind == {"agg": "aggregated", "beta=2": "one_step"} and res.regret_by_step == {}
    assert res.settings["agg"] == AGGREGATED
    for r in range(REPRO_RUNS):
        Y = system.simulate(300, seed=derive_seed(REPRO_SEED, r)).reshape(300, 1)
        Yk = onlinekf.SteadyStateKalmanFilter(system).predict_sequence(Y)
        agg = onlinekf.AggregatedPredictor(1, betas=AGGREGATED["betas"], t_init=20)
        Yo = np.full_like(Y, np.nan)
        for k in range(300):
            prediction = agg.predict()
            if prediction is not None:
                Yo[k] = prediction
            agg.update(Y[k])
        t0 = agg.t_init
        assert res.t_init["agg"] == t0 and np.isnan(Yo[:t0]).all() and not np.isnan(Yo[t0:]).any()
        regret = _regret_reference(Y, Yo, Yk, t0)  # eq. (4)
        loss = np.cumsum(np.sum((Yk - Yo)[t0:] ** 2, axis=1))  # eq. (16)
        np.testing.assert_allclose(res.regret["agg"][r], regret, rtol=1e-12, atol=1e-12 * np.abs(regret).max())
        np.testing.assert_allclose(res.square_loss["agg"][r], loss, rtol=1e-12)
    # The aggregate is not one of its members: the beta = 2 member alone scores differently.
    assert not np.array_equal(res.regret["agg"][:, -1], res.regret["beta=2"][:, -1])


def test_the_aggregated_kind_is_independent_of_threads_chunks_and_the_spec_form():
    system = onlinekf.paper_system()
    typed = onlinekf.PredictorSpec(kind="aggregated", betas=(1.0, 3.0), t_init=20, lam=0.5)
    dicts = {"agg": {"kind": "aggregated", "betas": [1.0, 3.0], "t_init": 20, "lam": 0.5}}
    kwargs = dict(n_steps=250, runs=9, seed=8)
    one = onlinekf.monte_carlo(system, predictors=dicts, threads=1, **kwargs)
    two = onlinekf.monte_carlo(system, predictors={"agg": typed}, threads=2, **kwargs)
    with concurrent.futures.ThreadPoolExecutor(max_workers=2) as pool:  # through _run_chunk's plain settings
        pooled = onlinekf.monte_carlo(system, predictors={"agg": typed}, threads=1, executor=pool, chunk_runs=4,
                                      **kwargs)
    assert len({float(v) for v in one.regret["agg"][:, -1]}) == 9
    for other in (two, pooled):
        assert other.t_init == one.t_init and other.kind == one.kind == {"agg": "aggregated"}
        assert np.array_equal(other.regret["agg"], one.regret["agg"])
        assert np.array_equal(other.square_loss["agg"], one.square_loss["agg"])
    assert two.settings["agg"]["betas"] == [1.0, 3.0] and two.settings["agg"]["kind"] == "aggregated"
    assert typed.betas == [1.0, 3.0] and typed.kind == onlinekf.PredictorKind.aggregated
    assert onlinekf.PredictorSpec(kind="aggregated").betas == [0.5, 1.0, 2.0, 4.0]
    assert onlinekf.PredictorSpec().betas is None and "betas=[1.0, 3.0]" in repr(typed)


@pytest.mark.parametrize(
    ("settings", "pattern"),
    [
        ({"kind": "aggregated", "betas": []}, r"predictors\[0\].*betas must not be empty"),
        ({"kind": "aggregated", "betas": [1.0, -1.0]}, r"predictors\[0\].*betas\[1\] must be positive and finite"),
        ({"kind": "aggregated", "betas": [math.inf]}, r"betas\[0\] must be positive and finite"),
        ({"kind": "aggregated", "past_horizon": 4}, r"predictors\[0\].*past_horizon must be unset"),
        ({"betas": [1.0, 2.0]}, r"^predictors\['a'\]: betas is a setting of aggregated predictors only"),
    ],
)
def test_the_aggregated_kind_refuses_bad_betas_naming_them(settings, pattern):
    with pytest.raises(ValueError, match=pattern):
        onlinekf.monte_carlo(onlinekf.paper_system(), 50, 2, {"a": settings})
