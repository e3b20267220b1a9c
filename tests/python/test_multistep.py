"""MultiStepPredictor (Section VI, f-steps ahead) and the f-step Kalman oracle.

Expected values: a batch ridge regression of the future outputs
Y_t = [y_t; ...; y_{t+f}] on Z_t = [y_{t-p}; ...; y_{t-1}] over the samples
t = p ... k - 1 - f written with numpy in this file (Section VI), the epoch
schedule of Section III with the f-step condition p_i + f < T_i (support.py),
the one-step OnlinePredictor (f = 0, bitwise), C A^j x^_k from a numpy filter
recursion with scipy's DARE, the eq. (4) regret summed in numpy, and the
growth laws of polylog vs linear regret with a variance-derived margin.
"""

from __future__ import annotations

import numpy as np
import pytest
import support
from support import SLOPE_THRESHOLD, derive_seed, epoch_horizon, loglog_slope

import onlinekf

METHODS = ["auto", "square_root", "sherman_morrison"]

# ---------------------------------------------------------------------------
# independent reference: the Section VI regression in numpy


def ridge_multi_step(Y: np.ndarray, p: int, f: int, k: int, lam: float) -> np.ndarray:
    """G~ = (sum Y_t Z_t^T)(lam I + sum Z_t Z_t^T)^{-1}, t = p ... k - 1 - f.

    Y_t = [y_t; ...; y_{t+f}] (m (f + 1) entries), Z_t = [y_{t-p}; ...; y_{t-1}].
    """
    m = Y.shape[1]
    ts = range(p, k - f)
    Z = np.array([Y[t - p : t].reshape(-1) for t in ts]).reshape(-1, m * p)
    T = np.array([Y[t : t + f + 1].reshape(-1) for t in ts]).reshape(-1, m * (f + 1))
    V = lam * np.eye(m * p) + Z.T @ Z
    return np.linalg.solve(V, (T.T @ Z).T).T


def multi_step_reference(Y, f, t_init, beta, lam, past_horizon=None):
    """(N, f + 1, m): [k, j] = prediction of y_{k+j} from y_0 ... y_{k-1}."""
    N, m = Y.shape
    out = np.full((N, f + 1, m), np.nan)
    for k in range(t_init, N):
        p = epoch_horizon(k, t_init, beta, past_horizon)
        out[k] = (ridge_multi_step(Y, p, f, k, lam) @ Y[k - p : k].reshape(-1)).reshape(f + 1, m)
    return out


def kalman_ahead_reference(system_matrices, Y, f):
    """C A^j x^_k with x^_{k+1} = A x^_k + K (y_k - C x^_k), x^_0 = 0, K from scipy."""
    A, C, Q, R = system_matrices
    K = support.kalman_gain(A, C, Q, R)
    N, m = Y.shape
    out = np.zeros((N, f + 1, m))
    x = np.zeros(A.shape[0])
    for k in range(N):
        z = x.copy()
        for j in range(f + 1):
            out[k, j] = C @ z
            z = A @ z
        x = A @ x + K @ (Y[k] - C @ x)
    return out


def stream(p, Y):
    rows = []
    for y in Y:
        pred = p.predict()
        rows.append(np.full((p.horizon + 1, Y.shape[1]), np.nan) if pred is None else pred)
        p.update(y)
    return np.array(rows)


# ---------------------------------------------------------------------------
# f = 0 is the one-step predictor, bit for bit


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(
    ("system", "n", "kwargs"),
    [
        ("paper", 3000, {"beta": 2.0, "t_init": 20}),
        ("paper", 500, {"past_horizon": 4, "t_init": 20}),
        ("stable", 700, {"beta": 1.0, "lam": 0.5}),
    ],
)
def test_horizon_zero_equals_the_one_step_predictor_bitwise(method, system, n, kwargs):
    s = onlinekf.paper_system() if system == "paper" else support.stable_two_output()
    Y = s.simulate(n, seed=21)
    one = onlinekf.OnlinePredictor(s.m, method=method, **kwargs)
    multi = onlinekf.MultiStepPredictor(s.m, horizon=0, method=method, **kwargs)
    assert multi.t_init == one.t_init
    ref = one.predict_sequence(Y)
    got = multi.predict_sequence(Y)
    assert got.shape == (n, 1, s.m)
    assert np.array_equal(got[:, 0, :], ref, equal_nan=True)
    assert np.array_equal(multi.G, one.G)
    assert (multi.epoch, multi.past_horizon, multi.active_method, multi.recoveries) == (
        one.epoch,
        one.past_horizon,
        one.active_method,
        one.recoveries,
    )
    assert np.array_equal(multi.predict()[0], one.predict())


def test_horizon_zero_monte_carlo_equals_the_one_step_regret_bitwise():
    predictors = {
        "one": {"beta": 2.0, "t_init": 20},
        "f=0": {"horizon": 0, "beta": 2.0, "t_init": 20},
    }
    res = onlinekf.monte_carlo(onlinekf.paper_system(), 400, 6, predictors, seed=5, threads=2)
    assert res.kind == {"one": "one_step", "f=0": "multi_step"}
    assert np.array_equal(res.regret["f=0"], res.regret["one"])
    assert np.array_equal(res.square_loss["f=0"], res.square_loss["one"])
    assert np.array_equal(res.regret_by_step["f=0"][0], res.regret["one"])


# ---------------------------------------------------------------------------
# schedule and predictions against the numpy regression


@pytest.mark.parametrize(("beta", "past_horizon", "f"), [(2.0, None, 1), (2.0, None, 5), (1.0, None, 3), (3.0, None, 2), (2.0, 4, 3)])
def test_default_t_init_leaves_room_for_the_horizon(beta, past_horizon, f):
    # beta = 2, f = 5: ceil(4 ln 4) = 6, p(6) = ceil(2 ln 6) = 4 and 4 + 5 >= 6;
    # T = 10: ceil(2 ln 10) = 5, 5 + 5 = 10 >= 10; T = 11: ceil(2 ln 11) = 5 < 11 - 5.
    p = onlinekf.MultiStepPredictor(1, horizon=f, beta=beta, past_horizon=past_horizon)
    assert p.t_init == support.default_t_init(beta, past_horizon, f)
    if (beta, f) == (2.0, 5):
        assert p.t_init == 11
    assert support.horizon_of(p.t_init, beta, past_horizon) + f < p.t_init


RIDGE_CASES = [
    # (f, beta, t_init, past_horizon, lam)
    (1, 2.0, None, None, 1.0),
    (3, 1.0, 20, None, 1.0),
    (2, 2.0, 20, None, 0.7),
    (4, 2.0, 16, 3, 2.0),
]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(("f", "beta", "t_init", "past_horizon", "lam"), RIDGE_CASES)
def test_predictions_equal_the_batch_ridge_regression_of_future_outputs(method, f, beta, t_init, past_horizon, lam):
    # Stable two-output system, 400 steps (4-6 epochs).  The bound 1e-8
    # relative leaves room for the conditioning of V_bar (the one-step test in
    # test_predictor.py measured < 3e-15 on the same data).
    Y = support.stable_two_output().simulate(400, seed=11)
    p = onlinekf.MultiStepPredictor(2, f, beta=beta, lam=lam, t_init=t_init, past_horizon=past_horizon, method=method)
    out = p.predict_sequence(Y)
    assert out.shape == (400, f + 1, 2) and out.dtype == np.float64
    ref = multi_step_reference(Y, f, p.t_init, beta, lam, past_horizon)
    assert np.array_equal(np.isnan(out), np.isnan(ref))
    assert np.isnan(out[: p.t_init]).all() and np.isfinite(out[p.t_init :]).all()
    scale = np.abs(ref[p.t_init :]).max()
    np.testing.assert_allclose(out[p.t_init :], ref[p.t_init :], rtol=1e-8, atol=1e-8 * scale)
    # G~ after all 400 rows: block row j predicts y_{k+j}, columns oldest lag first.
    G_ref = ridge_multi_step(Y, p.past_horizon, f, 400, lam)
    assert p.G.shape == (2 * (f + 1), 2 * p.past_horizon)
    np.testing.assert_allclose(p.G, G_ref, rtol=1e-8, atol=1e-8 * np.abs(G_ref).max())
    if method != "auto":
        assert p.active_method == method


def test_first_prediction_by_hand():
    # m = 1, f = 1, p = 1, T_init = 4, lam = 1, y = 1, 2, 3, 4.  At k = 4 the
    # complete samples are t = 1, 2 (t + f <= 3): Z_t = y_{t-1}, Y_t = (y_t, y_{t+1}):
    # V = 1 + 1 + 4 = 6, S = [2*1 + 3*2, 3*1 + 4*2] = [8, 11]: G = [8/6; 11/6],
    # predictions of y_4, y_5 from Z_4 = y_3 = 4: [32/6, 44/6].
    p = onlinekf.MultiStepPredictor(1, horizon=1, past_horizon=1, t_init=4, lam=1.0)
    for y in (1.0, 2.0, 3.0, 4.0):
        assert p.predict() is None
        p.update(y)
    np.testing.assert_allclose(p.predict(), [[32 / 6], [44 / 6]], rtol=1e-14)
    np.testing.assert_allclose(p.G, [[8 / 6], [11 / 6]], rtol=1e-14)
    # One update inside the epoch: y_4 = 5 completes sample t = 3 (Z = 3, Y = (4, 5)):
    # V = 15, S = [8 + 12, 11 + 15] = [20, 26]; prediction from Z_5 = y_4 = 5.
    p.update(5.0)
    np.testing.assert_allclose(p.G, [[20 / 15], [26 / 15]], rtol=1e-14)
    np.testing.assert_allclose(p.predict(), [[100 / 15], [130 / 15]], rtol=1e-14)


# ---------------------------------------------------------------------------
# binding == C++: whole sequence vs streaming, input forms


@pytest.mark.parametrize("method", METHODS)
def test_predict_sequence_equals_streaming_and_chunks_bitwise(method):
    Y = support.stable_two_output().simulate(600, seed=4)
    batch = onlinekf.MultiStepPredictor(2, 3, beta=1.0, t_init=20, method=method).predict_sequence(Y)
    streamed = stream(onlinekf.MultiStepPredictor(2, 3, beta=1.0, t_init=20, method=method), Y)
    assert np.array_equal(batch, streamed, equal_nan=True)
    p = onlinekf.MultiStepPredictor(2, 3, beta=1.0, t_init=20, method=method)
    parts = [p.predict_sequence(Y[a:b]) for a, b in ((0, 7), (7, 40), (40, 41), (41, 600))]
    assert np.array_equal(np.concatenate(parts), batch, equal_nan=True)
    assert p.n_observed == 600 and p.horizon == 3


def test_input_forms_give_identical_results():
    Y = np.round(4 * support.stable_two_output().simulate(200, seed=5))
    ref = onlinekf.MultiStepPredictor(2, 2, beta=1.0, t_init=20).predict_sequence(Y)
    for variant in (np.asfortranarray(Y), Y.tolist(), Y.astype(np.int32), Y.astype(np.float32), np.repeat(Y, 2, axis=0)[::2]):
        got = onlinekf.MultiStepPredictor(2, 2, beta=1.0, t_init=20).predict_sequence(variant)
        assert np.array_equal(got, ref, equal_nan=True)
    y1 = onlinekf.paper_system().simulate(100, seed=2)
    a = onlinekf.MultiStepPredictor(1, 1, t_init=20).predict_sequence(y1[:, 0])
    b = onlinekf.MultiStepPredictor(1, 1, t_init=20).predict_sequence(np.asfortranarray(y1))
    assert a.shape == (100, 2, 1) and np.array_equal(a, b, equal_nan=True)


# ---------------------------------------------------------------------------
# the f-step Kalman oracle C A^j x^_k


@pytest.mark.parametrize(("system", "f"), [("paper", 4), ("stable", 2), ("stable", 0)])
def test_kalman_horizon_oracle_matches_numpy(paper, system, f):
    if system == "paper":
        s, mats = onlinekf.paper_system(), paper
    else:
        s, mats = support.stable_two_output(), (support.STABLE_A, support.STABLE_C, support.STABLE_Q, support.STABLE_R)
    Y = s.simulate(300, seed=3)
    got = onlinekf.SteadyStateKalmanFilter(s).predict_sequence(Y, horizon=f)
    assert got.shape == (300, f + 1, s.m)
    ref = kalman_ahead_reference(mats, Y, f)
    # rho(A - K C) < 1 keeps the 1e-15 gain difference at rounding level; the
    # paper's A^4 multiplies |x^| by at most ~10.
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10 * np.abs(ref).max())
    one = onlinekf.SteadyStateKalmanFilter(s).predict_sequence(Y)
    np.testing.assert_allclose(got[:, 0, :], one, rtol=1e-15, atol=0)


def test_kalman_horizon_rejects_bad_arguments():
    s = support.stable_two_output(with_input=True)
    kf = onlinekf.SteadyStateKalmanFilter(s)
    Y = s.simulate(10, seed=1)
    with pytest.raises(ValueError, match="horizon"):
        kf.predict_sequence(Y, horizon=-1)
    with pytest.raises(ValueError, match="horizon and u"):
        kf.predict_sequence(Y, u=np.zeros((10, 1)), horizon=2)
    assert kf.n_observed == 0


# ---------------------------------------------------------------------------
# Monte Carlo: the per-step regret of eq. (4) with Y in place of y


def step_regret_reference(Y, Yo, Yk, t0):
    """(f + 1, N - t0) cumulative regret of step j by target time k.

    The prediction of y_k for step j was made at k - j; it is scored when
    k - j >= t0: ||y_k - Yo[k-j, j]||^2 - ||y_k - Yk[k-j, j]||^2 (eq. 4).
    Also returns the summed square loss ||Yk - Yo||^2 (eq. 16) by target time.
    """
    N, f1, _ = Yo.shape
    inc = np.zeros((f1, N))
    loss = np.zeros(N)
    for j in range(f1):
        for k in range(t0 + j, N):
            made = k - j
            inc[j, k] = np.sum((Y[k] - Yo[made, j]) ** 2) - np.sum((Y[k] - Yk[made, j]) ** 2)
            loss[k] += np.sum((Yk[made, j] - Yo[made, j]) ** 2)
    return np.cumsum(inc[:, t0:], axis=1), np.cumsum(loss[t0:])


@pytest.mark.parametrize("system", ["paper", "stable"])
def test_monte_carlo_multi_step_runs_are_reproducible_from_python(system):
    s = onlinekf.paper_system() if system == "paper" else support.stable_two_output()
    seed, runs, n = 47, 4, 300
    predictors = {
        "f=3": {"horizon": 3, "beta": 2.0, "t_init": 20},
        "f=1 p=2": {"kind": "multi_step", "horizon": 1, "past_horizon": 2, "t_init": 12, "method": "square_root"},
        "one": {"t_init": 20},
    }
    res = onlinekf.monte_carlo(s, n, runs, predictors, seed=seed, threads=2)
    assert res.horizon == {"f=3": 3, "f=1 p=2": 1, "one": 0}
    assert set(res.regret_by_step) == {"f=3", "f=1 p=2"}
    assert res.settings["f=3"] == predictors["f=3"]  # as given, without the resolved kind
    for name in ("f=3", "f=1 p=2"):
        settings = {k: v for k, v in predictors[name].items() if k != "kind"}
        f = settings.pop("horizon")
        t0 = res.t_init[name]
        steps = res.regret_by_step[name]
        assert steps.shape == (f + 1, runs, n - t0)
        for r in range(runs):
            assert derive_seed(seed, r) < 2**64
            Y = s.simulate(n, seed=derive_seed(seed, r))
            Yo = onlinekf.MultiStepPredictor(s.m, f, **settings).predict_sequence(Y)
            Yk = onlinekf.SteadyStateKalmanFilter(s).predict_sequence(Y, horizon=f)
            ref, loss = step_regret_reference(Y, Yo, Yk, t0)
            scale = np.abs(ref).max()
            np.testing.assert_allclose(steps[:, r, :], ref, rtol=1e-12, atol=1e-12 * scale)
            np.testing.assert_allclose(res.regret[name][r], ref.sum(axis=0), rtol=1e-12, atol=1e-12 * scale)
            np.testing.assert_allclose(res.square_loss[name][r], loss, rtol=1e-12, atol=1e-12 * loss.max())
            # Step j is first scored at target k = t0 + j.
            for j in range(1, f + 1):
                assert np.all(steps[j, r, :j] == 0.0)
        # Summaries per step.
        np.testing.assert_allclose(res.mean(name, step=f), steps[f].mean(axis=0), rtol=1e-14, atol=1e-12)
        np.testing.assert_allclose(res.std(name, step=0), steps[0].std(axis=0, ddof=1), rtol=1e-12, atol=1e-12)
    # table(step=j) leaves out the predictors without that step.
    rows = res.table([100, 300], step=2)
    assert [sorted(cells) for _, cells in rows] == [["f=3"], ["f=3"]]
    column = res.regret_by_step["f=3"][2][:, 300 - 1 - res.t_init["f=3"]]
    assert rows[1][1]["f=3"][0] == pytest.approx(column.mean(), rel=1e-12)
    # step 0 of a one-step predictor is its regret.
    assert np.array_equal(res.mean("one", step=0), res.mean("one"))
    with pytest.raises(ValueError, match="step"):
        res.mean("one", step=1)
    with pytest.raises(ValueError, match="step"):
        res.mean("f=3", step=4)
    with pytest.raises(ValueError, match="quantity"):
        res.mean("f=3", quantity="square_loss", step=0)


def test_monte_carlo_multi_step_is_bit_identical_across_threads_and_chunks():
    # Chunks (progress) concatenate the per-step arrays along the run axis.
    predictors = {"f=2": {"horizon": 2, "t_init": 20}, "one": {"t_init": 20}}
    kwargs = dict(n_steps=150, runs=9, predictors=predictors, seed=3)
    one = onlinekf.monte_carlo(onlinekf.paper_system(), threads=1, **kwargs)
    calls = []
    chunked = onlinekf.monte_carlo(onlinekf.paper_system(), threads=2, progress=lambda d, n: calls.append(d), **kwargs)
    assert len(calls) > 2  # really chunked
    assert np.array_equal(chunked.regret_by_step["f=2"], one.regret_by_step["f=2"])
    for name in predictors:
        assert np.array_equal(chunked.regret[name], one.regret[name])
        assert np.array_equal(chunked.square_loss[name], one.square_loss[name])


@pytest.mark.parametrize(
    ("predictors", "kwargs", "pattern"),
    [
        ({"a": {"kind": "multi_step"}}, {}, "horizon"),
        ({"a": {"horizon": -1}}, {}, "horizon"),
        ({"a": {"horizon": 1.5}}, {}, "horizon"),
        ({"a": {"kind": "one_step", "horizon": 2}}, {}, "horizon"),
        ({"a": {"kind": "two_step"}}, {}, "kind"),
        ({"a": {"horizon": 5, "past_horizon": 4, "t_init": 9}}, {}, "past_horizon|t_init"),
        ({"a": {"horizon": 2, "gamma": 1}}, {}, "gamma"),
    ],
)
def test_monte_carlo_rejects_bad_multi_step_settings(predictors, kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        onlinekf.monte_carlo(onlinekf.paper_system(), 50, 2, predictors, **kwargs)


def test_monte_carlo_multi_step_is_not_run_with_inputs():
    s = support.paper_with_input()
    with pytest.raises(ValueError, match="multi_step"):
        onlinekf.monte_carlo(s, 50, 2, {"a": {"horizon": 1}}, inputs="open_loop")


# ---------------------------------------------------------------------------
# rejected input


def test_constructor_validation():
    with pytest.raises(ValueError, match=r"\bm\b"):
        onlinekf.MultiStepPredictor(0, 1)
    with pytest.raises(ValueError, match="horizon"):
        onlinekf.MultiStepPredictor(1, -1)
    # p + f must be < T_init: past_horizon 4 + f 5 = 9 >= t_init 9.
    with pytest.raises(ValueError, match="past_horizon"):
        onlinekf.MultiStepPredictor(1, 5, past_horizon=4, t_init=9)
    assert onlinekf.MultiStepPredictor(1, 5, past_horizon=4, t_init=10).t_init == 10
    # beta = 2, T_init = 6: p_1 = 4, and 4 + f = 6 >= 6 for f = 2.
    with pytest.raises(ValueError, match="t_init"):
        onlinekf.MultiStepPredictor(1, 2, beta=2.0, t_init=6)
    with pytest.raises(ValueError, match="beta"):
        onlinekf.MultiStepPredictor(1, 1, beta=0.0)
    with pytest.raises(ValueError, match="method"):
        onlinekf.MultiStepPredictor(1, 1, method="qr")
    p = onlinekf.MultiStepPredictor(3, horizon=2, beta=1.5, lam=0.25, t_init=30, method="square_root")
    assert (p.m, p.horizon, p.beta, p.lam, p.t_init, p.method) == (3, 2, 1.5, 0.25, 30, "square_root")
    assert p.n_observed == 0 and p.epoch == 0 and p.past_horizon == 0 and p.predict() is None
    assert p.G.shape == (9, 0)
    assert "horizon=2" in repr(p)


@pytest.mark.parametrize("bad", [[1.0, 2.0, 3.0], [np.nan, 0.0], [np.inf, 0.0], None, ["a", "b"]])
def test_rejected_update_changes_nothing(bad):
    Y = support.stable_two_output().simulate(60, seed=9)
    p = onlinekf.MultiStepPredictor(2, 2, beta=1.0, t_init=20)
    p.predict_sequence(Y[:30])
    before, G = p.predict(), p.G
    with pytest.raises(ValueError, match=r"^y\b"):
        p.update(bad)
    assert p.n_observed == 30
    assert np.array_equal(p.predict(), before) and np.array_equal(p.G, G)
    rest = p.predict_sequence(Y[30:])
    clean = onlinekf.MultiStepPredictor(2, 2, beta=1.0, t_init=20).predict_sequence(Y)[30:]
    assert np.array_equal(rest, clean, equal_nan=True)


@pytest.mark.parametrize("bad", [np.zeros((5, 3)), np.zeros(5), np.zeros((5, 2, 1)), np.zeros((3, 2)) + 1j])
def test_predict_sequence_rejects_bad_shapes(bad):
    p = onlinekf.MultiStepPredictor(2, 1, t_init=20)
    with pytest.raises(ValueError, match=r"^Y\b"):
        p.predict_sequence(bad)
    assert p.n_observed == 0


# ---------------------------------------------------------------------------
# regret growth: polylog with beta ln T horizons, linear with a short constant one
#
# Statistic: the log-log slope of the mean regret between N = 1e3 and 1e5
# with a delta-method standard error over the runs (support.loglog_slope;
# the threshold 0.6 is justified in support.py).  The margin is k =
# t_margin(GROWTH_RUNS) standard errors, the upper 1e-6 quantile of Student's
# t with runs - 1 degrees of freedom (7.46 for 16 runs; with 8 runs it would
# be 14.2, which the stable p = 1 baseline, 0.843 - 14.2 * 0.018 = 0.59, does
# not pass): false-failure rate 1e-6 per check.  The threshold separates
# log^2 growth (slope 0.22 from 1e3 to 1e5) from the linear growth (slope
# ~1) of the nearest wrong predictor a slope can see, a past horizon that
# does not grow with T ("constant"); each step j is checked on its own, so
# one step with a linear regret fails even if the others hide it in the sum.
# Measured when the test was written (seed 1, 16 runs, f = 2, T_init = 20;
# slope (se), then slope + k se or slope - k se):
#   paper system:  beta = 2: R_1e3 = 30333, R_1e5 = 56891, slope 0.137 (0.0085) -> 0.200;
#                            per step j = 0, 1, 2: 0.144, 0.138, 0.136 (upper 0.216, 0.204, 0.200)
#                  p = 4:    R_1e3 = 56826, R_1e5 = 4.10e6, slope 0.929 (0.0103) -> 0.852
#   stable system: beta = 2: R_1e3 = 1015,  R_1e5 = 2677,  slope 0.211 (0.0047) -> 0.246;
#                            per step: 0.211, 0.209, 0.211 (upper 0.242, 0.243, 0.256)
#                  p = 1:    R_1e3 = 217,   R_1e5 = 10432, slope 0.841 (0.0102) -> 0.765
# The p = 1 baseline on the stable system: its bias C (A - K C) x^_{k-1} is
# stationary and not small (rho(A - K C) = 0.41), so the regret is linear.

GROWTH_STEPS = 100_000
GROWTH_RUNS = 16


@pytest.fixture(scope="module", params=["paper", "stable"])
def growth(request):
    if request.param == "paper":
        s, constant = onlinekf.paper_system(), 4
    else:
        s, constant = support.stable_two_output(), 1
    predictors = {
        "beta=2": {"horizon": 2, "beta": 2.0, "t_init": 20},
        "constant": {"horizon": 2, "past_horizon": constant, "t_init": 20},
    }
    return onlinekf.monte_carlo(s, GROWTH_STEPS, GROWTH_RUNS, predictors, seed=1, threads=2)


def test_multi_step_regret_grows_polylogarithmically(growth):
    slope, se, r_small, r_large = loglog_slope(growth.regret["beta=2"], 20, 1000, GROWTH_STEPS)
    assert r_small > 0
    k = support.t_margin(GROWTH_RUNS)
    assert slope + k * se < SLOPE_THRESHOLD, (slope, se, r_small, r_large)
    # Every step j on its own grows slower than N too.
    for j in range(3):
        s_j, se_j, _, _ = loglog_slope(growth.regret_by_step["beta=2"][j], 20, 1000, GROWTH_STEPS)
        assert s_j + k * se_j < SLOPE_THRESHOLD, (j, s_j, se_j)


def test_multi_step_regret_with_a_short_constant_horizon_grows_linearly(growth):
    slope, se, r_small, r_large = loglog_slope(growth.regret["constant"], 20, 1000, GROWTH_STEPS)
    assert slope - support.t_margin(GROWTH_RUNS) * se > SLOPE_THRESHOLD, (slope, se, r_small, r_large)
