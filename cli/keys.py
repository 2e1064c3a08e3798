"""``flexform keys init DIR``: the identities of a secure deployment (launcher/secure.py)."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from flexform.bus.session import DEFAULT_ENDPOINT, validate_endpoint
from flexform.cli.args import whole
from flexform.errors import UsageError
from flexform.ids import check_id
from flexform.launcher.secure import CERT_DAYS, identities, init_keys
from flexform.scenarios import load_scenario


@dataclass(frozen=True)
class KeysConfig:
    """What ``flexform keys init`` writes: every identity of a scenario's swarm."""

    dir: Path
    scenario: Path
    swarm: str = "default"
    tls: bool = False
    hosts: tuple[str, ...] = ("127.0.0.1",)  #: the router's addresses, for its certificate
    endpoint: str | None = None  #: observer.json5's connect endpoint; None: the default
    days: int = CERT_DAYS
    force: bool = False


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("keys", help="make the credentials of a secure swarm",
                       description="Credentials for a secure swarm (docs/security.md).")
    keys_sub = p.add_subparsers(dest="keys_command", metavar="ACTION", required=True)
    init = keys_sub.add_parser(
        "init", help="write every identity, the router's access control and observer.json5",
        description="Write a password and a TLS certificate for every process of SCENARIO's "
                    "swarm, their zenoh client configs, and the router's config (user/password "
                    "dictionary, access control generated from the scenario) into DIR. Paths in "
                    "the configs are DIR as given: run the processes from the same directory.")
    init.add_argument("dir", type=Path, metavar="DIR",
                      help="folder to write (made 0700, files 0600)")
    init.add_argument("--scenario", type=Path, required=True, metavar="SCENARIO",
                      help="scenario TOML file (robots, hierarchy)")
    init.add_argument("--swarm", default="default", metavar="NAME",
                      help="swarm name, the key prefix (default 'default')")
    init.add_argument("--tls", action="store_true",
                      help="configs use mutual TLS (connect with tls/HOST:PORT endpoints); "
                           "the access control then also checks each certificate's name")
    init.add_argument("--host", action="append", default=None, metavar="HOST",
                      help="IP or DNS name clients use to reach the router, for its "
                           "certificate (repeatable; default 127.0.0.1)")
    init.add_argument("--endpoint", default=None, metavar="ENDPOINT",
                      help=f"router endpoint written into observer.json5 (default "
                           f"{DEFAULT_ENDPOINT}, tls/ with --tls)")
    init.add_argument("--days", type=whole(1), default=CERT_DAYS, metavar="N",
                      help=f"certificate validity, days (default {CERT_DAYS})")
    init.add_argument("--force", action="store_true",
                      help="replace credentials already in DIR (rotation)")
    init.set_defaults(func=from_args)


def from_args(args: argparse.Namespace) -> int:
    return main(KeysConfig(args.dir, args.scenario, args.swarm, args.tls,
                           tuple(args.host or ("127.0.0.1",)), args.endpoint, args.days,
                           args.force))


def main(config: KeysConfig) -> int:
    scenario = load_scenario(config.scenario)
    default = DEFAULT_ENDPOINT.replace("tcp/", "tls/") if config.tls else DEFAULT_ENDPOINT
    endpoint = config.endpoint or default
    try:
        check_id(config.swarm, "swarm")
        validate_endpoint(endpoint)
        keydir = init_keys(config.dir, scenario, config.swarm, endpoint=endpoint,
                           tls_hosts=config.hosts, tls=config.tls, days=config.days,
                           overwrite=config.force)
    except (ValueError, FileExistsError) as err:
        raise UsageError(str(err)) from err
    print(f"flexform keys: wrote {', '.join(identities(scenario))} and the router's config "
          f"into {keydir.path}")
    print(f"  router:  flexform router --config {keydir.config('router')}")
    print(f"  observe: any zenoh tool with --config {keydir.config('observer')}")
    return 0
