# The router from the project's own image, for machines that cannot pull the
# official eclipse/zenoh image (no registry, an air-gapped site):
#
#   deploy/build-image.sh
#   docker compose -f deploy/docker-compose.yml -f deploy/compose.project-router.yml up -d --wait
#
# `tendril router` is a Zenoh router opened from the same eclipse-zenoh the
# services use, with the same config the certs service writes for zenohd
# (mTLS, access control); it loads no plugins, so its health is checked on its
# TLS port instead of through the REST plugin.
services:
  router:
    image: ${TENDRIL_IMAGE:-tendril:local}
    command: ["tendril", "router", "--listen", "tls/[::]:7447", "--zenoh-config", "/certs/zenoh.json5"]
    healthcheck:
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), timeout=3).close()"]
      interval: 30s
      timeout: 5s
      retries: 3
      start_period: 10s
