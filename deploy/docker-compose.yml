# skyhold on the emulator, one container per service, wired by service name through a
# Zenoh router. Works with `docker compose` (v2) and `docker-compose` (v1.29).
#
#   cd deploy && mkdir -p data && chmod 777 data
#   docker compose up --build -d            # router, emulator, bridge, vision, recorder
#   docker compose exec supervisor skyhold supervisor stabilise
#   docker compose exec supervisor skyhold supervisor track
#   docker compose down                     # the recording is in deploy/data/
#
# Every service is a Zenoh client of the router at tcp/router:7447, so all traffic goes
# through it (peers could not reach each other's loopback-only listeners across
# containers; multicast scouting does not cross container networks and is off). The test adds
# docker-compose.ci.yml (fixed subnet, router published on 127.0.0.1 only).

x-skyhold: &skyhold
  image: ${SKYHOLD_IMAGE:-skyhold:latest}
  build:
    context: ..
    dockerfile: deploy/Dockerfile
    network: host
    args:
      BASE_IMAGE: ${SKYHOLD_BASE_IMAGE:-python:3.11-slim-bookworm}
  init: true
  # a client whose router is not listening yet exits at once: start it again
  restart: on-failure
  stop_grace_period: 10s
  environment:
    SKYHOLD_UNIT: ${SKYHOLD_UNIT:-isp1}
    SKYHOLD_MODE: client
    SKYHOLD_CONNECT: tcp/router:7447
    NUMBA_CACHE_DIR: /tmp/numba

services:
  router:
    <<: *skyhold
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]

  emulator:
    <<: *skyhold
    command: ["emulator", "serve", "--host", "0.0.0.0", "--port", "5760",
              "--base", "${SKYHOLD_BASE_MOTION:-car}"]
    depends_on: [router]

  bridge:
    <<: *skyhold
    command: ["bridge", "--port", "socket://emulator:5760"]
    depends_on: [router, emulator]

  vision:
    <<: *skyhold
    command: ["vision", "--camera", "synthetic"]
    depends_on: [router]

  supervisor:
    <<: *skyhold
    command: ["supervisor", "record", "--out", "/data", "--name", "${SKYHOLD_RECORDING:-compose}",
              "--json", "/data/recorder-summary.json"]
    volumes:
      - ${SKYHOLD_DATA:-./data}:/data
    depends_on: [router]
