"""SITL-style dynamics service (DESIGN.md §3): a hexrotor and its autopilot.

Cores (no Zenoh): ``physics`` (6-DOF rigid body, RK4), ``wind``, ``attitude_control``
and ``mixer`` (the autopilot's inner loops), ``sensors`` (IMU, range finder),
``autopilot`` (PX4 / ArduPilot personalities), ``simulator`` (composes them, lockstep
``step_to``), ``mavlink_endpoint`` (pymavlink over UDP/TCP). ``node`` is the Zenoh
adapter and ``cli`` the ``contractflight sim`` command.
"""
