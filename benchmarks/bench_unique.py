#!/usr/bin/env python3
"""Benchmark: ``np.unique`` against ``meshops.unique_ints`` on the index arrays the stages sort.

    python benchmarks/bench_unique.py [--repeat 5]

numpy >= 2.3 answers ``np.unique(a)`` (no ``return_*`` flag) from a hash table; on this
machine that is several times slower than one sort for the arrays the mesh stages make:
face corner indices (few distinct values, each repeated ~6 times) and edge or cell keys
(mostly distinct int64).  Prints the median time of each and their ratio, measured in the
same run, and checks that both give the same array.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from wrinkleproc.meshops import unique_ints  # noqa: E402


def cases(rng: np.random.Generator) -> dict[str, np.ndarray]:
    out = {}
    for m in (100_000, 1_000_000):
        n_v = m // 2  # a closed mesh has about twice as many faces as vertices
        out[f"face corners, {m:,} faces"] = rng.permutation(np.repeat(np.arange(n_v), 6))[: 3 * m]
        out[f"edge keys, {3 * m // 2:,} distinct"] = rng.integers(0, 2**40, 3 * m // 2)
    return out


def timed(fn, a: np.ndarray, repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn(a)
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    print(f"numpy {np.__version__}")
    print(f"{'array':>34} {'np.unique s':>12} {'unique_ints s':>14} {'ratio':>7}")
    for name, a in cases(np.random.default_rng(0)).items():
        if not np.array_equal(np.unique(a), unique_ints(a)):
            print(f"{name}: the results differ", file=sys.stderr)
            return 1
        t_np, t_us = timed(np.unique, a, args.repeat), timed(unique_ints, a, args.repeat)
        print(f"{name:>34} {t_np:>12.4f} {t_us:>14.4f} {t_np / t_us:>7.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
