"""Exact neural complexity: ncframe's incremental Schur-complement enumeration vs a naive loop.

The naive baseline visits every subset in Python and calls ``numpy.linalg.slogdet`` on its
submatrix. Both run in this process on the same random covariance matrices; the script prints
JSON with medians over repeats, the ratio, the n = 20 exact time (target: under 5 s), the
peak memory of n = 20 (tracemalloc), and the sampled estimator on a larger system.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import platform
import statistics
import time
import tracemalloc

import numpy as np

from ncframe.complexity import neural_complexity


def naive_complexity(cov: np.ndarray) -> float:
    """Equation 3 with a Python loop over all 2^n subsets: one slogdet per subset."""
    n = cov.shape[0]
    d = np.sqrt(np.diag(cov))
    r = cov / np.outer(d, d)
    full = np.linalg.slogdet(r)[1]
    total = 0.0
    for k in range(1, n + 1):
        acc = 0.0
        for subset in itertools.combinations(range(n), k):
            acc += np.linalg.slogdet(r[np.ix_(subset, subset)])[1]
        total += 0.5 * (acc / math.comb(n, k) - k / n * full)
    return total


def random_cov(n: int, seed: int) -> np.ndarray:
    x = np.random.default_rng(seed).standard_normal((n, 2 * n))
    return x @ x.T


def median_time(fn, repeats: int) -> tuple[float, object]:
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 12, 14, 16])
    parser.add_argument("--naive-repeats", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--large", type=int, nargs="+", default=[20, 22, 24])
    parser.add_argument("--sampled-n", type=int, default=32)
    args = parser.parse_args()

    rows = []
    for n in args.sizes:
        cov = random_cov(n, n)
        t_naive, v_naive = median_time(lambda: naive_complexity(cov), args.naive_repeats)
        t_fast, v_fast = median_time(lambda: neural_complexity(cov), args.repeats)
        rows.append(
            {
                "n": n,
                "subsets": 2**n,
                "naive_s": t_naive,
                "ncframe_s": t_fast,
                "speedup": t_naive / t_fast,
                "abs_difference": abs(float(v_fast) - v_naive),
            }
        )

    large = []
    for n in args.large:
        cov = random_cov(n, n)
        t_fast, value = median_time(lambda: neural_complexity(cov), 3 if n <= 22 else 1)
        large.append({"n": n, "ncframe_s": t_fast, "c_n": float(value)})

    cov20 = random_cov(20, 20)
    tracemalloc.start()
    neural_complexity(cov20)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()

    cov_s = random_cov(args.sampled_n, 1)
    t_s, est = median_time(lambda: neural_complexity(cov_s, "sampled", samples=2000, seed=0), 3)

    n16 = next((r for r in rows if r["n"] == 16), None)
    n20 = next((r for r in large if r["n"] == 20), None)
    print(
        json.dumps(
            {
                "benchmark": "exact neural complexity vs naive per-subset slogdet loop",
                "machine": {"python": platform.python_version(), "numpy": np.__version__, "cpus": __import__("os").cpu_count()},
                "note": "medians over repeats; both methods measured in this run on the same matrices",
                "exact_vs_naive": rows,
                "exact_large": large,
                "peak_memory_n20_mib": peak / 2**20,
                "sampled": {"n": args.sampled_n, "samples_per_size": 2000, "seconds": t_s,
                            "c_n": float(est), "stderr": est.stderr},
                "targets": {
                    "n16_speedup_at_least_50": None if n16 is None else n16["speedup"] >= 50,
                    "n20_exact_under_5s": None if n20 is None else n20["ncframe_s"] < 5.0,
                },
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
