"""SITL-style dynamics service (DESIGN.md §3): a hexrotor and its autopilot.

Cores (no Zenoh): ``physics`` (6-DOF rigid body, RK4), ``wind``, ``attitude_control``
and ``mixer`` (the autopilot's inner loops), ``sensors`` (IMU, range finder),
``autopilot`` (the shared state machine and the ``Personality`` protocol) with
``autopilot_px4`` / ``autopilot_ardupilot``, ``flight_modes`` (the behaviour of each
mode), ``simulator`` (composes them, ``step_to`` in simulated time), ``mavlink_endpoint``
(pymavlink over the ``mavlink_links``: UDP, TCP, the in-process pipe ``inproc:NAME``).
``node`` is the bus adapter (real time, or driven by a lockstep stack's executor) and
``cli`` the ``contractflight sim`` command.
"""
