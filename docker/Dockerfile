# One slim image for every goalswap role: router, plant, leader, agent, recorder, monitor.
#
#   docker build -f docker/Dockerfile -t goalswap:latest .      (from the repository root)
#   docker run --rm goalswap:latest --help
#   docker compose -f docker/docker-compose.yml up -d            (see docs/deployment.md)
#
# The entrypoint is the `goalswap` CLI, so a service's command is its subcommand and flags
# (`command: ["agent", "/scenarios/sphere14.toml", "--id", "3", ...]`). Every dependency is a
# binary wheel on x86_64 and aarch64 (numpy, scipy, matplotlib, eclipse-zenoh, pymavlink,
# fastcrc, msgpack), so the slim base needs no compiler.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MAVLINK20=1 \
    MPLBACKEND=Agg

# the package from this repository (non-editable); the source tree is removed afterwards
WORKDIR /src
COPY pyproject.toml README.md ./
COPY agent ./agent
COPY gscommon ./gscommon
COPY sim_plant ./sim_plant
COPY ground ./ground
RUN pip install /src \
    && rm -rf /src \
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
