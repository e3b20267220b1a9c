"""onlinekf: online learning of the Kalman filter with logarithmic regret.

Implements Algorithm 1 of Tsiamis & Pappas, "Online Learning of the Kalman Filter With
Logarithmic Regret" (IEEE TAC 2023): an online predictor that, knowing nothing of the
model, predicts the next observation of a linear Gaussian system with regret against the
Kalman filter that grows only polylogarithmically.  Section VI's extensions are here too:
``MultiStepPredictor`` forecasts f steps ahead and ``InputPredictor`` predicts systems
driven by exogenous (open- or closed-loop) inputs.

The compiled core (``onlinekf._core``) does every loop over time steps and Monte Carlo
runs and checks every argument; this package adds the experiment runner and plotting
(``onlinekf.plotting``, the only module that imports matplotlib).
"""

from ._core import (
    AggregatedPredictor,
    InputMode,
    InputPredictor,
    LinearSystem,
    MonteCarloInputs,
    MonteCarloOptions,
    MultiStepPredictor,
    OnlinePredictor,
    OnlinePredictorBank,
    PredictorKind,
    PredictorSpec,
    SteadyStateKalmanFilter,
    __version__,
    input_markov_parameters,
    lqr_gain,
    markov_parameters,
    paper_system,
    paper_system_with_input,
    regret,
    set_simd_level,
    simd_level,
    simd_levels,
    solve_dare,
    stable_two_output_system,
)
from ._experiments import MonteCarloResult, monte_carlo
from ._pandas import accept_pandas as _accept_pandas

# Every predict_sequence takes and returns pandas objects too (onlinekf._pandas).
for _cls, _inputs in ((OnlinePredictor, None), (MultiStepPredictor, None), (InputPredictor, "U"),
                      (AggregatedPredictor, None), (SteadyStateKalmanFilter, "u")):
    _accept_pandas(_cls, _inputs)
del _cls, _inputs

__all__ = [
    "AggregatedPredictor", "InputMode", "InputPredictor", "LinearSystem", "MonteCarloInputs", "MonteCarloOptions", "MonteCarloResult",
    "MultiStepPredictor", "OnlinePredictor", "OnlinePredictorBank", "PredictorKind", "PredictorSpec", "SteadyStateKalmanFilter",
    "__version__", "input_markov_parameters", "lqr_gain", "markov_parameters", "monte_carlo",
    "paper_system", "paper_system_with_input", "regret", "set_simd_level", "simd_level", "simd_levels", "solve_dare",
    "stable_two_output_system",
]
