# One image for every skyhold service; the command picks the service:
#   docker run IMAGE emulator serve ...  |  bridge ...  |  vision ...  |  supervisor record ...
#   docker run IMAGE router --listen tcp/0.0.0.0:7447
# Build from the repository root:
#   docker build -f deploy/Dockerfile -t skyhold .
# On machines without a registry pass a local base (see docs/deploy.md):
#   docker build --network host --build-arg BASE_IMAGE=skyhold-base:bookworm-cc ...
ARG BASE_IMAGE=python:3.11-slim-bookworm

# Build stage: the venv with the dependencies and skyhold, whose install compiles the C
# firmware core (firmware/core) into the library the emulator runs; it needs a C compiler.
FROM ${BASE_IMAGE} AS build
ENV PYTHONDONTWRITEBYTECODE=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1
# The debootstrap base of the tests brings gcc; the official slim image gets it here.
RUN command -v cc >/dev/null \
 || (apt-get update && apt-get install -y --no-install-recommends gcc libc6-dev \
     && rm -rf /var/lib/apt/lists/*)
# The official image has python3 -m venv; the debootstrap base has python3-venv.
RUN python3 -m venv /opt/skyhold \
 && /opt/skyhold/bin/pip install --upgrade pip setuptools wheel
# Dependencies first (a layer that survives source edits), then the project itself. One
# image runs every service: the core and the extras vision, emulator and laptop (= `all`).
WORKDIR /src
COPY pyproject.toml README.md* ./
RUN /opt/skyhold/bin/python -c "import tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; x = p['optional-dependencies']; print('\\n'.join(p['dependencies'] + x['vision'] + x['emulator'] + x['laptop']))" > /tmp/requirements.txt \
 && /opt/skyhold/bin/pip install -r /tmp/requirements.txt
COPY setup.py MANIFEST.in ./
COPY skyhold ./skyhold
COPY schemas ./schemas
COPY services ./services
COPY firmware ./firmware
RUN /opt/skyhold/bin/pip install --no-deps . \
 && cd / \
 && /opt/skyhold/bin/skyhold --version \
 && /opt/skyhold/bin/python -c "from skyhold.plant_emulator.fwcore import FirmwareCore; FirmwareCore()"

# Runtime stage: the same base and the finished venv, no compiler.
FROM ${BASE_IMAGE}
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PATH=/opt/skyhold/bin:$PATH
COPY --from=build /opt/skyhold /opt/skyhold

RUN useradd --system --home-dir /var/lib/skyhold --create-home --shell /usr/sbin/nologin skyhold \
 && mkdir -p /data && chown skyhold:skyhold /data
USER skyhold
WORKDIR /var/lib/skyhold
EXPOSE 7447 5760
ENTRYPOINT ["skyhold"]
CMD ["--help"]
