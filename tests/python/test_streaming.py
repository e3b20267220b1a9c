"""The streaming fast path of the predictors' predict() / update(): a Python float for m = 1,
a float64 array read in place, a reusable output array -- the same numbers as the batch
predict_sequence (itself checked against independent references elsewhere), and the same
errors as the general path, with the predictor left unchanged."""

from __future__ import annotations

import numpy as np
import pytest

import onlinekf


def _paper(n, seed):
    return onlinekf.paper_system().simulate(n, seed=seed)


def test_float_and_out_stream_the_batch_numbers_bit_for_bit():
    Y = _paper(400, 1)
    ref = onlinekf.OnlinePredictor(1, t_init=20).predict_sequence(Y)
    p = onlinekf.OnlinePredictor(1, t_init=20)
    out = np.empty(1)
    streamed = np.empty((len(Y), 1))
    for k, v in enumerate(Y[:, 0].tolist()):  # Python floats
        got = p.predict(out)
        assert got is (None if k < 20 else out)
        streamed[k] = out  # NaN in the warm-up
        p.update(v)
    np.testing.assert_array_equal(streamed, ref)
    # A float64 row read in place, and np.float64 (a float subclass), give the same.
    q = onlinekf.OnlinePredictor(1, t_init=20)
    for k, row in enumerate(Y):
        q.update(row if k % 2 else np.float64(row[0]))
    assert np.array_equal(q.predict(), p.predict()) and np.array_equal(q.G, p.G)


def test_multi_step_out_and_input_predictor_floats():
    Y = _paper(300, 2)
    ref = onlinekf.MultiStepPredictor(1, 2, t_init=30).predict_sequence(Y)
    p = onlinekf.MultiStepPredictor(1, 2, t_init=30)
    out = np.empty((3, 1))
    for k, v in enumerate(Y[:, 0].tolist()):
        p.predict(out)
        np.testing.assert_array_equal(out, ref[k])
        p.update(v)
    system = onlinekf.paper_system_with_input()
    U = np.random.default_rng(2).standard_normal((300, 1))
    Yu = system.simulate(300, seed=2, u=U)
    ref = onlinekf.InputPredictor(1, 1, t_init=20).predict_sequence(Yu, U)
    p = onlinekf.InputPredictor(1, 1, t_init=20)
    out = np.empty(1)
    for k in range(300):
        p.predict(out)
        np.testing.assert_array_equal(out, ref[k])
        p.update(float(Yu[k, 0]), float(U[k, 0]))


BAD_OUT = [
    (np.empty(2), "wrong length"),
    (np.empty((1, 1)), "2-D for a vector"),
    (np.empty(1, dtype=np.float32), "float32"),
    ([0.0], "a list"),
    (np.frombuffer(b"\0" * 8), "read-only"),
]


@pytest.mark.parametrize(("out", "label"), BAD_OUT, ids=[label for _, label in BAD_OUT])
def test_a_bad_out_is_a_value_error_naming_it(out, label):
    p = onlinekf.OnlinePredictor(1, t_init=20)
    p.predict_sequence(_paper(30, 3))
    before = p.predict()
    with pytest.raises(ValueError, match=r"^out must be a writeable C-contiguous float64 array of shape \(1,\)"):
        p.predict(out)
    assert np.array_equal(p.predict(), before) and p.n_observed == 30
    m = onlinekf.MultiStepPredictor(1, 2, t_init=30)
    for wrong in (np.empty(3), np.empty((3, 2))[:, :1]):  # 1-D; (3, 1) but not contiguous
        with pytest.raises(ValueError, match=r"^out must be .* of shape \(3, 1\)"):
            m.predict(wrong)


@pytest.mark.parametrize(("bad", "match"), [
    (float("nan"), r"^y has a NaN or infinite entry"),
    (float("inf"), r"^y has a NaN or infinite entry"),
    (np.array([np.nan]), r"^y has a NaN or infinite entry"),
    (1e300, r"y\b.*larger"),  # beyond max_observation: the C++ check
    (np.array([1.0, 2.0]), r"^y must have shape \(1,\)"),
])
def test_a_bad_fast_y_is_the_general_paths_error_and_changes_nothing(bad, match):
    Y = _paper(60, 4)
    p = onlinekf.OnlinePredictor(1, t_init=20)
    p.predict_sequence(Y[:40])
    before, G = p.predict(), p.G
    with pytest.raises(ValueError, match=match):
        p.update(bad)
    assert p.n_observed == 40 and np.array_equal(p.predict(), before) and np.array_equal(p.G, G)
    np.testing.assert_array_equal(p.predict_sequence(Y[40:]),
                                  onlinekf.OnlinePredictor(1, t_init=20).predict_sequence(Y)[40:])


def test_a_float_for_two_outputs_and_a_bad_input_are_refused():
    p = onlinekf.OnlinePredictor(2)
    with pytest.raises(ValueError, match=r"^y must have shape \(2,\)"):
        p.update(1.0)
    q = onlinekf.InputPredictor(1, 1)
    with pytest.raises(ValueError, match=r"^u has a NaN or infinite entry"):
        q.update(1.0, float("nan"))
    assert q.n_observed == 0


def test_auto_condition_threshold_is_the_default_and_read_only():
    for p in (onlinekf.OnlinePredictor(1), onlinekf.MultiStepPredictor(1, 2), onlinekf.InputPredictor(1, 1)):
        # The documented default, 0.01 / machine epsilon, from numpy's epsilon.
        assert p.auto_condition_threshold == pytest.approx(0.01 / np.finfo(np.float64).eps, rel=1e-15)
        with pytest.raises(AttributeError):
            p.auto_condition_threshold = 1.0
