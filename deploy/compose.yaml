# The SITL stack as containers: one image (deploy/Containerfile, `make image`), one container
# per service on the container network `bus`; the router is its own container and every
# service a Zenoh peer connected to tcp/router:7447 (peers reach each other by name).
# MAVLink between sim and bridge: TCP by name (tcp:sim:5760), signed.
#   make image
#   podman-compose -f deploy/compose.yaml up -d     # or: docker compose -f deploy/compose.yaml up -d
#   podman-compose -f deploy/compose.yaml down
# The network is internal: nothing outside it (another container network, the LAN) reaches
# the bus, and the containers reach nothing outside. The host reaches the router at its
# container address (docs/containers.md: flying it, a ground station, a companion computer).
# Tested by tests/containers/test_stack.py (`make test-containers`).
x-service: &service
  image: ${CF_IMAGE:-localhost/contractflight:latest}
  networks: [bus]
  depends_on: [router]
  stop_signal: SIGTERM
  stop_grace_period: 5s
  environment:
    CF_LOG: ${CF_LOG:-INFO}

services:
  router:
    <<: *service
    depends_on: []
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
  sim:
    <<: *service
    command: ["sim", "--stack", "deploy/containers/stack.toml"]
  bridge:
    <<: *service
    depends_on: [router, sim]
    command: ["bridge", "--stack", "deploy/containers/stack.toml", "--url", "tcp:sim:5760",
              "--signing-key-file", "/run/secrets/mavlink-signing.key"]
    # the MAVLink signing key shared with the sim (SITL: public; on a vehicle, your key file)
    volumes: ["./containers/sitl-signing.key:/run/secrets/mavlink-signing.key:ro"]
  vo:
    <<: *service
    command: ["vo", "--stack", "deploy/containers/stack.toml"]
  fusion:
    <<: *service
    command: ["fusion", "--stack", "deploy/containers/stack.toml"]
  mpc:
    <<: *service
    command: ["mpc", "run", "--stack", "deploy/containers/stack.toml"]
    volumes: ["mpc-cache:/var/lib/contractflight/.cache"]   # the tightened sets, kept across restarts

networks:
  bus:
    internal: true

volumes:
  mpc-cache: {}
