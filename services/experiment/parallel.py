"""Fly a list of flights in parallel: on the local cores (a process pool, every flight in
a fresh process: the lockstep runtime's MAVLink pipe names are process-global), or on
a Dask distributed cluster (``--cluster ADDRESS``; the optional extra
``contractflight[cluster]``). The scores come back in the order of the jobs whatever the
order of completion, so a parallel run writes the same scores file, bit for bit, as a
serial one (every flight is a deterministic function of its setting and config).

Why Dask and not Ray: ``distributed`` is pure Python (a few MB over numpy, msgpack,
tornado), which a flight stack's venv carries without cost; Ray's wheel is a >60 MB
native runtime with its own object store and dashboard, for a workload of a few hundred
independent, seconds-long, CPU-bound tasks that needs none of that.
"""
from __future__ import annotations

import multiprocessing
import os
import sys
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from services.experiment.config import FlightConfig, Setting
from services.experiment.metrics import FlightScore


@dataclass(frozen=True)
class Job:
    """One flight of a grid; plot: write that flight's tracking plot there (PNG)."""

    setting: Setting
    config: FlightConfig
    plot: str = ""
    plot_title: str = ""


#: one flight at a time per process (the MAVLink pipe names are process-global)
_FLY_LOCK = threading.Lock()


def fly_job(job: Job) -> FlightScore:
    """Fly one job in this process (the worker function of every runner)."""
    from services.experiment.flight import fly, quiet_nodes
    from services.experiment.report import plot_flight

    quiet_nodes()
    with _FLY_LOCK:
        score, log = fly(job.setting, job.config)
    if job.plot:
        plot_flight(log.arrays(), job.plot_title, Path(job.plot))
    return score


def warm_designs(jobs: list[Job]) -> None:
    """Build (or load) each design kind the jobs need once, here, before the pool starts:
    parallel flights would otherwise all build the same sets and race on the cache file."""
    from services.experiment.flight import Flight
    from services.mpc.cache import design_key
    from services.mpc.controller import DESIGN_KIND, load_design

    seen = set()
    for job in jobs:
        flight = Flight(job.setting, job.config)
        kind = DESIGN_KIND[flight.mpc_cfg.controller]
        key = design_key(flight.profile, flight.mpc_cfg, kind)
        if key not in seen:
            seen.add(key)
            load_design(flight.profile, flight.mpc_cfg, kind)
        flight._dir.cleanup()


def default_workers() -> int:
    """The cores this process may use."""
    return max(1, len(os.sched_getaffinity(0)))


def progress_bar(total: int, quiet: bool):
    """A tqdm bar with ETA on stderr; disabled with quiet or when stderr is not a TTY."""
    from tqdm import tqdm

    return tqdm(total=total, unit="flight", file=sys.stderr, dynamic_ncols=True,
                disable=quiet or not sys.stderr.isatty())


def run_jobs(jobs: list[Job], workers: int = 0, cluster: str = "", quiet: bool = False,
             on_done: Callable[[Job, Any], None] | None = None,
             worker: Callable[[Job], Any] = fly_job) -> list[Any]:
    """Results of ``worker`` (default: fly_job's scores) on ``jobs``, in their order. workers:
    local processes (0 = every core, 1 = serial in this process); cluster: a Dask scheduler
    address (overrides workers). worker must be a module-level function (it is pickled)."""
    if cluster:
        done = _dask(jobs, cluster, worker)
    elif (workers or default_workers()) == 1:
        done = ((i, worker(j)) for i, j in enumerate(jobs))
    else:
        warm_designs(jobs)
        done = _pool(jobs, workers or default_workers(), worker)
    scores: list[Any] = [None] * len(jobs)
    with progress_bar(len(jobs), quiet) as bar:
        for i, score in done:
            scores[i] = score
            if on_done is not None:
                on_done(jobs[i], score)
            bar.update(1)
    return [s for s in scores if s is not None]


#: imported once by the forkserver, so a flight's fresh process starts with them
PRELOAD = ["services.experiment.flight", "services.experiment.report", "services.mpc.node", "services.sim.node",
           "services.fusion.node", "services.vo.node", "bridge.node"]


def seed_major(jobs: list[Job]) -> list[int]:
    """Job indices, every setting's first seed before any second one: a run stopped early
    has paired flights of every setting (the scores keep the jobs' order)."""
    return sorted(range(len(jobs)), key=lambda i: (jobs[i].config.seed, i))


def _pool(jobs: list[Job], workers: int, worker: Callable[[Job], Any]) -> Iterable[tuple[int, Any]]:
    """A forkserver pool (the flight modules preloaded once), a fresh process per flight."""
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)) or 1, mp_context=ctx,
                             max_tasks_per_child=1) as pool:
        futures = {pool.submit(worker, jobs[i]): i for i in seed_major(jobs)}
        for f in as_completed(futures):
            yield futures[f], f.result()


def _dask(jobs: list[Job], address: str, worker: Callable[[Job], Any]) -> Iterable[tuple[int, Any]]:
    """Every job a task on the Dask cluster at ``address`` (pure=False: never deduplicated)."""
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError as e:
        raise SystemExit("--cluster needs Dask distributed: pip install 'contractflight[cluster]'") from e
    with Client(address) as client:
        order = seed_major(jobs)
        futures = client.map(worker, [jobs[i] for i in order], pure=False)
        index = {f.key: i for i, f in zip(order, futures, strict=True)}
        for f in dask_completed(futures):
            yield index[f.key], f.result()
