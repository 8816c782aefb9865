"""Flight recording in MCAP (the one recording format of the project): every bus topic on
its own channel as JSON with a JSON Schema derived from its msgspec Struct, plus the
vehicle's pose, frames and camera images on Foxglove's well-known schemas; replay into a
bus, the flight report, and the live Foxglove WebSocket view (docs/recording.md).

Cores (no zenoh): json_form, foxglove_form, mcap_writer, mcap_reader, flight_report.
Adapters: node (the recorder Node), replay, viz and the command-line entry points.
The ``mcap`` and ``foxglove`` packages are imported only by the modules that use them.
"""
