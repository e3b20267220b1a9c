"""Time the paper's Fig. 1 experiment (1000 runs x 1000 steps, beta = 1, 2, 3
and p = 4, onlinekf.paper_system()) three ways in one run: through
OnlinePredictorBank (numpy simulation and Kalman oracle, the predictors as
banks of all runs), through onlinekf.monte_carlo as it is, and through the
vectorised numpy reference (bench/numpy_reference.py).  Prints the medians,
the ratios, the CPU model, the SIMD level of the bank kernels and the load
average before and after (the timings are only comparable at a low load).

    python bench/fig1_speed.py [--runs 1000] [--n-steps 1000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

import numpy as np

import onlinekf

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import numpy_reference  # noqa: E402

# The Fig. 1 predictors: T_init = 20 and lambda = 1 for each (as onlinekf.figure_experiments("figure1")).
FIG1 = {name: {**s, "t_init": 20, "lam": 1.0}
        for name, s in {"beta=1": {"beta": 1.0}, "beta=2": {"beta": 2.0}, "beta=3": {"beta": 3.0},
                        "p=4": {"past_horizon": 4}}.items()}


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def simd_level() -> str:
    return getattr(onlinekf, "simd_level", lambda: "baseline of the build (no runtime dispatch)")()


def fig1_bank(runs: int, n_steps: int, threads: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Cumulative regret (eq. 4) per predictor, (runs, n_steps - t_init): the
    outputs and the Kalman oracle by numpy, the predictors as banks."""
    A, C, Q, R = numpy_reference.paper_matrices()
    P, K = numpy_reference.kalman_gain(A, C, Q, R)
    n, m = A.shape[0], C.shape[0]
    rng = np.random.default_rng(seed)
    Lq, Lr, Lp = np.linalg.cholesky(Q), np.linalg.cholesky(R), np.linalg.cholesky(P)
    Y = np.empty((runs, n_steps, m))
    Yk = np.empty((runs, n_steps, m))
    x = rng.standard_normal((runs, n)) @ Lp.T
    xh = np.zeros((runs, n))
    for k in range(n_steps):
        y = x @ C.T + rng.standard_normal((runs, m)) @ Lr.T
        Yk[:, k] = xh @ C.T
        Y[:, k] = y
        xh = xh @ A.T + (y - Yk[:, k]) @ K.T
        x = x @ A.T + rng.standard_normal((runs, n)) @ Lq.T
    out = {}
    for name, settings in FIG1.items():
        bank = onlinekf.OnlinePredictorBank(runs, m, **settings)
        pred = bank.predict_sequence(Y, threads=threads)
        t0 = bank.t_init
        step = ((Y[:, t0:] - pred[:, t0:]) ** 2).sum(-1) - ((Y[:, t0:] - Yk[:, t0:]) ** 2).sum(-1)
        out[name] = np.cumsum(step, axis=1)
    return out


def median_time(f, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--n-steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    sys_ = onlinekf.paper_system()
    print(f"CPU: {cpu_model()} ({os.cpu_count()} logical cores); SIMD: {simd_level()}")
    print("load average (1, 5, 15 min) at start: " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    print(f"Fig. 1: {args.runs} runs x {args.n_steps} steps, predictors {', '.join(FIG1)}; medians of {args.repeats}")
    tn = median_time(lambda: numpy_reference.fig1_experiment(args.runs, args.n_steps, FIG1), max(1, args.repeats // 2))
    print(f"  numpy reference            {tn:8.3f} s")
    for threads in (1, 2):
        tb = median_time(lambda: fig1_bank(args.runs, args.n_steps, threads), args.repeats)
        tm = median_time(lambda: onlinekf.monte_carlo(sys_, args.n_steps, args.runs, FIG1, threads=threads), args.repeats)
        print(f"  threads={threads}: bank           {tb:8.3f} s  ({tn / tb:5.1f}x numpy)")
        print(f"  threads={threads}: monte_carlo    {tm:8.3f} s  ({tn / tm:5.1f}x numpy)")
    print("load average (1, 5, 15 min) at end: " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main()
