"""OnlinePredictorBank against independent scalar OnlinePredictors fed the same streams."""

import os
import platform
import subprocess
import sys

import numpy as np
import pytest

import onlinekf


def streams(S, N, seed=0):
    rng = np.random.default_rng(seed)
    e = rng.standard_normal((S, N + 50, 2))
    y = np.zeros_like(e)
    for k in range(1, N + 50):  # a stable two-output AR(1) process
        y[:, k] = 0.6 * y[:, k - 1] + e[:, k]
    return y[:, 50:]


def scalar_predictions(Y, **settings):
    p = onlinekf.OnlinePredictor(Y.shape[1], **settings)
    return p.predict_sequence(Y)


@pytest.mark.parametrize("method", ["square_root", "sherman_morrison", "auto"])
@pytest.mark.parametrize("past_horizon", [None, 3])
def test_bank_equals_scalar_predictors(method, past_horizon):
    Y = streams(11, 300)
    bank = onlinekf.OnlinePredictorBank(11, 2, beta=2, past_horizon=past_horizon, method=method)
    got = bank.predict_sequence(Y)
    assert got.shape == (11, 300, 2)
    for s in range(11):
        ref = scalar_predictions(Y[s], beta=2, past_horizon=past_horizon, method=method)
        np.testing.assert_array_equal(np.isnan(got[s]), np.isnan(ref))
        ok = ~np.isnan(ref)
        if method == "square_root" or past_horizon is not None and method == "auto":
            np.testing.assert_array_equal(got[s][ok], ref[ok])  # bit for bit
        else:
            np.testing.assert_allclose(got[s][ok], ref[ok], rtol=1e-12, atol=1e-12)


def test_step_by_step_threads_and_order():
    Y = streams(9, 200, seed=1)
    seq = onlinekf.OnlinePredictorBank(9, 2).predict_sequence(Y, threads=2)
    bank = onlinekf.OnlinePredictorBank(9, 2)
    for k in range(200):
        p = bank.predict()
        if p is None:
            assert np.isnan(seq[:, k]).all()
        else:
            np.testing.assert_array_equal(p, seq[:, k])
        bank.update(Y[:, k])
    rev = onlinekf.OnlinePredictorBank(9, 2).predict_sequence(Y[::-1].copy(), threads=1)
    np.testing.assert_array_equal(rev[::-1], seq)


def test_bad_input_names_the_stream_and_changes_nothing():
    Y = streams(4, 50)
    bank = onlinekf.OnlinePredictorBank(4, 2)
    bank.predict_sequence(Y)
    state = bank.to_bytes()
    bad = Y[:, 0].copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="stream 2"):
        bank.update(bad)
    with pytest.raises(ValueError, match="shape"):
        bank.update(np.zeros((3, 2)))
    assert bank.to_bytes() == state
    restored = onlinekf.OnlinePredictorBank.from_bytes(state)
    np.testing.assert_array_equal(restored.predict_sequence(Y), bank.predict_sequence(Y))


# --- the vector instruction set of the kernels (onlinekf.simd_level) -----------------------

LEVELS = ["sse2", "avx2", "avx512"]


def cpu_flags():
    """The feature flags of /proc/cpuinfo (Linux), an independent source for the CPU's levels."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return None


@pytest.fixture
def restore_level():
    yield
    onlinekf.set_simd_level("auto")


def test_simd_levels_are_those_of_the_cpu(restore_level):
    levels = onlinekf.simd_levels()
    assert levels and onlinekf.simd_level() in levels
    if not os.environ.get("ONLINEKF_SIMD"):
        assert onlinekf.simd_level() == levels[-1]  # the default: the widest
    flags = cpu_flags()
    if flags is not None and platform.machine() in ("x86_64", "AMD64"):
        assert levels[0] == "sse2"
        assert ("avx2" in levels) == ("avx2" in flags)
        assert ("avx512" in levels) == ("avx512f" in flags)


def test_bad_simd_level_is_refused_and_changes_nothing(restore_level):
    onlinekf.set_simd_level("sse2" if "sse2" in onlinekf.simd_levels() else "auto")
    before = onlinekf.simd_level()
    for bad in ["avx1024", "AVX2", ""] + [lv for lv in LEVELS if lv not in onlinekf.simd_levels()]:
        with pytest.raises(ValueError, match=f"'{bad}'"):
            onlinekf.set_simd_level(bad)
        assert onlinekf.simd_level() == before


@pytest.fixture(scope="module")
def level_reference():
    """Predictions at the first (narrowest) level: square-root, Sherman-Morrison and Auto banks."""
    onlinekf.set_simd_level(onlinekf.simd_levels()[0])
    Y = streams(11, 300, seed=3)
    out = {m: onlinekf.OnlinePredictorBank(11, 2, beta=2, method=m).predict_sequence(Y, threads=2)
           for m in ("square_root", "sherman_morrison", "auto")}
    onlinekf.set_simd_level("auto")
    return Y, out


@pytest.mark.parametrize("level", LEVELS)
def test_every_simd_level_gives_the_same_bits(level, level_reference, restore_level):
    if level not in onlinekf.simd_levels():
        pytest.skip(f"SIMD level {level!r} is not available on this CPU / build")
    onlinekf.set_simd_level(level)
    assert onlinekf.simd_level() == level
    Y, ref = level_reference
    for method, expected in ref.items():
        got = onlinekf.OnlinePredictorBank(11, 2, beta=2, method=method).predict_sequence(Y)
        np.testing.assert_array_equal(got, expected)  # bit for bit (NaN in the warm-up in both)
        if method == "square_root":  # and the scalar predictor's bits
            for s in range(11):
                np.testing.assert_array_equal(got[s], scalar_predictions(Y[s], beta=2, method=method))


def run_with_env(value, code):
    env = dict(os.environ, ONLINEKF_SIMD=value)
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("level", LEVELS)
def test_environment_variable_forces_a_level(level):
    if level not in onlinekf.simd_levels():
        pytest.skip(f"SIMD level {level!r} is not available on this CPU / build")
    r = run_with_env(level, "import onlinekf; print(onlinekf.simd_level())")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == level


def test_environment_variable_with_a_bad_level_is_refused():
    bad = [lv for lv in LEVELS if lv not in onlinekf.simd_levels()] + ["avx1024"]
    for value in bad:
        r = run_with_env(value, "import onlinekf\ntry:\n    onlinekf.OnlinePredictorBank(3, 1)\n"
                                "except ValueError as e:\n    print('ValueError', e)\n")
        assert r.returncode == 0, r.stderr
        assert r.stdout.startswith("ValueError") and "ONLINEKF_SIMD" in r.stdout and value in r.stdout
