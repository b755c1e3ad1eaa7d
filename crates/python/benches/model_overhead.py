"""The cost of a model evaluation from Python: one state per call, and a batch of 10,000.

    python crates/python/benches/model_overhead.py

Prints medians over repeated timings (per evaluation, in microseconds) for
``BipedModel.flow``, to set beside the Rust benchmark of the flow
(``cargo bench -p biped5 -- flow``, BENCHMARKS.md).
"""

import statistics
import timeit

import numpy as np

import hybrid_ocp as ho

m = ho.BipedModel()
rng = np.random.default_rng(0)
x1 = np.array([0.05, 0.35, -0.25, 0.1, -0.45, 0.6, -1.1, 0.4, 0.9, -0.3])
u1 = np.array([5.0, -12.0, 3.0, 20.0, -8.0])
xs = x1 + 0.05 * rng.standard_normal((10_000, 10))
us = u1 + rng.standard_normal((10_000, 5))


def per_eval(stmt, n_evals, number, repeat=15):
    t = timeit.repeat(stmt, number=number, repeat=repeat, globals=globals())
    return statistics.median(t) / number / n_evals * 1e6


one = per_eval("m.flow(x1, u1)", 1, 20_000)
batch = per_eval("m.flow(xs, us)", 10_000, 20)
guard_one = per_eval("m.guard(x1)", 1, 20_000)
print(f"flow, one state per call: {one:.3f} us per evaluation")
print(f"flow, a batch of 10,000:  {batch:.4f} us per evaluation ({batch * 1e4 / 1e3:.2f} ms per call)")
print(f"guard, one state per call: {guard_one:.3f} us per evaluation")
