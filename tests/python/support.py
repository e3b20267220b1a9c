"""Independent references shared by the Section VI test files.

Everything here is written from the paper (Sections III and VI) or from
closed forms with numpy / scipy; nothing calls onlinekf except to build the
systems under test (onlinekf's own definitions, checked against the matrices
typed in here by test_models.py::test_example_systems_are_the_papers).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla

import onlinekf

_MASK = 2**64 - 1


def derive_seed(seed: int, run: int) -> int:
    """Seed of Monte Carlo run r: the SplitMix64 hash documented in
    include/onlinekf/monte_carlo.hpp (derive_seed)."""
    z = (seed + 0x9E3779B97F4A7C15 * (run + 1)) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


# ---------------------------------------------------------------------------
# systems

PAPER_A = np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 0.9]])
PAPER_C = np.array([[1.0, 0.0, 0.0]])
#: The input of the Section VI experiments: it drives the third state, the
#: one the paper's chain of integrators starts from.
PAPER_B = np.array([[0.0], [0.0], [1.0]])

STABLE_A = np.array([[0.8, 0.3, 0.0], [-0.2, 0.7, 0.1], [0.0, 0.1, 0.5]])  # rho ~ 0.8
STABLE_C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
STABLE_Q = 0.5 * np.eye(3)
STABLE_R = 0.3 * np.eye(2)
STABLE_B = np.array([[1.0], [0.0], [0.5]])


def paper_with_input() -> onlinekf.LinearSystem:
    """The Section V system with B = [0; 0; 1]."""
    return onlinekf.paper_system_with_input()


def stable_two_output(with_input: bool = False) -> onlinekf.LinearSystem:
    """A stable system with two outputs (and the input B = STABLE_B when asked)."""
    s = onlinekf.stable_two_output_system()
    return onlinekf.LinearSystem(s.A, s.C, s.Q, s.R, B=STABLE_B) if with_input else s


def kalman_gain(A, C, Q, R):
    """K = A P C^T (C P C^T + R)^{-1} with P from scipy's filter DARE."""
    P = sla.solve_discrete_are(A.T, C.T, Q, R)
    return A @ P @ C.T @ np.linalg.inv(C @ P @ C.T + R)


def lqr_gain(A, B, Qc, Rc):
    """L = (R_c + B^T X B)^{-1} B^T X A with X from scipy's control DARE."""
    X = sla.solve_discrete_are(A, B, Qc, Rc)
    return np.linalg.solve(Rc + B.T @ X @ B, B.T @ X @ A)


def input_markov_reference(A, B, C, K, p):
    """G_p^in = [C F^{p-1} B, ..., C F B, C B], F = A - K C (Section VI)."""
    F = A - K @ C
    blocks, M = [], B.copy()
    for _ in range(p):
        blocks.append(C @ M)
        M = F @ M
    return np.hstack(blocks[::-1])


# ---------------------------------------------------------------------------
# the epoch schedule of Section III, with the f-step condition p_i + f < T_i


def horizon_of(T: int, beta: float, past_horizon: int | None) -> int:
    """p = max(1, ceil(beta ln T)) or the constant past horizon."""
    return past_horizon if past_horizon is not None else max(1, math.ceil(beta * math.log(T)))


def default_t_init(beta: float, past_horizon: int | None = None, f: int = 0) -> int:
    """ceil(2 beta ln 2 beta) (Lemma III.1), at least 1, raised until p_1 + f < T."""
    b2 = 2 * beta
    T = max(1, math.ceil(b2 * math.log(b2))) if b2 > 1 else 1
    while horizon_of(T, beta, past_horizon) + f >= T:
        T += 1
    return T


def epoch_horizon(k: int, t_init: int, beta: float, past_horizon: int | None) -> int:
    """Past horizon p_i of the epoch that contains time k >= t_init."""
    T = t_init
    while k >= 2 * T:
        T *= 2
    return horizon_of(T, beta, past_horizon)


# ---------------------------------------------------------------------------
# statistics


def loglog_slope(regret: np.ndarray, t_init: int, n_small: int, n_large: int):
    """Log-log growth slope of the mean regret between N = n_small and n_large.

    regret is a (runs, n_steps - t_init) array of cumulative regret (column
    c: after k = t_init + c).  slope = ln(mean R_large / mean R_small) /
    ln(n_large / n_small): 1 for linear growth, ln(ln^2 N_2 / ln^2 N_1) /
    ln(N_2 / N_1) (0.22 from 1e3 to 1e5) for log^2 growth.

    Standard error by the delta method over the independent runs: to first
    order ln(mean b) - ln(mean a) fluctuates like the mean over runs of
    x_r = b_r / E b - a_r / E a, so se = sd(x) / sqrt(runs) / ln(n_large /
    n_small), with E estimated by the sample means (this keeps the
    covariance of a and b within a run).
    """
    a = regret[:, n_small - 1 - t_init]
    b = regret[:, n_large - 1 - t_init]
    span = math.log(n_large / n_small)
    slope = math.log(b.mean() / a.mean()) / span
    x = b / b.mean() - a / a.mean()
    se = float(x.std(ddof=1) / math.sqrt(len(x)) / span)
    return slope, se, float(a.mean()), float(b.mean())


#: One threshold separates the two growth laws: from N = 1e3 to 1e5, log^2
#: growth multiplies the regret by (ln 1e5 / ln 1e3)^2 = 2.78 (slope 0.22),
#: linear growth by 100 (slope 1); 0.6 is the slope of their geometric
#: midpoint, 16.7.  The tests ask slope + k se < 0.6 for polylog regret and
#: slope - k se > 0.6 for linear regret.  The false-failure rate of a k-se
#: margin is that of Student's t with runs - 1 degrees of freedom (the se is
#: estimated from the runs), not the normal one: for k = 5 it is 2.1e-3 with
#: 6 runs (5 dof), 7.8e-4 with 8 runs (7 dof), 1.3e-5 with 30 runs and 6.3e-7
#: with 200 runs (normal: 2.9e-7).  Use t_margin(runs) for the margin of a
#: stated false-failure rate.
SLOPE_THRESHOLD = 0.6

#: The false-failure rate every statistical check of the suite is held to.
FALSE_FAILURE_RATE = 1e-6


def t_margin(runs: int, false_failure: float = FALSE_FAILURE_RATE) -> float:
    """Margin k, in standard errors, of a one-sided check "mean + k se < bound"
    on the mean of `runs` independent runs whose se is estimated from the
    runs: the upper `false_failure` quantile of Student's t with runs - 1
    degrees of freedom (4.90 for 200 runs at 1e-6, 24.8 for 6 runs)."""
    from scipy.stats import t

    if runs < 2:
        raise ValueError(f"runs must be >= 2, got {runs}")
    return float(t.isf(false_failure, runs - 1))


def increment_ratio_statistic(regret: np.ndarray, t_init: int, first: tuple, last: tuple, c: float):
    """Per-run x = (R_{last[1]} - R_{last[0]}) - c (R_{first[1]} - R_{first[0]})
    (R_t the cumulative regret after t observations, regret as in
    loglog_slope), its mean and standard error over the runs, and the mean
    increments.  With c between the increment ratios two growth laws predict,
    the sign of E x tells them apart."""

    def at(t: int) -> np.ndarray:
        return regret[:, t - 1 - t_init]

    d_first = at(first[1]) - at(first[0])
    d_last = at(last[1]) - at(last[0])
    x = d_last - c * d_first
    return float(x.mean()), float(x.std(ddof=1) / math.sqrt(len(x))), float(d_first.mean()), float(d_last.mean())


def polylog_increment_ratio(first: tuple, last: tuple) -> float:
    """Ratio of the increments of (ln t)^2 over `last` and over `first`
    (t-intervals (a, b)): the prediction of R_t = a + b (ln t)^2."""
    f = math.log(first[1]) ** 2 - math.log(first[0]) ** 2
    g = math.log(last[1]) ** 2 - math.log(last[0]) ** 2
    return g / f


def power_increment_ratio(first: tuple, last: tuple, alpha: float) -> float:
    """Ratio of the increments of t^alpha over `last` and over `first`: the
    prediction of R_t = a + c t^alpha."""
    return (last[1] ** alpha - last[0] ** alpha) / (first[1] ** alpha - first[0] ** alpha)
