"""precision_exhausted / rounding_error_bound and the RuntimeWarning of the bindings.

The Python predictors are double precision only (float predictors exist in
C++, tested in tests/cpp/test_float_precision.cpp), so the status is reached
here the way double reaches it: the Sherman-Morrison form, whose bound
cond(V_bar) eps passes the limit 1e-2 at cond(V_bar) = 4.5e13, on the paper's
Section V system (outputs growing like k^1.5, so cond(V_bar) grows
polynomially in the epoch length).

Independent reference: cond(V_bar) over the re-fit's samples t = p ... T - 1
(eq. 10) from numpy's SVD of the stacked least-squares matrix
[sqrt(lambda) I; Z^T] (V_bar = A^T A, so cond(V_bar) = (s_max / s_min)^2).
The SVD is backward stable: s_min is good to about eps s_max absolute, i.e.
to sqrt(cond(V_bar)) eps = 2e-9 relative at cond = 1e14.
"""

from __future__ import annotations

import pickle
import warnings

import numpy as np
import pytest

import onlinekf

LIMIT = 1e-2
EPS = np.finfo(np.float64).eps
N = 50_000
SEED = 7


@pytest.fixture(scope="module")
def paper_outputs():
    return onlinekf.paper_system().simulate(N, seed=SEED)


def reference_condition(Y: np.ndarray, p: int, T: int, lam: float) -> float:
    y = Y[:, 0]
    Z = np.lib.stride_tricks.sliding_window_view(y[: T - 1], p)  # row t - p = [y_{t-p}, ..., y_{t-1}], t = p ... T - 1
    A = np.vstack([np.sqrt(lam) * np.eye(p), Z])
    s = np.linalg.svd(A, compute_uv=False)
    return float((s[0] / s[-1]) ** 2)


def feed(pred, Y):
    """Update one row at a time; returns the RuntimeWarnings and the status at each epoch start."""
    epochs = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        epoch = pred.epoch
        for row in Y:
            pred.update(row)
            if pred.epoch != epoch:
                epoch = pred.epoch
                epochs.append((pred.n_observed, pred.past_horizon, pred.condition_estimate, pred.precision_exhausted,
                               pred.active_method))
    return [w for w in caught if issubclass(w.category, RuntimeWarning)], epochs


def test_sherman_morrison_in_double_warns_once_at_the_epoch_the_reference_condition_gives(paper_outputs):
    pred = onlinekf.OnlinePredictor(1, method="sherman_morrison")
    caught, epochs = feed(pred, paper_outputs)
    assert len(caught) == 1, [str(w.message) for w in caught]
    assert "precision" in str(caught[0].message)
    assert pred.precision_exhausted
    # The status at each epoch start against the independent cond(V_bar):
    # clear while cond_ref eps < limit, set once it exceeds twice the limit
    # (the estimate is a lower bound within a factor 2, ridge_refit.hpp).
    first_ref = None
    for T, p, estimate, exhausted, method in epochs:
        assert method == "sherman_morrison"
        ref = reference_condition(paper_outputs, p, T, 1.0)
        assert 0.5 * ref <= estimate <= 1.01 * ref, (T, estimate, ref)
        if ref * EPS < LIMIT:
            assert not exhausted, (T, ref)
        if ref * EPS > 2 * LIMIT:
            assert exhausted, (T, ref)
        if first_ref is None and ref * EPS > LIMIT:
            first_ref = T
    assert first_ref is not None and first_ref < N
    # The bound is the documented function of the estimate.
    assert pred.rounding_error_bound == pytest.approx(pred.condition_estimate * EPS, rel=1e-12)


def test_auto_and_square_root_in_double_never_warn_on_the_same_stream(paper_outputs):
    for method in ("auto", "square_root"):
        pred = onlinekf.OnlinePredictor(1, method=method)
        caught, epochs = feed(pred, paper_outputs)
        assert caught == [], method
        assert not any(e[3] for e in epochs)
        # square-root bound sqrt(cond) eps: far below the limit in double.
        assert 0 < pred.rounding_error_bound < 1e-6, (method, pred.rounding_error_bound)


def test_the_warning_is_once_per_object_also_through_predict_sequence(paper_outputs):
    pred = onlinekf.OnlinePredictor(1, method="sherman_morrison")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pred.predict_sequence(paper_outputs[: N // 2])
        pred.predict_sequence(paper_outputs[N // 2 :])
        n_first = len(caught)
        copy = pickle.loads(pickle.dumps(pred))  # a new object: warns anew at its next update
        assert copy.precision_exhausted
        copy.update(0.0)
        pred.update(0.0)
    assert n_first == 1
    assert len(caught) == 2
    assert all(issubclass(w.category, RuntimeWarning) for w in caught)


def test_the_warning_can_be_made_an_error_and_the_status_is_readable_in_the_warm_up():
    pred = onlinekf.OnlinePredictor(1)
    assert pred.rounding_error_bound == 0.0 and not pred.precision_exhausted
    sm = onlinekf.OnlinePredictor(1, method="sherman_morrison")
    Y = onlinekf.paper_system().simulate(N, seed=SEED)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(RuntimeWarning, match="precision"):
            sm.predict_sequence(Y)


@pytest.mark.parametrize("kind", ["multi_step", "input"])
def test_the_other_predictors_warn_too(kind):
    # The multi-step predictor on the paper's system without inputs (with
    # white inputs through B the regressors are better conditioned: its
    # bound stays at 0.005 by N = 5e4 on this seed).
    U = np.random.default_rng(3).standard_normal((N, 1))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if kind == "multi_step":
            pred = onlinekf.MultiStepPredictor(1, 2, method="sherman_morrison")
            pred.predict_sequence(onlinekf.paper_system().simulate(N, seed=SEED))
        else:
            Y = onlinekf.paper_system_with_input().simulate(N, seed=SEED, u=U)
            pred = onlinekf.InputPredictor(1, 1, method="sherman_morrison")
            pred.predict_sequence(Y, U)
    assert pred.precision_exhausted
    assert len([w for w in caught if issubclass(w.category, RuntimeWarning)]) == 1
