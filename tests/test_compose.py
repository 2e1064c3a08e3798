"""The container files: docker-compose.yml (+ the faults override), Dockerfile,
.dockerignore, scripts/compose-smoke. No Docker needed (the compose tools'
own `config -q` runs only where they are installed).

Every service's command is parsed with the real CLI parser
(``cli.main.build_parser().parse_args``), so a renamed flag or
subcommand breaks this test, not the demo.
"""

from __future__ import annotations

import copy
import ipaddress
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest
import yaml  # the dev extra has it: make installs it

from flexform.cli.main import build_parser
from flexform.scenarios import load_scenario

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "docker-compose.yml"
FAULTS = ROOT / "docker-compose.faults.yml"
SECURE = ROOT / "docker-compose.secure.yml"
#: the image's WORKDIR; compose mounts ./scenarios and ./runs under it
WORKDIR = "/opt/flexform"
ROBOT_SERVICE = re.compile(r"^robot(.+)$")
VAR = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?::?-([^}]*))?\}")


def interpolate(value: Any) -> Any:
    """Compose's ${VAR:-default} with every variable unset (the defaults)."""
    if isinstance(value, str):
        return VAR.sub(lambda m: m.group(2) or "", value)
    if isinstance(value, list):
        return [interpolate(v) for v in value]
    if isinstance(value, dict):
        return {k: interpolate(v) for k, v in value.items()}
    return value


def load(path: Path) -> dict:
    with path.open(encoding="utf-8") as f:
        return yaml.safe_load(f)


def merged(*paths: Path) -> dict:
    """The files merged the way compose does for the keys used here: an
    override's scalar or list (command, restart) replaces the base's."""
    out: dict = {"services": {}}
    for path in paths:
        doc = load(path)
        for name, service in doc.get("services", {}).items():
            out["services"].setdefault(name, {}).update(copy.deepcopy(service))
        for key, value in doc.items():
            if key != "services":
                out[key] = value
    return interpolate(out)


CONFIGS = {"plain": (BASE,), "faults": (BASE, FAULTS), "secure": (BASE, SECURE)}


@pytest.fixture(params=sorted(CONFIGS))
def config(request: pytest.FixtureRequest) -> dict:
    return merged(*CONFIGS[request.param])


def swarm_services(cfg: dict) -> dict[str, dict]:
    """Every service but the opt-in viewer (which runs rerun, not flexform)."""
    return {n: s for n, s in cfg["services"].items() if n != "viewer"}


def parse(service: dict):
    command = service["command"]
    assert isinstance(command, list) and all(isinstance(a, str) for a in command), command
    try:
        return build_parser().parse_args(command)
    except SystemExit as err:  # argparse's way of saying "bad arguments"
        pytest.fail(f"not a valid flexform command ({err}): {command}")


def scenario_file(args) -> Path:
    """A --scenario path in the container, as a file in the repo."""
    path = Path(args.scenario)
    if path.is_absolute():
        path = path.relative_to(WORKDIR)
    return ROOT / path


def endpoint_host(endpoint: str) -> str:
    proto, _, rest = endpoint.partition("/")
    assert proto in ("tcp", "tls"), endpoint
    return rest.rsplit(":", 1)[0]


# ----------------------------------------------------------------- the files


def test_files_parse_without_name_or_version_key():
    for path in (BASE, FAULTS, SECURE):
        doc = load(path)
        assert isinstance(doc, dict) and "services" in doc, path
        # docker-compose 1.29 rejects a top-level name:, compose v2 warns on version:
        assert "name" not in doc and "version" not in doc, path
    assert set(load(FAULTS)["services"]) <= set(load(BASE)["services"])
    assert set(load(SECURE)["services"]) <= set(load(BASE)["services"])


def test_secure_override_gives_every_process_its_own_identity_over_tls():
    services = swarm_services(merged(BASE, SECURE))
    for name, service in services.items():
        args = parse(service)
        robot = ROBOT_SERVICE.match(name)
        identity = f"robot-{robot.group(1)}" if robot else name
        assert args.config == f"keys/{identity}.json5", (name, args.config)
        assert f"./keys:{WORKDIR}/keys:ro" in service["volumes"], name
        endpoints = args.listen if name == "router" else args.connect
        assert all(e.startswith("tls/127.0.0.1:") for e in endpoints), (name, endpoints)
    # `flexform keys init keys ...` writes exactly the files the services name
    from flexform.launcher.secure import identities
    scenario = load_scenario(ROOT / "scenarios" / "compose-demo.toml")
    named = {Path(parse(s).config).stem for s in services.values()}
    assert named == {"router", *identities(scenario)} - {"observer", "operator"}


def test_services(config):
    services = swarm_services(config)
    robots = sorted(n for n in services if ROBOT_SERVICE.match(n))
    assert {"router", "world", "supervisor"} <= set(services)
    assert set(services) == {"router", "world", "supervisor", *robots}
    assert len(robots) >= 1


def test_every_command_is_a_flexform_command(config):
    services = swarm_services(config)
    for name, service in services.items():
        assert "entrypoint" not in service, f"{name}: uses the image's ENTRYPOINT (flexform)"
        args = parse(service)
        expected = "agent" if ROBOT_SERVICE.match(name) else name
        assert args.command == expected, (name, service["command"])


def test_realtime_scenarios_and_robot_ids(config):
    services = swarm_services(config)
    parsed = {n: parse(s) for n, s in services.items()}
    files = {scenario_file(a) for n, a in parsed.items() if n != "router"}
    assert len(files) == 1, f"one scenario for the whole swarm, got {files}"
    (path,) = files
    assert path.is_file(), path
    assert path.parent == ROOT / "scenarios"
    scenario = load_scenario(path)
    robots = {ROBOT_SERVICE.match(n).group(1): a for n, a in parsed.items()
              if ROBOT_SERVICE.match(n)}
    assert set(robots) == set(scenario.robot_ids)
    for rid, args in robots.items():
        assert args.robot == rid
    for name in ("world", *(f"robot{r}" for r in robots)):
        assert parsed[name].time_mode == "realtime", name


def test_supervisor_writes_into_the_runs_mount(config):
    sup = config["services"]["supervisor"]
    out = Path(str(parse(sup).out))
    assert not out.is_absolute() and out.parts[0] == "runs" and len(out.parts) == 2, out
    mounts = [v.split(":") for v in sup["volumes"]]
    assert ["./runs", f"{WORKDIR}/runs"] in [m[:2] for m in mounts]
    assert ["./scenarios", f"{WORKDIR}/scenarios", "ro"] in mounts


def test_bus_endpoints_are_loopback_and_agree(config):
    services = swarm_services(config)
    parsed = {n: parse(s) for n, s in services.items()}
    listen = parsed["router"].listen
    assert listen and len(listen) == 1
    for endpoint in listen:
        assert ipaddress.ip_address(endpoint_host(endpoint)).is_loopback, endpoint
    for name, args in parsed.items():
        if name == "router":
            continue
        assert args.connect == listen, f"{name} connects to {args.connect}, router {listen}"
        assert not args.listen, f"{name} must not listen: {args.listen}"
    for name, service in config["services"].items():
        for key, value in service.get("environment", {}).items():
            if key in ("FLEXFORM_ZENOH_CONNECT", "FLEXFORM_ZENOH_LISTEN"):
                for endpoint in str(value).split(","):
                    host = endpoint_host(endpoint.strip())
                    assert ipaddress.ip_address(host).is_loopback, (name, key, value)


def test_host_network_only_and_no_public_ports(config):
    assert "networks" not in config
    for name, service in config["services"].items():
        assert service.get("network_mode") == "host", name
        assert "networks" not in service, name
        for port in service.get("ports", []):
            spec = port if isinstance(port, dict) else {"host_ip": str(port).rsplit(":", 2)[0]}
            host_ip = spec.get("host_ip", "")
            assert host_ip and ipaddress.ip_address(host_ip.strip("[]")).is_loopback, (name, port)


def test_image_pull_policy_init_user(config):
    images = set()
    for name, service in config["services"].items():
        images.add(service["image"])
        assert service.get("pull_policy") == "never", name
        assert "build" not in service, name
        assert service.get("init") is True, name
        uid = str(service.get("user", "10001")).split(":")[0]
        assert uid not in ("0", "root"), name
    assert images == {"flexform:local"}


def test_startup_order_and_restart_policies(config):
    services = swarm_services(config)
    health = " ".join(services["router"]["healthcheck"]["test"])
    host, port = parse(services["router"]).listen[0].partition("/")[2].rsplit(":", 1)
    assert "create_connection" in health and f"('{host}', {port})" in health, health
    for name, service in services.items():
        if name == "router":
            continue
        assert service["depends_on"]["router"]["condition"] == "service_healthy", name
        if ROBOT_SERVICE.match(name):
            # a "kill" plan message makes the agent exit 137; the policy brings it back,
            # and the clean exit 0 after "stop" must not
            assert service.get("restart") == "on-failure", name
        else:
            assert service.get("restart", "no") == "no", name


def test_viewer_service():
    from flexform.recording.rerun_log import DEFAULT_GRPC_PORT, DEFAULT_WEB_PORT

    cfg = merged(BASE)
    viewer = cfg["services"]["viewer"]
    assert viewer["profiles"] == ["viewer"]
    assert viewer["entrypoint"] == ["rerun"]
    cmd = viewer["command"]
    assert "--serve-web" in cmd
    assert ipaddress.ip_address(cmd[cmd.index("--bind") + 1]).is_loopback
    # the supervisor's --viewer web finds (and reuses) a server on exactly these ports
    assert cmd[cmd.index("--port") + 1] == str(DEFAULT_GRPC_PORT)
    assert cmd[cmd.index("--web-viewer-port") + 1] == str(DEFAULT_WEB_PORT)
    assert f"127.0.0.1:{DEFAULT_WEB_PORT}/" in " ".join(viewer["healthcheck"]["test"])


@pytest.mark.parametrize("files", sorted(CONFIGS))
def test_supervisor_viewer_variable(files):
    """FLEXFORM_VIEWER picks the supervisor's --viewer: none by default, web for
    the viewer service."""
    for raw in (load(p)["services"]["supervisor"]["command"] for p in CONFIGS[files]):
        assert "${FLEXFORM_VIEWER:-none}" in raw
    sup = merged(*CONFIGS[files])["services"]["supervisor"]
    assert parse(sup).viewer == "none"
    for mode in ("web", "connect"):
        command = [mode if a == "none" else a for a in sup["command"]]
        assert parse({"command": command}).viewer == mode


# ------------------------------------------------------------ the scenarios


def test_compose_demo_is_a_prefix_of_paper_scenario_1():
    demo = load_scenario(ROOT / "scenarios/compose-demo.toml")
    paper = load_scenario(ROOT / "scenarios/paper-scenario1-delta.toml")
    assert demo.duration <= paper.duration
    assert demo.robots == paper.robots and demo.phases == paper.phases
    assert (demo.dt, demo.seed, demo.noise, demo.gains) == (paper.dt, paper.seed, paper.noise,
                                                            paper.gains)
    assert demo.reference_start == paper.reference_start
    assert demo.segments == paper.segments[:len(demo.segments)]
    assert demo.segments[-1].until == demo.duration
    assert not demo.link_faults and not demo.process_faults


def test_faults_demo_is_compose_demo_plus_faults():
    demo = load_scenario(ROOT / "scenarios/compose-demo.toml")
    faulty = load_scenario(ROOT / "scenarios/compose-demo-faults.toml")
    assert faulty.replace(name=demo.name, path=demo.path, description=demo.description,
                          link_faults=(), process_faults=()) == demo
    assert any(f.drop > 0 for f in faulty.link_faults)
    assert any(f.latency > 0 for f in faulty.link_faults)
    kills = [f for f in faulty.process_faults if f.action == "kill"]
    assert [(f.target, f.duration is not None) for f in kills] == [("3", True)]
    assert kills[0].at + kills[0].duration < faulty.duration


def test_override_runs_the_faults_scenario():
    for name, args in ((n, parse(s)) for n, s in swarm_services(merged(BASE, FAULTS)).items()):
        if name != "router":
            assert scenario_file(args).name == "compose-demo-faults.toml", name
    for name, args in ((n, parse(s)) for n, s in swarm_services(merged(BASE)).items()):
        if name != "router":
            assert scenario_file(args).name == "compose-demo.toml", name


# --------------------------------------------------- image and smoke script


def test_dockerfile():
    text = (ROOT / "Dockerfile").read_text(encoding="utf-8")
    assert re.search(r"^ARG BASE_IMAGE=python:3\.11-slim$", text, re.M)
    assert text.count("FROM ${BASE_IMAGE}") == 2  # two stages
    assert "--no-index" in text and "COPY .docker-cache/wheels" in text
    assert re.search(r'^ENTRYPOINT \["flexform"\]$', text, re.M)
    users = re.findall(r"^USER (\S+)$", text, re.M)
    assert users and users[-1] not in ("root", "0", "0:0")
    assert f"WORKDIR {WORKDIR}" in text
    ignore = (ROOT / ".dockerignore").read_text(encoding="utf-8").split()
    assert "*" in ignore and "!.docker-cache/wheels" in ignore and "!scenarios" in ignore


MY_FILES = ("Dockerfile", ".dockerignore", "docker-compose.yml", "docker-compose.faults.yml",
            "scripts/compose-smoke", "docs/docker.md", "scenarios/compose-demo.toml",
            "scenarios/compose-demo-faults.toml")


def test_no_pull_prune_bridge_or_remote_host():
    commands = re.compile(r"docker\s+pull|docker\s+(system|image|container|builder|volume|network)"
                          r"\s+prune|network\s+create|network_mode:\s*bridge|--network[ =]bridge")
    url = re.compile(r"\b[a-z][a-z0-9+.-]*://([^/\s:'\"`)]+)")
    for name in MY_FILES:
        path = ROOT / name
        if not path.exists():
            continue
        text = path.read_text(encoding="utf-8")
        assert not commands.search(text), (name, commands.search(text).group(0))
        for host in url.findall(text):
            assert host in ("127.0.0.1", "localhost"), (name, host)


def test_smoke_script_help():
    script = ROOT / "scripts/compose-smoke"
    assert script.stat().st_mode & 0o111
    text = script.read_text(encoding="utf-8")
    assert text.startswith("#!/usr/bin/env bash") and "set -euo pipefail" in text
    subprocess.run(["bash", "-n", str(script)], check=True)
    out = subprocess.run(["bash", str(script), "--help"], check=True, capture_output=True,
                         text=True, timeout=30).stdout
    assert "--faults" in out and "settled_max_e_l" in out
    bad = subprocess.run(["bash", str(script), "--no-such-flag"], capture_output=True,
                         text=True, timeout=30)
    assert bad.returncode == 2


def _compose_tools() -> list[list[str]]:
    tools = []
    if Path("/usr/bin/docker-compose").exists():
        tools.append(["/usr/bin/docker-compose"])  # Debian's 1.29 (not a wrapper)
    docker = shutil.which("docker")
    if docker and subprocess.run([docker, "compose", "version"], capture_output=True,
                                 timeout=30).returncode == 0:
        tools.append([docker, "compose"])
    return tools


@pytest.mark.parametrize("files", sorted(CONFIGS))
def test_compose_tools_accept_the_files(files):
    tools = _compose_tools()
    if not tools:
        pytest.skip("neither docker-compose 1.29 nor docker compose v2 installed")
    args = [a for path in CONFIGS[files] for a in ("-f", str(path))]
    for tool in tools:
        result = subprocess.run([*tool, "-p", "flexformtest", *args, "config", "-q"],
                                capture_output=True, text=True, timeout=60, cwd=ROOT)
        assert result.returncode == 0, (tool, result.stderr)
