"""OnlinePredictor (Algorithm 1 of Tsiamis & Pappas).

Expected values: the schedule formula of Section III (T_i = 2^{i-1} T_init,
p_i = max(1, ceil(beta ln T_i)), default T_init = ceil(2 beta ln 2 beta)
raised until p_1 < T_init) evaluated in Python, and a batch ridge regression
(eq. 10) written with numpy in this file.  Streaming vs batch equalities are
bitwise.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

import onlinekf

# ---------------------------------------------------------------------------
# independent references


def schedule(k: int, t_init: int, beta: float, past_horizon: int | None = None):
    """(epoch i, T_i, p_i) after k observations (Section III).

    Epoch i >= 1 covers k = T_i ... 2 T_i - 1 with T_i = 2^{i-1} T_init;
    during the warm-up k < T_init the epoch is 0 (reported length T_init,
    horizon 0).
    """
    if k < t_init:
        return 0, t_init, 0
    i, T = 1, t_init
    while k >= 2 * T:
        T *= 2
        i += 1
    p = past_horizon if past_horizon is not None else max(1, math.ceil(beta * math.log(T)))
    return i, T, p


def default_t_init(beta: float, past_horizon: int | None = None) -> int:
    """ceil(2 beta ln 2 beta) (Lemma III.1), at least 1, raised until p_1 < T."""
    b2 = 2 * beta
    T = max(1, math.ceil(b2 * math.log(b2))) if b2 > 1 else 1

    def horizon(T):
        return past_horizon if past_horizon is not None else max(1, math.ceil(beta * math.log(T)))

    while horizon(T) >= T:
        T += 1
    return T


def ridge_G(Y: np.ndarray, p: int, k: int, lam: float) -> np.ndarray:
    """G = (sum y_t Z_t^T)(lam I + sum Z_t Z_t^T)^{-1} over t = p ... k-1.

    Z_t = [y_{t-p}; ...; y_{t-1}] (oldest first, eq. 7).
    """
    m = Y.shape[1]
    d = m * p
    Z = np.stack([Y[t - p : t].reshape(-1) for t in range(p, k)]) if k > p else np.zeros((0, d))
    T = Y[p:k]
    V = lam * np.eye(d) + Z.T @ Z
    S = T.T @ Z  # m x d
    return np.linalg.solve(V, S.T).T  # V symmetric


def ridge_predictions(Y: np.ndarray, t_init: int, beta: float, lam: float, past_horizon=None):
    """Algorithm 1's predictions: row k = G(k) Z_k with G(k) fit on t = p_i .. k-1."""
    N, m = Y.shape
    out = np.full((N, m), np.nan)
    for k in range(t_init, N):
        _, _, p = schedule(k, t_init, beta, past_horizon)
        out[k] = ridge_G(Y, p, k, lam) @ Y[k - p : k].reshape(-1)
    return out


def stable_two_output_system():
    return onlinekf.stable_two_output_system()  # checked in test_models.py


# ---------------------------------------------------------------------------
# schedule


@pytest.mark.parametrize(
    ("beta", "t_init", "past_horizon"),
    [(2.0, None, None), (1.0, 20, None), (2.0, 20, None), (0.5, 10, None), (3.0, None, None), (2.0, 16, 3), (0.3, None, None)],
)
def test_epoch_schedule_matches_formula(beta, t_init, past_horizon):
    p = onlinekf.OnlinePredictor(1, beta=beta, t_init=t_init, past_horizon=past_horizon)
    expected_t_init = t_init if t_init is not None else default_t_init(beta, past_horizon)
    assert p.t_init == expected_t_init
    Y = onlinekf.paper_system().simulate(700, seed=1)
    for k in range(700):
        i, T, h = schedule(k, p.t_init, beta, past_horizon)
        assert (p.n_observed, p.epoch, p.epoch_length, p.past_horizon) == (k, i, T, h), k
        assert (p.predict() is None) == (k < p.t_init)
        G = p.G
        assert G.shape == (1, h)
        p.update(Y[k])
    assert p.epoch >= 5  # the loop crossed several doublings


def test_schedule_uses_natural_log_rounded_up():
    # beta = 1, T_init = 20: p = ceil(ln 20) = 3, ceil(ln 40) = 4, ceil(ln 80) = 5,
    # ceil(ln 160) = 6 (log2 would give 5, 6, 7, 8; rounding down 2, 3, 4, 5).
    p = onlinekf.OnlinePredictor(1, beta=1.0, t_init=20)
    horizons = {}
    for y in onlinekf.paper_system().simulate(200, seed=2):
        p.update(y)
        horizons[p.epoch_length] = p.past_horizon
    assert horizons == {20: 3, 40: 4, 80: 5, 160: 6}


@pytest.mark.parametrize("beta", [0.1, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0])
def test_default_t_init_formula(beta):
    # Closed forms: beta = 2: ceil(4 ln 4) = 6, p_1 = ceil(2 ln 6) = 4 < 6 -> 6.
    # beta = 3: ceil(6 ln 6) = 11, p_1 = ceil(3 ln 11) = 8 < 11 -> 11.
    # beta = 5: ceil(10 ln 10) = 24, p_1 = ceil(5 ln 24) = 16 -> 24.
    expected = {2.0: 6, 3.0: 11, 5.0: 24}
    t = onlinekf.OnlinePredictor(1, beta=beta).t_init
    assert t == default_t_init(beta)
    if beta in expected:
        assert t == expected[beta]
    assert max(1, math.ceil(beta * math.log(t))) < t


def test_constructor_validation():
    with pytest.raises(ValueError, match=r"\bm\b"):
        onlinekf.OnlinePredictor(0)
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="beta"):
            onlinekf.OnlinePredictor(1, beta=bad)
        with pytest.raises(ValueError, match="lambda|lam"):
            onlinekf.OnlinePredictor(1, lam=bad)
    with pytest.raises(ValueError, match="t_init"):
        onlinekf.OnlinePredictor(1, t_init=0)
    # beta = 2, T_init = 3: p_1 = ceil(2 ln 3) = 3 >= 3.
    with pytest.raises(ValueError, match="t_init"):
        onlinekf.OnlinePredictor(1, beta=2.0, t_init=3)
    # beta = 2, T_init = 4: p_1 = ceil(2 ln 4) = 3 < 4 is fine.
    assert onlinekf.OnlinePredictor(1, beta=2.0, t_init=4).t_init == 4
    with pytest.raises(ValueError, match="past_horizon"):
        onlinekf.OnlinePredictor(1, past_horizon=0)
    with pytest.raises(ValueError):
        onlinekf.OnlinePredictor(1, past_horizon=20, t_init=20)  # p must be < T_init
    with pytest.raises(ValueError, match="method"):
        onlinekf.OnlinePredictor(1, method="cholesky")
    p = onlinekf.OnlinePredictor(3, beta=1.5, lam=0.25, t_init=30, method="square_root")
    assert (p.m, p.beta, p.lam, p.t_init, p.method) == (3, 1.5, 0.25, 30, "square_root")
    assert p.n_observed == 0 and p.epoch == 0 and p.past_horizon == 0
    assert p.G.shape == (3, 0)
    assert p.predict() is None
    assert "m=3" in repr(p)


# ---------------------------------------------------------------------------
# predictions against a batch ridge regression written with numpy

RIDGE_CASES = [
    # (beta, t_init, past_horizon, lam)
    (2.0, None, None, 1.0),
    (1.0, 20, None, 1.0),
    (2.0, 20, None, 0.7),
    (0.5, 10, None, 3.0),
    (2.0, 16, 3, 1.0),
]


@pytest.mark.parametrize("method", ["auto", "square_root", "sherman_morrison"])
@pytest.mark.parametrize(("beta", "t_init", "past_horizon", "lam"), RIDGE_CASES)
def test_predictions_equal_batch_ridge_regression(method, beta, t_init, past_horizon, lam):
    # Stable system, 400 steps (5-7 epochs).  Measured when the test was
    # written: max |difference| / max |prediction| < 3e-15 for every case;
    # the bound 1e-8 relative leaves room for the conditioning of V_bar.
    Y = stable_two_output_system().simulate(400, seed=11)
    p = onlinekf.OnlinePredictor(2, beta=beta, lam=lam, t_init=t_init, past_horizon=past_horizon, method=method)
    out = p.predict_sequence(Y)
    ref = ridge_predictions(Y, p.t_init, beta, lam, past_horizon)
    assert np.array_equal(np.isnan(out), np.isnan(ref))
    assert np.isnan(out[: p.t_init]).all() and not np.isnan(out[p.t_init :]).any()
    scale = np.abs(ref[p.t_init :]).max()
    np.testing.assert_allclose(out[p.t_init :], ref[p.t_init :], rtol=1e-8, atol=1e-8 * scale)
    # The final estimate G~ is the ridge fit over t = p ... N-1, oldest lag first.
    G_ref = ridge_G(Y, p.past_horizon, 400, lam)
    np.testing.assert_allclose(p.G, G_ref, rtol=1e-8, atol=1e-8 * np.abs(G_ref).max())
    if method != "auto":
        assert p.active_method == method


def test_predictions_equal_batch_ridge_one_output():
    Y = onlinekf.LinearSystem([[0.9, 0.4], [0.0, 0.6]], [[1.0, 0.5]], np.eye(2), [[0.5]]).simulate(300, seed=3)
    p = onlinekf.OnlinePredictor(1, beta=1.5, lam=2.0, t_init=12)
    out = p.predict_sequence(Y)
    ref = ridge_predictions(Y, 12, 1.5, 2.0)
    scale = np.abs(ref[12:]).max()
    np.testing.assert_allclose(out[12:], ref[12:], rtol=1e-8, atol=1e-8 * scale)


def test_first_prediction_is_the_warm_up_fit_by_hand():
    # T_init = 4, past_horizon = 1, lam = 1, y = 1, 2, 3, 4: the first fit is
    # over t = 1..3 with Z_t = y_{t-1}: G = (2*1 + 3*2 + 4*3) / (1 + 1 + 4 + 9)
    # = 20 / 15, and the prediction of y_4 is G * y_3 = 20 / 15 * 4.
    p = onlinekf.OnlinePredictor(1, past_horizon=1, t_init=4, lam=1.0)
    for y in (1.0, 2.0, 3.0, 4.0):
        assert p.predict() is None
        p.update([y])
    assert p.predict()[0] == pytest.approx(20 / 15 * 4, rel=1e-14)
    assert p.G[0, 0] == pytest.approx(20 / 15, rel=1e-14)
    # One rank-one update inside the epoch: add t = 4 (Z = 4, y = 5):
    # G = (20 + 20) / (15 + 16) = 40 / 31.
    p.update([5.0])
    assert p.G[0, 0] == pytest.approx(40 / 31, rel=1e-14)
    assert p.predict()[0] == pytest.approx(40 / 31 * 5, rel=1e-14)


# ---------------------------------------------------------------------------
# binding == C++: batch predict_sequence vs streaming predict()/update()


def _stream(p, Y):
    rows = []
    for y in Y:
        pred = p.predict()
        if pred is None:
            rows.append(np.full(Y.shape[1], np.nan))
        else:
            assert pred.shape == (Y.shape[1],) and pred.dtype == np.float64
            rows.append(pred)
        p.update(y)
    return np.array(rows)


@pytest.mark.parametrize("method", ["auto", "square_root", "sherman_morrison"])
def test_predict_sequence_equals_streaming_bitwise(method):
    Y = stable_two_output_system().simulate(600, seed=4)
    batch = onlinekf.OnlinePredictor(2, beta=1.0, t_init=20, method=method).predict_sequence(Y)
    streamed = _stream(onlinekf.OnlinePredictor(2, beta=1.0, t_init=20, method=method), Y)
    assert batch.shape == (600, 2) and batch.dtype == np.float64
    assert np.array_equal(batch, streamed, equal_nan=True)
    assert np.isnan(batch[:20]).all() and np.isfinite(batch[20:]).all()
    # predict_sequence continues from the current state.
    p = onlinekf.OnlinePredictor(2, beta=1.0, t_init=20, method=method)
    parts = [p.predict_sequence(Y[a:b]) for a, b in ((0, 7), (7, 40), (40, 41), (41, 600))]
    assert np.array_equal(np.vstack(parts), batch, equal_nan=True)
    assert p.n_observed == 600


@pytest.mark.parametrize("cls, args", [(onlinekf.OnlinePredictor, (1,)), (onlinekf.MultiStepPredictor, (1, 2)),
                                       (onlinekf.InputPredictor, (1, 1))])
def test_reserve_changes_no_result_and_rejects_bad_steps(cls, args):
    # Against the same predictor without reserve(): the same bits and the same state image.
    Y = onlinekf.paper_system().simulate(700, seed=8)
    U = np.random.default_rng(9).standard_normal((700, 1))
    data = (Y, U) if cls is onlinekf.InputPredictor else (Y,)
    for refit in ("epoch_start", "spread"):
        a, b = cls(*args, t_init=20, refit=refit), cls(*args, t_init=20, refit=refit)
        b.reserve(500)
        assert np.array_equal(a.predict_sequence(*data), b.predict_sequence(*data), equal_nan=True)
        assert a.to_bytes() == b.to_bytes()
        before = b.to_bytes()
        for bad in (-1, 1.5, "10", True, 2**64):
            with pytest.raises(ValueError, match="steps"):
                b.reserve(bad)
        with pytest.raises(ValueError, match="reserve: steps = .* is too large"):
            b.reserve(2**62)
        assert b.to_bytes() == before


def test_paper_system_streaming_equals_batch_long_run():
    # The paper's marginally stable system, where Auto switches to the
    # square-root update as cond(V_bar) grows.
    Y = onlinekf.paper_system().simulate(5000, seed=6)
    p = onlinekf.OnlinePredictor(1, beta=2.0, t_init=20)
    batch = p.predict_sequence(Y)
    assert np.array_equal(batch, _stream(onlinekf.OnlinePredictor(1, beta=2.0, t_init=20), Y), equal_nan=True)


# ---------------------------------------------------------------------------
# input forms


def test_input_forms_give_identical_results():
    Y = np.round(4 * stable_two_output_system().simulate(200, seed=5))  # integer valued
    ref = onlinekf.OnlinePredictor(2, beta=1.0, t_init=20).predict_sequence(Y)
    for variant in (
        np.asfortranarray(Y),
        Y.tolist(),
        [tuple(r) for r in Y],
        Y.astype(np.int64),
        Y.astype(np.int16),
        Y.astype(np.float32),
        Y.astype(">f8"),
        np.vstack([Y, Y])[:200],
        np.repeat(Y, 2, axis=0)[::2],  # strided view
        Y[::-1][::-1],
    ):
        got = onlinekf.OnlinePredictor(2, beta=1.0, t_init=20).predict_sequence(variant)
        assert np.array_equal(got, ref, equal_nan=True)
    # Streaming with lists, tuples, int arrays, (m, 1) and (1, m) columns.
    p = onlinekf.OnlinePredictor(2, beta=1.0, t_init=20)
    forms = (list, tuple, lambda r: r.astype(np.int32), lambda r: r.reshape(2, 1), lambda r: r.reshape(1, 2), np.asfortranarray)
    streamed = []
    for k, y in enumerate(Y):
        pred = p.predict()
        streamed.append(np.full(2, np.nan) if pred is None else pred)
        p.update(forms[k % len(forms)](y))
    assert np.array_equal(np.array(streamed), ref, equal_nan=True)


def test_one_output_accepts_1d_sequences_and_scalars():
    y = onlinekf.paper_system().simulate(150, seed=8)
    ref = onlinekf.OnlinePredictor(1, beta=2.0, t_init=20).predict_sequence(y)
    assert ref.shape == (150, 1)
    for variant in (y[:, 0], y[:, 0].tolist(), np.asfortranarray(y)):
        got = onlinekf.OnlinePredictor(1, beta=2.0, t_init=20).predict_sequence(variant)
        assert np.array_equal(got, ref, equal_nan=True)
    p = onlinekf.OnlinePredictor(1, beta=2.0, t_init=20)
    streamed = []
    for k, v in enumerate(y[:, 0]):
        pred = p.predict()
        streamed.append(np.nan if pred is None else pred[0])
        p.update(float(v) if k % 3 == 0 else (np.float64(v) if k % 3 == 1 else [v]))
    assert np.array_equal(np.array(streamed)[:, None], ref, equal_nan=True)


# ---------------------------------------------------------------------------
# rejected input


BAD_Y = [
    ([1.0, 2.0, 3.0], "wrong length"),
    ([1.0], "too short"),
    ([[1.0, 2.0], [3.0, 4.0]], "2-D 2x2"),
    ([1.0, np.nan], "NaN"),
    ([np.inf, 0.0], "Inf"),
    ([-np.inf, 0.0], "-Inf"),
    (["a", "b"], "strings"),
    ("ab", "a string"),
    (np.array([1.0, None], dtype=object), "objects"),
    ([1.0 + 0j, 2.0], "complex"),
    (None, "None"),
]


@pytest.mark.parametrize(("bad", "label"), BAD_Y, ids=[label for _, label in BAD_Y])
@pytest.mark.parametrize("when", [5, 19, 20, 33, 39, 40])  # warm-up, last warm-up step, in epochs, boundaries
def test_rejected_update_changes_nothing(bad, label, when):
    Y = stable_two_output_system().simulate(60, seed=9)
    p = onlinekf.OnlinePredictor(2, beta=1.0, t_init=20)
    p.predict_sequence(Y[:when])
    before = p.predict()
    G_before = p.G
    with pytest.raises(ValueError, match=r"^y\b"):
        p.update(bad)
    assert p.n_observed == when
    after = p.predict()
    assert (before is None) == (after is None)
    if before is not None:
        assert np.array_equal(before, after)
    assert np.array_equal(p.G, G_before)
    # The rest of the run is exactly that of a predictor that never saw it.
    rest = p.predict_sequence(Y[when:])
    clean = onlinekf.OnlinePredictor(2, beta=1.0, t_init=20).predict_sequence(Y)[when:]
    assert np.array_equal(rest, clean, equal_nan=True)


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((5, 3)),
        np.zeros(5),  # 1-D only for m = 1
        np.zeros((5, 2, 1)),
        [[0.0, np.nan]],
        [[0.0, np.inf]],
        [["a", "b"]],
        np.zeros((3, 2)) + 1j,
        np.array([[None, 1.0]], dtype=object),
    ],
)
def test_predict_sequence_rejects_bad_input_and_changes_nothing(bad):
    Y = stable_two_output_system().simulate(30, seed=10)
    p = onlinekf.OnlinePredictor(2, beta=1.0, t_init=20)
    p.predict_sequence(Y[:25])
    before = p.predict()
    with pytest.raises(ValueError, match=r"^Y\b"):
        p.predict_sequence(bad)
    assert p.n_observed == 25
    assert np.array_equal(p.predict(), before)


def test_update_at_the_magnitude_bound_is_accepted_and_above_it_refused():
    """C++ OnlinePredictor::update accepts |y| <= max_observation() =
    sqrt(DBL_MAX) * 1e-6 (every square in the updates and re-fits then stays
    finite) and refuses larger entries with std::domain_error (ValueError
    here), changing nothing.  At the bound the update is accepted, and the
    state stays finite through the following updates and the next re-fit
    (k = 40); one ulp above it, the update is refused and the state is
    byte-for-byte what it was.
    """
    bound = math.sqrt(sys.float_info.max) * 1e-6  # the same IEEE operations as the C++
    Y = onlinekf.paper_system().simulate(60, seed=1)
    for method in ("sherman_morrison", "square_root", "auto"):
        p = onlinekf.OnlinePredictor(1, beta=1.0, t_init=20, method=method)
        p.predict_sequence(Y[:30])
        before = p.to_bytes()
        with pytest.raises(ValueError):
            p.update([math.nextafter(bound, math.inf)])
        with pytest.raises(ValueError):
            p.update([-math.nextafter(bound, math.inf)])
        assert p.n_observed == 30
        assert p.to_bytes() == before
        p.update([bound])
        assert p.n_observed == 31
        for k in range(31, 60):
            pred = p.predict()
            assert np.isfinite(pred).all(), (method, k)
            p.update(Y[k])
        assert p.epoch == 2  # the re-fit at k = 40 has run with the bound in its data
        assert np.isfinite(p.predict()).all(), method
