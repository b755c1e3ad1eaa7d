"""Library builds and basin maps over a ``dask.distributed`` client.

Install with ``pip install ./crates/python[distributed]``. Any client
works: a ``LocalCluster`` on one machine, a ``dask_jobqueue`` cluster
(Slurm, PBS, ...) or workers started over ssh (README "From Python").

Both drivers give what one process gives (timings excepted):

* :func:`build_library` runs the library's continuation schedule
  (:class:`hybrid_ocp._native.LibraryPlan`): a grid point is submitted as
  soon as the point it starts from is solved, so each is solved from the
  start of the single-process build.
* :func:`basin_map` splits the map's independent runs into tasks and
  merges their results as ``cargo xtask merge basin`` does.
"""

from __future__ import annotations

import json
from typing import Any, Optional

from . import Config, Gait, Library, _basin_grid, _config, _native


def _as_completed():
    try:
        from distributed import as_completed
    except ImportError as e:  # pragma: no cover - depends on the extra
        raise ImportError("hybrid_ocp.distributed needs dask.distributed: pip install ./crates/python[distributed]") from e
    return as_completed


def build_library(client: Any, config: Config = None) -> Library:
    """The gait library of the configuration's ``[library]`` grid, its points solved on ``client``'s workers."""
    as_completed = _as_completed()
    plan = _native.LibraryPlan(_config(config))
    text = plan.config
    running = {}

    def submit(ready):
        for index, speed, slope, start in ready:
            f = client.submit(_native.solve_library_point, speed, slope, start, text, pure=False)
            running[f.key] = index
            yield f

    pending = as_completed(list(submit(plan.take_ready())))
    for future in pending:
        plan.complete(running.pop(future.key), future.result())
        for f in submit(plan.take_ready()):
            pending.add(f)
    return plan.finish()


def basin_map(
    client: Any,
    gait: Gait,
    controller: str = "phase-interpolated",
    impulses: int = 17,
    max_impulse: float = 60.0,
    phases: int = 10,
    library: Optional[Library] = None,
    config: Config = None,
    tasks: Optional[int] = None,
) -> dict:
    """The basin map (the dict of ``basin.json``) of ``controller`` on ``gait``, its runs spread over ``client``.

    ``tasks``: how many tasks the runs are split into (default: four per worker thread).
    """
    text, grid = _basin_grid(gait, controller, impulses, max_impulse, phases, config)
    runs = impulses * phases
    if tasks is None:
        tasks = 4 * max(1, sum(client.nthreads().values()))
    tasks = max(1, min(tasks, runs))
    shared_gait = client.scatter(gait, broadcast=True)
    shared_library = client.scatter(library, broadcast=True) if library is not None else None
    chunks = [list(range(i, runs, tasks)) for i in range(tasks)]
    futures = [
        client.submit(_native.basin_map, grid, shared_gait, chunk, shared_library, text, pure=False) for chunk in chunks
    ]
    return json.loads(_native.merge_basin(client.gather(futures)))
