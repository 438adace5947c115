# One image for every skyhold service; the command picks the service:
#   docker run IMAGE emulator serve ...  |  bridge ...  |  vision ...  |  supervisor record ...
#   docker run IMAGE router --listen tcp/0.0.0.0:7447
# Build from the repository root:
#   docker build -f deploy/Dockerfile -t skyhold .
# On machines without a registry pass a local base (see docs/deploy.md):
#   docker build --network host --build-arg BASE_IMAGE=skyhold-base:bookworm-cc ...
ARG BASE_IMAGE=python:3.11-slim-bookworm

# Layers: on a storage driver without copy-on-write (vfs, the only one on some CI hosts)
# every instruction, even ENV or WORKDIR, stores a full copy of the filesystem. So each
# stage has few instructions, and the runtime stage sets all its metadata before its one
# large COPY, which comes last (vfs on a 2-core machine: built in 4.0 min, was 9.7).

# Build stage: the venv with the dependencies and skyhold, whose install compiles the C
# firmware core (firmware/core) into the library the emulator runs; it needs a C compiler.
# The debootstrap base of the tests brings gcc; the official slim image gets it here. The
# official image has python3 -m venv; the debootstrap base has python3-venv.
FROM ${BASE_IMAGE} AS build
ENV PYTHONDONTWRITEBYTECODE=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1
RUN (command -v cc >/dev/null \
     || (apt-get update && apt-get install -y --no-install-recommends gcc libc6-dev \
         && rm -rf /var/lib/apt/lists/*)) \
 && python3 -m venv /opt/skyhold \
 && /opt/skyhold/bin/pip install --upgrade pip setuptools wheel
# Dependencies first (a layer that survives source edits), then the project itself. One
# image runs every service: the core and the extras vision, emulator and laptop (= `all`).
COPY pyproject.toml README.md* /src/
RUN /opt/skyhold/bin/python -c "import tomllib; p = tomllib.load(open('/src/pyproject.toml', 'rb'))['project']; x = p['optional-dependencies']; print('\\n'.join(p['dependencies'] + x['vision'] + x['emulator'] + x['laptop']))" > /tmp/requirements.txt \
 && /opt/skyhold/bin/pip install -r /tmp/requirements.txt
# The sources (setup.py, MANIFEST.in, skyhold, schemas, services, firmware: the
# .dockerignore at the repository root lets only these in)
COPY . /src/
RUN /opt/skyhold/bin/pip install --no-deps /src \
 && cd / \
 && /opt/skyhold/bin/skyhold --version \
 && /opt/skyhold/bin/python -c "from skyhold.plant_emulator.fwcore import FirmwareCore; FirmwareCore()"

# Runtime stage: the same base and the finished venv, no compiler.
FROM ${BASE_IMAGE}
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PATH=/opt/skyhold/bin:$PATH
RUN useradd --system --home-dir /var/lib/skyhold --create-home --shell /usr/sbin/nologin skyhold \
 && mkdir -p /data && chown skyhold:skyhold /data
USER skyhold
WORKDIR /var/lib/skyhold
EXPOSE 7447 5760
ENTRYPOINT ["skyhold"]
CMD ["--help"]
# last: owned by root, so the service user cannot change its own code
COPY --from=build /opt/skyhold /opt/skyhold
