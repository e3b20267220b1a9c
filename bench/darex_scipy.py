"""scipy's residuals on the real DAREX cases of scipy's own test suite.

Run: python bench/darex_scipy.py (needs scipy with its tests installed).  The
onlinekf column of the README table is test_riccati.cpp, "the DAREX benchmark
collection".

The cases are imported from scipy/linalg/tests/test_solvers.py (not copied):
TestSolveDiscreteAre.cases[4:19] are DAREX #1 ... #15 (Benner, Laub &
Mehrmann 1995).  The residual is the one scipy's test asserts on: max |entry| of
A^T X A - X + Q - A^T X B (R + B^T X B)^{-1} B^T X A, and the relative one of
onlinekf (Frobenius norm / (||Q||_F + ||X||_F (1 + ||A||_F^2))).
"""
import numpy as np
import scipy
from scipy.linalg import solve, solve_discrete_are
from scipy.linalg.tests.test_solvers import TestSolveDiscreteAre as T

print("scipy", scipy.__version__, "numpy", np.__version__)
for j in range(4, 19):
    a, b, q, r, _ = T.cases[j]
    a, b, q, r = (np.asarray(m, dtype=float) for m in (a, b, q, r))
    tol = T.max_tol[j]
    rpd = np.linalg.eigvalsh(r).min() > 0
    qpsd = np.linalg.eigvalsh((q + q.T) / 2).min() >= -1e-14 * max(1, abs(q).max())
    try:
        x = solve_discrete_are(a, b, q, r)
        xa, xb = x @ a, x @ b
        res = a.T @ xa - x + q - a.T @ xb @ solve(r + b.T @ xb, b.T @ xa)
        absres = abs(res).max()
        rel = np.linalg.norm(res) / (np.linalg.norm(q) + np.linalg.norm(x) * (1 + np.linalg.norm(a) ** 2))
        print(f"DAREX #{j-3:2d} n={a.shape[0]:3d} R>0={rpd!s:5} Q>=0={qpsd!s:5} tol={tol:.1e} "
              f"scipy max|res|={absres:.2e} rel={rel:.2e}")
    except Exception as e:  # noqa: BLE001
        print(f"DAREX #{j-3:2d} n={a.shape[0]:3d} R>0={rpd!s:5} Q>=0={qpsd!s:5} tol={tol:.1e} scipy raises {type(e).__name__}: {e}")
