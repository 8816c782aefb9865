"""Config of the motion-capture source (TOML, validated by msgspec); every field has its unit."""
from __future__ import annotations

from typing import Annotated, Literal

import msgspec
from msgspec import Meta

#: libmotioncapture's system types (motioncapture.connect's first argument)
SYSTEMS = ("vicon", "optitrack", "optitrack_closed_source", "qualisys", "vrpn", "nokov", "motionanalysis",
           "fzmotion", "mock")

PositiveS = Annotated[float, Meta(gt=0.0)]


class MocapConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """system: a libmotioncapture type (SYSTEMS); hostname: the mocap server's address
    (port where the system takes one, e.g. VRPN "host:3883"); rigid_body: the vehicle's name
    in the mocap software. world_frame: the mocap's axes, "zup_xnorth" (x north, y west, z up:
    Vicon/Qualisys/OptiTrack with Z up, the x axis pointed north) or "ned" (already NED).
    latency_s: the system's delay from exposure to our receipt [s] (measure it: docs/real-vehicle.md),
    subtracted from the receive instant to stamp the estimate. position_sigma_m [m],
    velocity_sigma_mps [m/s]: the estimate's standard deviations (measured with a static body).
    velocity_tau_s: time constant of the first-order low pass on the finite-difference
    velocity [s]. max_gap_s: a larger gap between poses restarts the velocity [s].
    options: further libmotioncapture options (strings), e.g. {"add_labeled_markers": "0"}."""

    system: Literal["vicon", "optitrack", "optitrack_closed_source", "qualisys", "vrpn", "nokov",
                    "motionanalysis", "fzmotion", "mock"] = "vicon"
    hostname: str = "127.0.0.1"
    rigid_body: str = "v1"
    world_frame: Literal["zup_xnorth", "ned"] = "zup_xnorth"
    latency_s: Annotated[float, Meta(ge=0.0, le=0.5)] = 0.005
    position_sigma_m: PositiveS = 0.002
    velocity_sigma_mps: PositiveS = 0.03
    velocity_tau_s: PositiveS = 0.03
    max_gap_s: PositiveS = 0.1
    options: dict[str, str] = {}
