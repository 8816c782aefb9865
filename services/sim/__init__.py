"""SITL-style dynamics service (DESIGN.md §3): a hexrotor and its autopilot.

Cores (no Zenoh): ``physics`` (6-DOF rigid body, RK4), ``wind``, ``attitude_control``
and ``mixer`` (the autopilot's inner loops), ``sensors`` (IMU, range finder),
``autopilot`` (the shared state machine and the ``Personality`` protocol) with
``autopilot_px4`` / ``autopilot_ardupilot``, ``flight_modes`` (the behaviour of each
mode), ``simulator`` (composes them, ``step_to`` in simulated time), ``mavlink_endpoint``
(pymavlink over the ``mavlink_links``: UDP, TCP, the in-process pipe ``inproc:NAME``).

Firmware in the loop (config ``backend``): real autopilot firmware flies the same physics,
sensors and camera instead of a personality. ``ardupilot_json`` / ``ardupilot_lockstep``
(ArduPilot SITL's JSON physics interface, UDP) and ``px4_hil`` / ``px4_lockstep`` (PX4's
simulator MAVLink API, TCP 4560 + N; ``px4_airframe`` writes our hexa as a PX4 airframe) are
the pure protocol and lockstep cores; ``firmware_links`` holds their sockets and the real-time
loop, ``firmware_process`` starts and stops the firmware binary.

``node`` is the bus adapter (real time, driven by a lockstep stack's executor, or paced by a
firmware) and ``cli`` the ``contractflight sim`` command.
"""
