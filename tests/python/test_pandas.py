"""pandas in and out of every predict_sequence (onlinekf._pandas): the same numbers as the
numpy path (which the other test files check against independent references), with the
input's type, index (a DatetimeIndex and its freq), name and columns kept."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import onlinekf

pd = pytest.importorskip("pandas")


def _dates(n):
    return pd.date_range("2024-01-01", periods=n, freq="h", name="time")


def test_series_in_series_out_with_the_datetime_index():
    y = onlinekf.paper_system().simulate(300, seed=1)[:, 0]
    s = pd.Series(y, index=_dates(300), name="level")
    got = onlinekf.OnlinePredictor(1, t_init=20).predict_sequence(s)
    ref = onlinekf.OnlinePredictor(1, t_init=20).predict_sequence(y)
    assert isinstance(got, pd.Series)
    assert got.name == "level"
    assert isinstance(got.index, pd.DatetimeIndex) and got.index.equals(s.index) and got.index.freq == s.index.freq
    assert got.index.name == "time"
    np.testing.assert_array_equal(got.to_numpy(), ref[:, 0])


def test_dataframe_in_dataframe_out_with_its_columns():
    Y = onlinekf.stable_two_output_system().simulate(200, seed=2)
    df = pd.DataFrame(Y, index=_dates(200), columns=pd.Index(["north", "south"], name="sensor"))
    got = onlinekf.OnlinePredictor(2, t_init=20).predict_sequence(df)
    ref = onlinekf.OnlinePredictor(2, t_init=20).predict_sequence(Y)
    assert isinstance(got, pd.DataFrame)
    assert list(got.columns) == ["north", "south"] and got.columns.name == "sensor"
    assert got.index.equals(df.index)
    np.testing.assert_array_equal(got.to_numpy(), ref)


def test_multi_step_is_a_dataframe_with_step_and_output_columns():
    Y = onlinekf.stable_two_output_system().simulate(200, seed=3)
    df = pd.DataFrame(Y, index=_dates(200), columns=["a", "b"])
    got = onlinekf.MultiStepPredictor(2, 3, t_init=30).predict_sequence(df)
    ref = onlinekf.MultiStepPredictor(2, 3, t_init=30).predict_sequence(Y)  # (N, 4, 2)
    assert isinstance(got.columns, pd.MultiIndex) and list(got.columns.names) == ["step", "output"]
    assert list(got.columns) == [(j, c) for j in range(4) for c in ("a", "b")]
    assert got.index.equals(df.index)
    for j in range(4):
        for i, c in enumerate("ab"):
            np.testing.assert_array_equal(got[(j, c)].to_numpy(), ref[:, j, i])
    np.testing.assert_array_equal(got[2].to_numpy(), ref[:, 2, :])  # out[j]: the DataFrame of step j
    # A Series: the output level holds its name.
    s = pd.Series(Y[:, 0], index=_dates(200), name="a")
    one = onlinekf.MultiStepPredictor(1, 2, t_init=30).predict_sequence(s)
    assert list(one.columns) == [(0, "a"), (1, "a"), (2, "a")]
    np.testing.assert_array_equal(one.to_numpy(),
                                  onlinekf.MultiStepPredictor(1, 2, t_init=30).predict_sequence(Y[:, 0])[:, :, 0])


def test_input_predictor_takes_inputs_with_the_same_index():
    system = onlinekf.paper_system_with_input()
    U = np.random.default_rng(4).standard_normal((300, 1))
    Y = system.simulate(300, seed=4, u=U)
    y, u = pd.Series(Y[:, 0], index=_dates(300), name="y"), pd.DataFrame(U, index=_dates(300), columns=["u"])
    ref = onlinekf.InputPredictor(1, 1, t_init=20).predict_sequence(Y, U)[:, 0]
    for args, kwargs in (((u,), {}), ((), {"U": u}), ((U,), {}), ((u["u"],), {})):
        got = onlinekf.InputPredictor(1, 1, t_init=20).predict_sequence(y, *args, **kwargs)
        assert isinstance(got, pd.Series) and got.index.equals(y.index)
        np.testing.assert_array_equal(got.to_numpy(), ref)
    # numpy Y with pandas U: numpy out.
    got = onlinekf.InputPredictor(1, 1, t_init=20).predict_sequence(Y, u)
    assert isinstance(got, np.ndarray)
    np.testing.assert_array_equal(got[:, 0], ref)
    # Rows are matched by position, so a different index is refused (nothing consumed).
    p = onlinekf.InputPredictor(1, 1, t_init=20)
    shifted = u.set_axis(_dates(301)[1:])
    with pytest.raises(ValueError, match=r"^U must have the index of Y"):
        p.predict_sequence(y, shifted)
    assert p.n_observed == 0


def test_kalman_filter_keeps_the_index_with_inputs_and_horizon():
    system = onlinekf.paper_system()
    Y = system.simulate(100, seed=5)
    s = pd.Series(Y[:, 0], index=_dates(100), name="y")
    got = onlinekf.SteadyStateKalmanFilter(system).predict_sequence(s, horizon=2)
    ref = onlinekf.SteadyStateKalmanFilter(system).predict_sequence(Y, horizon=2)
    assert list(got.columns) == [(0, "y"), (1, "y"), (2, "y")] and got.index.equals(s.index)
    np.testing.assert_array_equal(got.to_numpy(), ref[:, :, 0])
    with_b = onlinekf.paper_system_with_input()
    U = np.random.default_rng(5).standard_normal((100, 1))
    Yu = with_b.simulate(100, seed=5, u=U)
    got = onlinekf.SteadyStateKalmanFilter(with_b).predict_sequence(pd.Series(Yu[:, 0], index=_dates(100)),
                                                                   u=pd.DataFrame(U, index=_dates(100)))
    np.testing.assert_array_equal(got.to_numpy(),
                                  onlinekf.SteadyStateKalmanFilter(with_b).predict_sequence(Yu, u=U)[:, 0])


def test_missing_values_of_pandas_are_nan():
    y = onlinekf.paper_system().simulate(120, seed=6)[:, 0]
    y_nan = y.copy()
    y_nan[[30, 31, 70]] = np.nan
    nullable = pd.Series(y_nan, index=_dates(120), dtype="Float64")  # pd.NA, not NaN
    assert nullable.isna().sum() == 3
    p = onlinekf.OnlinePredictor(1, t_init=20)
    got = p.predict_sequence(nullable, missing="skip")
    q = onlinekf.OnlinePredictor(1, t_init=20)
    ref = q.predict_sequence(y_nan, missing="skip")
    np.testing.assert_array_equal(got.to_numpy(), ref[:, 0])
    np.testing.assert_array_equal(p.gaps, [30, 31, 70])
    # missing="error" names the row, as for numpy, and consumes nothing.
    r = onlinekf.OnlinePredictor(1, t_init=20)
    with pytest.raises(ValueError, match=r"^Y has a NaN at row 30"):
        r.predict_sequence(nullable)
    assert r.n_observed == 0


def test_non_numeric_columns_are_a_value_error_naming_y():
    df = pd.DataFrame({"a": [1.0, 2.0, 3.0], "b": ["x", "y", "z"]})
    p = onlinekf.OnlinePredictor(2)
    with pytest.raises(ValueError, match=r"^Y must be a real numeric array"):
        p.predict_sequence(df)
    assert p.n_observed == 0
    with pytest.raises(ValueError, match=r"^Y must have shape \(N, 2\)"):  # a Series for m = 2
        p.predict_sequence(df["a"])


def test_docstring_says_so():
    for cls in (onlinekf.OnlinePredictor, onlinekf.MultiStepPredictor, onlinekf.InputPredictor,
                onlinekf.SteadyStateKalmanFilter):
        assert "pandas" in cls.predict_sequence.__doc__ and "Predict each row" in cls.predict_sequence.__doc__


def test_numpy_calls_do_not_import_pandas(subprocess_env):
    code = ("import sys, numpy as np, onlinekf\n"
            "onlinekf.OnlinePredictor(1).predict_sequence(np.zeros(50))\n"
            "onlinekf.InputPredictor(1, 1).predict_sequence(np.zeros(50), U=np.zeros(50))\n"
            "print('pandas' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], env=subprocess_env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stderr
