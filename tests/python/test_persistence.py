"""State persistence from Python: pickle, to_bytes/from_bytes, save/load.

The reference is the uninterrupted object itself: a restored copy must make
exactly the same predictions (bit for bit) on the rest of the data.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import onlinekf

def _data(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    system = onlinekf.paper_system_with_input()
    u = np.random.default_rng(seed).standard_normal((n, 1))
    return system.simulate(n, seed, u=u), u


def _make(kind: str, method: str):
    if kind == "one":
        return onlinekf.OnlinePredictor(1, method=method)
    if kind == "multi":
        return onlinekf.MultiStepPredictor(1, horizon=2, method=method)
    return onlinekf.InputPredictor(1, 1, method=method)


def _feed(p, Y, U, rows) -> list:
    out = []
    for k in rows:
        pred = p.predict()
        out.append(None if pred is None else np.array(pred))
        if isinstance(p, onlinekf.InputPredictor):
            p.update(Y[k], U[k])
        else:
            p.update(Y[k])
    return out


@pytest.mark.parametrize("kind", ["one", "multi", "input"])
@pytest.mark.parametrize("method", ["auto", "sherman_morrison", "square_root"])
@pytest.mark.parametrize("how", ["pickle", "bytes", "file"])
def test_restored_predictor_continues_bit_for_bit(kind, method, how, tmp_path):
    Y, U = _data(700, 3)
    a = _make(kind, method)
    _feed(a, Y, U, range(300))  # mid-epoch (epochs start at 8 * 2^i)
    if how == "pickle":
        b = pickle.loads(pickle.dumps(a))
    elif how == "bytes":
        b = type(a).from_bytes(a.to_bytes())
    else:
        a.save(tmp_path / "state.bin")
        b = type(a).load(str(tmp_path / "state.bin"))
    assert type(b) is type(a)
    assert (b.n_observed, b.epoch, b.past_horizon) == (a.n_observed, a.epoch, a.past_horizon)
    assert b.to_bytes() == a.to_bytes()
    pa = _feed(a, Y, U, range(300, 700))
    pb = _feed(b, Y, U, range(300, 700))
    for x, y in zip(pa, pb):
        assert np.array_equal(x, y)


def test_kalman_filter_pickles():
    Y, U = _data(80, 4)
    system = onlinekf.paper_system_with_input()
    a = onlinekf.SteadyStateKalmanFilter(system)
    for k in range(40):
        a.update(Y[k], U[k])
    b = pickle.loads(pickle.dumps(a))
    assert b.n_observed == 40
    assert np.array_equal(a.predict_sequence(Y[40:], u=U[40:]), b.predict_sequence(Y[40:], u=U[40:]))


def test_corrupted_truncated_and_foreign_images_raise_value_error(tmp_path):
    Y, _ = _data(100, 5)
    p = onlinekf.OnlinePredictor(1)
    p.predict_sequence(Y)
    image = p.to_bytes()
    for n in range(0, len(image), 7):
        with pytest.raises(ValueError, match="state file"):
            onlinekf.OnlinePredictor.from_bytes(image[:n])
    for i in range(0, len(image), 11):
        bad = bytearray(image)
        bad[i] ^= 0xFF
        with pytest.raises(ValueError, match="state file"):
            onlinekf.OnlinePredictor.from_bytes(bytes(bad))
    with pytest.raises(ValueError, match="OnlinePredictor"):
        onlinekf.MultiStepPredictor.from_bytes(image)
    (tmp_path / "junk.bin").write_bytes(b"not a state file")
    with pytest.raises(ValueError, match="state file"):
        onlinekf.OnlinePredictor.load(tmp_path / "junk.bin")
    with pytest.raises(OSError):
        onlinekf.OnlinePredictor.load(tmp_path / "missing" / "state.bin")
    with pytest.raises(TypeError):
        p.save(42)
