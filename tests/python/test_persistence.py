"""State persistence from Python: pickle, to_bytes/from_bytes, save/load.

The reference is the uninterrupted object itself: a restored copy must make
exactly the same predictions (bit for bit) on the rest of the data.  The
crash-safety tests kill a saving process (SIGKILL, on POSIX) and check that
the file on disk is always a complete state, the old one or the new one.
"""

from __future__ import annotations

import os
import pickle
import signal
import sys
import time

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
    _feed(a, Y, U, range(300))  # mid-epoch (epochs start at T_init 2^i = 6 * 2^i by default)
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


# ---------------------------------------------------------------------------
# Crash-safe save(path).  The saving processes are forked children of this
# interpreter (no interpreter start-up per kill), which leave with os._exit.
# ---------------------------------------------------------------------------
_needs_fork = pytest.mark.skipif(
    sys.platform == "win32" or not hasattr(os, "fork"), reason="needs fork() and SIGKILL (POSIX)"
)


def _two_states() -> tuple:
    """Two predictors in different states (a larger image takes longer to write)."""
    Y, _ = _data(300, 8)
    a = onlinekf.MultiStepPredictor(1, horizon=3)
    a.predict_sequence(Y[:200])
    b = onlinekf.MultiStepPredictor(1, horizon=3)
    b.predict_sequence(Y[:300])
    assert a.to_bytes() != b.to_bytes()
    return a, b


def _fork_saver(path, predictors, count) -> int:
    """Forks a child that saves predictors[0], predictors[1], ... in turn to
    path, count times (forever if None), and exits 0, or 1 on any error."""
    pid = os.fork()
    if pid == 0:  # the child: never return into pytest
        status = 1
        try:
            i = 0
            while count is None or i < count:
                predictors[i % len(predictors)].save(path)
                i += 1
            status = 0
        finally:
            os._exit(status)
    return pid


def _temporary_files(path) -> list:
    """Files next to path whose name extends path's (temporary files of saves),
    other than the user's own path + ".tmp"."""
    return sorted(
        q.name
        for q in path.parent.iterdir()
        if q.name.startswith(path.name + ".") and q.name != path.name + ".tmp"
    )


@_needs_fork
def test_save_killed_at_random_moments_leaves_the_old_or_the_new_state(tmp_path):
    # A child saves two states in turn in a loop and is SIGKILLed after a
    # seeded random delay, 100 times.  After every kill the file must load and
    # be exactly one of the two states.  A user's own path + ".tmp" must be
    # left alone (a fixed temporary name overwrites it and renames it away).
    a, b = _two_states()
    images = (a.to_bytes(), b.to_bytes())
    path = tmp_path / "state.bin"
    user_tmp = tmp_path / "state.bin.tmp"
    user_tmp.write_bytes(b"the user's own file")
    a.save(path)
    rng = np.random.default_rng(20240615)
    interrupted = 0  # kills that landed inside a save (they leave its temporary file)
    for _ in range(100):
        pid = _fork_saver(path, (a, b), None)
        time.sleep(rng.uniform(0.0, 0.004))
        os.kill(pid, signal.SIGKILL)
        _, status = os.waitpid(pid, 0)
        assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL
        loaded = onlinekf.MultiStepPredictor.load(path)
        assert loaded.to_bytes() in images
        leftovers = _temporary_files(path)
        interrupted += len(leftovers)
        for name in leftovers:
            (tmp_path / name).unlink()
    assert user_tmp.read_bytes() == b"the user's own file"
    # The test exercised what it names: some kills interrupted a save (each
    # save is mostly its fsync, so nearly all of them do).
    assert interrupted > 0


@_needs_fork
def test_concurrent_saves_to_one_path_never_leave_a_file_that_fails_to_load(tmp_path):
    # Two processes save different states to one path, 100 times each, while
    # this one loads it.  Every load must give one of the two states and both
    # savers must succeed.  (With a fixed temporary name one saver renames the
    # other's half-written file into place, or fails to rename: "No such file
    # or directory".)
    a, b = _two_states()
    images = (a.to_bytes(), b.to_bytes())
    path = tmp_path / "state.bin"
    a.save(path)
    pids = [_fork_saver(path, (a,), 100), _fork_saver(path, (b,), 100)]
    statuses = {}
    loads = 0
    try:
        while len(statuses) < 2:
            loaded = onlinekf.MultiStepPredictor.load(path)
            assert loaded.to_bytes() in images
            loads += 1
            for pid in pids:
                if pid not in statuses:
                    done, status = os.waitpid(pid, os.WNOHANG)
                    if done:
                        statuses[pid] = status
    finally:
        for pid in pids:
            if pid not in statuses:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
    assert all(os.WIFEXITED(s) and os.WEXITSTATUS(s) == 0 for s in statuses.values())
    assert loads > 0
    assert onlinekf.MultiStepPredictor.load(path).to_bytes() in images
    assert _temporary_files(path) == []
