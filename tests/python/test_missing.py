"""What a missing observation (a NaN row) means in predict_sequence.

The policy under test, for OnlinePredictor, MultiStepPredictor,
InputPredictor and SteadyStateKalmanFilter (with and without inputs and
horizon):

* missing="error" (default): a NaN raises ValueError naming the array, row
  and column, and the object is exactly as before the call -- the whole input
  is checked before any row is consumed;
* missing="skip": a row with a NaN (in Y, or in U with inputs) is not
  consumed; its output row is the prediction made from the rows before it,
  time does not advance, and the row index is recorded in `gaps`;
* an infinite entry is always an error.

Expected values: the same object run on the rows that are kept (the
definition of "not consumed"), with the output of each skipped row taken
from the prediction that precedes it; np.flatnonzero of the NaN mask for
`gaps`.
"""

from __future__ import annotations

import numpy as np
import pytest
import support

import onlinekf

N = 120
SYSTEM = support.stable_two_output(with_input=True)
U = np.random.default_rng(17).standard_normal((N, 1))
Y = SYSTEM.simulate(N, seed=19, u=U)

# name -> (factory, run(obj, Y, U, **kwargs), uses U)
CASES = {
    "OnlinePredictor": (lambda: onlinekf.OnlinePredictor(2, beta=1.0, t_init=20), lambda o, y, u, **kw: o.predict_sequence(y, **kw), False),
    "MultiStepPredictor": (lambda: onlinekf.MultiStepPredictor(2, 2, beta=1.0, t_init=20), lambda o, y, u, **kw: o.predict_sequence(y, **kw), False),
    "InputPredictor": (lambda: onlinekf.InputPredictor(2, 1, beta=1.0, t_init=20), lambda o, y, u, **kw: o.predict_sequence(y, u, **kw), True),
    "Kalman": (lambda: onlinekf.SteadyStateKalmanFilter(SYSTEM), lambda o, y, u, **kw: o.predict_sequence(y, **kw), False),
    "Kalman u": (lambda: onlinekf.SteadyStateKalmanFilter(SYSTEM), lambda o, y, u, **kw: o.predict_sequence(y, u=u, **kw), True),
    "Kalman horizon": (lambda: onlinekf.SteadyStateKalmanFilter(SYSTEM), lambda o, y, u, **kw: o.predict_sequence(y, horizon=2, **kw), False),
}
NAMES = list(CASES)


def state_of(obj):
    """What must not change when a call is rejected."""
    state = {"n_observed": obj.n_observed, "gaps": obj.gaps.tolist(), "predict": obj.predict()}
    if hasattr(obj, "G"):
        state["G"] = obj.G
    if hasattr(obj, "G_in"):
        state["G_in"] = obj.G_in
    return state


def assert_same_state(a, b):
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], np.ndarray) or a[key] is None:
            assert (a[key] is None) == (b[key] is None), key
            if a[key] is not None:
                assert np.array_equal(a[key], b[key]), key
        else:
            assert a[key] == b[key], key


def reference_with_gaps(name, mask):
    """Outputs of a fresh object on the kept rows, spread over all rows.

    Row k of the result is the output the object gives after consuming the
    kept rows before k: the kept run is extended with one extra (dummy) row,
    whose output is the prediction after the last kept row.
    """
    factory, run, _ = CASES[name]
    keep = ~mask
    Yk = np.vstack([Y[keep], np.zeros((1, 2))])
    Uk = np.vstack([U[keep], np.zeros((1, 1))])
    obj = factory()
    outputs = run(obj, Yk, Uk)
    consumed_before = np.concatenate([[0], np.cumsum(keep)[:-1]])
    return outputs[consumed_before], int(keep.sum())


# ---------------------------------------------------------------------------
# missing="error"


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize(("row", "column"), [(0, 0), (17, 1), (N - 31, 0)])  # rows of the second call
def test_a_nan_raises_naming_the_row_and_changes_nothing(name, row, column):
    factory, run, _ = CASES[name]
    obj = factory()
    run(obj, Y[:30], U[:30])
    before = state_of(obj)
    bad = Y[30:].copy()
    bad[row, column] = np.nan
    for kwargs in ({}, {"missing": "error"}):
        with pytest.raises(ValueError, match=rf"^Y has a NaN at row {row}, column {column} \(a missing observation\)"):
            run(obj, bad, U[30:], **kwargs)
        assert_same_state(state_of(obj), before)
    # The rest of the run is that of an object that never saw the bad call.
    rest = run(obj, Y[30:], U[30:])
    clean = run(factory(), Y, U)[30:]
    assert np.array_equal(rest, clean, equal_nan=True)


@pytest.mark.parametrize("name", ["InputPredictor", "Kalman u"])
def test_a_nan_in_the_inputs_raises_naming_them(name):
    factory, run, _ = CASES[name]
    obj = factory()
    bad_u = U.copy()
    bad_u[33, 0] = np.nan
    with pytest.raises(ValueError, match=r"^[Uu] has a NaN at row 33"):
        run(obj, Y, bad_u)
    assert obj.n_observed == 0


# ---------------------------------------------------------------------------
# missing="skip"

GAP_PATTERNS = {
    "one inside an epoch": [47],
    "first row and warm-up end": [0, 19, 20],
    "a run of rows and the last": [60, 61, 62, 63, N - 1],
    "every other row": list(range(30, 90, 2)),
}


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("pattern", list(GAP_PATTERNS))
def test_skipped_rows_are_not_consumed_and_are_recorded(name, pattern):
    factory, run, uses_u = CASES[name]
    rows = GAP_PATTERNS[pattern]
    mask = np.zeros(N, dtype=bool)
    mask[rows] = True
    Yn, Un = Y.copy(), U.copy()
    for i, k in enumerate(rows):
        # A NaN in one entry is enough; with inputs put some of them in U.
        if uses_u and i % 2:
            Un[k, 0] = np.nan
        else:
            Yn[k, i % 2] = np.nan
    obj = factory()
    got = run(obj, Yn, Un, missing="skip")
    expected, kept = reference_with_gaps(name, mask)
    assert got.shape == expected.shape
    assert np.array_equal(got, expected, equal_nan=True)
    assert obj.n_observed == kept == N - len(rows)
    gaps = obj.gaps
    assert gaps.dtype == np.int64 and gaps.ndim == 1
    assert np.array_equal(gaps, np.flatnonzero(mask))
    # A skipped row repeats the prediction of the row after it (nothing was
    # consumed in between), unless it is the last row.
    for k in rows:
        if k + 1 < N and not mask[k + 1]:
            assert np.array_equal(got[k], got[k + 1], equal_nan=True)


@pytest.mark.parametrize("name", NAMES)
def test_gaps_describe_the_last_call(name):
    factory, run, _ = CASES[name]
    obj = factory()
    assert obj.gaps.shape == (0,)
    Yn = Y.copy()
    Yn[[5, 9]] = np.nan
    run(obj, Yn[:50], U[:50], missing="skip")
    assert obj.gaps.tolist() == [5, 9]  # row indices of that call's input
    # A rejected call leaves them; a clean call empties them.
    with pytest.raises(ValueError):
        run(obj, Y[50:] + np.inf, U[50:], missing="skip")
    with pytest.raises(ValueError):
        run(obj, np.where(np.arange(20)[:, None] == 3, np.nan, Y[50:70]), U[50:70])
    assert obj.gaps.tolist() == [5, 9]
    run(obj, Y[50:60], U[50:60], missing="skip")
    assert obj.gaps.tolist() == []
    run(obj, Yn[:10], U[:10], missing="skip")
    assert obj.gaps.tolist() == [5, 9]
    run(obj, Y[60:70], U[60:70])  # missing="error" with no NaN
    assert obj.gaps.tolist() == []
    with pytest.raises(AttributeError):
        obj.gaps = np.zeros(0, dtype=np.int64)


def test_all_rows_missing_consumes_nothing():
    p = onlinekf.OnlinePredictor(2, t_init=20)
    out = p.predict_sequence(np.full((5, 2), np.nan), missing="skip")
    assert np.isnan(out).all() and p.n_observed == 0 and p.gaps.tolist() == [0, 1, 2, 3, 4]


# ---------------------------------------------------------------------------
# always errors


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("missing", ["error", "skip"])
@pytest.mark.parametrize("value", [np.inf, -np.inf])
def test_an_infinite_entry_is_always_an_error(name, missing, value):
    factory, run, _ = CASES[name]
    obj = factory()
    run(obj, Y[:25], U[:25])
    before = state_of(obj)
    bad = Y[25:].copy()
    bad[10, 1] = value
    # With "skip" an earlier NaN does not hide it; with "error" the first
    # problem in row order is reported, so the NaN comes after it.
    bad[5 if missing == "skip" else 15, 0] = np.nan
    with pytest.raises(ValueError, match=r"^Y has an infinite entry at row 10, column 1"):
        run(obj, bad, U[25:], missing=missing)
    assert_same_state(state_of(obj), before)


@pytest.mark.parametrize("name", ["OnlinePredictor", "MultiStepPredictor", "InputPredictor"])
def test_a_too_large_entry_late_in_the_sequence_changes_nothing(name):
    # The predictors refuse |y| above sqrt(max double) * 1e-6 (~1.3e148); a
    # whole sequence is checked before its first row is consumed, so the
    # valid rows before the bad one are not consumed either.
    factory, run, _ = CASES[name]
    obj = factory()
    bad = Y.copy()
    bad[80, 0] = 1e200
    with pytest.raises(ValueError, match=r"^Y has an entry larger than .* at row 80, column 0"):
        run(obj, bad, U)
    assert obj.n_observed == 0 and obj.predict() is None


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("missing", ["ignore", "", "Skip", "raise"])
def test_an_unknown_missing_policy_is_refused(name, missing):
    factory, run, _ = CASES[name]
    obj = factory()
    with pytest.raises(ValueError, match=r"^missing must be 'error' or 'skip'"):
        run(obj, Y, U, missing=missing)
    assert obj.n_observed == 0


def test_streaming_update_still_refuses_nan():
    for obj, args in (
        (onlinekf.OnlinePredictor(2), ([np.nan, 0.0],)),
        (onlinekf.MultiStepPredictor(2, 1), ([np.nan, 0.0],)),
        (onlinekf.InputPredictor(2, 1), ([0.0, 0.0], [np.nan])),
        (onlinekf.SteadyStateKalmanFilter(SYSTEM), ([np.nan, 0.0],)),
    ):
        with pytest.raises(ValueError, match="NaN"):
            obj.update(*args)
        assert obj.n_observed == 0
