"""The vector level (onlinekf.simd_level) of the scalar predictors' dynamic-size kernels.

At a regressor dimension d = past_horizon * m above 16 the Sherman-Morrison and square-root steps
of the precompiled extension run the copy compiled for onlinekf.simd_level(), the level the banks
use too (test_bank.py).  The copies are plain loops with fixed-order sums and no FMA, so every
level must give the same bits; the runs also match a numpy ridge solve written here.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys

import numpy as np
import pytest

import onlinekf

LEVELS = ["sse2", "avx2", "avx512"]
CASES = [(1, 24, "sherman_morrison"), (1, 24, "square_root"), (2, 12, "sherman_morrison"), (2, 12, "square_root")]
T_INIT, N, LAM = 60, 400, 1.0


def outputs(m, N, seed):
    """A stable AR(1) process with m outputs (N x m)."""
    rng = np.random.default_rng(seed)
    e = rng.standard_normal((N + 50, m))
    y = np.zeros_like(e)
    for k in range(1, N + 50):
        y[k] = 0.6 * y[k - 1] + e[k]
    return y[50:]


def ridge_prediction(Y, p, k, lam):
    """y~_k of eq. 10 from y_0 ... y_{k-1}: regressors z_t = [y_{t-p}; ...; y_{t-1}] (oldest first)."""
    Z = np.array([Y[t - p:t].reshape(-1) for t in range(p, k)])
    G = np.linalg.solve(lam * np.eye(Z.shape[1]) + Z.T @ Z, Z.T @ Y[p:k]).T
    return G @ Y[k - p:k].reshape(-1)


def run(m, p, method):
    pred = onlinekf.OnlinePredictor(m, t_init=T_INIT, past_horizon=p, method=method, lam=LAM)
    return pred.predict_sequence(outputs(m, N + 1, seed=10 * m + p))


@pytest.fixture
def restore_level():
    yield
    onlinekf.set_simd_level("auto")


@pytest.fixture(scope="module")
def reference():
    """Each case at the first (narrowest) level."""
    onlinekf.set_simd_level(onlinekf.simd_levels()[0])
    try:
        return {c: run(*c) for c in CASES}
    finally:
        onlinekf.set_simd_level("auto")


@pytest.mark.parametrize("level", LEVELS)
@pytest.mark.parametrize("case", CASES, ids=[f"m{m}-p{p}-{meth}" for m, p, meth in CASES])
def test_dynamic_kernels_give_the_same_bits_at_every_level(level, case, reference, restore_level):
    if level not in onlinekf.simd_levels():
        pytest.skip(f"SIMD level {level!r} is not available on this CPU / build")
    onlinekf.set_simd_level(level)
    assert onlinekf.simd_level() == level
    m, p, method = case
    got = run(m, p, method)
    np.testing.assert_array_equal(got, reference[case])  # bit for bit (NaN in the warm-up in both)
    Y = outputs(m, N + 1, seed=10 * m + p)
    exact = ridge_prediction(Y, p, N, LAM)
    assert np.max(np.abs(got[N] - exact)) <= 1e-9 * max(1.0, np.max(np.abs(Y[N])))


def digest(a):
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


CODE = (
    "import sys\n"
    "sys.path[:0] = {path!r}\n"
    "import test_simd as t\n"
    "print(t.digest(t.run(1, 24, 'sherman_morrison')))\n"
    "try:\n"
    "    print(t.onlinekf.simd_level())\n"
    "except ValueError:\n"
    "    print('ValueError')\n"
)


@pytest.mark.parametrize("value", LEVELS + ["avx1024"])
def test_environment_variable_sets_the_level_of_the_scalar_kernels(value):
    # ONLINEKF_SIMD forces a level for the scalar predictors too; a bad value (which simd_level()
    # and the bank's constructor report, test_bank.py) leaves them at the default level: an update
    # never throws for it.  Either way the bits are those of the in-process run.
    if value in LEVELS and value not in onlinekf.simd_levels():
        pytest.skip(f"SIMD level {value!r} is not available on this CPU / build")
    env = dict(os.environ, ONLINEKF_SIMD=value)
    code = CODE.format(path=[os.path.dirname(__file__)])
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    bits, level = r.stdout.split()
    assert bits == digest(run(1, 24, "sherman_morrison"))
    assert level == (value if value in LEVELS else "ValueError")
