# The ltm-guidance image: the ground-station service (`guidance`) and the bundled simulator
# (`vehicle-sim`). Build from the repository root:
#   docker build -f docker/Dockerfile -t ltm-guidance .
# Two stages: the builder makes the wheel; the runtime installs only that wheel (and its
# dependencies from PyPI) on a slim base and runs as a non-root user.
ARG PYTHON_VERSION=3.11

FROM python:${PYTHON_VERSION}-slim AS builder
WORKDIR /src
# only what the wheel is built from (tests/test_docker_files.py builds a wheel from these)
COPY pyproject.toml README.md LICENSE ./
COPY guidance ./guidance
COPY vehicle_sim ./vehicle_sim
RUN python -m pip wheel --no-cache-dir --no-deps --wheel-dir /dist .

FROM python:${PYTHON_VERSION}-slim
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
COPY --from=builder /dist /tmp/dist
RUN python -m pip install --no-cache-dir /tmp/dist/*.whl \
    && rm -rf /tmp/dist \
    && useradd --create-home --uid 10001 --shell /usr/sbin/nologin guidance \
    && install -d -o guidance -g guidance /home/guidance/out
# the missions, for `guidance fly /opt/ltm-guidance/missions/NAME.yaml`
COPY missions /opt/ltm-guidance/missions
USER guidance
WORKDIR /home/guidance
ENTRYPOINT ["guidance"]
CMD ["--help"]
