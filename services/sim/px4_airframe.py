"""The PX4 airframe of our hexrotor, written from the vehicle file, and the rootfs PX4 SITL
boots it from (its install's etc/ plus this airframe).

PX4 has no stock SITL airframe of this hexa: 3011_jsbsim_hexarotor_x leaves CA_ROTOR_COUNT
at rc.mc_defaults' 4 and puts rotor 0 on the right. So ``airframe_script`` states the
control allocation of *our* rotors (services/sim/physics.rotor_positions, ROTOR_SPIN):
CA_ROTORi_PX/PY = rotor i's position [m], CA_ROTORi_KM = spin_i * k_M/k_T (PX4: KM > 0 is
counter-clockwise, a positive body z reaction torque, our spin +1), PWM_MAIN_FUNCi = Motor i,
so HIL_ACTUATOR_CONTROLS controls[i] is our rotor i. THR_MDL_FAC 1: PX4 makes thrust
proportional to output^2, which is our rotor (output = rotor speed, thrust ~ speed^2), so
MPC_THR_HOVER is our hover thrust m g / (6 T_max) exactly. COM_RCL_EXCEPT 4: no RC is
needed in OFFBOARD (the sim has none); NAV_DLL_ACT 0: no GCS needed.

Extra parameter files (the sim's ``firmware.params``, e.g. deploy/autopilots/px4/vision.params)
hold ``NAME VALUE`` lines (``#`` comments); they become ``param set-default`` lines after
ours, so they win, and a fresh run folder boots with them.
"""
from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path

from services.sim.physics import ROTOR_SPIN, rotor_positions
from services.sim.vehicle import VehicleConfig

#: PX4_SIM_MODEL of our airframe (file etc/init.d-posix/airframes/<AIRFRAME_ID>_<name>)
AIRFRAME_MODEL = "cf_hexa_x"
AIRFRAME_ID = 10050


def param_lines(files: Sequence[str | Path]) -> list[str]:
    """``param set-default NAME VALUE`` of every ``NAME VALUE`` line of the files (module doc)."""
    out = []
    for f in files:
        for raw in Path(f).expanduser().read_text().splitlines():
            words = raw.split("#", 1)[0].split()
            if not words:
                continue
            if len(words) != 2:
                raise ValueError(f"{f}: {raw!r} is not 'NAME VALUE'")
            out.append(f"param set-default {words[0]} {words[1]}")
    return out


def airframe_script(vehicle: VehicleConfig, params: Sequence[str | Path] = ()) -> str:
    """The airframe file's text (module doc); ``params``: extra parameter files."""
    af = vehicle.airframe
    lines = ["#!/bin/sh", "#", f"# @name contractflight {vehicle.name} (written by services/sim/px4_airframe.py)",
             "#", "# @type Hexarotor x", "#", ". ${R}etc/init.d/rc.mc_defaults", "",
             "param set-default MAV_TYPE 13", "param set-default CA_AIRFRAME 0", "param set-default CA_ROTOR_COUNT 6"]
    for i, ((x, y), spin) in enumerate(zip(rotor_positions(af.arm_length_m), ROTOR_SPIN, strict=True)):
        lines += [f"param set-default CA_ROTOR{i}_PX {x:.6f}", f"param set-default CA_ROTOR{i}_PY {y:.6f}",
                  f"param set-default CA_ROTOR{i}_KM {spin * af.yaw_moment_per_thrust_m:.6f}",
                  f"param set-default PWM_MAIN_FUNC{i + 1} {101 + i}"]
    lines += ["param set-default THR_MDL_FAC 1.0", f"param set-default MPC_THR_HOVER {af.hover_thrust():.4f}",
              "param set-default COM_RCL_EXCEPT 4", "param set-default NAV_DLL_ACT 0"]
    return "\n".join([*lines, *param_lines(params), ""])


def px4_rootfs(install: Path, run_dir: Path, vehicle: VehicleConfig, params: Sequence[str | Path] = ()) -> Path:
    """run_dir/rootfs with a copy of the install's etc/ and our airframe (with the extra
    parameter files ``params``) added; returns the folder holding etc/ (PX4's data path is <it>/etc)."""
    root = run_dir / "rootfs"
    etc = root / "etc"
    if etc.exists():
        shutil.rmtree(etc)
    shutil.copytree(install / "etc", etc, symlinks=True)
    frame = etc / "init.d-posix" / "airframes" / f"{AIRFRAME_ID}_{AIRFRAME_MODEL}"
    frame.write_text(airframe_script(vehicle, params))
    frame.chmod(0o755)
    return root
