"""The gait, the simulation and an experiment from Python against the CLI's files."""

import json

import numpy as np
import pytest

import hybrid_ocp as ho
from conftest import read_json, without_timings, xtask


def test_the_gait_equals_the_clis_gait_json(cli_gait_dir, py_gait):
    cli = without_timings(read_json(cli_gait_dir / "gait.json"))
    mine = without_timings(json.loads(py_gait.to_json()))
    assert mine == cli
    assert py_gait.ddp_status == "converged"
    assert py_gait.states.shape == (101, 10)
    assert py_gait.controls.shape == (100, 5)
    assert py_gait.gains.shape == (100, 5, 10)
    np.testing.assert_array_equal(py_gait.gains[3], np.array(cli["ddp"]["gains"][3]))


def test_gait_files_pass_between_python_and_the_cli(cli_gait_dir, py_gait, tmp_path):
    loaded = ho.Gait.load(cli_gait_dir / "gait.json")
    np.testing.assert_array_equal(loaded.states, py_gait.states)
    path = tmp_path / "gait.json"
    py_gait.save(path)
    out = tmp_path / "pd"
    xtask("evaluate", "pd", "--horizon", "1", "--gait", str(path), "--out", str(out))
    assert (out / "evaluate-pd.json").exists()


def test_an_experiment_is_the_clis_json(cli_gait_dir, py_gait, tmp_path):
    out = tmp_path / "cli"
    xtask("evaluate", "pd", "--horizon", "2", "--gait", str(cli_gait_dir / "gait.json"), "--out", str(out))
    cli = without_timings(read_json(out / "evaluate-pd.json"))
    # the CLI finds the paper's literal method's gait beside the gait; Python is given it
    literal = ho.Gait.load(cli_gait_dir / "gait-paper-literal.json")
    mine = without_timings(ho.evaluate("pd", py_gait, horizon=2.0, literal=literal))
    assert mine == cli
    assert any(c["controller"] == "paper-literal" for c in mine["cases"])


def test_a_simulation_is_the_experiments_run(py_gait):
    table = ho.evaluate("pd", py_gait, horizon=2.0)
    normal = [c for c in table["cases"] if c["case"] == "normal" and c["controller"] == "phase-interpolated"]
    assert len(normal) == 1
    run = ho.simulate(py_gait, "phase-interpolated", horizon=2.0)
    assert run["survived"]
    assert run["torque_cost"] == normal[0]["torque_cost"]
    assert run["x"].shape == (len(run["t"]), 10)
    assert run["u"].shape[1] == 5
    np.testing.assert_array_equal(run["x"][0], py_gait.states[0])
    assert len(run["impact_times"]) >= 2


def test_a_push_from_python_is_the_push_experiment(py_gait):
    # 30 N s at t = 3 s for 0.1 s: the paper's push (Fig. 3)
    run = ho.simulate(py_gait, "phase-interpolated", horizon=5.0, pushes=[(30.0, 3.0, 0.1)])
    calm = ho.simulate(py_gait, "phase-interpolated", horizon=5.0)
    assert run["survived"]
    k = np.searchsorted(run["t"], 3.05)
    assert not np.allclose(run["x"][k], calm["x"][k]), "the push moves the state"
    np.testing.assert_array_equal(run["x"][: np.searchsorted(run["t"], 2.99)], calm["x"][: np.searchsorted(calm["t"], 2.99)])


def test_a_library_equals_the_clis_library_json(tmp_path):
    from conftest import ROOT

    config = str(ROOT / "tests" / "golden" / "library.toml")
    out = tmp_path / "cli"
    xtask("library", "--config", config, "--out", str(out))
    cli = ho.Library.load(out / "library.json")
    mine = ho.build_library(config=config)
    assert len(mine) == len(cli) > 0
    assert (mine.speeds, mine.slopes) == (cli.speeds, cli.slopes)
    for a, b in zip(mine.gaits, cli.gaits):
        assert without_timings(json.loads(a.to_json())) == without_timings(json.loads(b.to_json()))
    saved = tmp_path / "py" / "library.json"
    saved.parent.mkdir()
    mine.save(saved)
    assert len(ho.Library.load(saved)) == len(mine)


def test_long_calls_let_other_python_threads_run():
    import threading

    done = []
    t = threading.Thread(target=lambda: done.append(ho.optimize_gait()))
    ticks = 0
    t.start()
    while t.is_alive():
        ticks += 1
    t.join()
    assert done and done[0].ddp_status == "converged"
    # with the interpreter held for the whole solve (about 0.5 s) the loop
    # would run only between the thread's start and the call
    assert ticks > 100_000, f"the main thread ran {ticks} times during the solve"


def test_a_run_that_breaks_a_physical_limit_says_which_and_the_pinned_foot_walks_on(py_gait):
    push = [(60.0, 3.0, 0.01)]
    run = ho.simulate(py_gait, "phase-interpolated", horizon=8.0, pushes=push)
    assert not run["survived"]
    b = run["broken_limit"]
    assert b["limit"] in run["fall_reason"]
    assert 3.0 <= b["since"] <= b["time"] == run["final_time"] and b["value"] > b["bound"]
    pinned = ho.simulate(py_gait, "phase-interpolated", horizon=8.0, pushes=push, physical=False)
    assert pinned["survived"] and pinned["broken_limit"] is None and pinned["final_time"] == 8.0
