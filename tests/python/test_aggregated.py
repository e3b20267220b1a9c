"""Tests of onlinekf.AggregatedPredictor (one Algorithm 1 per beta, AdaHedge-weighted) and of
the schedule options every predictor takes (max_past_horizon, refit).

References: a direct numpy AdaHedge (de Rooij et al. 2014) over separately built
OnlinePredictor members, and the default re-fit schedule for refit="spread".
"""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

import onlinekf

BETAS = (0.5, 1.0, 2.0, 4.0)


def _adahedge_reference(losses: np.ndarray) -> np.ndarray:
    """Weights (N, K) before each row of `losses` (N, K), AdaHedge written out directly."""
    N, K = losses.shape
    L = np.zeros(K)
    gap = 0.0
    out = np.empty((N, K))
    for t in range(N):
        if gap == 0.0:
            w = (L == L.min()).astype(float)
        else:
            w = np.exp(-math.log(K) / gap * (L - L.min()))
        w /= w.sum()
        out[t] = w
        l = losses[t]
        h = w @ l
        lead = l[w > 0].min()
        if gap == 0.0:
            mix = lead
        else:
            eta = math.log(K) / gap
            mix = lead - math.log(np.sum(w * np.exp(-eta * (l - lead)))) / eta
        gap += max(0.0, h - mix)
        L += l
    return out


@pytest.mark.parametrize("system", ["paper", "stable"])
def test_weights_and_predictions_equal_a_direct_adahedge(system):
    sys_ = onlinekf.paper_system() if system == "paper" else onlinekf.stable_two_output_system()
    Y = np.asarray(sys_.simulate(1200, seed=7)).reshape(1200, -1)
    m = Y.shape[1]
    agg = onlinekf.AggregatedPredictor(m, betas=BETAS, t_init=20)
    members = [onlinekf.OnlinePredictor(m, beta=b, t_init=20) for b in BETAS]
    member_preds = np.stack([p.predict_sequence(Y) for p in members], axis=1)  # (N, K, m)
    weights = []
    preds = np.empty_like(Y)
    for k in range(Y.shape[0]):
        p = agg.predict()
        if k < agg.t_init:
            assert p is None
        else:
            preds[k] = p
            weights.append(agg.weights)
        agg.update(Y[k])
    start = agg.t_init
    losses = ((Y[start:, None, :] - member_preds[start:]) ** 2).sum(axis=2)
    ref = _adahedge_reference(losses)
    np.testing.assert_allclose(np.array(weights), ref, rtol=0, atol=1e-9)
    mixture = np.einsum("nk,nkm->nm", ref, member_preds[start:])
    np.testing.assert_allclose(preds[start:], mixture, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(agg.losses, losses.sum(axis=0), rtol=1e-10)
    own = ((Y[start:] - preds[start:]) ** 2).sum()
    assert agg.aggregate_loss == pytest.approx(own, rel=1e-10)


def test_predict_sequence_equals_the_step_loop_and_persistence():
    Y = np.asarray(onlinekf.stable_two_output_system().simulate(600, seed=3))
    a = onlinekf.AggregatedPredictor(2, betas=(1.0, 2.0), t_init=20)
    b = onlinekf.AggregatedPredictor(2, betas=(1.0, 2.0), t_init=20)
    out = a.predict_sequence(Y[:300])
    assert np.isnan(out[:20]).all() and not np.isnan(out[20:]).any()
    for k in range(300):
        p = b.predict()
        if p is not None:
            np.testing.assert_array_equal(p, out[k])
        b.update(Y[k])
    np.testing.assert_array_equal(a.weights, b.weights)
    assert a.weights.sum() == pytest.approx(1.0)
    c = onlinekf.AggregatedPredictor.from_bytes(a.to_bytes())
    d = pickle.loads(pickle.dumps(a))
    rest = a.predict_sequence(Y[300:])
    np.testing.assert_array_equal(c.predict_sequence(Y[300:]), rest)
    np.testing.assert_array_equal(d.predict_sequence(Y[300:]), rest)
    assert a.to_bytes() == c.to_bytes() == d.to_bytes()


def test_bad_arguments_raise_value_error_and_change_nothing():
    with pytest.raises(ValueError, match="betas must not be empty"):
        onlinekf.AggregatedPredictor(1, betas=())
    with pytest.raises(ValueError, match="positive"):
        onlinekf.AggregatedPredictor(1, betas=(1.0, -1.0))
    agg = onlinekf.AggregatedPredictor(1, t_init=20)
    agg.predict_sequence(np.arange(50.0) * 0.01)
    before = agg.to_bytes()
    with pytest.raises(ValueError):
        agg.update([1.0, 2.0])
    with pytest.raises(ValueError, match="row 3"):
        agg.predict_sequence(np.array([0.0, 1.0, 2.0, np.nan]))
    assert agg.to_bytes() == before
    with pytest.raises(ValueError):
        onlinekf.AggregatedPredictor.from_bytes(before[:40])


@pytest.mark.parametrize("cls,args", [(onlinekf.OnlinePredictor, (2,)), (onlinekf.MultiStepPredictor, (2, 1))])
def test_spread_refit_equals_the_epoch_start_refit(cls, args):
    Y = np.asarray(onlinekf.stable_two_output_system().simulate(3000, seed=11))
    a = cls(*args, t_init=20)
    b = cls(*args, t_init=20, refit="spread")
    pa, pb = a.predict_sequence(Y), b.predict_sequence(Y)
    ok = ~np.isnan(pa)
    assert ok.any() and (np.isnan(pb) == ~ok).all()
    gap = np.abs(pa[ok] - pb[ok]).max() / np.abs(pa[ok]).max()
    assert gap < 1e-9
    assert b.to_bytes() != a.to_bytes()  # a spread fit is in progress in b's state


def test_max_past_horizon_caps_p_and_bounds_the_state():
    Y = np.asarray(onlinekf.paper_system().simulate(20000, seed=2)).ravel()
    p = onlinekf.OnlinePredictor(1, t_init=20, max_past_horizon=8)
    p.predict_sequence(Y[:5000])
    size = len(p.to_bytes())
    p.predict_sequence(Y[5000:])
    assert p.past_horizon == 8
    assert abs(len(p.to_bytes()) - size) <= 8 * 100  # the window, not 15000 more records
    with pytest.raises(ValueError, match="max_past_horizon"):
        onlinekf.OnlinePredictor(1, max_past_horizon=0)
    with pytest.raises(ValueError, match="refit"):
        onlinekf.OnlinePredictor(1, refit="sometimes")


def test_history_owner_is_the_member_released_last():
    # With T_init = 20 the epochs start at T = 20 * 2^i, and a member's history is released at the
    # first of them with ceil(beta ln T) >= P = 8 (its p final): beta = 4 at T = 20 (ln T >= 2),
    # beta = 2 at T = 80 (ln T >= 4), beta = 1 at T = 1280 (ln T >= 7), beta = 0.5 at
    # T = 1310720 (ln T >= 14).  The owner is the one released last; the first of a tie; 0 when
    # nothing is released.
    def owner(betas, cap):
        return onlinekf.AggregatedPredictor(1, betas=betas, t_init=20, max_past_horizon=cap).history_owner
    assert owner((4.0, 2.0, 1.0, 0.5), 8) == 3
    assert owner((2.0, 1.0, 4.0), 8) == 1
    assert owner((4.0, 0.5, 0.5), 8) == 1
    assert owner((4.0, 2.0, 1.0, 0.5), None) == 0


@pytest.mark.parametrize("refit", ["epoch_start", "spread"])
@pytest.mark.parametrize("t_init", [None, 20])
def test_reserve_changes_no_result_and_rejects_bad_steps(refit, t_init):
    # Against the same aggregate without reserve(): the same bits and the same state image.
    Y = np.asarray(onlinekf.paper_system().simulate(900, seed=12)).reshape(900, -1)
    a = onlinekf.AggregatedPredictor(1, t_init=t_init, refit=refit)
    b = onlinekf.AggregatedPredictor(1, t_init=t_init, refit=refit)
    b.reserve(400)
    b.reserve(900)
    assert np.array_equal(a.predict_sequence(Y), b.predict_sequence(Y), equal_nan=True)
    assert a.to_bytes() == b.to_bytes()
    before = b.to_bytes()
    for bad in (-1, 1.5, "10", True, 2**64):
        with pytest.raises(ValueError, match="steps"):
            b.reserve(bad)
    with pytest.raises(ValueError, match="AggregatedPredictor::reserve: steps = .* is too large"):
        b.reserve(2**62)
    assert b.to_bytes() == before
    # The reserved aggregate goes on like the other one.
    Z = np.asarray(onlinekf.paper_system().simulate(300, seed=13)).reshape(300, -1)
    b.reserve(1200)
    assert np.array_equal(a.predict_sequence(Z), b.predict_sequence(Z), equal_nan=True)
    assert a.to_bytes() == b.to_bytes()
