"""The online contract monitor (services/vo/contract_monitor.py) and the MPC's mode gate
(services/mpc/mode_gate.py): a mode degraded on purpose (its compute budget tightened
through the cost model: a core 6x slower; the shipped deltas, wall-clock time on the
profiling machine, sit above the cost model's figures, so a mildly slower core does not bind;
modes 4-7 have the slack to absorb even 6x, as an anytime estimator should) is reported, on the VO's own estimates for
frames drawn by the sim's renderer; the MpcNode, in lockstep, sends the Contract for
another mode on the first estimate after the violation, and the mode again once cleared.

The reference of the innovation here is the truth dressed as the fused state (5 mm std);
in flight it is fusion's StateEstimate."""
from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np
import tomli_w

from schemas.messages import Contract, ContractViolation, ControllerStatus, StateEstimate
from schemas.profile import load_profile
from schemas.stack import ServiceSpec, StackConfig
from services.mpc.config import load_mpc_config
from services.runtime.lockstep import LockstepStack
from services.vo.contract_monitor import ContractMonitor, MonitorConfig
from services.vo.contract_vo import ContractVo, VoFrame
from services.vo.deadline import CostModel, ModelComputeClock, StageCostModel
from services.vo.vo_config import modes_from_profile

ROOT = Path(__file__).resolve().parents[2]
SIM_PROFILE = ROOT / "deploy/profiles/sim-vo.toml"
PAPER_PROFILE = ROOT / "deploy/profiles/paper-odroid-svo.toml"
PERIOD_NS = 50_000_000
HOVER_NED_M = (0.0, 0.0, -1.0)
#: how much dearer every stage is on the degraded core (mode 2 then breaks its epsilon)
SLOW = 6.0


def _slow(model: CostModel, factor: float) -> CostModel:
    """Every stage ``factor`` times dearer (a slower or busier core)."""
    def s(m: StageCostModel) -> StageCostModel:
        return StageCostModel(fixed_s=m.fixed_s * factor, per_unit_s=m.per_unit_s * factor)
    return CostModel(frame=s(model.frame), klt=s(model.klt), ransac=s(model.ransac), refine=s(model.refine),
                     detect=s(model.detect))


def _reference(f, stamp_ns: int) -> StateEstimate:
    cov = np.diag([0.005 ** 2] * 3 + [0.02 ** 2] * 3).ravel().tolist()
    return StateEstimate(stamp_ns=stamp_ns, position_ned_m=tuple(f.truth_position_ned_m),
                         velocity_ned_mps=tuple(f.truth_velocity_ned_mps), covariance=cov, frame_seq=f.frame_seq)


def _monitored(flight, mode_id: int, clock_model: CostModel) -> list[tuple[int, ContractViolation]]:
    profile = load_profile(SIM_PROFILE)
    vo = ContractVo(flight.camera, modes_from_profile(profile), initial_mode=mode_id,
                    initial_position_ned_m=flight.frames[0].truth_position_ned_m,
                    clock=ModelComputeClock(clock_model))
    monitor, out, previous = ContractMonitor(profile, MonitorConfig(enabled=True)), [], None
    for k, f in enumerate(flight.frames):
        est = vo.process(VoFrame(image=f.image, stamp_ns=f.stamp_ns, frame_seq=f.frame_seq, q_wxyz=f.q_wxyz,
                                 range_m=f.range_m))
        for v in monitor.tick(f.stamp_ns):
            out.append((k, v))
        hit = monitor.on_estimate(est, 0.0, previous)
        if hit is not None:
            out.append((k, hit))
        previous = _reference(f, f.stamp_ns)
    return out


def test_a_mode_on_a_6x_slower_core_is_reported_and_a_healthy_one_is_not(flight_short):
    assert _monitored(flight_short, 2, CostModel()) == []
    got = _monitored(flight_short, 2, _slow(CostModel(), SLOW))
    first_k, first = got[0]
    # the anytime VO cuts its work to the deadline, so a slow core breaks delta (the first
    # map) and epsilon (the truncated tracking) together
    assert first.violated and first.reason in ("delay", "error", "lost") and first.mode_id == 2
    assert first.broken_fraction > MonitorConfig().max_broken_fraction
    assert first_k <= MonitorConfig().min_frames  # judged on the first window's frames
    cleared = [(k, v) for k, v in got if not v.violated]
    assert cleared and cleared[0][0] - first_k == round(MonitorConfig().hold_s * 1e9 / PERIOD_NS)
    again = [(k, v) for k, v in got if v.violated][1]  # still slow after probation: blocked again
    assert again[0] > cleared[0][0]


def test_the_mode_gate_of_the_mpc_node_switches_away_on_the_next_frame_and_back_once_cleared(tmp_path):
    traj = tmp_path / "hover.toml"
    traj.write_text(tomli_w.dumps({"name": "hover", "waypoints": [
        {"t_s": 0.0, "position_ned_m": list(HOVER_NED_M), "velocity_ned_mps": [0.0] * 3},
        {"t_s": 60.0, "position_ned_m": list(HOVER_NED_M), "velocity_ned_mps": [0.0] * 3}]}))
    cfg = msgspec.structs.replace(load_mpc_config(str(ROOT / "deploy/mpc.toml")), trajectory=str(traj),
                                  profile_path=str(PAPER_PROFILE))
    stack = StackConfig(vehicle="gate", clock="lockstep",
                        services=[ServiceSpec(name="mpc", command="mpc", args=["run"])])
    contracts: list[Contract] = []
    statuses: list[ControllerStatus] = []
    with LockstepStack(stack, configs={"mpc": cfg}) as ls:
        ls.tap(Contract, contracts.append)
        ls.tap(ControllerStatus, statuses.append)
        est, viol = ls.bus.publisher(StateEstimate), ls.bus.publisher(ContractViolation)
        reply = ls.command("mpc", "start")
        assert reply is not None and reply.ok, reply
        t0, mode = ls.now_ns() + PERIOD_NS, 0
        for k in range(30):
            t = t0 + k * PERIOD_NS
            ls.run_until(t)
            if k == 10:
                chosen = contracts[-1].mode_id
                viol.put(ContractViolation(stamp_ns=t, mode_id=chosen, violated=True, reason="delay",
                                           frame_seq=k))
                ls.run_for(0.001)
                # answered at once, before the next estimate: a lost mode would give none
                assert contracts[-1].mode_id != chosen and contracts[-1].from_frame_seq == k + 1
            if k == 20:
                viol.put(ContractViolation(stamp_ns=t, mode_id=chosen, violated=False, reason="cleared"))
                ls.run_for(0.001)
            mode = contracts[-1].mode_id if contracts else mode
            est.put(StateEstimate(stamp_ns=ls.now_ns(), position_ned_m=HOVER_NED_M, velocity_ned_mps=(0.0,) * 3,
                                  covariance=[0.0] * 36, kind="frame", frame_seq=k, mode_id=mode))
        ls.run_for(0.02)
        assert ls.callback_errors() == {"mpc": 0}
    by_frame = {c.from_frame_seq - 1: c for c in contracts}
    assert all(by_frame[k].mode_id == chosen for k in range(5, 10))  # hover: one mode is best
    assert all(by_frame[k].mode_id != chosen for k in range(10, 20))  # the first frame after the violation on
    assert all("mode_blocked" in s.flags for s in statuses if 10 <= s.frame_seq < 20)
    assert by_frame[20].mode_id == chosen  # shown good again: chosen again


def test_two_lost_estimates_in_a_row_are_a_violation_before_the_window_fills():
    """A lost mode gives fusion nothing, so the MPC gets no state to step on: the monitor
    does not wait for min_frames (5) but reports the second LOST in a row (lost_frames)."""
    from schemas.messages import QUALITY_LOST, QUALITY_OK, VoEstimate

    profile = load_profile(SIM_PROFILE)
    m = profile.modes[0]
    monitor = ContractMonitor(profile, MonitorConfig(enabled=True))

    def est(k: int, quality: int) -> VoEstimate:
        return VoEstimate(stamp_ns=k * PERIOD_NS, position_ned_m=HOVER_NED_M, velocity_ned_mps=(0.0,) * 3,
                          covariance=[1e-6] * 36, frame_seq=k, mode_id=m.id, quality=quality,
                          compute_time_s=0.5 * m.delta_s, deadline_s=m.delta_s, deadline_met=True)

    ref = StateEstimate(stamp_ns=0, position_ned_m=HOVER_NED_M, velocity_ned_mps=(0.0,) * 3,
                        covariance=[0.0] * 36)
    # one LOST between good frames is not a streak; two in a row are
    verdicts = [monitor.on_estimate(est(k, q), 0.0, msgspec.structs.replace(ref, stamp_ns=k * PERIOD_NS))
                for k, q in enumerate([QUALITY_OK, QUALITY_LOST, QUALITY_OK, QUALITY_LOST, QUALITY_LOST])]
    assert verdicts[:4] == [None] * 4
    assert verdicts[4] is not None and verdicts[4].violated and verdicts[4].reason == "lost"
    assert verdicts[4].frame_seq == 4 and monitor.blocked == {m.id}
