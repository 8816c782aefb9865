"""The contract monitor in a closed-loop lockstep flight with the real VO
(deploy/stacks/lockstep-vo.toml: sim camera -> camera ingest -> VO -> fusion -> MPC ->
bridge -> sim) on the shipped sim-vo profile, the hourglass at its own speed (up to
1.4 m/s: the envelope the profile was measured in), the monitor on (its default; set
explicitly here so the test does not depend on it):

- nominal: the flight with the monitor on flies every scored frame inside the volume
  (the monitor reports modes only in the take-off transient: LOST on the ground, 2-4 cm
  innovations while climbing below the profiled 0.6 m; docs/VO.md gives the figures);
- degraded on purpose: the VO node is given a tighter CPU budget for the mode the MPC
  flew most (its delta x 0.1 in the profile the VO node reads; fusion and the MPC keep
  the shipped contract), so the mode's work is cut short and it breaks its contract in
  steady flight, where the nominal flight reported nothing. The monitor publishes the
  violation, the MPC's contract for the next frame is already another mode and stays
  off it until the mode is cleared, and the flight stays inside the volume without a
  failsafe.
(At twice the speed, beyond the profiled envelope, every mode breaks its error contract:
docs/VO.md.)"""
from __future__ import annotations

from collections import Counter
from pathlib import Path

import msgspec
import pytest

from schemas.messages import Contract, ContractViolation
from schemas.profile import load_profile, save_profile
from services.experiment.config import STACK_FOR_ESTIMATOR, FlightConfig, Setting
from services.experiment.flight import Flight, service_setup
from services.experiment.metrics import FlightScore
from services.vo.contract_monitor import MonitorConfig

STACK = STACK_FOR_ESTIMATOR["vo"]
FLIGHT = FlightConfig(stack=STACK, takeoff_s=3.0, settle_s=1.5, extra_s=0.0)

pytestmark = pytest.mark.slow


def _fly(vo_profile: str | None = None) -> tuple[Flight, FlightScore, list[Contract], list[ContractViolation]]:
    contracts: list[Contract] = []
    verdicts: list[ContractViolation] = []
    flight = Flight(Setting(controller="rampc", alpha=0.0), FLIGHT,
                    taps=[(Contract, contracts.append), (ContractViolation, verdicts.append)])
    vo_cfg, _ = service_setup(STACK, "vo")
    vo_cfg = msgspec.structs.replace(vo_cfg, monitor=MonitorConfig(enabled=True))
    flight.configs["vo"] = msgspec.structs.replace(vo_cfg, profile=vo_profile) if vo_profile else vo_cfg
    score = flight.run()
    return flight, score, contracts, verdicts


@pytest.fixture(scope="module")
def nominal():
    return _fly()


def _tight(tmp_path: Path, mode_id: int, factor: float) -> str:
    shipped = load_profile(service_setup(STACK, "vo")[0].profile)
    modes = [msgspec.structs.replace(m, delta_s=m.delta_s * factor) if m.id == mode_id else m for m in shipped.modes]
    path = tmp_path / "vo-budget.toml"
    save_profile(msgspec.structs.replace(shipped, modes=modes), path)
    return str(path)


def test_the_nominal_flight_with_the_monitor_on_flies_every_frame_inside_the_volume(nominal):
    flight, score, _, _ = nominal
    assert score.violations == 0 and not score.failsafe and score.steps == flight.n_scored


def test_a_mode_on_a_tighter_cpu_budget_is_reported_and_the_mpc_switches_away_on_the_next_frame(nominal, tmp_path):
    flight0, _, contracts0, verdicts0 = nominal
    flown = Counter(c.mode_id for c in contracts0 if c.stamp_ns >= flight0.t0_ns).most_common(1)[0][0]
    quiet_from = max((v.frame_seq for v in verdicts0 if v.violated), default=0)  # the nominal's last report
    flight, score, contracts, verdicts = _fly(_tight(tmp_path, flown, 0.1))
    hits = [v for v in verdicts if v.violated and v.mode_id == flown and v.frame_seq > quiet_from]
    assert hits, (quiet_from, verdicts)
    first = hits[0]
    cleared = [v for v in verdicts if not v.violated and v.mode_id == flown and v.stamp_ns > first.stamp_ns]
    until = cleared[0].stamp_ns if cleared else None
    # the violation comes with frame k's estimate; the first contract the MPC sends after
    # it (on the next fused estimate it gets: frame k + 1's, or a later one while the
    # degraded mode is LOST) is already another mode, and so is every one until cleared
    after = sorted((c for c in contracts if c.stamp_ns >= first.stamp_ns
                    and (until is None or c.stamp_ns < until)), key=lambda c: c.stamp_ns)
    assert after and all(c.mode_id != flown for c in after), [(c.from_frame_seq, c.mode_id) for c in after[:5]]
    assert after[0].from_frame_seq > first.frame_seq
    assert score.violations == 0 and not score.failsafe
