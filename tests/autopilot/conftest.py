"""Where the real autopilot firmware is, for the tests marked `autopilot` (every test in this folder).

The binaries are built outside the repository by deploy/sitl/build-px4.sh and
deploy/sitl/build-ardupilot.sh (deploy/sitl/README.md). The tests find them through
- CF_PX4_SITL: the PX4 SITL install folder (bin/px4 and etc/, as build-px4.sh installs them),
- CF_ARDUPILOT_SITL: the arducopter SITL binary (copter.parm and copter-hexa.parm beside it, or
  an ArduPilot tree's build/sitl/bin/arducopter with Tools/autotest/default_params),
and default to what the build scripts install: $CF_FIRMWARE_DIR/px4 and
$CF_FIRMWARE_DIR/ardupilot/arducopter, CF_FIRMWARE_DIR being ~/.cache/contractflight when unset.
A missing binary skips the test with the reason and the command that builds it.
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from services.sim.firmware_process import ARDUPILOT_DEFAULTS, ardupilot_defaults

HERE = Path(__file__).resolve().parent


def firmware_dir() -> Path:
    """Where the build scripts install the firmware (CF_FIRMWARE_DIR, default ~/.cache/contractflight)."""
    return Path(os.environ.get("CF_FIRMWARE_DIR", Path.home() / ".cache" / "contractflight")).expanduser()


def find_px4_sitl() -> tuple[Path | None, str]:
    """The PX4 SITL install folder and "", or None and why it is not usable."""
    d = Path(os.environ.get("CF_PX4_SITL", firmware_dir() / "px4")).expanduser()
    if not (d / "bin" / "px4").is_file() or not (d / "etc" / "init.d-posix" / "rcS").is_file():
        return None, (f"PX4 SITL not built: no {d}/bin/px4 with etc/init.d-posix/rcS; run "
                      "deploy/sitl/build-px4.sh PX4_SOURCE_DIR (or set CF_PX4_SITL to an install folder)")
    return d, ""


def find_ardupilot_sitl() -> tuple[Path | None, str]:
    """The arducopter SITL binary and "", or None and why it is not usable."""
    b = Path(os.environ.get("CF_ARDUPILOT_SITL", firmware_dir() / "ardupilot" / "arducopter")).expanduser()
    if not b.is_file() or not os.access(b, os.X_OK):
        return None, (f"ArduPilot SITL not built: no executable {b}; run "
                      "deploy/sitl/build-ardupilot.sh ARDUPILOT_SOURCE_DIR (or set CF_ARDUPILOT_SITL to arducopter)")
    if ardupilot_defaults(b) is None:
        return None, (f"ArduPilot SITL at {b} has no {' / '.join(ARDUPILOT_DEFAULTS)} beside it (nor in "
                      "its source tree's Tools/autotest/default_params); reinstall with deploy/sitl/build-ardupilot.sh")
    return b, ""


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Every test in this folder runs real firmware: it carries the `autopilot` marker."""
    for item in items:
        if HERE in Path(str(item.path)).resolve().parents:
            item.add_marker(pytest.mark.autopilot)


def found_or_skip(found: tuple[Path | None, str]) -> Path:
    """The path a find_* function found, or skip the test with its reason."""
    path, why = found
    if path is None:
        pytest.skip(why)
    return path


@pytest.fixture(scope="session")
def px4_sitl_dir() -> Path:
    """The PX4 SITL install folder (bin/px4, etc/); skips the test when it is absent."""
    return found_or_skip(find_px4_sitl())


@pytest.fixture(scope="session")
def ardupilot_sitl_bin() -> Path:
    """The arducopter SITL binary; skips the test when it is absent."""
    return found_or_skip(find_ardupilot_sitl())


@pytest.fixture(scope="session")
def ardupilot_defaults_files(ardupilot_sitl_bin: Path) -> list[Path]:
    """copter.parm and copter-hexa.parm of that binary (ArduCopter SITL's --defaults, in order)."""
    files = ardupilot_defaults(ardupilot_sitl_bin)
    assert files is not None  # find_ardupilot_sitl checked it
    return files
