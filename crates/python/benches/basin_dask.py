"""The basin map of 10^4 closed-loop runs (100 impulses x 100 push starts): one process against a
2-worker ``LocalCluster``, alternately.

    python crates/python/benches/basin_dask.py [--rounds 2] [--impulses 100] [--phases 100]

One process: ``hybrid_ocp.basin_map`` (the runs in parallel on rayon's threads, as
``cargo xtask basin``). The cluster: ``hybrid_ocp.distributed.basin_map`` on two worker processes
of one thread each (one Rust thread each), the cluster started once and its start-up timed apart.
Prints each wall time, the medians and their ratio, and checks the maps are equal.
"""

import argparse
import statistics
import time

import distributed

import hybrid_ocp as ho
from hybrid_ocp import distributed as hd


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--impulses", type=int, default=100)
    p.add_argument("--phases", type=int, default=100)
    a = p.parse_args()

    gait = ho.optimize_gait()
    t0 = time.perf_counter()
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0", env={"RAYON_NUM_THREADS": "1"}
    )
    client = distributed.Client(cluster)
    client.run(lambda: __import__("hybrid_ocp"))
    print(f"cluster start-up: {time.perf_counter() - t0:.2f} s")
    one, two = [], []
    for r in range(a.rounds):
        t = time.perf_counter()
        single = ho.basin_map(gait, impulses=a.impulses, phases=a.phases)
        one.append(time.perf_counter() - t)
        t = time.perf_counter()
        spread = hd.basin_map(client, gait, impulses=a.impulses, phases=a.phases)
        two.append(time.perf_counter() - t)
        assert spread["survived"] == single["survived"], "the maps differ"
        n = len(single["survived"])
        print(f"round {r + 1}: one process {one[-1]:.2f} s, 2 workers {two[-1]:.2f} s ({n} runs, {single['survived_count']} survived)")
    m1, m2 = statistics.median(one), statistics.median(two)
    print(f"median: one process {m1:.2f} s, 2-worker LocalCluster {m2:.2f} s, ratio {m2 / m1:.3f}")
    client.close()
    cluster.close()


if __name__ == "__main__":  # the workers are processes that import this file
    main()
