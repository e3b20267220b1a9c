"""Side-by-side timings in one run: onlinekf vs a numpy implementation of
Algorithm 1, onlinekf's per-step cost vs the BLAS-2 floor, and the paper's
Fig. 1 experiment end to end.  Prints a table; --plot writes a figure.

Usage: python bench/compare.py [--repeats 5] [--plot bench/compare.png]

Medians of --repeats repetitions; ratios are taken within this one run.
Set OPENBLAS_NUM_THREADS=1 (done below before numpy is imported) so the BLAS
floor is one thread like onlinekf's per-step kernel.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import platform
import statistics
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy.linalg.blas as blas  # noqa: E402

import onlinekf  # noqa: E402
from onlinekf._experiments import figure_experiments  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import numpy_reference  # noqa: E402

#: The predictors of the paper's Fig. 1, as `onlinekf figure1` runs them.
FIG1 = figure_experiments("figure1")[0].predictors


def median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def per_step_onlinekf(d, method, repeats):
    """Seconds per predict+update inside an epoch, m = 1, past horizon d."""
    t_init = max(4 * d, 512)
    Y = onlinekf.LinearSystem([[0.8, 0.1], [0.0, 0.5]], [1.0, 1.0], np.eye(2), [[1.0]]).simulate(2 * t_init, seed=1)

    def run():
        p = onlinekf.OnlinePredictor(1, past_horizon=d, t_init=t_init, method=method)
        p.predict_sequence(Y[:t_init])
        t0 = time.perf_counter()
        p.predict_sequence(Y[t_init : 2 * t_init - 1])
        return (time.perf_counter() - t0) / (t_init - 1)

    return statistics.median(run() for _ in range(repeats))


def per_step_blas_floor(d, repeats):
    """Seconds for one dsymv + one dsyr at size d (one thread, from Python)."""
    rng = np.random.default_rng(0)
    M = rng.standard_normal((d, d))
    P = np.asfortranarray(M @ M.T / d + np.eye(d))
    z = rng.standard_normal(d)
    n = max(200, 200000 // (d * d) + 1)

    def run():
        Pl = P
        for _ in range(n):
            g = blas.dsymv(1.0, Pl, z)
            Pl = blas.dsyr(-1e-9, g, a=Pl, overwrite_a=1)

    return median_time(run, repeats) / n


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--n-steps", type=int, default=1000)
    ap.add_argument("--plot", default=None, help="write a figure of the per-step costs here")
    args = ap.parse_args(argv)

    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.python_implementation()} "
          f"{platform.python_version()}, numpy {np.__version__}, onlinekf {onlinekf.__version__}")
    print(f"medians of {args.repeats} repetitions\n")

    rows = []
    print(f"{'d':>5} {'SM ns/step':>12} {'SR ns/step':>12} {'dsymv+dsyr ns':>14} {'SM/floor':>9} {'SR/floor':>9}")
    for d in (6, 13, 16, 64, 256, 512):
        sm = per_step_onlinekf(d, "sherman_morrison", args.repeats)
        sr = per_step_onlinekf(d, "square_root", args.repeats)
        fl = per_step_blas_floor(d, args.repeats)
        rows.append((d, sm, sr, fl))
        print(f"{d:>5} {sm * 1e9:>12.1f} {sr * 1e9:>12.1f} {fl * 1e9:>14.1f} {sm / fl:>9.2f} {sr / fl:>9.2f}")

    print(f"\nFig. 1 experiment ({args.runs} runs x {args.n_steps} steps, predictors β=1,2,3 and p=4, Kalman oracle)")
    sys_ = onlinekf.paper_system()
    t1 = median_time(lambda: onlinekf.monte_carlo(sys_, args.n_steps, args.runs, FIG1, threads=1), args.repeats)
    t2 = median_time(lambda: onlinekf.monte_carlo(sys_, args.n_steps, args.runs, FIG1, threads=2), args.repeats)
    tn = median_time(lambda: numpy_reference.fig1_experiment(args.runs, args.n_steps, FIG1), max(1, args.repeats // 2))
    print(f"  numpy reference          {tn:8.3f} s")
    print(f"  onlinekf, threads = 1    {t1:8.3f} s   ({tn / t1:5.1f}x faster)")
    print(f"  onlinekf, threads = 2    {t2:8.3f} s   ({tn / t2:5.1f}x faster)")

    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        ds = [r[0] for r in rows]
        ax.loglog(ds, [r[1] * 1e9 for r in rows], "o-", label="onlinekf Sherman–Morrison")
        ax.loglog(ds, [r[2] * 1e9 for r in rows], "s-", label="onlinekf square-root")
        ax.loglog(ds, [r[3] * 1e9 for r in rows], "k--", label="dsymv + dsyr (OpenBLAS, 1 thread)")
        ax.set_xlabel("d = m p")
        ax.set_ylabel("ns per predict + update")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=150)
        print(f"\nwrote {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
