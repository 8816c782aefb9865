"""The content of ``fcu/status`` (VehicleStatus): the autopilot as reported, the failsafe, the
setpoint counters, the hover thrust in use (learned, bridge/hover_thrust.py; 0 with
climb-rate semantics, where the autopilot's own loop holds the height), the attitude trim in
use (learned, bridge/tilt_trim.py) and the message: the
pre-flight check's failure first, then a mode change the bridge did not ask for (bridge/mode_watch.py),
else the autopilot's last STATUSTEXT or bridge note."""
from __future__ import annotations

from typing import Any

from schemas.messages import VehicleStatus


def vehicle_status(now_ns: int, connected: bool, fcu: Any, failsafe: Any, sched: Any, admission: Any,
                   blocked: str) -> VehicleStatus:
    """fcu: the AutopilotSession; failsafe, sched, admission: the bridge's cores."""
    ap, mapper = fcu.ap, fcu.mapper
    return VehicleStatus(
        stamp_ns=now_ns, connected=connected, armed=ap.armed, mode=ap.mode, offboard=ap.offboard,
        autopilot=ap.personality, failsafe=failsafe.reason, setpoint_age_s=failsafe.setpoint_age_s(now_ns),
        late_setpoints=sched.late, rejected_setpoints=mapper.rejected + admission.dropped, battery_v=ap.battery_v,
        message=(blocked or fcu.modes.note or fcu.text)[:200],
        hover_thrust=mapper.hover_thrust if mapper.semantics == "thrust" else 0.0,
        trim_accel_ne_mps2=(float(mapper.trim_accel_ne[0]), float(mapper.trim_accel_ne[1])))
