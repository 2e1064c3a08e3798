# Override for a secure swarm: every process authenticates with its own
# identity (Zenoh user/password), every link is mutual TLS, and the router
# enforces the access control generated from the scenario (default deny; a
# robot writes only its own keys). See docs/security.md.
#
# Make the identities once (from the repo root; the paths inside the configs
# are `keys/...`, which is where this file mounts them, read-only):
#
#   flexform keys init keys --scenario scenarios/compose-demo.toml --swarm compose --tls
#   FLEXFORM_UID=$(id -u) FLEXFORM_GID=$(id -g) docker compose -p flexform \
#       -f docker-compose.yml -f docker-compose.secure.yml \
#       up --attach supervisor --exit-code-from supervisor
#
# The key files are mode 0600: run the containers as their owner
# (FLEXFORM_UID/FLEXFORM_GID, as above). keys/observer.json5 watches the swarm
# read-only from the host (its connect endpoint is tls/127.0.0.1:7447), and
# keys/operator.json5 is the identity of flexform drive / formation set.
# Rotate: `flexform keys init keys ... --force`, then restart everything
# (docs/security.md, "Rotation").
#
# Only the commands and the mounts change; the rest comes from docker-compose.yml.
# The router's healthcheck there still works: it only opens a TCP connection.

x-keys: &keys ./keys:/opt/flexform/keys:ro
x-scenarios: &scenarios ./scenarios:/opt/flexform/scenarios:ro

services:
  router:
    command: ["router", "--listen", "tls/127.0.0.1:${FLEXFORM_PORT:-7447}", "--config", "keys/router.json5"]
    volumes:
      - *scenarios
      - *keys

  world:
    command: ["world", "scenarios/compose-demo.toml", "--time-mode", "realtime",
              "--connect", "tls/127.0.0.1:${FLEXFORM_PORT:-7447}", "--config", "keys/world.json5"]
    volumes:
      - *scenarios
      - *keys

  supervisor:
    command: ["supervisor", "scenarios/compose-demo.toml",
              "--out", "runs/${FLEXFORM_RUN:-compose-demo-secure}", "--viewer", "${FLEXFORM_VIEWER:-none}",
              "--connect", "tls/127.0.0.1:${FLEXFORM_PORT:-7447}", "--config", "keys/supervisor.json5"]
    volumes:
      - *scenarios
      - ./runs:/opt/flexform/runs
      - *keys

  robot1:
    command: ["agent", "--robot", "1", "scenarios/compose-demo.toml", "--time-mode", "realtime",
              "--connect", "tls/127.0.0.1:${FLEXFORM_PORT:-7447}", "--config", "keys/robot-1.json5"]
    volumes:
      - *scenarios
      - *keys

  robot2:
    command: ["agent", "--robot", "2", "scenarios/compose-demo.toml", "--time-mode", "realtime",
              "--connect", "tls/127.0.0.1:${FLEXFORM_PORT:-7447}", "--config", "keys/robot-2.json5"]
    volumes:
      - *scenarios
      - *keys

  robot3:
    command: ["agent", "--robot", "3", "scenarios/compose-demo.toml", "--time-mode", "realtime",
              "--connect", "tls/127.0.0.1:${FLEXFORM_PORT:-7447}", "--config", "keys/robot-3.json5"]
    volumes:
      - *scenarios
      - *keys

  robot4:
    command: ["agent", "--robot", "4", "scenarios/compose-demo.toml", "--time-mode", "realtime",
              "--connect", "tls/127.0.0.1:${FLEXFORM_PORT:-7447}", "--config", "keys/robot-4.json5"]
    volumes:
      - *scenarios
      - *keys
