# Override for the faults demo: the same swarm on scenarios/compose-demo-faults.toml
# (compose-demo.toml plus a fault schedule: 10 % loss and 50 ms ± 20 ms latency
# on every link from 4 s to the end, bursty loss on 2->4 from 20 to 24 s, and
# robot 3's agent killed at 21 s; its container's `restart: on-failure`
# policy in docker-compose.yml brings it back). See docs/docker.md.
#
#   docker compose -p flexform -f docker-compose.yml -f docker-compose.faults.yml \
#       up --attach supervisor --exit-code-from supervisor
#   docker compose -p flexform -f docker-compose.yml -f docker-compose.faults.yml down
#   scripts/compose-smoke --faults       # the same, checked
#
# Only the commands change (an override replaces a service's `command`);
# everything else (image, host networking, healthchecks, restart policies)
# comes from docker-compose.yml.

services:
  world:
    command: ["world", "scenarios/compose-demo-faults.toml", "--time-mode", "realtime",
              "--connect", "tcp/127.0.0.1:${FLEXFORM_PORT:-7447}"]

  supervisor:
    command: ["supervisor", "scenarios/compose-demo-faults.toml",
              "--out", "runs/${FLEXFORM_RUN:-compose-demo-faults}", "--viewer", "${FLEXFORM_VIEWER:-none}",
              "--time-mode", "realtime", "--connect", "tcp/127.0.0.1:${FLEXFORM_PORT:-7447}"]

  robot1:
    command: ["agent", "--robot", "1", "scenarios/compose-demo-faults.toml",
              "--time-mode", "realtime", "--connect", "tcp/127.0.0.1:${FLEXFORM_PORT:-7447}"]

  robot2:
    command: ["agent", "--robot", "2", "scenarios/compose-demo-faults.toml",
              "--time-mode", "realtime", "--connect", "tcp/127.0.0.1:${FLEXFORM_PORT:-7447}"]

  robot3:
    command: ["agent", "--robot", "3", "scenarios/compose-demo-faults.toml",
              "--time-mode", "realtime", "--connect", "tcp/127.0.0.1:${FLEXFORM_PORT:-7447}"]
    # explicit here too: the kill at 21 s relies on it
    restart: on-failure

  robot4:
    command: ["agent", "--robot", "4", "scenarios/compose-demo-faults.toml",
              "--time-mode", "realtime", "--connect", "tcp/127.0.0.1:${FLEXFORM_PORT:-7447}"]
