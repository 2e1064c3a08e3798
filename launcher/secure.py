"""Identities of a secure swarm: passwords, certificates and zenoh config files.

:func:`init_keys` writes one folder, per run (``flexform up --secure``) or
once for a deployment (``flexform keys init DIR``)::

    DIR/dictionary.txt          user:password lines, read by the router only
    DIR/router.json5            the router's auth, TLS and access control
    DIR/<identity>.json5        one client config per process (robot-<id>,
                                world, supervisor, observer)
    DIR/ca.pem, DIR/<identity>.pem, DIR/<identity>.key, DIR/router.*
                                the TLS CA and each identity's certificate

Every file is mode 0600 and the folder 0700: a password or a private key
is never on a command line. The access control comes from the scenario:
which robots exist and, from the hierarchy, which robots each one may
listen to (its upstream in every phase and every robot above it, because
a robot re-attaches further up when its upstream dies).
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
import secrets
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from flexform.bus.acl import (
    SERVICE_USERS,
    TlsFiles,
    client_config,
    robot_user,
    router_config,
    swarm_grants,
)
from flexform.bus.keys import Keys
from flexform.control.hierarchy import natural_roles
from flexform.ids import REF_ID
from flexform.scenarios import Scenario

CERT_DAYS = 365
"""Validity of the generated certificates, days (rotate before; docs/security.md)."""

ROUTER_NAMES = ("localhost",)
"""DNS names in the router's certificate, besides ``tls_hosts``."""


def possible_upstreams(scenario: Scenario) -> dict[str, set[str]]:
    """Each robot's possible upstreams: in every phase its natural upstream and
    every robot above that one (flexform.control.hierarchy.roles_without skips lost robots
    only upwards). The formation reference is :data:`bus.keys.REF_ID`."""
    out: dict[str, set[str]] = {rid: set() for rid in scenario.robot_ids}
    for phase in scenario.phases:
        natural = natural_roles(phase)
        for rid, role in natural.items():
            up = role.upstream
            while True:
                out[rid].add(up)
                if up == REF_ID:
                    break
                up = natural[up].upstream
    return out


def identities(scenario: Scenario) -> list[str]:
    """Every user name of a swarm: its robots', then the world, supervisor, observer."""
    return [*(robot_user(r) for r in scenario.robot_ids), *SERVICE_USERS]


@dataclass(frozen=True)
class KeyDir:
    """A folder :func:`init_keys` wrote."""

    path: Path

    def config(self, identity: str) -> Path:
        """The zenoh client config of ``identity`` (``router`` for the router's)."""
        return self.path / f"{identity}.json5"

    def process_config(self, name: str) -> Path:
        """The config of a launcher child: "router", "world", "supervisor" or a robot id."""
        if name in ("router", *SERVICE_USERS):
            return self.config(name)
        return self.config(robot_user(name))


# --- certificates ----------------------------------------------------------------------


def _write_private(path: Path, data: bytes) -> None:
    """Write a file only its owner can read (created so, never widened after)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "flexform"),
                      x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _pem_key(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


class _CA:
    """A one-folder certificate authority (P-256, SHA-256)."""

    def __init__(self, days: int) -> None:
        self.key = ec.generate_private_key(ec.SECP256R1())
        self.days = days
        self.now = datetime.datetime.now(datetime.UTC)
        self.cert = (
            self._builder(_name("flexform CA"), self.key.public_key())
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(
                digital_signature=False, content_commitment=False, key_encipherment=False,
                data_encipherment=False, key_agreement=False, key_cert_sign=True, crl_sign=True,
                encipher_only=False, decipher_only=False), critical=True)
            .sign(self.key, hashes.SHA256()))

    def _builder(self, subject: x509.Name, public_key: ec.EllipticCurvePublicKey
                 ) -> x509.CertificateBuilder:
        return (x509.CertificateBuilder().subject_name(subject).issuer_name(_name("flexform CA"))
                .public_key(public_key).serial_number(x509.random_serial_number())
                .not_valid_before(self.now - datetime.timedelta(minutes=5))
                .not_valid_after(self.now + datetime.timedelta(days=self.days)))

    def issue(self, common_name: str, hosts: Iterable[str] = ()) -> tuple[bytes, bytes]:
        """(certificate PEM, private key PEM) for ``common_name``; ``hosts`` become
        subject alternative names (IP addresses or DNS names) for a server."""
        key = ec.generate_private_key(ec.SECP256R1())
        sans: list[x509.GeneralName] = [x509.DNSName(common_name)]
        for host in hosts:
            try:
                sans.append(x509.IPAddress(ipaddress.ip_address(host)))
            except ValueError:
                sans.append(x509.DNSName(host))
        cert = (self._builder(_name(common_name), key.public_key())
                .add_extension(x509.SubjectAlternativeName(sans), critical=False)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .sign(self.key, hashes.SHA256()))
        return cert.public_bytes(serialization.Encoding.PEM), _pem_key(key)


# --- the folder ------------------------------------------------------------------------


def _dump(path: Path, conf: dict) -> None:
    _write_private(path, (json.dumps(conf, indent=2) + "\n").encode())


def init_keys(directory: Path | str, scenario: Scenario, swarm: str, *,
              endpoint: str | None = None, tls_hosts: Iterable[str] = ("127.0.0.1",),
              tls: bool = False, days: int = CERT_DAYS, overwrite: bool = False) -> KeyDir:
    """Generate every identity of ``scenario``'s swarm into ``directory``.

    Paths inside the configs are ``directory`` as given (relative stays
    relative: the processes resolve it from their working directory, so a
    folder made as ``keys`` in the repo works mounted as /opt/flexform/keys).
    ``tls`` makes every config use its certificate (and the router require
    one, whose common name the access control also checks); certificates are
    written either way. ``endpoint`` goes into observer.json5's connect list.

    Raises
    ------
    FileExistsError
        If the folder holds a dictionary already and ``overwrite`` is False.
    """
    base = Path(directory)
    keys = Keys(swarm)
    if (base / "dictionary.txt").exists() and not overwrite:
        raise FileExistsError(f"{base} already holds credentials (rotate with --force)")
    base.mkdir(parents=True, exist_ok=True)
    os.chmod(base, 0o700)
    ca = _CA(days)
    _write_private(base / "ca.pem", ca.cert.public_bytes(serialization.Encoding.PEM))
    users = identities(scenario)
    passwords = {user: secrets.token_urlsafe(24) for user in users}  # never a ':'
    files: dict[str, TlsFiles] = {}
    for name in ["router", *users]:
        hosts = [*ROUTER_NAMES, *tls_hosts] if name == "router" else ()
        cert, key = ca.issue(name, hosts)
        _write_private(base / f"{name}.pem", cert)
        _write_private(base / f"{name}.key", key)
        files[name] = TlsFiles(str(base / "ca.pem"), str(base / f"{name}.pem"),
                               str(base / f"{name}.key"))
    _write_private(base / "dictionary.txt",
                   "".join(f"{u}:{p}\n" for u, p in passwords.items()).encode())
    grants = swarm_grants(keys, possible_upstreams(scenario))
    if tls:
        grants = [replace(g, cert_name=g.user) for g in grants]
    _dump(base / "router.json5", router_config(str(base / "dictionary.txt"), grants,
                                               files["router"] if tls else None))
    for user in users:
        connect = [endpoint] if endpoint and user == "observer" else []
        _dump(base / f"{user}.json5", client_config(user, passwords[user],
                                                    files[user] if tls else None, connect))
    return KeyDir(base)


def prepare_run(out: Path, scenario: Scenario, swarm: str, endpoint: str,
                tls: bool = False) -> KeyDir:
    """Fresh identities for one run in ``out/keys``, and ``out/observer.json5``:
    a complete client config (endpoint included) that any zenoh tool can use
    to watch the run read-only."""
    keydir = init_keys(out / "keys", scenario, swarm, endpoint=endpoint, tls=tls,
                       overwrite=True)
    _write_private(out / "observer.json5", keydir.config("observer").read_bytes())
    return keydir
