"""onlinekf as a river forecaster (the ``river`` extra): ``OnlineKalmanForecaster`` adapts the
online predictors to ``river.time_series.base.Forecaster`` and computes nothing itself."""

from __future__ import annotations

import numbers
from array import array

try:
    from river.time_series.base import Forecaster
except ImportError as error:  # pragma: no cover - exercised with river hidden
    raise ImportError("onlinekf.river needs the 'river' extra: pip install onlinekf[river]") from error

import numpy as np

from . import _core
from ._recursive import recursive_forecast

__all__ = ["OnlineKalmanForecaster"]


def _inputs(keys: list, x: dict, name: str) -> list:
    """The input vector u_t: the features `keys` of x, in that order."""
    missing = [key for key in keys if key not in x]
    if missing:
        raise ValueError(f"{name} lacks the feature {missing[0]!r} (the features are fixed at the first "
                         f"learn_one: {keys})")
    bad = [key for key in keys if not isinstance(x[key], numbers.Real)]
    if bad:
        raise ValueError(f"{name}[{bad[0]!r}] must be a real number, got {x[bad[0]]!r}")
    return [x[key] for key in keys]


class OnlineKalmanForecaster(Forecaster):
    """Online learning of the Kalman filter (Tsiamis & Pappas) as a river forecaster.

    Without features, ``forecast(h)`` is a ``MultiStepPredictor``'s direct forecast (a longer
    horizon than before rebuilds it with f = h - 1 and replays the observations).  The numeric
    entries of ``x`` (keys fixed at the first ``learn_one``) are the input u_t of an
    ``InputPredictor``; ``forecast(h, xs)`` then feeds a copy of it its own forecasts and
    ``xs[0] ... xs[h - 2]``.  In the warm-up a forecast repeats the last observation (0.0
    before any).  Parameters as in ``onlinekf.OnlinePredictor``.  Example: ``evaluate(
    river.datasets.AirlinePassengers(), OnlineKalmanForecaster(), river.metrics.MAE(), horizon=12)``.
    """

    def __init__(self, beta: float = 2.0, lam: float = 1.0, t_init: int | None = None,
                 past_horizon: int | None = None, method: str = "auto"):
        self.beta, self.lam, self.t_init, self.past_horizon, self.method = beta, lam, t_init, past_horizon, method
        _core.OnlinePredictor(1, **self._options())  # a bad option is a ValueError now, not at the first call
        self._keys: list | None = None  # the numeric features of x (None until the first learn_one)
        self._predictor = None  # MultiStepPredictor(1, f) or InputPredictor(1, q), made at the first learn_one
        self._history = array("d")  # the observations, replayed when the horizon grows (no inputs)
        self._last = 0.0  # the last observation: the forecast of the warm-up

    def _options(self) -> dict:
        return {key: getattr(self, key) for key in ("beta", "lam", "t_init", "past_horizon", "method")}

    def learn_one(self, y: float, x: dict | None = None) -> None:
        """Consume y_t (and the features x_t); ValueError, changing nothing, for bad input."""
        predictor, keys = self._predictor, self._keys
        if keys is None:  # the first call fixes the inputs (kept only if it succeeds)
            keys = sorted((k for k, v in (x or {}).items() if isinstance(v, numbers.Real)), key=str)
            predictor = (_core.InputPredictor(1, len(keys), **self._options()) if keys
                         else _core.MultiStepPredictor(1, 0, **self._options()))
        if keys:
            if x is None:
                raise ValueError(f"x must hold the features {keys} (fixed at the first learn_one)")
            predictor.update(y, _inputs(keys, x, "x"))
        else:
            predictor.update(y)  # ValueError, changing nothing, for a bad y
            self._history.append(y)
        self._predictor, self._keys, self._last = predictor, keys, float(y)

    def forecast(self, horizon: int, xs: list[dict] | None = None) -> list[float]:
        """Forecasts of y_{t+1} ... y_{t+horizon}, a list of floats; changes nothing learnt."""
        if isinstance(horizon, bool) or not isinstance(horizon, numbers.Integral) or horizon < 1:
            raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
        if self._predictor is None:
            return [self._last] * horizon
        if self._keys:
            if horizon > 1 and (xs is None or len(xs) < horizon - 1):
                raise ValueError(f"xs must hold the features of the next {horizon - 1} steps (at least horizon - 1 "
                                 f"dicts), got {0 if xs is None else len(xs)}")
            inputs = [_inputs(self._keys, xs[j], f"xs[{j}]") for j in range(horizon - 1)]  # all checked first
            return [float(y[0]) for y in recursive_forecast(self._predictor, inputs, np.array([self._last]))]
        if self._predictor.horizon < horizon - 1:  # grow the horizon and replay the observations
            grown = _core.MultiStepPredictor(1, horizon - 1, **self._options())
            grown.predict_sequence(np.frombuffer(self._history, dtype=np.float64))
            self._predictor = grown
        prediction = self._predictor.predict()
        return [self._last] * horizon if prediction is None else prediction[:horizon, 0].tolist()

    @classmethod
    def _unit_test_params(cls):
        yield {}
        yield {"beta": 1.0, "past_horizon": 2, "method": "square_root"}
