"""onlinekf.river.OnlineKalmanForecaster: river's own estimator checks, river's forecasting
evaluation on its bundled AirlinePassengers, and the forecasts against closed forms."""

from __future__ import annotations

import importlib
import math
import pickle
import sys

import numpy as np
import pytest

import onlinekf

river = pytest.importorskip("river")
from river import datasets, metrics  # noqa: E402

from onlinekf.river import OnlineKalmanForecaster  # noqa: E402


def _river_checks():
    """river's estimator checks: river.checks in recent versions, else river.utils.estimator_checks."""
    try:
        return importlib.import_module("river.checks")
    except ImportError:
        return importlib.import_module("river.utils.estimator_checks")


@pytest.mark.parametrize("params", list(OnlineKalmanForecaster._unit_test_params()), ids=["defaults", "p2"])
def test_passes_rivers_estimator_checks(params):
    checks = _river_checks()
    model = OnlineKalmanForecaster(**params)
    assert not model._unit_test_skips()  # nothing skipped by us
    ran = []
    for check in checks.yield_checks(model):
        check(model.clone())
        ran.append(check.__name__)
    assert {"check_learn_one", "check_forecast", "check_pickling_supports_roundtrip"} <= set(ran)


def _evaluate_module():
    """river.evaluate's forecasting functions (recent river), else river.time_series'."""
    from river import evaluate

    if hasattr(evaluate, "iter_evaluate"):
        return evaluate
    from river import time_series

    return time_series


def test_evaluate_on_airline_passengers_scores_the_multi_step_forecasts():
    horizon = 12
    evaluate = _evaluate_module()
    result = evaluate.evaluate(datasets.AirlinePassengers(), OnlineKalmanForecaster(), metrics.MAE(), horizon=horizon)
    # The same MAE per step, by hand, following river's procedure: iter_evaluate learns
    # y_0 ... y_{h-1}, then for k = h ... N-1-h forecasts after learning y_0 ... y_{k-1},
    # scores the forecast list against y_{k+1} ... y_{k+h} (river's pairing: one step past
    # the next value), and learns y_k.  The forecasts are rows of a MultiStepPredictor of
    # horizon h - 1 run over the series (rows[k, j] predicts y_{k+j}; warm-up: the last value).
    y = np.array([v for _, v in datasets.AirlinePassengers()], dtype=float)
    rows = onlinekf.MultiStepPredictor(1, horizon - 1).predict_sequence(y)[:, :, 0]
    errors, naive = np.zeros((0, horizon)), np.zeros((0, horizon))
    for k in range(horizon, len(y) - horizon):
        forecast = rows[k] if not np.isnan(rows[k, 0]) else np.full(horizon, y[k - 1])
        errors = np.vstack([errors, np.abs(forecast - y[k + 1: k + 1 + horizon])])
        naive = np.vstack([naive, np.abs(y[k - 1] - y[k + 1: k + 1 + horizon])])
    got = [m.get() for m in result.metrics]
    np.testing.assert_allclose(got, errors.mean(axis=0), rtol=1e-12)
    # A bound that a broken adapter (e.g. forecasts of the wrong step) fails: it beats
    # repeating the last value, scored the same way (measured: MAE 29.9 against 48.9 on
    # average over the 12 steps; the series and the predictor are deterministic).
    assert np.mean(got) < 0.8 * naive.mean()


def test_iter_evaluate_yields_a_forecast_list_per_step():
    evaluate = _evaluate_module()
    steps = list(evaluate.iter_evaluate(datasets.AirlinePassengers(), OnlineKalmanForecaster(), metrics.MAE(),
                                        horizon=3))
    assert len(steps) == 144 - 2 * 3 + 1 - 1
    for _, _, y_pred, _ in steps:
        assert isinstance(y_pred, list) and len(y_pred) == 3 and all(isinstance(v, float) for v in y_pred)


def test_forecast_before_learning_and_in_the_warm_up():
    model = OnlineKalmanForecaster(t_init=10)
    assert model.forecast(3) == [0.0, 0.0, 0.0]
    for v in (1.0, 2.0, 4.0):
        model.learn_one(v)
    assert model.forecast(2) == [4.0, 4.0]  # persistence in the warm-up


def test_horizon_grows_on_demand_and_replays_the_observations():
    y = onlinekf.paper_system().simulate(400, seed=3)[:, 0]
    model = OnlineKalmanForecaster()
    for v in y:
        model.learn_one(float(v))
    ref1 = onlinekf.MultiStepPredictor(1, 0)
    ref1.predict_sequence(y)
    assert model.forecast(1) == [float(ref1.predict()[0, 0])]
    ref4 = onlinekf.MultiStepPredictor(1, 3)
    ref4.predict_sequence(y)
    assert model.forecast(4) == ref4.predict()[:, 0].tolist()
    assert model._predictor.horizon == 3
    assert model.forecast(2) == ref4.predict()[:2, 0].tolist()  # never shrinks


def _first_order_series(n, a=0.8, b=1.5, seed=0):
    """y_{t+1} = a y_t + b u_t exactly (no noise): the input predictor with p = 1 learns (a, b)."""
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(n + 3)
    y = np.zeros(n)
    for t in range(n - 1):
        y[t + 1] = a * y[t] + b * u[t]
    return y, u


def test_exogenous_features_run_the_input_predictor_and_forecast_recursively():
    a, b = 0.8, 1.5
    y, u = _first_order_series(3000, a, b)
    model = OnlineKalmanForecaster(past_horizon=1, lam=1e-6)
    for t in range(len(y)):
        model.learn_one(float(y[t]), {"u": float(u[t]), "when": "a date, ignored"})
    assert model._keys == ["u"]
    xs = [{"u": float(u[len(y) + j])} for j in range(3)]
    got = model.forecast(4, xs)
    # Closed form: y~_{t+1} = a y_t + b u_t, then y~_{t+j+1} = a y~_{t+j} + b xs[j - 1].
    expected, last = [], a * y[-1] + b * u[len(y) - 1]
    expected.append(last)
    for j in range(3):
        last = a * last + b * xs[j]["u"]
        expected.append(last)
    np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-6)
    # The one-step forecast is the input predictor's own prediction.
    ref = onlinekf.InputPredictor(1, 1, past_horizon=1, lam=1e-6)
    ref.predict_sequence(y, u[: len(y)])
    assert got[0] == float(ref.predict()[0])
    # A forecast does not change what the model learnt.
    before = pickle.dumps(model)
    model.forecast(4, xs)
    assert pickle.dumps(model) == before


def test_bad_input_is_a_value_error_that_changes_nothing():
    model = OnlineKalmanForecaster()
    model.learn_one(1.0, {"u": 0.5})
    before = pickle.dumps(model)
    for y, x, match in ((2.0, {"v": 1.0}, r"^x lacks the feature 'u'"),
                        (2.0, {"u": "high"}, r"^x\['u'\] must be a real number"),
                        (2.0, None, r"^x must hold the features \['u'\]"),
                        (math.nan, {"u": 1.0}, r"^y\b")):
        with pytest.raises(ValueError, match=match):
            model.learn_one(y, x)
        assert pickle.dumps(model) == before
    with pytest.raises(ValueError, match=r"^horizon must be a positive integer"):
        model.forecast(0)
    with pytest.raises(ValueError, match=r"^xs must hold the features of the next 2 steps"):
        model.forecast(3, [{"u": 1.0}])
    with pytest.raises(ValueError, match=r"beta must be positive"):
        OnlineKalmanForecaster(beta=-1.0)
    first = OnlineKalmanForecaster()
    with pytest.raises(ValueError, match=r"^y\b"):
        first.learn_one(math.inf, {"u": 1.0})
    assert first._keys is None and first._predictor is None  # the first call fixes nothing when it fails


def test_import_without_river_names_the_extra(monkeypatch):
    for name in [n for n in sys.modules if n == "river" or n.startswith("river.")]:
        monkeypatch.setitem(sys.modules, name, None)  # as if river were not installed
    monkeypatch.delitem(sys.modules, "onlinekf.river")
    with pytest.raises(ImportError, match=r"onlinekf.river needs the 'river' extra: pip install onlinekf\[river\]"):
        importlib.import_module("onlinekf.river")
