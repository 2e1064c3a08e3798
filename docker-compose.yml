# The flexform swarm in containers: a Zenoh router, the sim-world, the
# supervisor and one container per robot, all from one image
# (Dockerfile, `flexform:local`). See docs/docker.md.
#
# A finite demo: the world runs compose-demo.toml (paper scenario 1 cut to
# 30 s) in realtime; when its clock ends, the supervisor stops the agents,
# writes trajectory.csv, metrics.json, routes.png and errors.png into
# ./runs/${FLEXFORM_RUN} and exits 0. Attach to the supervisor only and take
# its exit code (the world and the agents exit before it has written its
# files, and a killed agent's exit would abort a plain
# --abort-on-container-exit run):
#
#   docker compose -p flexform up --attach supervisor --exit-code-from supervisor   # v2
#   docker-compose -p flexform up --exit-code-from supervisor supervisor            # 1.29
#   docker compose -p flexform down
#
# or just run scripts/compose-smoke, which builds the image and checks convergence.
#
# Networking: every service uses the host's network stack (network_mode: host;
# no bridge network is created) and every endpoint is on 127.0.0.1, so
# nothing listens beyond loopback. That is why there is no `ports:` and no
# docker-compose.host.yml: host networking is in this file.
#
# Variables (all optional; their defaults are after `:-`):
#   FLEXFORM_IMAGE  image to run (flexform:local, built by scripts/compose-smoke)
#   FLEXFORM_PORT   the router's TCP port on 127.0.0.1 (7447)
#   FLEXFORM_SWARM  swarm name, the Zenoh key prefix flexform/<swarm>/ (compose)
#   FLEXFORM_RUN    output folder under ./runs (compose-demo)
#   FLEXFORM_UID, FLEXFORM_GID  user the containers run as (10001, the image's
#                   non-root user); set them to `id -u`/`id -g` so that the files
#                   in ./runs are yours
#   FLEXFORM_VIEWER the supervisor's --viewer: none (default: run.rrd is
#                   written at the end) or web (stream live; start the viewer
#                   service first, see below)
#
# Parses with compose v2 and with Debian's docker-compose 1.29 (no top-level
# `name:`: pass -p). tests/test_compose.py checks every command against the CLI.

x-flexform: &flexform
  image: ${FLEXFORM_IMAGE:-flexform:local}
  pull_policy: never
  network_mode: host
  init: true
  user: "${FLEXFORM_UID:-10001}:${FLEXFORM_GID:-10001}"
  environment:
    FLEXFORM_SWARM: ${FLEXFORM_SWARM:-compose}
  volumes:
    - ./scenarios:/opt/flexform/scenarios:ro

services:
  router:
    <<: *flexform
    command: ["router", "--listen", "tcp/127.0.0.1:${FLEXFORM_PORT:-7447}"]
    # the others connect only once the router accepts TCP connections
    healthcheck:
      test: ["CMD", "python", "-c",
             "import socket; socket.create_connection(('127.0.0.1', ${FLEXFORM_PORT:-7447}), 1).close()"]
      interval: 1s
      timeout: 2s
      retries: 30
      start_period: 30s

  world:
    <<: *flexform
    command: ["world", "scenarios/compose-demo.toml", "--time-mode", "realtime",
              "--connect", "tcp/127.0.0.1:${FLEXFORM_PORT:-7447}"]
    depends_on:
      router:
        condition: service_healthy

  supervisor:
    <<: *flexform
    # prints a per-robot summary and exits 0 when the formation converged.
    # FLEXFORM_VIEWER=web streams the run live into the viewer service below
    # (docs/docker.md, "Rerun viewer")
    command: ["supervisor", "scenarios/compose-demo.toml",
              "--out", "runs/${FLEXFORM_RUN:-compose-demo}", "--viewer", "${FLEXFORM_VIEWER:-none}",
              "--time-mode", "realtime", "--connect", "tcp/127.0.0.1:${FLEXFORM_PORT:-7447}"]
    volumes:
      - ./scenarios:/opt/flexform/scenarios:ro
      - ./runs:/opt/flexform/runs
    depends_on:
      router:
        condition: service_healthy
      world:
        condition: service_started
      robot1:
        condition: service_started
      robot2:
        condition: service_started
      robot3:
        condition: service_started
      robot4:
        condition: service_started

  # One container per robot. A plan message "kill" makes an agent exit with
  # status 137, as a crash would; `restart: on-failure` brings it back (with no
  # memory). The "stop" at the end of the run is a clean exit 0: no restart.
  robot1:
    <<: *flexform
    command: ["agent", "--robot", "1", "scenarios/compose-demo.toml",
              "--time-mode", "realtime", "--connect", "tcp/127.0.0.1:${FLEXFORM_PORT:-7447}"]
    restart: on-failure
    depends_on:
      router:
        condition: service_healthy

  robot2:
    <<: *flexform
    command: ["agent", "--robot", "2", "scenarios/compose-demo.toml",
              "--time-mode", "realtime", "--connect", "tcp/127.0.0.1:${FLEXFORM_PORT:-7447}"]
    restart: on-failure
    depends_on:
      router:
        condition: service_healthy

  robot3:
    <<: *flexform
    command: ["agent", "--robot", "3", "scenarios/compose-demo.toml",
              "--time-mode", "realtime", "--connect", "tcp/127.0.0.1:${FLEXFORM_PORT:-7447}"]
    restart: on-failure
    depends_on:
      router:
        condition: service_healthy

  robot4:
    <<: *flexform
    command: ["agent", "--robot", "4", "scenarios/compose-demo.toml",
              "--time-mode", "realtime", "--connect", "tcp/127.0.0.1:${FLEXFORM_PORT:-7447}"]
    restart: on-failure
    depends_on:
      router:
        condition: service_healthy

  # The rerun web viewer, opt-in: `--profile viewer`. It serves the viewer on
  # http://127.0.0.1:9090 and a gRPC proxy on 127.0.0.1:9876, the fixed ports
  # of the supervisor's `--viewer web` (recording/rerun_log.py), which reuses
  # a server that already listens there. Start it before the swarm:
  #   docker compose -p flexform --profile viewer up -d --wait viewer
  #   FLEXFORM_VIEWER=web docker compose -p flexform up --attach supervisor --exit-code-from supervisor
  # and open http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy
  # It stays up after the run, until `down --profile viewer`.
  viewer:
    image: ${FLEXFORM_IMAGE:-flexform:local}
    pull_policy: never
    network_mode: host
    init: true
    user: "${FLEXFORM_UID:-10001}:${FLEXFORM_GID:-10001}"
    profiles: ["viewer"]
    entrypoint: ["rerun"]
    command: ["--serve-web", "--bind", "127.0.0.1", "--port", "9876", "--web-viewer-port", "9090"]
    healthcheck:
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:9090/', timeout=2)"]
      interval: 2s
      timeout: 3s
      retries: 15
      start_period: 30s
