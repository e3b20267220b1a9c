"""onlinekf.sktime.OnlineKalmanForecaster: sktime's own estimator checks (nothing skipped),
update continuing the online predictor, multivariate y and exogenous X against closed forms."""

from __future__ import annotations

import importlib
import sys
import warnings

import numpy as np
import pytest

import onlinekf

pytest.importorskip("sktime")
import pandas as pd  # noqa: E402
from sktime.utils.estimator_checks import check_estimator  # noqa: E402

from onlinekf.sktime import OnlineKalmanForecaster  # noqa: E402


def test_passes_sktimes_estimator_checks():
    # Every test of sktime's suite for forecasters, on both get_test_params sets; none is
    # skipped by us (tests_to_exclude and fixtures_to_exclude are left empty).  pytest makes
    # warnings errors (pyproject.toml); sktime's own modules call pandas APIs that pandas 3
    # deprecates (measured: sktime 1.3.0's datatypes/_series/_check.py and
    # forecasting/base/_base.py), so only pandas' deprecation warnings raised from sktime's
    # modules are let through -- any from onlinekf still fail the check.
    deprecation = getattr(pd.errors, "PandasDeprecationWarning", DeprecationWarning)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=deprecation, module=r"sktime(\.|$)")
        results = check_estimator(OnlineKalmanForecaster, raise_exceptions=False, verbose=False)
    failed = {name: result for name, result in results.items() if result != "PASSED"}
    assert not failed, failed
    assert len(results) > 100  # the suite did run


def _monthly(values):
    return pd.DataFrame(values, index=pd.period_range("2000-01", periods=len(values), freq="M"),
                        columns=[f"y{i}" for i in range(values.shape[1])] if values.ndim == 2 else None)


def test_fit_predict_are_the_multi_step_predictors_forecasts_and_update_continues_online():
    Y = onlinekf.stable_two_output_system().simulate(500, seed=7)
    y = _monthly(Y)
    fh = [1, 2, 3]
    forecaster = OnlineKalmanForecaster().fit(y.iloc[:300], fh=fh)
    ref = onlinekf.MultiStepPredictor(2, 2)
    ref.predict_sequence(Y[:300])
    got = forecaster.predict()
    assert list(got.columns) == ["y0", "y1"]
    assert list(got.index) == list(pd.period_range("2025-01", periods=3, freq="M"))
    np.testing.assert_array_equal(got.to_numpy(), ref.predict())
    # update consumes the new rows into the same predictor (no re-fit): the forecasts are
    # those of one predictor that saw all 500 rows, bit for bit.
    fitted = forecaster.predictor_
    forecaster._fit = None  # a re-fit would fail
    forecaster.update(y.iloc[300:450])
    forecaster.update(y.iloc[450:])
    assert forecaster.predictor_ is fitted and fitted.n_observed == 500
    ref_all = onlinekf.MultiStepPredictor(2, 2)
    ref_all.predict_sequence(Y)
    np.testing.assert_array_equal(forecaster.predict().to_numpy(), ref_all.predict())
    assert forecaster.get_tag("capability:update") and forecaster.get_tag("capability:multivariate")


def test_a_longer_horizon_at_predict_replays_into_a_temporary_predictor():
    y = pd.Series(onlinekf.paper_system().simulate(300, seed=8)[:, 0], name="level")
    forecaster = OnlineKalmanForecaster().fit(y)  # no fh: f = 0
    ref = onlinekf.MultiStepPredictor(1, 4)
    ref.predict_sequence(y.to_numpy())
    got = forecaster.predict(fh=[2, 5])
    assert isinstance(got, pd.Series) and got.name == "level" and list(got.index) == [301, 304]
    np.testing.assert_array_equal(got.to_numpy(), ref.predict()[[1, 4], 0])
    assert forecaster.predictor_.horizon == 0  # predict left the fitted state alone


def test_exogenous_inputs_forecast_recursively_like_the_closed_form():
    a, b, n = 0.8, 1.5, 3000
    rng = np.random.default_rng(9)
    u = rng.standard_normal(n + 4)
    y = np.zeros(n)
    for t in range(n - 1):
        y[t + 1] = a * y[t] + b * u[t]  # exactly first order: the input predictor (p = 1) learns a, b
    index = pd.RangeIndex(n + 4)
    X = pd.DataFrame({"u": u}, index=index)
    forecaster = OnlineKalmanForecaster(past_horizon=1, lam=1e-6).fit(pd.Series(y), X=X.iloc[:n])
    got = forecaster.predict(fh=[1, 2, 3, 4], X=X.iloc[n:])
    expected, last = [], a * y[-1] + b * u[n - 1]
    for j in range(4):
        expected.append(last)
        last = a * last + b * u[n + j]
    np.testing.assert_allclose(got.to_numpy(), expected, rtol=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match=r"X must hold the exogenous rows of the 3 steps"):
        forecaster.predict(fh=[1, 2, 3, 4], X=X.iloc[n: n + 1])


def test_import_without_sktime_names_the_extra(monkeypatch):
    for name in [n for n in sys.modules if n == "sktime" or n.startswith("sktime.")]:
        monkeypatch.setitem(sys.modules, name, None)  # as if sktime were not installed
    monkeypatch.delitem(sys.modules, "onlinekf.sktime")
    with pytest.raises(ImportError, match=r"onlinekf.sktime needs the 'sktime' extra: pip install onlinekf\[sktime\]"):
        importlib.import_module("onlinekf.sktime")
