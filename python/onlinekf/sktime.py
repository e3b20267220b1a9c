"""onlinekf as an sktime forecaster (the ``sktime`` extra): ``OnlineKalmanForecaster`` adapts the
online predictors to sktime's ``BaseForecaster`` and computes nothing itself."""

from __future__ import annotations

try:
    from sktime.forecasting.base import BaseForecaster
except ImportError as error:  # pragma: no cover - exercised with sktime hidden
    raise ImportError("onlinekf.sktime needs the 'sktime' extra: pip install onlinekf[sktime]") from error

import numpy as np
import pandas as pd

from . import _core
from ._pandas import _values
from ._recursive import recursive_forecast

__all__ = ["OnlineKalmanForecaster"]


class OnlineKalmanForecaster(BaseForecaster):
    """Online learning of the Kalman filter (Tsiamis & Pappas) as an sktime forecaster.

    Without X, a ``MultiStepPredictor`` of f + 1 = the largest step of the ``fh`` given to
    ``fit`` (a longer one at ``predict`` replays the observations into a temporary predictor).
    With X (the input u_t acting on y_{t+1} onward), an ``InputPredictor``: ``predict(fh, X)``
    feeds a copy of it its own predictions and the rows of X after the cutoff.  ``update``
    continues the online predictor with the new rows: nothing is re-fitted.  In the warm-up a
    prediction repeats the last observation.  Parameters as in ``onlinekf.OnlinePredictor``.

    >>> from sktime.datasets import load_airline
    >>> from onlinekf.sktime import OnlineKalmanForecaster
    >>> y = load_airline()
    >>> y_pred = OnlineKalmanForecaster().fit(y[:-12], fh=range(1, 13)).predict()
    """

    _tags = {
        "authors": ["onlinekf developers"],
        "maintainers": ["onlinekf developers"],
        "python_dependencies": None,
        "y_inner_mtype": "pd.DataFrame",
        "X_inner_mtype": "pd.DataFrame",
        "capability:multivariate": True,
        "capability:exogenous": True,
        "capability:insample": False,
        "capability:pred_int": False,
        "capability:pred_int:insample": False,
        "capability:missing_values": False,
        "capability:non_contiguous_X": False,
        "capability:categorical_in_X": False,
        "capability:update": True,
        "requires-fh-in-fit": False,
        "X-y-must-have-same-index": True,
        "fit_is_empty": False,
    }

    def __init__(self, beta=2.0, lam=1.0, t_init=None, past_horizon=None, method="auto"):
        self.beta, self.lam, self.t_init, self.past_horizon, self.method = beta, lam, t_init, past_horizon, method
        super().__init__()

    def _options(self) -> dict:
        return {key: getattr(self, key) for key in ("beta", "lam", "t_init", "past_horizon", "method")}

    def _fit(self, y, X, fh):
        self._with_inputs, m = X is not None and X.shape[1] > 0, y.shape[1]
        if self._with_inputs:
            self.predictor_ = _core.InputPredictor(m, X.shape[1], **self._options())
        else:
            steps = fh.to_relative(self.cutoff).to_numpy() if fh is not None else np.array([1])
            self.predictor_ = _core.MultiStepPredictor(m, int(max(steps.max(), 1)) - 1, **self._options())
        self._columns, self._history, self._last_index = y.columns, [], None  # history: replayed for a longer fh
        return self._update(y, X)

    def _update(self, y, X=None, update_params=True):
        # rows already consumed are not consumed again
        new = np.ones(len(y), dtype=bool) if self._last_index is None else y.index > self._last_index
        if not new.any():
            return self
        Y = y.to_numpy(dtype=np.float64)[new]
        if self._with_inputs:
            if X is None:
                raise ValueError("X must be given to update: the forecaster was fitted with X")
            self.predictor_.predict_sequence(Y, _values(X.loc[y.index[new]], "X"))
        else:
            self.predictor_.predict_sequence(Y)
            self._history.append(Y)
        self._last, self._last_index = Y[-1].copy(), y.index[new][-1]
        return self

    def _predict(self, fh, X):
        steps = fh.to_relative(self.cutoff).to_numpy().astype(int)
        h = int(steps.max())
        if self._with_inputs:  # steps 2 ... h from a copy fed its own predictions and the rows of X after the cutoff
            future = X.loc[X.index > self._last_index] if X is not None else None
            if h > 1 and (future is None or len(future) < h - 1):
                raise ValueError(f"X must hold the exogenous rows of the {h - 1} steps after the cutoff before the "
                                 f"last step of fh (contiguous), got {0 if future is None else len(future)}")
            U = _values(future.iloc[: h - 1], "X") if h > 1 else []
            forecasts = np.array(recursive_forecast(self.predictor_, U, self._last))
        else:
            predictor = self.predictor_
            if predictor.horizon < h - 1:  # a temporary predictor of the longer horizon
                predictor = _core.MultiStepPredictor(len(self._columns), h - 1, **self._options())
                predictor.predict_sequence(np.concatenate(self._history))
            prediction = predictor.predict()
            forecasts = np.tile(self._last, (h, 1)) if prediction is None else prediction[:h]
        return pd.DataFrame(forecasts[steps - 1], index=fh.to_absolute_index(self.cutoff), columns=self._columns)

    @classmethod
    def get_test_params(cls, parameter_set="default"):
        """Parameter sets for sktime's estimator checks."""
        return [{}, {"beta": 1.0, "past_horizon": 2, "method": "square_root"}]
