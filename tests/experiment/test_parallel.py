"""The parallel runner gives the serial run's scores, bit for bit (apart from the
wall-clock fields, metrics.WALL_CLOCK_FIELDS), in the jobs' order: 4 flights on a local
process pool and on a local Dask cluster (distributed.LocalCluster, worker processes)
started here, against the same 4 flights flown one after another in this process."""
from __future__ import annotations

import msgspec
import pytest

from services.experiment.config import FlightConfig, Setting
from services.experiment.metrics import without_wall_clock
from services.experiment.parallel import Job, run_jobs

pytestmark = pytest.mark.slow  # a process pool and a dask cluster, each flying the grid

JOBS = [Job(Setting(controller=c, alpha=0.01, fixed_mode=3), FlightConfig(time_scale=2.0, seed=seed))
        for c in ("fixed_rmpc", "rampc") for seed in (0, 1)]


def encoded(scores) -> bytes:
    return msgspec.json.encode([without_wall_clock(s) for s in scores])


@pytest.fixture(scope="module")
def serial() -> bytes:
    scores = run_jobs(JOBS, workers=1, quiet=True)
    assert [(s.label, s.seed) for s in scores] == [(j.setting.label, j.config.seed) for j in JOBS]
    assert len({s.j_true for s in scores}) == 4      # four different flights, not one repeated
    return encoded(scores)


def test_a_local_process_pool_gives_the_serial_scores(serial):
    assert encoded(run_jobs(JOBS, workers=2, quiet=True)) == serial


def test_a_dask_cluster_gives_the_serial_scores(serial):
    distributed = pytest.importorskip("distributed", reason="Dask distributed is not installed "
                                      "(pip install 'contractflight[cluster]')")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        assert encoded(run_jobs(JOBS, cluster=cluster.scheduler_address, quiet=True)) == serial
