"""Optimal control of a five-link planar walker through its impacts.

The periodic gait is optimised by sparse collocation (SQP), refined by
discounted infinite-horizon DDP through the impact map, and walked by a
time-invariant controller made of DDP's local linear models (Liu and
Atkeson, "Neighboring Optimal Control for Periodic Tasks for Systems with
Discontinuous Dynamics"). This package binds the Rust crates of the
workspace; the files it reads and writes (``gait.json``, ``library.json``,
``evaluate-*.json``) are those of ``cargo xtask``.

Configurations are given as TOML text, as the path of a TOML file or of an
artifact (whose ``config`` is reused, as ``--config`` does), or as a dict
of sections (``{"ddp": {"solver": {"tolerance": 1e-10}}}``).
"""

from __future__ import annotations

import json
from typing import Any, Mapping, Optional, Sequence, Tuple, Union

from . import _native
from ._native import BipedModel, Gait, GoalFailed, Library, controllers, default_config

__all__ = [
    "BipedModel",
    "Gait",
    "GoalFailed",
    "Library",
    "basin_map",
    "build_library",
    "check_config",
    "controllers",
    "default_config",
    "evaluate",
    "optimize_gait",
    "simulate",
]

Config = Union[None, str, Mapping[str, Any]]


def _toml_value(v: Any, key: str) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x, key) for x in v) + "]"
    raise TypeError(f"config key `{key}`: {type(v).__name__} is not a TOML value")


def _toml(d: Mapping[str, Any], prefix: str = "") -> str:
    lines = []
    tables = []
    for k, v in d.items():
        if isinstance(v, Mapping):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {_toml_value(v, prefix + k)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in tables:
        name = prefix + k
        body = _toml(v, name + ".")
        out += f"\n[{name}]\n" + body
    return out


def _config(config: Config) -> Optional[str]:
    if config is None or isinstance(config, str):
        return config
    if isinstance(config, Mapping):
        return _toml(config) + "\n"
    raise TypeError(f"config must be None, TOML text, a path or a dict, not {type(config).__name__}")


def check_config(config: Config) -> str:
    """The configuration resolved (every key, defaults filled in), as TOML; raises ValueError naming a bad key."""
    text = _config(config)
    return _native.check_config(text if text is not None else "\n")


def optimize_gait(speed: Optional[float] = None, slope: float = 0.0, config: Config = None) -> Gait:
    """Optimises the periodic gait at ``speed`` [m/s] on ``slope`` [degrees]: stage 1 then the DDP."""
    return _native.optimize_gait(speed, slope, _config(config))


def build_library(config: Config = None, out: Optional[str] = None) -> Library:
    """Builds the gait library of the configuration's ``[library]`` grid (``out``: write and resume there)."""
    return _native.build_library(_config(config), out)


def simulate(
    gait: Gait,
    controller: str = "phase-interpolated",
    horizon: float = 10.0,
    slope: float = 0.0,
    pushes: Sequence[Tuple[float, float, float]] = (),
    x0: Any = None,
    library: Optional[Library] = None,
    config: Config = None,
    physical: bool = True,
) -> dict:
    """Simulates a controller on the gait; ``pushes`` are ``(impulse [N s], start [s], duration [s])``.

    With ``physical`` (the default) the run ends when the robot breaks one of its physical
    limits (the stance contact, the joints' ranges and speeds): ``broken_limit`` says which,
    when and by how much; ``physical=False`` simulates the pinned-foot model, which only falls.

    Returns ``t``, ``x``, ``u`` (numpy arrays), ``outputs`` and ``output_names``,
    ``impact_times``, ``survived``, ``fall_reason``, ``broken_limit``, ``final_time``, ``torque_cost``,
    ``peak_torque``.
    """
    return _native.simulate(gait, controller, horizon, slope, list(pushes), x0, library, _config(config), physical)


def evaluate(
    experiment: str,
    gait: Gait,
    library: Optional[Library] = None,
    config: Config = None,
    out: Optional[str] = None,
    **options: Any,
) -> dict:
    """Runs ``push``, ``incline``, ``pd`` or ``compare``; returns the dict of its ``evaluate-*.json``.

    ``options``: ``sweep``, ``horizon``, ``impulse``, ``at``, ``duration``, ``backward``, ``degrees``
    (the CLI's flags), ``literal`` (the paper's literal method's ``Gait``: its ``paper-literal``
    row). Raises ``GoalFailed`` when the default controller misses the goal (the artifact is
    written to ``out`` all the same).
    """
    return json.loads(_native.evaluate(experiment, gait, library, _config(config), out, **options))


def basin_map(
    gait: Gait,
    controller: str = "phase-interpolated",
    impulses: int = 17,
    max_impulse: float = 60.0,
    phases: int = 10,
    library: Optional[Library] = None,
    config: Config = None,
) -> dict:
    """The basin map of ``controller`` on ``gait``: the dict of ``cargo xtask basin``'s ``basin.json``.

    Survival over ``impulses`` push impulses from ``-max_impulse`` to ``max_impulse`` [N s] times
    ``phases`` push starts over one period after ``evaluation.push_at``; ``survived[k]`` is run
    ``k = i * phases + j``. ``hybrid_ocp.distributed.basin_map`` spreads the runs over a Dask client.
    """
    text, grid = _basin_grid(gait, controller, impulses, max_impulse, phases, config)
    return json.loads(_native.basin_map(grid, gait, None, library, text))


def _basin_grid(gait: Gait, controller: str, impulses: int, max_impulse: float, phases: int, config: Config):
    """The configuration (the gait's unless given) and the grid (JSON) of a basin map."""
    text = _config(config) or gait.config
    return text, _native.basin_grid(controller, impulses, max_impulse, phases, text)
