"""Per-call cost of streaming from Python, next to the C++ step cost.

    python bench/python_call_overhead.py [--steps N] [--repeats R] [--past-horizon P]

Streams the Section V system's observations (m = 1, N = 2000 steps as in the paper) through
an OnlinePredictor one predict() + update(y) pair at a time, in the forms a Python user
writes, and prints the median over R repeats of the cost per pair.  The C++ step cost is
that of the same pairs run by predict_sequence (the loop in C++, one predict and one update
per row), so "pair - C++ step" is the cost of the two Python calls.  Each repeat starts a new
predictor and consumes the first 100 steps (the warm-up) with predict_sequence before timing;
the timed steps include their share of the epoch re-fits, as the C++ loop does.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import onlinekf


def _stream(p, ys, step) -> float:
    """Seconds per predict + update pair over ys."""
    start = time.perf_counter()
    for y in ys:
        step(p, y)
    return (time.perf_counter() - start) / len(ys)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=2000, help="steps N per repeat (default 2000)")
    parser.add_argument("--repeats", type=int, default=100, help="repeats; the median is printed (default 100)")
    parser.add_argument("--past-horizon", type=int, default=None,
                        help="a constant past horizon (default: beta ln T, beta = 2)")
    args = parser.parse_args()
    warm = 100
    Y = onlinekf.paper_system().simulate(args.steps, seed=1)
    floats = Y[warm:, 0].tolist()  # Python floats
    rows = list(Y[warm:])  # (1,) float64 arrays
    out = np.empty(1)

    def plain(p, y):  # a fresh array from predict(), an array y
        p.predict()
        p.update(y)

    def fast(p, y):  # the fast path: a reusable output, a float y
        p.predict(out)
        p.update(y)

    def fresh_float(p, y):
        p.predict()
        p.update(y)

    def listed(p, y):  # the general path: a list y, converted by numpy
        p.predict()
        p.update([y])

    def start():
        p = onlinekf.OnlinePredictor(1, past_horizon=args.past_horizon)
        p.predict_sequence(Y[:warm])
        return p

    cases = [("predict(out) + update(float)", fast, floats),
             ("predict() + update(float)", fresh_float, floats),
             ("predict() + update(array (1,))", plain, rows),
             ("predict() + update([float])", listed, floats)]
    costs = {label: [] for label, _, _ in cases}
    cpp = []
    for _ in range(args.repeats):  # interleaved, so that a load change hits every case alike
        p = start()
        t0 = time.perf_counter()
        p.predict_sequence(Y[warm:])
        cpp.append((time.perf_counter() - t0) / (args.steps - warm))
        for label, step, ys in cases:
            costs[label].append(_stream(start(), ys, step))
    c = float(np.median(cpp))
    horizon = f"past horizon {args.past_horizon}" if args.past_horizon else "past horizon 2 ln T"
    print(f"OnlinePredictor(1), paper system, {horizon}, steps {warm} ... {args.steps - 1}, "
          f"median of {args.repeats} repeats")
    width = max(map(len, costs))
    print(f"{'C++ step (predict_sequence, per row)':<{width}}  {c * 1e6:7.3f} us")
    for label, samples in costs.items():
        cost = float(np.median(samples))
        print(f"{label:<{width}}  {cost * 1e6:7.3f} us per pair  ({(cost - c) * 1e6:6.3f} us in the two Python calls)")


if __name__ == "__main__":
    main()
