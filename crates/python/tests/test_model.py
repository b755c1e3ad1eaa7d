"""The model from Python against the CLI's ``cargo xtask model``, to 1e-12."""

import json

import numpy as np
import pytest

import hybrid_ocp as ho
from conftest import xtask

STATES = [
    ([0.05, 0.35, -0.25, 0.1, -0.45], [0.6, -1.1, 0.4, 0.9, -0.3], [5.0, -12.0, 3.0, 20.0, -8.0]),
    ([-0.1, 0.2, 0.15, -0.05, 0.3], [-0.2, 0.5, 1.4, -0.7, 0.1], [0.0, 0.0, 0.0, 0.0, 0.0]),
    ([0.2, -0.1, 0.3, 0.25, -0.2], [1.0, 0.3, -0.6, 0.2, 0.8], [-30.0, 15.0, 40.0, -5.0, 10.0]),
]


def cli_model(q, qd, u, slope=0.0):
    fmt = lambda v: ",".join(repr(float(x)) for x in v)
    return json.loads(xtask("model", "--q", fmt(q), "--qdot", fmt(qd), "--u", fmt(u), "--slope", repr(slope), "--impact"))


@pytest.mark.parametrize("slope", [0.0, 4.0])
@pytest.mark.parametrize("q,qd,u", STATES)
def test_one_state_agrees_with_the_cli(q, qd, u, slope):
    m = ho.BipedModel(slope_deg=slope)
    ref = cli_model(q, qd, u, slope)
    x = np.array(q + qd)
    xdot = m.flow(x, u)
    assert xdot.shape == (10,)
    np.testing.assert_allclose(xdot[:5], qd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(xdot[5:], ref["qddot"], rtol=1e-12, atol=1e-12)
    assert m.guard(x) == pytest.approx(ref["guard"], rel=1e-12, abs=1e-12)
    np.testing.assert_allclose(m.ground_force(x, u), [ref["grf_tangential"], ref["grf_normal"]], rtol=1e-12, atol=1e-9)
    if ref["cop"] is None:
        assert np.isnan(m.cop(x, u))
    else:
        assert m.cop(x, u) == pytest.approx(ref["cop"], rel=1e-12, abs=1e-12)
    np.testing.assert_allclose(m.impact(x), ref["impact"]["x_plus"], rtol=1e-12, atol=1e-12)
    assert m.slope == pytest.approx(ref["slope_rad"], rel=1e-15)


def test_a_batch_is_the_rows_one_by_one():
    m = ho.BipedModel()
    rng = np.random.default_rng(7)
    xs = np.array([q + qd for q, qd, _ in STATES]) + 0.01 * rng.standard_normal((3, 10))
    us = rng.standard_normal((3, 5)) * 10
    batch = m.flow(xs, us)
    assert batch.shape == (3, 10)
    for k in range(3):
        np.testing.assert_array_equal(batch[k], m.flow(xs[k], us[k]))
        np.testing.assert_array_equal(m.impact(xs)[k], m.impact(xs[k]))
        assert m.guard(xs)[k] == m.guard(xs[k])


def test_a_large_batch_detached_from_the_interpreter_gives_the_same_rows():
    m = ho.BipedModel()
    x = np.array(STATES[0][0] + STATES[0][1])
    xs = np.tile(x, (1000, 1))
    us = np.tile(STATES[0][2], (1000, 1))
    out = m.flow(xs, us)
    assert out.shape == (1000, 10)
    np.testing.assert_array_equal(out, np.tile(m.flow(x, STATES[0][2]), (1000, 1)))
