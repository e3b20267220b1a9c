"""OnlinePredictorBank against independent scalar OnlinePredictors fed the same streams."""

import numpy as np
import pytest

import onlinekf


def streams(S, N, seed=0):
    rng = np.random.default_rng(seed)
    e = rng.standard_normal((S, N + 50, 2))
    y = np.zeros_like(e)
    for k in range(1, N + 50):  # a stable two-output AR(1) process
        y[:, k] = 0.6 * y[:, k - 1] + e[:, k]
    return y[:, 50:]


def scalar_predictions(Y, **settings):
    p = onlinekf.OnlinePredictor(Y.shape[1], **settings)
    return p.predict_sequence(Y)


@pytest.mark.parametrize("method", ["square_root", "sherman_morrison", "auto"])
@pytest.mark.parametrize("past_horizon", [None, 3])
def test_bank_equals_scalar_predictors(method, past_horizon):
    Y = streams(11, 300)
    bank = onlinekf.OnlinePredictorBank(11, 2, beta=2, past_horizon=past_horizon, method=method)
    got = bank.predict_sequence(Y)
    assert got.shape == (11, 300, 2)
    for s in range(11):
        ref = scalar_predictions(Y[s], beta=2, past_horizon=past_horizon, method=method)
        np.testing.assert_array_equal(np.isnan(got[s]), np.isnan(ref))
        ok = ~np.isnan(ref)
        if method == "square_root" or past_horizon is not None and method == "auto":
            np.testing.assert_array_equal(got[s][ok], ref[ok])  # bit for bit
        else:
            np.testing.assert_allclose(got[s][ok], ref[ok], rtol=1e-12, atol=1e-12)


def test_step_by_step_threads_and_order():
    Y = streams(9, 200, seed=1)
    seq = onlinekf.OnlinePredictorBank(9, 2).predict_sequence(Y, threads=2)
    bank = onlinekf.OnlinePredictorBank(9, 2)
    for k in range(200):
        p = bank.predict()
        if p is None:
            assert np.isnan(seq[:, k]).all()
        else:
            np.testing.assert_array_equal(p, seq[:, k])
        bank.update(Y[:, k])
    rev = onlinekf.OnlinePredictorBank(9, 2).predict_sequence(Y[::-1].copy(), threads=1)
    np.testing.assert_array_equal(rev[::-1], seq)


def test_bad_input_names_the_stream_and_changes_nothing():
    Y = streams(4, 50)
    bank = onlinekf.OnlinePredictorBank(4, 2)
    bank.predict_sequence(Y)
    state = bank.to_bytes()
    bad = Y[:, 0].copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="stream 2"):
        bank.update(bad)
    with pytest.raises(ValueError, match="shape"):
        bank.update(np.zeros((3, 2)))
    assert bank.to_bytes() == state
    restored = onlinekf.OnlinePredictorBank.from_bytes(state)
    np.testing.assert_array_equal(restored.predict_sequence(Y), bank.predict_sequence(Y))
