"""Every CLI entry point answers a bad input with one clear error line and a non-zero exit
code, never a traceback (real `contractflight` processes). Exit codes (docs/CONTRIBUTING.md):
2 = the input is wrong (stack file, config, options), 1 = it could not start or failed."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.procs import free_port


def _run(*args: str, timeout_s: float = 90.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "services.runtime.cli", *args], capture_output=True,
                          text=True, timeout=timeout_s)


def _bad_files(tmp: Path) -> dict[str, Path]:
    binary = tmp / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00vehicle = 1\n")
    return {"directory": tmp, "binary": binary}


CASES = {
    # name: (argv builder, exit code, text the error must contain)
    "up-stack-is-a-directory": (lambda t: ["up", "--stack", str(t)], 2, "is a directory, not a file"),
    "up-stack-not-utf8": (lambda t: ["up", "--stack", str(_bad_files(t)["binary"])], 2,
                          "not a text (UTF-8) file"),
    "node-stack-not-utf8": (lambda t: ["mpc", "run", "--stack", str(_bad_files(t)["binary"])], 2,
                            "not a text (UTF-8) file"),
    "bridge-missing-signing-key-file": (
        lambda t: ["bridge", "--url", f"udpin:127.0.0.1:{free_port()}", "--signing-key-file", "/nonexistent"],
        1, "bridge cannot start: signing key file '/nonexistent'"),
    "bridge-real-link-without-key": (
        lambda t: ["bridge", "--url", f"udpin:0.0.0.0:{free_port()}"], 1, "bridge cannot start: "),
    "sim-negative-speed": (lambda t: ["sim", "--speed", "-5", "--no-camera"], 2,
                           "sim command line: speed = -5.0"),
    "keys-existing-directory": (lambda t: ["keys", str(t)], 2, "refusing to overwrite keys"),
    "cmd-stack-is-a-directory": (lambda t: ["cmd", "bridge", "ping", "--stack", str(t)], 2,
                                 "is a directory, not a file"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_bad_input_is_one_clear_error_and_a_nonzero_exit_code(case, tmp_path):
    argv, code, text = CASES[case]
    (tmp_path / "occupied").write_text("")   # keys refuses a non-empty directory
    r = _run(*argv(tmp_path))
    out = r.stdout + r.stderr
    assert r.returncode == code, out
    assert text in out, out
    assert "Traceback" not in out, out
