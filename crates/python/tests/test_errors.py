"""Bad input raises a Python exception with the library's message."""

import numpy as np
import pytest

import hybrid_ocp as ho


def test_a_bad_config_key_is_named():
    with pytest.raises(ValueError, match="ddp.solver"):
        ho.check_config({"ddp": {"solver": {"tolerence": 1e-9}}})


def test_a_bad_config_value_is_named():
    with pytest.raises(ValueError, match="tolerance"):
        ho.check_config("[ddp.solver]\ntolerance = -1.0\n")


def test_a_dict_config_is_the_same_as_its_toml():
    a = ho.check_config({"ddp": {"solver": {"tolerance": 1e-10}}, "cost": {"desired_speed": 0.6}})
    b = ho.check_config("[cost]\ndesired_speed = 0.6\n[ddp.solver]\ntolerance = 1e-10\n")
    assert a == b
    assert "desired_speed = 0.6" in a


def test_a_state_of_the_wrong_shape_is_refused():
    m = ho.BipedModel()
    with pytest.raises(ValueError, match=r"x must have shape \(10,\) or \(n, 10\)"):
        m.flow(np.zeros(9), np.zeros(5))
    with pytest.raises(ValueError, match="one control per state"):
        m.flow(np.zeros((3, 10)), np.zeros((2, 5)))


def test_a_non_finite_state_is_refused_not_propagated():
    m = ho.BipedModel()
    x = np.zeros(10)
    x[3] = np.nan
    with pytest.raises(ValueError, match="row 0 is not finite"):
        m.flow(x, np.zeros(5))


def test_an_out_of_range_target_is_refused():
    with pytest.raises(ValueError, match=r"speed must be in \(0.05, 3\) m/s"):
        ho.optimize_gait(speed=5.0)


def test_an_unknown_controller_and_experiment_are_named(py_gait):
    with pytest.raises(ValueError, match="unknown controller `pid`"):
        ho.simulate(py_gait, "pid", horizon=0.1)
    with pytest.raises(ValueError, match="unknown experiment `walk`"):
        ho.evaluate("walk", py_gait)
    with pytest.raises(ValueError, match="needs a library"):
        ho.evaluate("compare", py_gait)


def test_a_missing_gait_file_says_what_to_do(tmp_path):
    with pytest.raises((ValueError, OSError), match="cargo xtask optimize"):
        ho.Gait.load(tmp_path / "nothing.json")
