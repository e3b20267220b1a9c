"""InputPredictor (Section VI, prediction with inputs), the input-driven oracle,
closed-loop simulation and input_markov_parameters.

Expected values: a batch ridge regression of y_t on
Z^c_t = [y_{t-p}; ...; y_{t-1}; u_{t-p}; ...; u_{t-1}] in numpy (Section VI),
G_p^in = [C (A-KC)^{p-1} B, ..., C B] and the filter recursion
x^_{k+1} = A x^_k + B u_k + K e_k with K from scipy's solve_discrete_are,
the LQR gain from scipy's control DARE, the stationary closed-loop output
variance from scipy's solve_discrete_lyapunov, the open-loop simulation with
the same seed (same plant noise), and growth laws of the regret with
variance-derived margins (support.py).
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
import scipy.linalg as sla
import support
from support import SLOPE_THRESHOLD, derive_seed, epoch_horizon, loglog_slope, t_margin

import onlinekf

METHODS = ["auto", "square_root", "sherman_morrison"]

# ---------------------------------------------------------------------------
# independent references


def ridge_with_inputs(Y, U, p, k, lam):
    """[G_p G_p^in] = (sum y_t Z^c_t^T)(lam I + sum Z^c_t Z^c_t^T)^{-1}, t = p ... k-1."""
    ts = range(p, k)
    Z = np.array([np.concatenate([Y[t - p : t].reshape(-1), U[t - p : t].reshape(-1)]) for t in ts])
    T = Y[p:k]
    V = lam * np.eye(Z.shape[1]) + Z.T @ Z
    return np.linalg.solve(V, (T.T @ Z).T).T


def input_predictions_reference(Y, U, t_init, beta, lam, past_horizon=None):
    N, m = Y.shape
    out = np.full((N, m), np.nan)
    for k in range(t_init, N):
        p = epoch_horizon(k, t_init, beta, past_horizon)
        z = np.concatenate([Y[k - p : k].reshape(-1), U[k - p : k].reshape(-1)])
        out[k] = ridge_with_inputs(Y, U, p, k, lam) @ z
    return out


def filter_states(A, B, C, K, Y, U):
    """x^_k of x^_{k+1} = A x^_k + B u_k + K (y_k - C x^_k), x^_0 = 0."""
    X = np.zeros((len(Y), A.shape[0]))
    x = np.zeros(A.shape[0])
    for k in range(len(Y)):
        X[k] = x
        x = A @ x + B @ U[k] + K @ (Y[k] - C @ x)
    return X


def stable_with_input_matrices():
    return support.STABLE_A, support.STABLE_B, support.STABLE_C, support.STABLE_Q, support.STABLE_R


def paper_with_input_matrices():
    return support.PAPER_A, support.PAPER_B, support.PAPER_C, np.eye(3), np.eye(1)


def paper_lqr():
    A, B, _, _, _ = paper_with_input_matrices()
    return support.lqr_gain(A, B, np.eye(3), np.eye(1))


# ---------------------------------------------------------------------------
# InputPredictor against the numpy regression


RIDGE_CASES = [
    # (beta, t_init, past_horizon, lam)
    (2.0, None, None, 1.0),
    (1.0, 20, None, 0.5),
    (2.0, 16, 3, 2.0),
]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(("beta", "t_init", "past_horizon", "lam"), RIDGE_CASES)
def test_predictions_equal_the_batch_ridge_regression_on_past_outputs_and_inputs(method, beta, t_init, past_horizon, lam):
    # Measured < 1e-13 relative when written; 1e-8 leaves room for cond(V_bar).
    s = support.stable_two_output(with_input=True)
    U = np.random.default_rng(7).standard_normal((400, 1))
    Y = s.simulate(400, seed=13, u=U)
    p = onlinekf.InputPredictor(2, 1, beta=beta, lam=lam, t_init=t_init, past_horizon=past_horizon, method=method)
    out = p.predict_sequence(Y, U)
    assert out.shape == (400, 2) and out.dtype == np.float64
    ref = input_predictions_reference(Y, U, p.t_init, beta, lam, past_horizon)
    assert np.array_equal(np.isnan(out), np.isnan(ref))
    scale = np.abs(ref[p.t_init :]).max()
    np.testing.assert_allclose(out[p.t_init :], ref[p.t_init :], rtol=1e-8, atol=1e-8 * scale)
    # [G_p G_p^in] in the paper's order of Z^c, and its two blocks.
    P = p.past_horizon
    G_ref = ridge_with_inputs(Y, U, P, 400, lam)
    tol = 1e-8 * np.abs(G_ref).max()
    assert p.G.shape == (2, 3 * P) and p.G_out.shape == (2, 2 * P) and p.G_in.shape == (2, P)
    np.testing.assert_allclose(p.G, G_ref, rtol=1e-8, atol=tol)
    np.testing.assert_allclose(p.G_out, G_ref[:, : 2 * P], rtol=1e-8, atol=tol)
    np.testing.assert_allclose(p.G_in, G_ref[:, 2 * P :], rtol=1e-8, atol=tol)
    if method != "auto":
        assert p.active_method == method


def test_first_prediction_by_hand():
    # m = q = 1, p = 1, T_init = 3, lam = 1; y = 1, 2, 4 and u = 1, 0, 1.
    # Samples t = 1, 2: Z^c = (y_{t-1}, u_{t-1}) = (1, 1), (2, 0); targets 2, 4.
    # V = I + [[5, 1], [1, 1]] = [[6, 1], [1, 2]], S = [2 + 8, 2] = [10, 2]:
    # G = S V^{-1} = [10, 2] [[2, -1], [-1, 6]] / 11 = [18, 2] / 11;
    # prediction of y_3 from (y_2, u_2) = (4, 1): (72 + 2) / 11.
    p = onlinekf.InputPredictor(1, 1, past_horizon=1, t_init=3, lam=1.0)
    for y, u in ((1.0, 1.0), (2.0, 0.0), (4.0, 1.0)):
        assert p.predict() is None
        p.update(y, u)
    np.testing.assert_allclose(p.G, [[18 / 11, 2 / 11]], rtol=1e-14)
    np.testing.assert_allclose(p.G_in, [[2 / 11]], rtol=1e-14)
    np.testing.assert_allclose(p.predict(), [74 / 11], rtol=1e-14)


@pytest.mark.parametrize("method", METHODS)
def test_predict_sequence_equals_streaming_and_chunks_bitwise(method):
    s = support.stable_two_output(with_input=True)
    U = np.random.default_rng(3).standard_normal((500, 1))
    Y = s.simulate(500, seed=4, u=U)
    batch = onlinekf.InputPredictor(2, 1, beta=1.0, t_init=20, method=method).predict_sequence(Y, U)
    p = onlinekf.InputPredictor(2, 1, beta=1.0, t_init=20, method=method)
    streamed = []
    for k, (y, u) in enumerate(zip(Y, U)):
        pred = p.predict()
        streamed.append(np.full(2, np.nan) if pred is None else pred)
        p.update(y, float(u[0]) if k % 2 else u)  # a scalar input is accepted for q = 1
    assert np.array_equal(np.array(streamed), batch, equal_nan=True)
    p = onlinekf.InputPredictor(2, 1, beta=1.0, t_init=20, method=method)
    parts = [p.predict_sequence(Y[a:b], U[a:b, 0]) for a, b in ((0, 19), (19, 21), (21, 500))]
    assert np.array_equal(np.vstack(parts), batch, equal_nan=True)
    F = onlinekf.InputPredictor(2, 1, beta=1.0, t_init=20, method=method).predict_sequence(np.asfortranarray(Y), U.tolist())
    assert np.array_equal(F, batch, equal_nan=True)


def test_constructor_and_update_validation():
    with pytest.raises(ValueError, match=r"\bq\b"):
        onlinekf.InputPredictor(1, 0)
    with pytest.raises(ValueError, match=r"\bm\b"):
        onlinekf.InputPredictor(0, 1)
    with pytest.raises(ValueError, match="t_init"):
        onlinekf.InputPredictor(1, 1, beta=2.0, t_init=3)
    p = onlinekf.InputPredictor(2, 3, beta=1.5, lam=0.5, t_init=25, method="sherman_morrison")
    assert (p.m, p.q, p.beta, p.lam, p.t_init, p.method) == (2, 3, 1.5, 0.5, 25, "sherman_morrison")
    assert p.G.shape == (2, 0) and p.G_in.shape == (2, 0) and p.G_out.shape == (2, 0)
    assert "q=3" in repr(p)

    s = support.stable_two_output(with_input=True)
    U = np.random.default_rng(1).standard_normal((40, 1))
    Y = s.simulate(40, seed=2, u=U)
    p = onlinekf.InputPredictor(2, 1, beta=1.0, t_init=20)
    p.predict_sequence(Y[:30], U[:30])
    before, G = p.predict(), p.G
    for y, u, name in (
        (Y[30], [1.0, 2.0], "u"),
        (Y[30], [np.nan], "u"),
        (Y[30], [np.inf], "u"),
        (Y[30], None, "u"),
        ([1.0, 2.0, 3.0], U[30], "y"),
        ([np.nan, 0.0], U[30], "y"),
    ):
        with pytest.raises(ValueError, match=rf"^{name}\b"):
            p.update(y, u)
        assert p.n_observed == 30
        assert np.array_equal(p.predict(), before) and np.array_equal(p.G, G)
    # Whole sequences of the wrong length or dimension.
    for Yb, Ub, pattern in (
        (Y[30:], U[30:39], r"^U must have 10 rows like Y, got 9"),
        (Y[30:], np.zeros((10, 2)), r"^U must have shape \(N, 1\)"),
        (Y[30:], np.zeros((10, 1, 1)), r"^U\b"),
        (Y[30:, :1], U[30:], r"^Y must have shape \(N, 2\)"),
        (Y[30:], None, r"^U\b"),
    ):
        with pytest.raises(ValueError, match=pattern):
            p.predict_sequence(Yb, Ub)
        assert p.n_observed == 30
    assert np.array_equal(p.predict_sequence(Y[30:], U[30:]), onlinekf.InputPredictor(2, 1, beta=1.0, t_init=20).predict_sequence(Y, U)[30:])


# ---------------------------------------------------------------------------
# G_p^in and the input-driven oracle


@pytest.mark.parametrize("p", [1, 2, 5, 12])
def test_input_markov_parameters_match_the_closed_form(p):
    for A, B, C, Q, R in (stable_with_input_matrices(), paper_with_input_matrices()):
        s = onlinekf.LinearSystem(A, C, Q, R, B=B)
        ref = support.input_markov_reference(A, B, C, support.kalman_gain(A, C, Q, R), p)
        got = onlinekf.input_markov_parameters(s, p)
        assert got.shape == (C.shape[0], B.shape[1] * p)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * max(1.0, np.abs(ref).max()))
        assert np.array_equal(onlinekf.input_markov_parameters(onlinekf.SteadyStateKalmanFilter(s), p), got)
    # Two inputs: block j holds q = 2 columns.
    A, B, C, Q, R = stable_with_input_matrices()
    B2 = np.hstack([B, [[0.0], [1.0], [0.0]]])
    s2 = onlinekf.LinearSystem(A, C, Q, R, B=B2)
    ref2 = support.input_markov_reference(A, B2, C, support.kalman_gain(A, C, Q, R), p)
    np.testing.assert_allclose(onlinekf.input_markov_parameters(s2, p), ref2, rtol=0, atol=1e-12)


def test_input_markov_parameters_reject_bad_arguments():
    with pytest.raises(ValueError, match="inputs"):
        onlinekf.input_markov_parameters(onlinekf.paper_system(), 3)
    with pytest.raises(ValueError, match=r"\bp\b"):
        onlinekf.input_markov_parameters(support.paper_with_input(), 0)
    with pytest.raises(ValueError, match="system_or_filter"):
        onlinekf.input_markov_parameters(np.eye(3), 2)


def test_kalman_predict_sequence_with_inputs_matches_numpy():
    A, B, C, Q, R = stable_with_input_matrices()
    s = onlinekf.LinearSystem(A, C, Q, R, B=B)
    U = np.random.default_rng(5).standard_normal((300, 1))
    Y = s.simulate(300, seed=6, u=U)
    got = onlinekf.SteadyStateKalmanFilter(s).predict_sequence(Y, u=U)
    ref = filter_states(A, B, C, support.kalman_gain(A, C, Q, R), Y, U) @ C.T
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10 * np.abs(Y).max())
    # Without u the filter assumes u = 0: a different (worse) prediction.
    assert not np.allclose(onlinekf.SteadyStateKalmanFilter(s).predict_sequence(Y), got)
    kf = onlinekf.SteadyStateKalmanFilter(s)
    with pytest.raises(ValueError, match=r"^u must have 300 rows"):
        kf.predict_sequence(Y, u=U[:-1])
    with pytest.raises(ValueError, match=r"^u\b"):
        kf.predict_sequence(Y, u=np.zeros((300, 2)))
    with pytest.raises(ValueError, match="no input"):
        onlinekf.SteadyStateKalmanFilter(support.stable_two_output()).predict_sequence(Y, u=U)
    assert kf.n_observed == 0


# ---------------------------------------------------------------------------
# closed-loop simulation: u_k = -L x^_k + sigma xi_k


def test_closed_loop_inputs_are_the_feedback_of_the_kalman_state_plus_white_excitation():
    A, B, C, Q, R = paper_with_input_matrices()
    s = support.paper_with_input()
    L = paper_lqr()
    K = support.kalman_gain(A, C, Q, R)
    N = 20000
    # Without excitation u_k = -L x^_k exactly, x^ from the numpy recursion.
    Y0, U0 = s.simulate(400, seed=3, feedback=L, excitation=0.0)
    assert Y0.shape == (400, 1) and U0.shape == (400, 1)
    Xh = filter_states(A, B, C, K, Y0, U0)
    np.testing.assert_allclose(U0, -Xh @ L.T, rtol=0, atol=1e-10 * max(1.0, np.abs(U0).max()))
    # With excitation sigma: xi_k = (u_k + L x^_k) / sigma is white N(0, 1).
    # N = 20000: the sample mean has sd 1/sqrt(N), the sample variance
    # sqrt(2/N), the lag-1 correlation 1/sqrt(N), as has its correlation with
    # the innovation e_k of the same step; 6-sd bands.
    sigma = 0.7
    Y, U = s.simulate(N, seed=4, feedback=L, excitation=sigma)
    Xh = filter_states(A, B, C, K, Y, U)
    xi = ((U + Xh @ L.T) / sigma)[:, 0]
    assert abs(xi.mean()) < 6 / math.sqrt(N)
    assert abs(xi.var() - 1.0) < 6 * math.sqrt(2 / N)
    assert abs(np.mean(xi[1:] * xi[:-1])) < 6 / math.sqrt(N)
    e = (Y - Xh @ C.T)[:, 0]
    assert abs(np.mean(xi * e) / e.std()) < 6 / math.sqrt(N)
    # The default excitation is 1.
    Yd, Ud = s.simulate(300, seed=8, feedback=L)
    Y1, U1 = s.simulate(300, seed=8, feedback=L, excitation=1.0)
    assert np.array_equal(Yd, Y1) and np.array_equal(Ud, U1)


def test_closed_loop_plant_is_the_open_loop_plant_driven_by_the_same_inputs():
    # "The plant noise is the same as without feedback for the same seed":
    # replaying the closed-loop inputs open loop gives the same outputs and
    # states, bit for bit.
    s = support.paper_with_input()
    Y, U, X = s.simulate(500, seed=11, feedback=paper_lqr(), excitation=0.5, return_states=True)
    Yo, Xo = s.simulate(500, seed=11, u=U, return_states=True)
    assert np.array_equal(Y, Yo) and np.array_equal(X, Xo)
    # F-ordered and list feedback give the same.
    L = paper_lqr()
    assert np.array_equal(s.simulate(50, seed=1, feedback=np.asfortranarray(L))[0], s.simulate(50, seed=1, feedback=L.tolist())[0])
    assert np.array_equal(s.simulate(50, seed=1, feedback=L[0])[1], s.simulate(50, seed=1, feedback=L)[1])


def test_closed_loop_keeps_the_paper_system_stable():
    # rho(A - B L) < 1 for the LQR gain, so the closed loop (plant + filter)
    # z = [x; x^]: z_{k+1} = M z_k + N [w; v; xi],
    #   M = [[A, -B L], [K C, A - K C - B L]],  N = [[I, 0, sigma B], [0, K, sigma B]]
    # has a stationary covariance S = M S M^T + N W N^T (scipy Lyapunov
    # solver), and var y_k -> C S_xx C^T + R.  At k = 199 the transient of the
    # initial condition is below rho(M)^398 ~ 1e-128.  Over R independent
    # seeds the sample variance of y_199 has sd s2 sqrt(2 / (R - 1)): 6-sd band.
    A, B, C, Q, R = paper_with_input_matrices()
    L = paper_lqr()
    K = support.kalman_gain(A, C, Q, R)
    assert max(abs(np.linalg.eigvals(A - B @ L))) < 1
    sigma = 1.0
    M = np.block([[A, -B @ L], [K @ C, A - K @ C - B @ L]])
    assert max(abs(np.linalg.eigvals(M))) < 1
    Nn = np.block([[np.eye(3), np.zeros((3, 1)), sigma * B], [np.zeros((3, 3)), K, sigma * B]])
    W = sla.block_diag(Q, R, np.eye(1))
    S = sla.solve_discrete_lyapunov(M, Nn @ W @ Nn.T)
    s2 = float((C @ S[:3, :3] @ C.T + R)[0, 0])
    s = support.paper_with_input()
    seeds = 3000
    last = np.array([s.simulate(200, seed=seed, feedback=L, excitation=sigma)[0][-1, 0] for seed in range(seeds)])
    assert abs(last.var(ddof=1) - s2) < 6 * s2 * math.sqrt(2 / (seeds - 1)), (last.var(ddof=1), s2)
    # Without feedback the same plant is marginally stable: its output
    # variance at k = 199 is far larger (the chain of integrators).
    open_last = np.array([s.simulate(200, seed=seed)[-1, 0] for seed in range(300)])
    assert open_last.var(ddof=1) > 100 * s2


def test_closed_loop_simulation_rejects_bad_arguments():
    s = support.paper_with_input()
    L = paper_lqr()
    cases = [
        (dict(feedback=np.zeros((1, 3))), "feedback.*stabil"),  # rho(A) = 1
        (dict(feedback=np.zeros((1, 2))), r"^feedback must have shape \(q, n\) = \(1, 3\)"),
        (dict(feedback=np.zeros((2, 3))), r"^feedback must have shape"),
        (dict(feedback=[[np.nan, 0.0, 0.0]]), r"^feedback\b"),
        (dict(feedback=L, excitation=-1.0), r"^excitation\b"),
        (dict(feedback=L, excitation=float("inf")), r"^excitation\b"),
        (dict(feedback=L, excitation="a"), r"^excitation\b"),
        (dict(feedback=L, u=np.zeros((10, 1))), r"u and feedback"),
        (dict(excitation=1.0), r"^excitation is only used with feedback"),
    ]
    for kwargs, pattern in cases:
        with pytest.raises(ValueError, match=pattern):
            s.simulate(10, seed=1, **kwargs)
    with pytest.raises(ValueError, match="no input matrix"):
        onlinekf.paper_system().simulate(10, feedback=L)


# ---------------------------------------------------------------------------
# Monte Carlo with inputs


def test_monte_carlo_closed_loop_runs_are_reproducible_from_python():
    s = support.paper_with_input()
    L = paper_lqr()
    seed, runs, n, sigma = 47, 4, 300, 0.8
    predictors = {"in": {"kind": "input", "t_init": 20}, "out": {"t_init": 20}, "in p=2": {"kind": "input", "past_horizon": 2, "t_init": 10}}
    res = onlinekf.monte_carlo(s, n, runs, predictors, seed=seed, threads=2, inputs="closed_loop", excitation=sigma, feedback=L)
    assert (res.inputs, res.excitation) == ("closed_loop", sigma)
    assert res.kind == {"in": "input", "out": "one_step", "in p=2": "input"}
    assert res.regret_by_step == {}
    assert "closed_loop" in repr(res)
    for r in range(runs):
        Y, U = s.simulate(n, seed=derive_seed(seed, r), feedback=L, excitation=sigma)
        Yk = onlinekf.SteadyStateKalmanFilter(s).predict_sequence(Y, u=U)
        for name, setting in predictors.items():
            options = {k: v for k, v in setting.items() if k != "kind"}
            if setting.get("kind") == "input":
                Yo = onlinekf.InputPredictor(1, 1, **options).predict_sequence(Y, U)
            else:
                Yo = onlinekf.OnlinePredictor(1, **options).predict_sequence(Y)
            t0 = res.t_init[name]
            # Same C++ arithmetic in the same order (m = 1): bit-identical.
            assert np.array_equal(res.regret[name][r], onlinekf.regret(Y, Yo, Yk, start=t0)), (name, r)
            loss = np.cumsum(np.sum((Yk - Yo)[t0:] ** 2, axis=1))
            np.testing.assert_allclose(res.square_loss[name][r], loss, rtol=1e-12)


@pytest.mark.parametrize("inputs", ["open_loop", "closed_loop"])
def test_monte_carlo_with_inputs_is_bit_identical_across_threads_and_chunks(inputs):
    # The open-loop inputs come from each run's own seeded stream, so the
    # results cannot depend on the thread that ran it or on chunking.
    predictors = {"in": {"kind": "input", "t_init": 20}, "out": {"t_init": 20}}
    kwargs = dict(n_steps=150, runs=9, predictors=predictors, seed=3, inputs=inputs, excitation=0.6,
                  feedback=paper_lqr() if inputs == "closed_loop" else None)
    s = support.paper_with_input()
    one = onlinekf.monte_carlo(s, threads=1, **kwargs)
    chunked = onlinekf.monte_carlo(s, threads=2, progress=lambda d, n: None, **kwargs)
    for name in predictors:
        assert np.array_equal(chunked.regret[name], one.regret[name])
        assert np.array_equal(chunked.square_loss[name], one.square_loss[name])
    # Different excitation, different runs.
    other = onlinekf.monte_carlo(s, threads=2, **{**kwargs, "excitation": 0.3})
    assert not np.array_equal(other.regret["in"], one.regret["in"])


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"predictors": {"a": {"kind": "input"}}}, "input predictor needs inputs"),
        ({"inputs": "sideways"}, "inputs"),
        ({"inputs": "closed_loop"}, "feedback"),
        ({"inputs": "open_loop", "feedback": "L"}, "feedback"),
        ({"inputs": "closed_loop", "feedback": np.zeros((1, 3))}, "stabil"),
        ({"inputs": "closed_loop", "feedback": np.zeros((1, 2))}, "feedback"),
        ({"inputs": "open_loop", "excitation": -1.0}, "excitation"),
        ({"inputs": "open_loop", "excitation": float("nan")}, "excitation"),
        ({"inputs": "open_loop", "excitation": True}, "excitation"),
    ],
)
def test_monte_carlo_rejects_bad_input_settings(kwargs, pattern):
    args = {"predictors": {"a": {"kind": "input", "t_init": 20}}}
    args.update(kwargs)
    with pytest.raises(ValueError, match=pattern):
        onlinekf.monte_carlo(support.paper_with_input(), 50, 2, **args)


def test_monte_carlo_inputs_need_a_system_with_inputs():
    with pytest.raises(ValueError, match="input"):
        onlinekf.monte_carlo(onlinekf.paper_system(), 50, 2, {"a": {"t_init": 20}}, inputs="open_loop")
    with pytest.raises(ValueError, match="input"):
        onlinekf.monte_carlo(onlinekf.paper_system(), 50, 2, {"a": {"kind": "input", "t_init": 20}})


# ---------------------------------------------------------------------------
# regret growth with inputs (support.loglog_slope, threshold in support.py).
# Every band is mean +- k se with se estimated from the runs and k =
# t_margin(runs), the upper 1e-6 quantile of Student's t with runs - 1
# degrees of freedom (24.8 for 6 runs): false-failure rate 1e-6 per check.
# Measured when the test was written (seed 1, 6 runs, T_init = 20,
# excitation 1, N = 1e5; slope with its se):
#   paper, open loop:   inputs beta = 2: R_1e3 = 1349, R_1e5 = 3267,    slope 0.192 (0.009)
#                       inputs p = 2:    R_1e3 = 7872, R_1e5 = 881052,  slope 1.024 (0.014)
#                       outputs only:    R_1e3 = 3442, R_1e5 = 247697,  slope 0.929 (0.010)
#   paper, closed loop: inputs beta = 2: R_1e3 = 898,  R_1e5 = 2731,    slope 0.242 (0.006)
#                       inputs p = 2:    R_1e3 = 1248, R_1e5 = 114588,  slope 0.982 (0.006)
#                       outputs only:    R_1e3 = 28519, R_1e5 = 2.70e6, slope 0.988 (0.004)
#   stable, open loop:  inputs beta = 2: R_1e3 = 410,  R_1e5 = 1020,    slope 0.198 (0.008)
#                       inputs p = 1:    R_1e3 = 94,   R_1e5 = 6199,    slope 0.910 (0.011)
#                       outputs only:    R_1e3 = 1677, R_1e5 = 126973,  slope 0.940 (0.005)
# so the tightest check, stable p = 1, has 0.910 - 24.8 * 0.011 = 0.64 > 0.6.
# In closed loop the system is stable (rho(A - B L) = 0.47), so the bias of a
# constant p is C (A - K C)^p x^_{k-p} with rho(A - K C) = 0.48: p = 2 leaves
# a linear regret, p = 4 a much smaller one (slope 0.52 at N = 1e5).
#
# What the threshold separates: log^2 growth (slope 0.22 from 1e3 to 1e5)
# from linear growth (slope 1), the regret of the nearest wrong predictor
# that a slope can see -- a horizon that does not grow (the "constant" one
# here, checked against the same threshold from the other side) or a
# predictor that ignores the inputs ("outputs only", a fraction checked
# below).  A schedule one epoch late keeps log^2 growth and needs the
# increment-ratio statistic with hundreds of runs (test_monte_carlo.py).

INPUT_GROWTH_STEPS = 100_000
INPUT_GROWTH_RUNS = 6
INPUT_SCENARIOS = ["paper open loop", "paper closed loop", "stable open loop"]


@pytest.fixture(scope="module", params=INPUT_SCENARIOS)
def input_growth(request):
    paper = request.param.startswith("paper")
    s = support.paper_with_input() if paper else support.stable_two_output(with_input=True)
    predictors = {
        "inputs": {"kind": "input", "beta": 2.0, "t_init": 20},
        "constant": {"kind": "input", "past_horizon": 2 if paper else 1, "t_init": 20},
        "outputs only": {"beta": 2.0, "t_init": 20},
    }
    closed = request.param.endswith("closed loop")
    return onlinekf.monte_carlo(
        s,
        INPUT_GROWTH_STEPS,
        INPUT_GROWTH_RUNS,
        predictors,
        seed=1,
        threads=2,
        inputs="closed_loop" if closed else "open_loop",
        feedback=paper_lqr() if closed else None,
    )


def test_input_predictor_regret_grows_polylogarithmically(input_growth):
    slope, se, r_small, r_large = loglog_slope(input_growth.regret["inputs"], 20, 1000, INPUT_GROWTH_STEPS)
    assert r_small > 0
    assert slope + t_margin(INPUT_GROWTH_RUNS) * se < SLOPE_THRESHOLD, (input_growth.inputs, slope, se, r_small, r_large)


def test_input_predictor_with_a_short_constant_horizon_grows_linearly(input_growth):
    slope, se, r_small, r_large = loglog_slope(input_growth.regret["constant"], 20, 1000, INPUT_GROWTH_STEPS)
    assert slope - t_margin(INPUT_GROWTH_RUNS) * se > SLOPE_THRESHOLD, (input_growth.inputs, slope, se, r_small, r_large)


def test_input_predictor_regret_is_a_small_fraction_of_the_output_only_regret(input_growth):
    # ln(mean R_in / mean R_out) at N = 1e4 and 1e5, and its change between
    # them, with delta-method standard errors over the runs (as in
    # support.loglog_slope): to first order ln(mean a / mean b) fluctuates
    # like the mean of x_r = a_r / E a - b_r / E b, and the change like the
    # mean of the per-run difference of those x_r (the same runs at both N,
    # so the difference keeps their covariance).  Measured ratios at N = 1e4 /
    # 1e5: 0.084 / 0.013 (paper, open loop), 0.006 / 0.001 (closed loop),
    # 0.050 / 0.008 (stable): the output-only regret is linear, so the
    # fraction keeps shrinking.  Claims: below 0.1 at N = 1e5, and smaller at
    # 1e5 than at 1e4 (the wrong predictor, outputs only, has fraction 1).
    k = t_margin(INPUT_GROWTH_RUNS)
    logs, xs = [], []
    for n in (10_000, INPUT_GROWTH_STEPS):
        a = input_growth.regret["inputs"][:, n - 1 - 20]
        b = input_growth.regret["outputs only"][:, n - 1 - 20]
        logs.append(math.log(a.mean() / b.mean()))
        xs.append(a / a.mean() - b / b.mean())
    runs = INPUT_GROWTH_RUNS
    se_large = xs[1].std(ddof=1) / math.sqrt(runs)
    change = logs[1] - logs[0]
    se_change = (xs[1] - xs[0]).std(ddof=1) / math.sqrt(runs)
    assert logs[1] + k * se_large < math.log(0.1), (input_growth.inputs, logs, se_large)
    assert change + k * se_change < 0, (input_growth.inputs, logs, change, se_change)


# ---------------------------------------------------------------------------
# G~_p^in -> G_p^in = [C (A-KC)^{p-1} B, ..., C B]
#
# Open loop on the paper system (white inputs, G_IN_SEEDS = 24 seeds): the
# relative Frobenius error e_N = |G~_in - G_p^in| / |G_p^in| at N = 1e3, 1e4,
# 1e5 (p the predictor's current horizon: 13, 18, 23).  Measured when written
# (24 seeds): mean e = 0.227, 0.094, 0.031; mean ln(e_1e4 / e_1e3) = -0.88
# (se 0.051), ln(e_1e5 / e_1e4) = -1.10 (se 0.040), ln(e_1e5 / e_1e3) = -1.98
# (se 0.049); the upper band of e_1e5 is 0.037.  A ridge estimate converges like 1/sqrt(N): ln(1/sqrt(10)) =
# -1.15 per decade.  Checks, with t_margin(G_IN_SEEDS) = 6.3 se (false-failure
# rate 1e-6 each): the error decreases over each decade, and over the two
# decades by at least sqrt(10) (half the 1/sqrt(N) rate); and the estimate is
# closer to G_p^in than the nearest wrong answer, the same coefficients one
# lag off (a regressor misaligned by one step): e_N at 1e5 is below a third
# of |G_p^in - shift(G_p^in)| / |G_p^in| (0.69 for p = 23).

G_IN_SEEDS = 24


def _shifted(ref: np.ndarray) -> np.ndarray:
    """G_p^in with every lag moved one step older: lag j's coefficient at lag j + 1."""
    out = np.zeros_like(ref)
    out[:, :-1] = ref[:, 1:]
    return out


def _g_in_errors(seed):
    A, B, C, Q, R = paper_with_input_matrices()
    K = support.kalman_gain(A, C, Q, R)
    s = support.paper_with_input()
    U = np.random.default_rng(100 + seed).standard_normal((100_000, 1))
    Y = s.simulate(100_000, seed=seed, u=U)
    p = onlinekf.InputPredictor(1, 1, beta=2.0, t_init=20)
    errors, done = [], 0
    for n in (1_000, 10_000, 100_000):
        p.predict_sequence(Y[done:n], U[done:n])
        done = n
        ref = support.input_markov_reference(A, B, C, K, p.past_horizon)
        errors.append(np.linalg.norm(p.G_in - ref) / np.linalg.norm(ref))
    shift_error = np.linalg.norm(_shifted(ref) - ref) / np.linalg.norm(ref)
    return errors + [shift_error]


def test_learned_input_coefficients_approach_the_input_markov_parameters():
    with ThreadPoolExecutor(max_workers=2) as pool:  # the loops release the GIL
        rows = np.array(list(pool.map(_g_in_errors, range(G_IN_SEEDS))))
    errors, shift_error = rows[:, :3], rows[:, 3]
    assert errors.shape == (G_IN_SEEDS, 3)
    k = t_margin(G_IN_SEEDS)
    log_ratios = np.log(errors[:, 1:] / errors[:, :-1])
    means = log_ratios.mean(axis=0)
    ses = log_ratios.std(axis=0, ddof=1) / math.sqrt(G_IN_SEEDS)
    assert np.all(means + k * ses < 0), (errors.mean(axis=0), means, ses)
    total = np.log(errors[:, 2] / errors[:, 0])
    assert total.mean() + k * total.std(ddof=1) / math.sqrt(G_IN_SEEDS) < -math.log(math.sqrt(10)), (total.mean(), total.std())
    # The wrong answer one lag off is far: p = 23 at N = 1e5 in every run.
    assert np.all(shift_error == shift_error[0]) and shift_error[0] > 0.3, shift_error[0]
    last = np.log(errors[:, 2])
    bound = last.mean() + k * last.std(ddof=1) / math.sqrt(G_IN_SEEDS)
    assert bound < math.log(shift_error[0] / 3), (math.exp(bound), shift_error[0])
