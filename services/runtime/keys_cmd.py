"""`contractflight keys DIR`: the secrets of a vehicle, made once, kept on the vehicle.

DIR gets a CA (``ca.pem``; its key ``ca-key.pem`` belongs off the vehicle once done), one
key and certificate per identity (``<id>-key.pem`` / ``<id>-cert.pem``, common name
``<id>.contractflight``: the router's access control, deploy/zenoh/router-tls.json5, grants
by it) for the router, every service (of ``--stack``, else SERVICES), the operator and a
ground station, and the MAVLink 2 signing key shared by the bridge and the autopilot
(``mavlink-signing.key``, 64 hex digits). Private keys are 0600 from their creation
(umask 077), DIR 0700; an existing non-empty DIR is refused, never overwritten (it is made
in a sibling folder and renamed into place, so a failure leaves no half-made DIR).

Made with the ``openssl`` command line (P-256 keys, SHA-256): it is on every Linux
companion computer, and the `cryptography` package would be a new native dependency of
the flight stack for one command run once per vehicle.
"""
from __future__ import annotations

import argparse
import ipaddress
import logging
import os
import secrets
import shutil
import subprocess
import tempfile
from pathlib import Path

from schemas.stack import StackError, load_stack

log = logging.getLogger(__name__)

#: identities every vehicle has besides its services
FIXED_IDENTITIES = ("router", "operator", "gcs")
#: services when no stack is given (the companion stacks' services, the sim for SITL)
SERVICES = ("camera", "vo", "fusion", "mpc", "bridge", "sim", "record")
#: the MAVLink 2 signing key file in DIR (schemas.mavlink_protocol.signing_key reads it)
SIGNING_KEY_FILE = "mavlink-signing.key"
CN_SUFFIX = ".contractflight"


class KeysError(RuntimeError):
    """The keys cannot be made (names the file or the openssl step)."""


def common_name(identity: str) -> str:
    return identity + CN_SUFFIX


def _openssl(d: Path, *args: str) -> None:
    try:
        r = subprocess.run(["openssl", *args], cwd=d, capture_output=True, text=True, timeout=60,
                           preexec_fn=lambda: os.umask(0o077))
    except FileNotFoundError:
        raise KeysError("the openssl command is not installed (apt install openssl)") from None
    if r.returncode != 0:
        raise KeysError(f"openssl {args[0]} failed: {r.stderr.strip()}")


def _san(host: str) -> str:
    try:
        ipaddress.ip_address(host)
        return f"IP:{host}"
    except ValueError:
        return f"DNS:{host}"


def _leaf(d: Path, identity: str, usage: str, sans: list[str], days: int) -> None:
    """P-256 key ``<id>-key.pem`` and certificate ``<id>-cert.pem`` signed by the CA."""
    cn = common_name(identity)
    (d / f"{identity}.ext").write_text(
        "basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\n"
        f"extendedKeyUsage={usage}\nsubjectAltName={','.join([f'DNS:{cn}', *sans])}\n")
    _openssl(d, "req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes",
             "-keyout", f"{identity}-key.pem", "-out", f"{identity}.csr", "-subj", f"/CN={cn}")
    _openssl(d, "x509", "-req", "-in", f"{identity}.csr", "-CA", "ca.pem", "-CAkey", "ca-key.pem",
             "-CAcreateserial", "-days", str(days), "-sha256", "-extfile", f"{identity}.ext",
             "-out", f"{identity}-cert.pem")
    (d / f"{identity}.ext").unlink()
    (d / f"{identity}.csr").unlink()


def make_keys(out: Path, identities: list[str], router_hosts: list[str], days: int = 365) -> list[str]:
    """Make the CA, a certificate per identity and the signing key in ``out`` (which
    must not exist or be empty). Returns the identities made."""
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise KeysError(f"{out} exists and is not an empty directory: refusing to overwrite keys")
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))   # 0700
    try:
        _openssl(stage, "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes",
                 "-keyout", "ca-key.pem", "-out", "ca.pem", "-days", str(days), "-sha256",
                 "-subj", "/CN=contractflight vehicle CA", "-addext", "basicConstraints=critical,CA:TRUE",
                 "-addext", "keyUsage=critical,keyCertSign,cRLSign")
        names = list(dict.fromkeys([*FIXED_IDENTITIES, *identities]))
        for identity in names:
            if identity == "router":
                sans = [_san(h) for h in ["127.0.0.1", "localhost", *router_hosts]]
                _leaf(stage, identity, "serverAuth,clientAuth", sans, days)
            else:
                _leaf(stage, identity, "clientAuth", [], days)
        fd = os.open(stage / SIGNING_KEY_FILE, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(secrets.token_hex(32) + "\n")
        (stage / "ca.srl").unlink(missing_ok=True)
        for p in stage.iterdir():
            p.chmod(0o600 if p.name.endswith("-key.pem") or p.name == SIGNING_KEY_FILE else 0o644)
        if out.exists():
            out.rmdir()          # empty (checked above)
        stage.rename(out)
        out.chmod(0o700)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    return names


def stack_identities(stack_file: str) -> list[str]:
    return [s.name for s in load_stack(stack_file).services if s.command != "router"]


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="contractflight keys", description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("dir", metavar="DIR", help="new directory for the keys (e.g. /etc/contractflight/tls)")
    p.add_argument("--stack", metavar="FILE", help="one certificate per service of this stack file "
                                                   f"(default: {', '.join(SERVICES)})")
    p.add_argument("--router-host", action="append", default=[], metavar="ADDR",
                   help="address or name a ground station connects the router by (repeatable; "
                        "127.0.0.1 and localhost are always in its certificate)")
    p.add_argument("--days", type=int, default=365, help="validity of the certificates [days]")
    args = p.parse_args(argv)
    if args.days <= 0:
        log.error("--days %d: the certificates' validity must be at least 1 day", args.days)
        return 2
    try:
        identities = stack_identities(args.stack) if args.stack else list(SERVICES)
        names = make_keys(Path(args.dir), identities, args.router_host, args.days)
    except (StackError, KeysError, OSError) as e:
        log.error("%s", e)
        return 2
    print(f"{args.dir}: CA, certificates for {', '.join(names)}, {SIGNING_KEY_FILE}\n"
          f"keep {args.dir}/ca-key.pem off the vehicle (it signs new identities)")
    return 0
