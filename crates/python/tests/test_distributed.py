"""The Dask drivers against one process: a 3 x 3 library and a 10 x 10 basin map, identical.

Needs the ``distributed`` extra; ``.ci/run`` sets ``HYBRID_OCP_TEST_DASK=1``, which makes its
absence a failure instead of a skip.
"""

import json
import os
import pickle

import pytest

import hybrid_ocp as ho

import conftest
from conftest import read_json, xtask

if os.environ.get("HYBRID_OCP_TEST_DASK") == "1":
    import distributed
else:
    distributed = pytest.importorskip("distributed")

from hybrid_ocp import distributed as hd  # noqa: E402


LIBRARY_3X3 = "[library]\nspeeds = [0.45, 0.5, 0.55]\nslopes = [-3.0, 0.0, 3.0]\n"


def without_timings(v):
    return conftest.without_timings(v, also=("shard",))


@pytest.fixture(scope="module")
def client():
    # two worker processes of one thread each; the Rust side runs one thread per worker
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0", env={"RAYON_NUM_THREADS": "1"}
    ) as cluster, distributed.Client(cluster) as c:
        yield c


def test_gaits_and_libraries_pickle_as_their_json(py_gait):
    again = pickle.loads(pickle.dumps(py_gait))
    assert again.to_json() == py_gait.to_json()
    with pytest.raises(ValueError, match="not a gait file"):
        ho.Gait.from_json("{}")


def test_a_3x3_library_on_two_workers_equals_the_single_process_build(client):
    single = ho.build_library(config=LIBRARY_3X3)
    spread = hd.build_library(client, config=LIBRARY_3X3)
    assert len(single) == 9
    assert without_timings(json.loads(spread.to_json())) == without_timings(json.loads(single.to_json()))
    again = pickle.loads(pickle.dumps(spread))
    assert again.to_json() == spread.to_json()


def test_a_10x10_basin_map_on_two_workers_equals_one_process_and_the_cli(client, cli_gait_dir, tmp_path):
    gait = ho.Gait.load(cli_gait_dir / "gait.json")
    single = ho.basin_map(gait, impulses=10, max_impulse=90.0, phases=10)
    spread = hd.basin_map(client, gait, impulses=10, max_impulse=90.0, phases=10, tasks=7)
    xtask(
        "basin", "--gait", str(cli_gait_dir / "gait.json"), "--impulses", "10", "--max-impulse", "90",
        "--phases", "10", "--out", str(tmp_path), "--quiet",
    )
    cli = read_json(tmp_path / "basin.json")
    assert len(single["survived"]) == 100
    assert 0 < single["survived_count"] < 100, "the grid reaches pushes that fell and pushes that did not"
    assert spread["runs"] == list(range(100))
    assert without_timings(spread) == without_timings(single)
    assert without_timings(cli) == without_timings(single)


def test_the_plan_refuses_misuse_with_its_reason():
    plan = ho._native.LibraryPlan(LIBRARY_3X3)
    assert len(plan) == 9 and plan.remaining == 9
    ready = plan.take_ready()
    assert [(v, s, start) for _, v, s, start in ready] == [(0.5, 0.0, None)], "the seed alone, from the default guess"
    with pytest.raises(ValueError, match="points not solved"):
        plan.finish()
    with pytest.raises(ValueError, match="point 5 of the continuation is not running"):
        plan.complete(5, json.dumps({"gait": None, "why": ["x"]}))
    with pytest.raises(ValueError, match="not a point result"):
        plan.complete(ready[0][0], "{}")
    with pytest.raises(ValueError, match="continuation"):
        ho._native.LibraryPlan('[library]\ncontinuation = "fallback"\n')


def test_basin_shards_that_miss_runs_are_refused(py_gait):
    grid = ho._native.basin_grid("phase-interpolated", 2, 10.0, 2, py_gait.config)
    part = ho._native.basin_map(grid, py_gait, [0, 1])
    with pytest.raises(ValueError, match="2 of the 4 basin runs are in no shard"):
        ho._native.merge_basin([part])
    with pytest.raises(ValueError, match="is in two shards"):
        ho._native.merge_basin([part, part])
    with pytest.raises(ValueError, match="unknown controller"):
        ho._native.basin_grid("nope", 2, 10.0, 2)
