"""pandas in and out of every ``predict_sequence``: ``accept_pandas(cls)`` wraps the compiled method
so that pandas observations (and inputs) pass their values to it and its result comes back as Y's
type with Y's index.  The checks, the loop and the errors stay the compiled method's; pandas is
never imported here (objects are recognised by their type's module)."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

__all__ = ["accept_pandas"]

_DOC = """
pandas: Y may be a Series (m = 1) or DataFrame (m columns), the inputs a Series or DataFrame with
Y's index; the result is then of Y's type with Y's index, name or columns.  An (N, f + 1, m) result
is a DataFrame with MultiIndex columns (step, output): column (j, c) predicts column c of y_{k+j}.
"""


def _is_pandas(obj: Any) -> bool:
    """Whether obj is a pandas Series or DataFrame (without importing pandas)."""
    module = type(obj).__module__  # "pandas" (pandas >= 3) or "pandas.core.series" ...
    return module.split(".")[0] == "pandas" and hasattr(obj, "to_numpy") and hasattr(obj, "index")


def _values(obj: Any, name: str) -> np.ndarray:
    """The float64 values of a Series/DataFrame; pandas' missing values (NA, NaT) become NaN."""
    try:
        return obj.to_numpy(dtype=np.float64, na_value=np.nan)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be a real numeric array: {error}") from None


def _wrap(Y: Any, result: np.ndarray) -> Any:
    """result (N, m) or (N, f + 1, m) as Y's pandas type with Y's index and labels."""
    import pandas as pd  # Y is a pandas object, so pandas is installed

    series = isinstance(Y, pd.Series)
    if result.ndim == 2:
        if series:
            return pd.Series(result[:, 0], index=Y.index, name=Y.name)
        return pd.DataFrame(result, index=Y.index, columns=Y.columns)
    labels = pd.Index([Y.name]) if series else Y.columns
    columns = pd.MultiIndex.from_product([range(result.shape[1]), labels], names=["step", labels.name or "output"])
    return pd.DataFrame(result.reshape(len(result), -1), index=Y.index, columns=columns)


def accept_pandas(cls: type, inputs: str | None = None) -> None:
    """Make ``cls.predict_sequence`` accept pandas objects.  ``inputs``: the name of its
    input-sequence argument ("U" or "u"), whose index must then equal Y's."""
    compiled = cls.predict_sequence

    @functools.wraps(compiled)
    def predict_sequence(self, Y, *args, **kwargs):
        args = list(args)
        place, key = (args, 0) if args else (kwargs, inputs)  # where the inputs were passed, if they were
        U = place[key] if inputs is not None and (args or inputs in kwargs) else None
        if _is_pandas(U):
            place[key] = _values(U, inputs)
            if _is_pandas(Y) and not Y.index.equals(U.index):
                raise ValueError(f"{inputs} must have the index of Y (the rows are matched by position)")
        if not _is_pandas(Y):
            return compiled(self, Y, *args, **kwargs)
        return _wrap(Y, compiled(self, _values(Y, "Y"), *args, **kwargs))

    predict_sequence.__doc__ = (compiled.__doc__ or "").rstrip("\n") + "\n" + _DOC
    cls.predict_sequence = predict_sequence
