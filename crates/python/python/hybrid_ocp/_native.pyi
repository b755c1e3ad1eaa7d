"""Type stubs of the compiled module (the Rust crate ``crates/python``)."""

from os import PathLike
from typing import Any, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

_Path = Union[str, PathLike[str]]
_Batch = npt.ArrayLike  # shape (d,) for one row, (n, d) for a batch

class GoalFailed(Exception):
    """The run completed and its artifact is written, but the default controller missed the goal."""

class BipedModel:
    """The five-link biped of a configuration on a slope; every method takes one state or a batch."""

    def __init__(self, slope_deg: float = 0.0, config: Optional[str] = None) -> None: ...
    @property
    def slope(self) -> float:
        """The ground slope [rad]."""
    def flow(self, x: _Batch, u: _Batch) -> npt.NDArray[np.float64]:
        """``xdot = f(x, u)``: (10,) or (n, 10) from states (10,)/(n, 10) and torques (5,)/(n, 5)."""
    def impact(self, x: _Batch) -> npt.NDArray[np.float64]:
        """The impact map ``x+ = H(x-)`` (relabelling and plastic impact)."""
    def guard(self, x: _Batch) -> Union[float, npt.NDArray[np.float64]]:
        """The swing foot's height above the ground [m]."""
    def cop(self, x: _Batch, u: _Batch) -> Union[float, npt.NDArray[np.float64]]:
        """The centre of pressure from the stance ankle [m] (NaN without a positive normal force)."""
    def ground_force(self, x: _Batch, u: _Batch) -> npt.NDArray[np.float64]:
        """The ground reaction on the stance foot, (tangential, normal) [N]."""

class Gait:
    """A periodic gait: the collocation optimum and its DDP refinement with the local models."""

    @staticmethod
    def load(path: _Path) -> Gait: ...
    def save(self, path: _Path) -> None: ...
    def to_json(self) -> str: ...
    @staticmethod
    def from_json(text: str) -> Gait: ...
    @property
    def speed(self) -> float: ...
    @property
    def slope_degrees(self) -> float: ...
    @property
    def period(self) -> float: ...
    @property
    def step_length(self) -> float: ...
    @property
    def mean_speed(self) -> float: ...
    @property
    def collocation_status(self) -> Optional[str]: ...
    @property
    def collocation_cost(self) -> float: ...
    @property
    def ddp_status(self) -> Optional[str]: ...
    @property
    def value(self) -> Optional[float]: ...
    @property
    def dt(self) -> float: ...
    @property
    def states(self) -> npt.NDArray[np.float64]:
        """x_bar, shape (N + 1, 10)."""
    @property
    def controls(self) -> npt.NDArray[np.float64]:
        """u_bar, shape (N, 5)."""
    @property
    def gains(self) -> npt.NDArray[np.float64]:
        """K, shape (N, 5, 10): u = u_bar - K (x - x_bar)."""
    @property
    def value_gradients(self) -> npt.NDArray[np.float64]:
        """V_x, shape (N, 10)."""
    @property
    def value_hessians(self) -> npt.NDArray[np.float64]:
        """V_xx, shape (N, 10, 10)."""
    @property
    def config(self) -> str:
        """The resolved configuration (TOML) the gait was made with."""

class Library:
    """A gait library over a grid of speeds and slopes."""

    @staticmethod
    def load(path: _Path) -> Library: ...
    def save(self, path: _Path) -> None: ...
    def to_json(self) -> str: ...
    @staticmethod
    def from_json(text: str) -> Library: ...
    @property
    def gaits(self) -> list[Gait]: ...
    @property
    def speeds(self) -> list[float]: ...
    @property
    def slopes(self) -> list[float]: ...
    @property
    def failures(self) -> str:
        """The grid points left out, as JSON text."""
    def __len__(self) -> int: ...

class LibraryPlan:
    """The continuation schedule of a library build, for drivers that solve its points elsewhere."""

    def __init__(self, config: Optional[str] = ...) -> None: ...
    @property
    def config(self) -> str: ...
    def take_ready(self) -> list[Tuple[int, float, float, Optional[str]]]:
        """The points whose start is settled: (index, speed, slope, start gait JSON or None)."""
    def complete(self, index: int, result: str) -> None: ...
    @property
    def remaining(self) -> int: ...
    def __len__(self) -> int: ...
    def finish(self) -> Library: ...

def solve_library_point(speed: float, slope: float, start: Optional[str] = ..., config: Optional[str] = ...) -> str: ...
def basin_grid(
    controller: str = ..., impulses: int = ..., max_impulse: float = ..., phases: int = ..., config: Optional[str] = ...
) -> str: ...
def basin_map(
    grid: str,
    gait: Gait,
    runs: Optional[Sequence[int]] = ...,
    library: Optional[Library] = ...,
    config: Optional[str] = ...,
) -> str: ...
def merge_basin(shards: Sequence[str]) -> str: ...
def default_config() -> str:
    """The commented default configuration (TOML)."""

def check_config(config: str) -> str: ...
def optimize_gait(speed: Optional[float], slope: float, config: Optional[str]) -> Gait: ...
def build_library(config: Optional[str], out: Optional[_Path]) -> Library: ...
def controllers() -> list[str]:
    """The controllers' names, the default first."""

def simulate(
    gait: Gait,
    controller: str = ...,
    horizon: float = ...,
    slope: float = ...,
    pushes: Sequence[Tuple[float, float, float]] = ...,
    x0: Optional[npt.ArrayLike] = ...,
    library: Optional[Library] = ...,
    config: Optional[str] = ...,
    physical: bool = ...,
) -> dict[str, Any]: ...
def evaluate(
    experiment: str,
    gait: Gait,
    library: Optional[Library] = ...,
    config: Optional[str] = ...,
    out: Optional[_Path] = ...,
    sweep: bool = ...,
    horizon: Optional[float] = ...,
    impulse: Optional[float] = ...,
    at: Optional[float] = ...,
    duration: Optional[float] = ...,
    backward: bool = ...,
    degrees: Optional[float] = ...,
    literal: Optional[Gait] = ...,
) -> str: ...
