"""The runtime: the only package that touches Zenoh (DESIGN.md §3), and the one wiring of
every Node on either of its two transports.

- Zenoh (processes): ``session``, ``bus``, ``liveliness``; a node runs with
  ``node_lifecycle.run_process`` on the ``thread_driver`` (one worker thread, ``inbox``).
- In-process (lockstep): ``local_network`` + ``local_bus`` (same Bus API, no encode),
  ``executor`` (deterministic, on ``clock.SteppedClock``), ``lockstep_driver``,
  ``lockstep.LockstepStack`` (a stack file's nodes in one process), ``mavlink_pipe``.
- The Node: ``node`` (its surface), ``command_server``, ``health``, ``stats``,
  ``ratelog``; ``node_cli`` (options, ``run_node``); ``registry`` (command -> Node class);
  ``service_spec`` (a stack entry resolved and checked as its process would).
- Tools: ``cli`` (dispatch), ``launcher`` (``up``), ``router_cmd``, ``echo_cmd``,
  ``status_cmd``, ``cmd_cmd``, ``selfcheck``, ``demo``.

Import submodules explicitly. ``clock``, ``ratelog``, ``executor`` and ``mavlink_pipe`` are
plain Python and may be used by cores.
"""
