"""Shared fixtures of the onlinekf Python test suite.

Run against the installed package, e.g. (from the repository root)
    python3 -m venv .venv && .venv/bin/pip install .[test,all] && .venv/bin/python -m pytest tests/python -q
(tests/run_all.sh does this in build/venv).

Expected values in these tests never come from onlinekf itself: they come from
scipy, closed forms, numpy re-implementations written in the tests, or the
paper.  Statistical tests use fixed seeds and tolerances derived from the
variance of the statistic (written next to each test).
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

# Figures are drawn in-process by the CLI tests; never open a window.
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture
def subprocess_env() -> dict:
    """Environment for ``[sys.executable, "-m", "onlinekf", ...]`` subprocesses.

    PYTHONPATH is passed through (it points at the development tree with the
    built extension); sys.path entries of this interpreter are appended so the
    child finds the same ``onlinekf`` even when it was put on sys.path by
    other means.
    """
    env = dict(os.environ)
    parts = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    import onlinekf

    package_parent = os.path.dirname(os.path.dirname(os.path.abspath(onlinekf.__file__)))
    if package_parent not in parts:
        parts.insert(0, package_parent)
    env["PYTHONPATH"] = os.pathsep.join(parts)
    env["MPLBACKEND"] = "Agg"
    env.setdefault("PYTHONIOENCODING", "utf-8")
    return env


@pytest.fixture
def python_executable() -> str:
    return sys.executable


def paper_matrices():
    """The Section V system of Tsiamis & Pappas, typed in from the paper."""
    A = np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 0.9]])
    C = np.array([[1.0, 0.0, 0.0]])
    Q = np.eye(3)
    R = np.eye(1)
    return A, C, Q, R


@pytest.fixture
def paper():
    return paper_matrices()
