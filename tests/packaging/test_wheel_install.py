"""The installed package works outside its source tree (what `pip install`, a wheel and the
container image all do): the wheel is built offline, installed into a fresh venv in a
temporary directory, and every command runs from a temporary cwd with no repository in
sight. Shipped files (configs, stacks, vehicles, profiles, trajectories, Zenoh configs) are
found through importlib.resources (schemas/resources.py)."""
from __future__ import annotations

import json
import os
import shutil
import signal
import site
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # builds a wheel and installs it into a fresh venv

ROOT = Path(__file__).resolve().parents[2]
#: what the wheel is built from (the rest of the tree is not needed, and not copied)
SOURCES = ("pyproject.toml", "README.md", "schemas", "services", "bridge", "deploy")
SKIP = shutil.ignore_patterns("__pycache__", "*.pyc", "*.png", "Containerfile", "compose.yaml", "image.sh")


class Installed:
    """A venv outside the tree with the wheel installed; ``run`` executes in ``cwd``."""

    def __init__(self, venv: Path, cwd: Path) -> None:
        self.venv, self.cwd = venv, cwd
        self.bin = venv / "bin"
        self.env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
        self.env.update(PATH=f"{self.bin}{os.pathsep}{os.environ.get('PATH', '')}", PYTHONUNBUFFERED="1")

    def run(self, *argv: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess:
        return subprocess.run(argv, cwd=self.cwd, env=self.env, capture_output=True, text=True,
                              timeout=timeout_s)

    def python(self, code: str) -> str:
        done = self.run(str(self.bin / "python"), "-c", code)
        assert done.returncode == 0, done.stderr
        return done.stdout


def build_wheel(out: Path) -> Path:
    """`pip wheel --no-deps` of a copy of the sources (the build does not write into the tree)."""
    src = out / "src"
    src.mkdir()
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=SKIP)
        else:
            shutil.copy2(ROOT / name, src / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(out / "wheels"),
                    str(src)], check=True, cwd=out, timeout=300)
    (wheel,) = (out / "wheels").glob("contractflight-*.whl")
    return wheel


def make_venv(venv: Path, wheel: Path) -> None:
    """A fresh venv whose dependencies are this interpreter's (offline: nothing is
    downloaded). Only site-packages paths are added, as plain entries: the .pth files there
    (an editable install's finder) are not run, so the source tree stays invisible."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    (purelib,) = venv.glob("lib/python*/site-packages")
    (purelib / "_deps_of_the_test_interpreter.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install",
                    "--quiet", "--no-deps", "--no-index", str(wheel)], check=True, timeout=300)


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Installed:
    base = tmp_path_factory.mktemp("wheel")
    make_venv(base / "venv", build_wheel(base))
    cwd = base / "elsewhere"
    cwd.mkdir()
    return Installed(base / "venv", cwd)


def test_the_installed_packages_are_the_wheel_not_the_source_tree(installed: Installed) -> None:
    paths = json.loads(installed.python(
        "import json, bridge, deploy, schemas, services; "
        "print(json.dumps([m.__file__ for m in (bridge, deploy, schemas, services)]))"))
    for path in paths:
        assert Path(path).is_relative_to(installed.venv), path
        assert not Path(path).is_relative_to(ROOT), path


def test_every_shipped_file_of_the_tree_is_in_the_wheel_and_resolves_from_any_cwd(installed: Installed) -> None:
    wanted = sorted(p.relative_to(ROOT).as_posix() for pattern in ("deploy/*.toml", "deploy/*/*.toml",
                                                                   "deploy/*/*.json5", "deploy/*/*.service")
                    for p in ROOT.glob(pattern))
    resolved = json.loads(installed.python(
        "import json, sys; from schemas.resources import resolve; "
        f"print(json.dumps({{p: str(resolve(p)) for p in {wanted!r}}}))"))
    for name, path in resolved.items():
        assert Path(path).is_file(), name
        assert Path(path).is_relative_to(installed.venv), (name, path)


def test_a_stack_file_and_the_configs_it_names_load_from_the_installed_package(installed: Installed) -> None:
    out = installed.python(
        "from pathlib import Path; from schemas.stack import load_stack; from schemas.resources import resolve; "
        "s = load_stack('deploy/stacks/sitl.toml'); "
        "print([str(resolve(Path('deploy/stacks') / x.config)) for x in s.services if x.config])")
    assert out.count(str(installed.venv)) == 4, out


def installed_commands(installed: Installed) -> list[str]:
    return json.loads(installed.python("import json; from services.runtime.cli import COMMANDS; "
                                       "print(json.dumps(list(COMMANDS)))"))


def test_every_command_prints_its_help_from_outside_the_tree(installed: Installed) -> None:
    done = installed.run("contractflight", "--help")
    assert done.returncode == 0 and "commands:" in done.stdout, done.stderr
    for command in installed_commands(installed):
        done = installed.run("contractflight", command, "--help")
        assert done.returncode == 0, f"contractflight {command} --help: {done.stderr[-2000:]}"
        assert "usage:" in done.stdout, (command, done.stdout)


def test_the_sim_runs_with_its_shipped_vehicle_file_and_stops_cleanly_on_sigterm(installed: Installed) -> None:
    argv = ["contractflight", "sim", "--personality", "px4", "--no-camera", "--links", "udp",
            "--udp-local-ports", "0", "0", "--vehicle", f"wheel{os.getpid()}"]
    proc = subprocess.Popen(argv, cwd=installed.cwd, env=installed.env, stderr=subprocess.PIPE, text=True)
    try:
        lines: list[str] = []
        deadline = time.monotonic() + 60.0
        assert proc.stderr is not None
        while time.monotonic() < deadline and not any("clock realtime" in line for line in lines):
            line = proc.stderr.readline()
            if not line:
                break
            lines.append(line)
        assert any("sim px4, clock realtime" in line for line in lines), "".join(lines)
        assert proc.poll() is None, "".join(lines)
        proc.send_signal(signal.SIGTERM)
        rest = proc.communicate(timeout=30)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, "".join(lines) + rest
    assert "Traceback" not in rest, rest


def test_a_lockstep_flight_from_outside_the_tree(installed: Installed) -> None:
    out = installed.cwd / "flight"
    done = installed.run("contractflight", "experiment", "--trajectory", "deploy/trajectories/hourglass.toml",
                         "--seeds", "1", "--controllers", "fixed_rmpc", "--modes", "3", "--out", str(out),
                         timeout_s=280.0)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-4000:]
    (score,) = json.loads((out / "scores.json").read_text())
    assert score["violations"] == 0, score
    assert score["rms_pos_m"] < 0.06, score
