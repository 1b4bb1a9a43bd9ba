# The deployment shape: a Zenoh router, and the sim, the reactive controller and the
# optimizer as separate services, each a Zenoh client of the router; plus an example
# obstacle client sweeping a sphere across the arm. From the repository root:
#
#   docker compose -f docker/compose.yaml up --build
#
# The router's port 7447 is published on the host, so `zenarm watch` or the Python
# script on the host (or on another machine, with --connect tcp/HOST:7447) joins in.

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
    command: ["router", "--zenoh-config", "config/zenoh/router.json5"]
    ports: ["7447:7447"]

  sim:
    <<: *zenarm
    entrypoint: ["zenarm-sim"]
    command: ["--zenoh-mode", "client", "--connect", "tcp/router:7447"]

  reactive:
    <<: *zenarm
    entrypoint: ["zenarm-reactive"]
    command: ["--zenoh-mode", "client", "--connect", "tcp/router:7447"]

  optimizer:
    <<: *zenarm
    entrypoint: ["zenarm-optimizer"]
    command: ["--zenoh-mode", "client", "--connect", "tcp/router:7447"]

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
      - "--connect"
      - "tcp/router:7447"
