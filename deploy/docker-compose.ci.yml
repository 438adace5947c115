# CI override for deploy/docker-compose.yml: every address in play is one the test made
# (an explicit subnet), and the only published port is the router's, on 127.0.0.1.
#   docker-compose -p skyhold-ci -f docker-compose.yml -f docker-compose.ci.yml up -d --no-build
services:
  router:
    ports:
      - "127.0.0.1:${SKYHOLD_ROUTER_PORT:-17447}:7447"

networks:
  default:
    ipam:
      config:
        - subnet: ${SKYHOLD_CI_SUBNET:-172.31.247.0/24}
