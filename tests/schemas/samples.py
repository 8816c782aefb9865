"""One valid instance of every registered message type (shared by the schema tests)."""
from __future__ import annotations

from schemas import messages as m

COV = [0.0] * 36


def sample_messages() -> list[m.Message]:
    return [
        m.CameraFrame(seq=3, stamp_ns=10, width=4, height=2, step=4, data=bytes(range(8))),
        m.CameraInfo(width=640, height=480, k=(400.0, 0.0, 320.0, 0.0, 400.0, 240.0, 0.0, 0.0, 1.0),
                     d=[0.1, -0.01, 0.0, 0.0, 0.0]),
        m.ImuSample(stamp_ns=5, accel_mps2=(0.1, 0.0, -9.8), gyro_radps=(0.0, 0.01, 0.0)),
        m.AttitudeSample(q_wxyz=(1.0, 0.0, 0.0, 0.0), rates_radps=(0.0, 0.0, 0.1)),
        m.RangeSample(distance_m=1.02, quality=90),
        m.VoEstimate(frame_seq=7, position_ned_m=(0.1, 0.2, -1.0), velocity_ned_mps=(0.0, 0.0, 0.0),
                     covariance=COV, mode_id=2, compute_time_s=0.012, deadline_s=0.034,
                     deadline_met=True, n_features=140),
        m.StateEstimate(position_ned_m=(0.1, 0.2, -1.0), velocity_ned_mps=(0.3, 0.0, 0.0), covariance=COV,
                        frame_seq=7, nis=2.5),
        m.Contract(mode_id=1, from_frame_seq=8, delta_s=0.03, epsilon_m=0.049),
        m.AttitudeSetpoint(roll_rad=0.05, pitch_rad=-0.02, thrust_accel_mps2=0.3,
                           apply_at_ns=1_000_034_000, frame_seq=7, mode_id=2),
        m.ControllerStatus(frame_seq=7, chosen_mode=1, costs=[1.0, 0.9, float("inf"), 1.2],
                           feasible=[True, True, False, True], solve_time_s=[1e-4] * 4),
        m.VehicleStatus(connected=True, armed=True, mode="OFFBOARD", autopilot="px4", offboard=True),
        m.GroundTruth(position_ned_m=(0.0, 0.0, -1.0), velocity_ned_mps=(0.0, 0.0, 0.0), q_wxyz=(1.0, 0.0, 0.0, 0.0)),
        m.ClockTick(stamp_ns=50_000_000, step_ns=2_000_000, real_time_factor=40.0),
        m.Health(service="mpc", state="running", topics=[m.TopicStats(key="cf/v1/a", direction="in", count=3)]),
        m.Command(target="bridge", verb="arm", request_id=4),
        m.CommandReply(request_id=4, ok=True, message="armed"),
        m.ContractViolation(mode_id=2, violated=True, reason="delay", frame_seq=9, delay_s=0.004, delta_s=0.0018,
                            error_m=0.01, epsilon_m=0.0064, broken_fraction=0.4),
    ]
