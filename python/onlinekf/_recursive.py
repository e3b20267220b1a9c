"""The recursive multi-step forecast with inputs that the river and sktime adapters share."""

from __future__ import annotations

import copy


def recursive_forecast(predictor, inputs, fallback) -> list:
    """Steps 1 ... len(inputs) + 1: the first from `predictor` as it is, each next one from a
    copy fed its own previous forecast and the input of that step; `fallback` in the warm-up.
    The caller's predictor is left as it was."""
    out = []
    for j in range(len(inputs) + 1):
        if j == 1:
            predictor = copy.copy(predictor)
        if j > 0:
            predictor.update(out[-1], inputs[j - 1])
        prediction = predictor.predict()
        out.append(fallback if prediction is None else prediction)
    return out
