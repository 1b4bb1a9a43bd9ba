# The deployment shape: the access-controlled Zenoh router over mutual TLS, and the sim,
# the reactive controller and the optimizer as separate services, each a Zenoh client
# of the router under its own role; plus an example obstacle client sweeping a sphere
# across the arm. From the repository root, with the certificates made first
# (docker/README.md):
#
#   ZENARM_CERTS=~/zenarm-certs docker compose -f docker/compose.yaml up --build
#
# - The router is config/zenoh/tls-router.json5: TLS only, a client certificate of your
#   CA required, the certificate's common name (CN) is the role, deny by default.
# - Each service mounts, read-only, the CA's certificate and only its own certificate
#   and key from the host folder $ZENARM_CERTS (required: compose stops with a message
#   when it is not set). Never the CA's key.
# - The router's port is published on the host's loopback only (127.0.0.1:7447), so
#   `zenarm watch` with the viewer's certificate works on the host
#   (`--connect tls/localhost:7447`). To reach it from other machines, say so:
#   ZENARM_PUBLISH_ADDR=0.0.0.0 (every interface) or one of the host's addresses;
#   ZENARM_PORT changes the host port (default 7447).

x-zenarm: &zenarm
  image: zenarm:latest
  restart: on-failure
  depends_on: [router]

services:
  router:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: zenarm:latest
    command: ["router", "--zenoh-config", "config/zenoh/tls-router.json5"]
    ports:
      - "${ZENARM_PUBLISH_ADDR:-127.0.0.1}:${ZENARM_PORT:-7447}:7447"
    volumes:
      - "${ZENARM_CERTS:?set ZENARM_CERTS to the folder of certificates made with config/zenoh/make-certs.sh (docker/README.md)}/ca.pem:/opt/zenarm/certs/ca.pem:ro"
      - "${ZENARM_CERTS}/router.pem:/opt/zenarm/certs/router.pem:ro"
      - "${ZENARM_CERTS}/router-key.pem:/opt/zenarm/certs/router-key.pem:ro"

  sim:
    <<: *zenarm
    entrypoint: ["zenarm-sim"]
    command:
      ["--zenoh-config", "config/zenoh/tls-client-sim.json5", "--connect", "tls/router:7447"]
    volumes:
      - "${ZENARM_CERTS}/ca.pem:/opt/zenarm/certs/ca.pem:ro"
      - "${ZENARM_CERTS}/sim.pem:/opt/zenarm/certs/sim.pem:ro"
      - "${ZENARM_CERTS}/sim-key.pem:/opt/zenarm/certs/sim-key.pem:ro"

  reactive:
    <<: *zenarm
    entrypoint: ["zenarm-reactive"]
    command:
      ["--zenoh-config", "config/zenoh/tls-client-reactive.json5", "--connect", "tls/router:7447"]
    volumes:
      - "${ZENARM_CERTS}/ca.pem:/opt/zenarm/certs/ca.pem:ro"
      - "${ZENARM_CERTS}/reactive.pem:/opt/zenarm/certs/reactive.pem:ro"
      - "${ZENARM_CERTS}/reactive-key.pem:/opt/zenarm/certs/reactive-key.pem:ro"

  optimizer:
    <<: *zenarm
    entrypoint: ["zenarm-optimizer"]
    command:
      ["--zenoh-config", "config/zenoh/tls-client-optimizer.json5", "--connect", "tls/router:7447"]
    volumes:
      - "${ZENARM_CERTS}/ca.pem:/opt/zenarm/certs/ca.pem:ro"
      - "${ZENARM_CERTS}/optimizer.pem:/opt/zenarm/certs/optimizer.pem:ro"
      - "${ZENARM_CERTS}/optimizer-key.pem:/opt/zenarm/certs/optimizer-key.pem:ro"

  obstacle-client:
    <<: *zenarm
    depends_on: [router, sim]
    command:
      - "obstacle"
      - "sweep"
      - "ball"
      - "--sphere"
      - "0.05"
      - "--from"
      - "0.45"
      - "-0.4"
      - "0.5"
      - "--to"
      - "0.45"
      - "0.4"
      - "0.5"
      - "--speed"
      - "0.1"
      - "--back-and-forth"
      - "--zenoh-config"
      - "config/zenoh/tls-client-obstacles.json5"
      - "--connect"
      - "tls/router:7447"
    volumes:
      - "${ZENARM_CERTS}/ca.pem:/opt/zenarm/certs/ca.pem:ro"
      - "${ZENARM_CERTS}/obstacles.pem:/opt/zenarm/certs/obstacles.pem:ro"
      - "${ZENARM_CERTS}/obstacles-key.pem:/opt/zenarm/certs/obstacles-key.pem:ro"
