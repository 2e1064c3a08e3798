# One image for every part of the swarm: router, world, supervisor, agents
# (and the rerun web viewer). See docs/docker.md.
#
# The build is offline: it installs the project and its dependencies from a
# wheelhouse made on the host by scripts/docker-wheelhouse
# (.docker-cache/wheels), with pip --no-index. Build it with
#
#   docker build --network none --build-arg BASE_IMAGE=flexform-base:bookworm \
#       -t flexform:local .
#
# BASE_IMAGE: any Debian-like image with python3 (3.11, the wheelhouse's ABI)
# and the venv module. The default is the standard python:3.11-slim; on a
# machine without a registry, scripts/docker-base-image makes
# flexform-base:bookworm (debootstrap) and scripts/compose-smoke passes it.
# The image's PID 1 should be an init (tini): compose sets `init: true`; with
# plain `docker run`, pass --init.
ARG BASE_IMAGE=python:3.11-slim

# ---- stage 1: a venv with flexform, from the wheelhouse only -----------------
FROM ${BASE_IMAGE} AS build
# lets scripts/compose-smoke find (and remove, by ID) this stage's leftover image
LABEL org.flexform.stage=build
COPY .docker-cache/wheels /wheels
# PIP_CONFIG_FILE=/dev/null: no index, no find-links from any pip config
RUN python3 -m venv /opt/venv \
 && PIP_CONFIG_FILE=/dev/null PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 \
    /opt/venv/bin/pip install --no-index --find-links /wheels flexform \
 && /opt/venv/bin/flexform --help >/dev/null \
 && /opt/venv/bin/rerun --version

# ---- stage 2: the runtime image -----------------------------------------------
FROM ${BASE_IMAGE}
LABEL org.flexform.stage=runtime \
      org.opencontainers.image.title="flexform" \
      org.opencontainers.image.description="Kwon & Chwa 2012 formation control as a robot swarm over Zenoh"
ARG UID=10001
ARG GID=10001
# a fixed non-root user; its home is writable by any uid, so compose's
# `user: UID:GID` (to own the files written into ./runs) works too
RUN groupadd --gid "${GID}" flexform \
 && useradd --uid "${UID}" --gid "${GID}" --home-dir /home/flexform --create-home \
        --shell /usr/sbin/nologin flexform \
 && chmod 1777 /home/flexform \
 && mkdir -p /opt/flexform/runs \
 && chown "${UID}:${GID}" /opt/flexform/runs
COPY --from=build /opt/venv /opt/venv
# the repo's scenarios; docker-compose.yml mounts ./scenarios over them read-only
COPY scenarios /opt/flexform/scenarios
ENV PATH=/opt/venv/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    HOME=/home/flexform \
    MPLBACKEND=Agg \
    MPLCONFIGDIR=/tmp/matplotlib
# paths inside the container are the repo's: scenarios/..., runs/...
WORKDIR /opt/flexform
USER ${UID}:${GID}
ENTRYPOINT ["flexform"]
CMD ["--help"]
