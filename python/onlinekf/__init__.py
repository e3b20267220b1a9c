"""onlinekf: online learning of the Kalman filter with logarithmic regret (Algorithm 1 of Tsiamis &
Pappas, IEEE TAC 2023, with Section VI's ``MultiStepPredictor`` and ``InputPredictor``).

The compiled core (``onlinekf._core``) does the loops and checks the arguments; this package adds the
Monte Carlo runner, pandas support and plotting (``onlinekf.plotting``, the only module importing matplotlib).
"""

from ._core import (
    AggregatedPredictor, InputMode, InputPredictor, LinearSystem, MonteCarloInputs, MonteCarloOptions,
    MultiStepPredictor, OnlinePredictor, OnlinePredictorBank, PredictorKind, PredictorSpec, SteadyStateKalmanFilter,
    __version__, input_markov_parameters, lqr_gain, markov_parameters, paper_system, paper_system_with_input, regret,
    set_simd_level, simd_level, simd_levels, solve_dare, stable_two_output_system,
)
from ._experiments import MonteCarloResult, monte_carlo
from ._pandas import accept_pandas as _accept_pandas

# Every predict_sequence takes and returns pandas objects too (onlinekf._pandas).
for _cls, _inputs in ((OnlinePredictor, None), (MultiStepPredictor, None), (InputPredictor, "U"),
                      (AggregatedPredictor, None), (SteadyStateKalmanFilter, "u")):
    _accept_pandas(_cls, _inputs)
del _cls, _inputs

__all__ = [
    "AggregatedPredictor", "InputMode", "InputPredictor", "LinearSystem", "MonteCarloInputs", "MonteCarloOptions",
    "MonteCarloResult", "MultiStepPredictor", "OnlinePredictor", "OnlinePredictorBank", "PredictorKind",
    "PredictorSpec", "SteadyStateKalmanFilter", "__version__", "input_markov_parameters", "lqr_gain",
    "markov_parameters", "monte_carlo", "paper_system", "paper_system_with_input", "regret", "set_simd_level",
    "simd_level", "simd_levels", "solve_dare", "stable_two_output_system",
]
