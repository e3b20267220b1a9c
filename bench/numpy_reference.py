"""A straightforward numpy implementation of Algorithm 1 (Tsiamis & Pappas 2023),
vectorised over Monte Carlo runs, used as the baseline of bench/compare.py.

It is written the way a careful researcher would: the simulation, the Kalman
oracle and every predictor advance all runs at once with batched numpy
operations; the epoch re-fit forms the ridge normal equations and a batched
inverse of V_bar (which the Sherman-Morrison recursion of Section III then
updates with G~ inside the epoch).  (It is fine on the paper's N = 1000
experiment; the normal equations are what fails on long runs, see README.)
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

import onlinekf


def paper_matrices():
    """A, C, Q, R of the Section V system (onlinekf.paper_system(), its one definition)."""
    s = onlinekf.paper_system()
    return s.A, s.C, s.Q, s.R


def kalman_gain(A, C, Q, R):
    """Steady-state P and K from scipy's DARE solver."""
    P = scipy.linalg.solve_discrete_are(A.T, C.T, Q, R)
    K = A @ P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    return P, K


def horizon(beta, T, past_horizon):
    return past_horizon if past_horizon is not None else max(1, math.ceil(beta * math.log(T)))


def fig1_experiment(runs, n_steps, predictors, seed=0):
    """Regret of each predictor (dict name -> settings) over `runs` runs.

    Returns dict name -> (runs, n_steps - t_init) cumulative regret.
    """
    A, C, Q, R = paper_matrices()
    n, m = A.shape[0], C.shape[0]
    P, K = kalman_gain(A, C, Q, R)
    rng = np.random.default_rng(seed)
    Lq, Lr, Lp = np.linalg.cholesky(Q), np.linalg.cholesky(R), np.linalg.cholesky(P)

    Y = np.empty((n_steps, runs, m))
    Yk = np.empty((n_steps, runs, m))
    x = rng.standard_normal((runs, n)) @ Lp.T
    xh = np.zeros((runs, n))
    for k in range(n_steps):
        y = x @ C.T + rng.standard_normal((runs, m)) @ Lr.T
        Yk[k] = xh @ C.T
        Y[k] = y
        xh = xh @ A.T + (y - Yk[k]) @ K.T
        x = x @ A.T + rng.standard_normal((runs, n)) @ Lq.T

    out = {}
    for name, s in predictors.items():
        beta, lam = s.get("beta", 2.0), s.get("lam", 1.0)
        t_init, ph = s["t_init"], s.get("past_horizon")
        regret = np.zeros((runs, n_steps - t_init))
        acc = np.zeros(runs)
        T = t_init
        while T < n_steps:
            p = horizon(beta, T, ph)
            d = m * p
            # Batch re-fit over t = p ... T-1 (eq. 10), normal equations.
            Z = np.stack([Y[t - p:t].transpose(1, 0, 2).reshape(runs, d) for t in range(p, T)], axis=1)
            Yt = Y[p:T].transpose(1, 0, 2)
            V = lam * np.eye(d) + np.einsum("rti,rtj->rij", Z, Z)
            S = np.einsum("rti,rtj->rij", Yt, Z)
            Vinv = np.linalg.inv(V)
            G = S @ Vinv
            for k in range(T, min(2 * T, n_steps)):
                z = Y[k - p:k].transpose(1, 0, 2).reshape(runs, d)
                yt = np.einsum("rij,rj->ri", G, z)
                e = Y[k] - yt
                acc += np.sum(e * e, axis=1) - np.sum((Y[k] - Yk[k]) ** 2, axis=1)
                regret[:, k - t_init] = acc
                g = np.einsum("rij,rj->ri", Vinv, z)
                a = 1.0 / (1.0 + np.sum(z * g, axis=1))
                Vinv -= a[:, None, None] * g[:, :, None] * g[:, None, :]
                G += a[:, None, None] * e[:, :, None] * g[:, None, :]
            T *= 2
        out[name] = regret
    return out
