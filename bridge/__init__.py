"""MAVLink bridge to PX4 / ArduPilot (DESIGN.md §1, §6): docs/bridge.md."""
