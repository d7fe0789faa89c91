# Tendril as containers: a Zenoh router, simulated robots, a learner and the
# API gateway (docs/deploy.md). From the repository root:
#
#   cp deploy/.env.example deploy/.env      # then set TENDRIL_API_TOKEN in it
#   docker compose -f deploy/docker-compose.yml up --build
#   docker compose -f deploy/docker-compose.yml up --scale robot_sim=4
#
# Compose reads deploy/.env (the folder of this file) for the ${...} below.
#
# The Zenoh plane is secure: the one-shot certs service makes a CA once and one
# certificate per service (docs/security.md), each in its own volume; the router
# listens on tls/ with mutual authentication and access control per role, and
# every service mounts only its own key.
# tests/deploy/ checks this file against the compose specification and the
# services' real settings, and starts the same commands as plain processes.
name: tendril

# What the three Tendril services share: one image built from deploy/Dockerfile
# with the repository root as the build context.
x-tendril: &tendril
  image: ${TENDRIL_IMAGE:-tendril:local}
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  # a real PID 1 (tini): forwards SIGTERM to the service and reaps children
  init: true
  restart: unless-stopped

services:
  certs:
    <<: *tendril
    # once: the CA (kept in pki-ca, which no other service mounts) and a folder
    # per identity; later runs reuse the CA and issue only what is missing.
    # Robots are named at run time (@hostname), so they share one fleet
    # certificate (robot:*); learner-1 is the learner's id and certificate.
    command: ["tendril", "certs", "deployment", "--out", "/pki", "--router-san", "router",
              "--learner", "learner-1", "--base", "/etc/tendril/zenoh-router.json5"]
    restart: "no"
    volumes:
      - pki-ca:/pki/ca
      - pki-router:/pki/router
      - pki-robot:/pki/robot
      - pki-learner:/pki/learner
      - pki-gateway:/pki/gateway
      - pki-operator:/pki/operator
      - pki-observer:/pki/observer
      - type: bind
        source: ./zenoh-router.json5
        target: /etc/tendril/zenoh-router.json5
        read_only: true

  router:
    # The official zenohd image, at the version of eclipse-zenoh that the
    # services use (pyproject.toml pins it); its entrypoint is zenohd. Its
    # config names its certificate files relative to its own folder.
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/certs/zenoh.json5"]
    working_dir: /certs
    volumes:
      - pki-router:/certs:ro
    depends_on:
      certs:
        condition: service_completed_successfully
    ports:
      # loopback by default: robots on this machine may join; set
      # TENDRIL_ROUTER_PUBLISH=0.0.0.0:7447 to let real robots elsewhere in
      # (with a certificate of this deployment's CA: docs/security.md).
      - "${TENDRIL_ROUTER_PUBLISH:-127.0.0.1:7447}:7447"
    # as zenoh's own docs run it (`docker run --init`): PID 1 ignores a SIGTERM
    # it has no handler for, so without init `docker stop` would wait for SIGKILL
    init: true
    restart: unless-stopped
    healthcheck:
      # the router's REST plugin, on the container's loopback (zenoh-router.json5),
      # answers from the router's admin space; busybox wget is in the image
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:8000/@/local/router"]
      interval: 30s
      timeout: 5s
      retries: 3
      start_period: 10s

  robot_sim:
    <<: *tendril
    command: ["tendril", "sim"]
    volumes:
      - pki-robot:/certs:ro
    environment:
      TENDRIL_ROUTER_ENDPOINT: tls/router:7447
      TENDRIL_ZENOH_CONFIG: /certs/zenoh.json5
      # @hostname: each container serves one robot named after its own host
      # name (Docker's container id), so `--scale robot_sim=N` gives N robots.
      TENDRIL_ROBOTS: ${TENDRIL_ROBOTS:-@hostname}
      TENDRIL_SCENARIO: ${TENDRIL_SCENARIO:-planar}
      # the emulated link, per deployment: none, lan, gateway, gateway-fast;
      # the five below override single fields of it (empty: the profile's value)
      TENDRIL_LINK_PROFILE: ${TENDRIL_LINK_PROFILE:-none}
      TENDRIL_DELAY_MS: ${TENDRIL_DELAY_MS:-}
      TENDRIL_JITTER_MS: ${TENDRIL_JITTER_MS:-}
      TENDRIL_LOSS: ${TENDRIL_LOSS:-}
      TENDRIL_DUPLICATE: ${TENDRIL_DUPLICATE:-}
      TENDRIL_REORDER: ${TENDRIL_REORDER:-}
    depends_on:
      router:
        condition: service_healthy
    healthcheck:
      # every robot of this container answers on tendril/<id>/info through the
      # router (the check resolves @hostname in the same container, so to the same id)
      test: ["CMD", "tendril", "health", "sim"]
      interval: 30s
      timeout: 15s
      retries: 3
      # importing SAPIEN and setting up the CPU renderer take a while
      start_period: 60s

  learner:
    <<: *tendril
    command: ["tendril", "learner"]
    environment:
      TENDRIL_ROUTER_ENDPOINT: tls/router:7447
      TENDRIL_ZENOH_CONFIG: /certs/zenoh.json5
      # the name on its certificate: access control is written per learner id
      TENDRIL_LEARNER_ID: learner-1
      TENDRIL_RUNS_DIR: /var/lib/tendril/runs
      TENDRIL_API_URL: http://api:8000
      TENDRIL_API_TOKEN: ${TENDRIL_API_TOKEN:?set TENDRIL_API_TOKEN in deploy/.env (see deploy/.env.example)}
    volumes:
      # checkpoints: a restarted learner resumes its unfinished runs from them
      - runs:/var/lib/tendril/runs
      - pki-learner:/certs:ro
    depends_on:
      router:
        condition: service_healthy
      # uploads to the gateway are retried, so the learner need not wait for it
      api:
        condition: service_started
    # a stopped learner cancels its runs and writes their checkpoints first
    stop_grace_period: 30s
    healthcheck:
      # this container's learner answers on tendril/learner/learner-1/alive
      test: ["CMD", "tendril", "health", "learner"]
      interval: 30s
      timeout: 15s
      retries: 3
      start_period: 30s

  api:
    <<: *tendril
    command: ["tendril", "api"]
    environment:
      TENDRIL_API_TOKEN: ${TENDRIL_API_TOKEN:?set TENDRIL_API_TOKEN in deploy/.env (see deploy/.env.example)}
      TENDRIL_API_READ_TOKEN_REQUIRED: ${TENDRIL_API_READ_TOKEN_REQUIRED:-false}
      # all interfaces of the container, or the published port reaches nothing
      TENDRIL_API_HOST: 0.0.0.0
      TENDRIL_API_PORT: "8000"
      TENDRIL_DB: /var/lib/tendril/registry/registry.db
      # training runs go to the learner through the router
      TENDRIL_ROUTER_ENDPOINT: tls/router:7447
      TENDRIL_ZENOH_CONFIG: /certs/zenoh.json5
    volumes:
      - registry:/var/lib/tendril/registry
      - pki-gateway:/certs:ro
    ports:
      # loopback by default, like the router: TENDRIL_API_PUBLISH=0.0.0.0:8000 serves the network
      - "${TENDRIL_API_PUBLISH:-127.0.0.1:8000}:8000"
    depends_on:
      router:
        condition: service_healthy
    healthcheck:
      # GET /health on the port the gateway listens on (TENDRIL_API_PORT)
      test: ["CMD", "tendril", "health", "api"]
      interval: 30s
      timeout: 10s
      retries: 3
      start_period: 20s

volumes:
  # the policy registry (SQLite); back it up with the api stopped
  registry:
  # the learner's checkpoints and finished runs
  runs:
  # certificates: the CA (only the certs service mounts it), then one folder per
  # identity; pki-operator and pki-observer are for people (docs/deploy.md)
  pki-ca:
  pki-router:
  pki-robot:
  pki-learner:
  pki-gateway:
  pki-operator:
  pki-observer:
