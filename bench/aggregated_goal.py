"""AggregatedPredictor against its members: regret (simulated systems, against the Kalman
filter) or one-step MSE on the second half (statsmodels series), for betas 0.5, 1, 2, 4.

Goal: aggregate <= 1.1 x the best member in hindsight and better than the median member.

Run:  python bench/aggregated_goal.py [--n 20000] [--seeds 5]
(needs onlinekf built, and statsmodels for the real series.)
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import onlinekf

BETAS = (0.5, 1.0, 2.0, 4.0)


def score_simulated(system, n, seeds):
    """Mean regret over seeds: sum_k ||y_k - y~_k||^2 - ||y_k - y^_k||^2 (Kalman), k >= t_init."""
    agg_r, mem_r = [], []
    for seed in range(seeds):
        Y = np.asarray(system.simulate(n, seed=seed)).reshape(n, -1)
        m = Y.shape[1]
        kf = onlinekf.SteadyStateKalmanFilter(system).predict_sequence(Y)
        agg = onlinekf.AggregatedPredictor(m, betas=BETAS, t_init=20)
        pa = agg.predict_sequence(Y)
        start = agg.t_init
        base = ((Y[start:] - kf[start:]) ** 2).sum()
        agg_r.append(((Y[start:] - pa[start:]) ** 2).sum() - base)
        mem_r.append([((Y[start:] - onlinekf.OnlinePredictor(m, beta=b, t_init=20).predict_sequence(Y)[start:]) ** 2).sum()
                      - base for b in BETAS])
    return float(np.mean(agg_r)), np.mean(np.array(mem_r), axis=0)


def score_series(y):
    """One-step MSE on the second half of a series (standardised by the first half)."""
    y = np.asarray(y, dtype=float)
    y = y[~np.isnan(y)]
    half = len(y) // 2
    y = (y - y[:half].mean()) / y[:half].std()
    agg = onlinekf.AggregatedPredictor(1, betas=BETAS)
    pa = agg.predict_sequence(y)
    t0 = max(half, agg.t_init)
    mse = lambda p: float(np.mean((y[t0:] - p[t0:, 0]) ** 2))  # p is (N, 1)
    return mse(pa), np.array([mse(onlinekf.OnlinePredictor(1, beta=b, t_init=agg.t_init).predict_sequence(y))
                              for b in BETAS])


def series():
    try:
        import statsmodels.api as sm
    except ImportError:
        print("statsmodels not installed: real series skipped")
        return {}
    d = sm.datasets
    return {
        "co2 (weekly, NaN dropped)": d.co2.load_pandas().data["co2"].to_numpy(),
        "sunspots (yearly)": d.sunspots.load_pandas().data["SUNACTIVITY"].to_numpy(),
        "elnino (monthly)": d.elnino.load_pandas().data.iloc[:, 1:13].to_numpy().ravel(),
        "nile (yearly)": d.nile.load_pandas().data["volume"].to_numpy(),
    }


def row(name, what, agg, members):
    best, median = members.min(), float(np.median(members))
    ok = agg <= 1.1 * best and agg < median
    cells = " | ".join(f"{v:.4g}" for v in members)
    print(f"| {name} | {what} | {cells} | {agg:.4g} | {agg / best:.3f} | {agg / median:.3f} | {'yes' if ok else 'no'} |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args()
    print("| data | score | " + " | ".join(f"beta={b}" for b in BETAS) +
          " | aggregate | agg / best | agg / median | goal met |")
    print("|---|---|" + "---|" * (len(BETAS) + 4))
    for name, system in (("paper's system", onlinekf.paper_system()),
                         ("stable two-output", onlinekf.stable_two_output_system())):
        agg, members = score_simulated(system, args.n, args.seeds)
        row(f"{name}, N = {args.n}, {args.seeds} seeds", "mean regret", agg, members)
    for name, y in series().items():
        agg, members = score_series(y)
        row(f"{name}, n = {len(y)}", "MSE, 2nd half", agg, members)
    # Polylogarithmic regret of the aggregate on the paper's system to N = 1e5
    # (monte_carlo, 20 runs, seed 0): R_N / ln^2 N should level off or fall.
    res = onlinekf.monte_carlo(onlinekf.paper_system(), 100000, 20,
                               {"agg": {"kind": "aggregated", "betas": list(BETAS), "t_init": 20}}, seed=0)
    R, t0 = res.regret["agg"], res.t_init["agg"]
    print("\nR_N / ln^2 N of the aggregate, paper's system, 20 runs: " + ", ".join(
        f"N = {n}: {R[:, n - 1 - t0].mean() / np.log(n) ** 2:.2f} "
        f"(sd of the mean {R[:, n - 1 - t0].std(ddof=1) / np.sqrt(len(R)) / np.log(n) ** 2:.2f})"
        for n in (1000, 10000, 100000)))
    # Cost per step relative to one predictor (beta = 2), paper's system.
    Y = np.asarray(onlinekf.paper_system().simulate(200000, seed=1)).ravel()
    t = time.perf_counter(); onlinekf.OnlinePredictor(1, t_init=20).predict_sequence(Y); one = time.perf_counter() - t
    t = time.perf_counter(); onlinekf.AggregatedPredictor(1, t_init=20).predict_sequence(Y); agg = time.perf_counter() - t
    print(f"\ncost, N = 200000 paper's system: one predictor {one:.2f} s, aggregate of {len(BETAS)} {agg:.2f} s "
          f"({agg / one:.1f}x)")


if __name__ == "__main__":
    main()
