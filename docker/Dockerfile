# One image for every goalswap role: router, plant, leader, agent, recorder, monitor.
#
#   docker build -f docker/Dockerfile -t goalswap:latest .      (from the repository root)
#   docker run --rm goalswap:latest --help
#   docker compose -p goalswap-sphere14 -f docker/docker-compose.yml up -d   (docs/deployment.md)
#
# Build arguments:
#   BASE   a Debian-based image with Python >= 3.11 and pip (default: the official slim Python
#          image). Debian's own python3 works too: `--build-arg BASE=goalswap-base:bookworm`, a
#          debootstrap'ed bookworm with python3, python3-venv, python3-pip, ca-certificates,
#          passwd (tests/docker/engine.py builds it when no registry is reachable).
#   PLOTS  1 (default): matplotlib, for `goalswap sim ... --compare` figures and `goalswap
#          plot`; 0: without it (-100 MB), enough for every role a compose file runs.
#
# The entrypoint is the `goalswap` CLI, so a service's command is its subcommand and flags
# (`command: ["agent", "/scenarios/sphere14.toml", "--id", "3", ...]`). Every dependency is a
# binary wheel on x86_64 and aarch64 (numpy, scipy, matplotlib, eclipse-zenoh, pymavlink,
# fastcrc, msgpack), so the slim base needs no compiler.
ARG BASE=python:3.11-slim
FROM ${BASE}
ARG PLOTS=1

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_ROOT_USER_ACTION=ignore \
    MAVLINK20=1 \
    MPLBACKEND=Agg

# the package from this repository (non-editable); the source tree is removed afterwards.
# Smaller, in the same layer: pymavlink's generated dialects except MAVLink 2 `common` (the
# only one goalswap imports; -85 MB) and, with PLOTS=0, matplotlib and what only it needs.
WORKDIR /src
COPY pyproject.toml README.md ./
COPY agent ./agent
COPY gscommon ./gscommon
COPY sim_plant ./sim_plant
COPY ground ./ground
RUN python3 -m pip install /src \
    && cd / && rm -rf /src \
    && site="$(python3 -c 'import pymavlink, os; print(os.path.dirname(pymavlink.__file__))')" \
    && rm -rf "$site/dialects/v10" \
    && find "$site/dialects/v20" -maxdepth 1 -type f ! -name '__init__.py' \
            ! -name 'common.py' -delete \
    && find "$site/dialects/v20/__pycache__" -type f ! -name '__init__.*' \
            ! -name 'common.*' -delete \
    && if [ "$PLOTS" = 0 ]; then python3 -m pip uninstall -y -q matplotlib fonttools \
            pillow kiwisolver contourpy cycler pyparsing; fi \
    && python3 -c 'from pymavlink.dialects.v20 import common; import zenoh, scipy, ground.cli' \
    && useradd --create-home --uid 1000 --user-group goalswap \
    && mkdir -p /runs /scenarios \
    && chown goalswap:goalswap /runs

# the repository's scenarios, for `docker run ... sim /opt/goalswap/scenarios/pentagon.toml`;
# compose files mount the scenario directory at /scenarios instead
COPY scenarios /opt/goalswap/scenarios

USER goalswap
WORKDIR /runs
VOLUME ["/runs"]
# zenoh router; PX4 SITL-style offboard MAVLink ports of vehicles 1..20 (plant)
EXPOSE 7447/tcp 14580-14599/udp
# compose files give each service its own `goalswap health ROLE` check
HEALTHCHECK NONE
ENTRYPOINT ["goalswap"]
CMD ["--help"]
