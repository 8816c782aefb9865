# The SITL stack as containers: one router, every service a peer connected to it.
# docker compose -f deploy/compose.yaml up
# (tests run the same topology with network namespaces: tests/integration/test_netns.py)
x-service: &service
  image: contractflight
  build: { context: .., dockerfile: deploy/Dockerfile }
  depends_on: [router]
  stop_signal: SIGTERM
  stop_grace_period: 3s
  environment:
    CF_LOG: INFO

services:
  router:
    <<: *service
    depends_on: []
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
  sim:
    <<: *service
    command: ["sim", "--personality", "px4", "--connect", "tcp/router:7447"]
    ports: ["14550:14550/udp"]
  vo:
    <<: *service
    command: ["vo", "--connect", "tcp/router:7447"]
  fusion:
    <<: *service
    command: ["fusion", "--connect", "tcp/router:7447", "--config", "/opt/contractflight/deploy/fusion.toml"]
  mpc:
    <<: *service
    command: ["mpc", "--connect", "tcp/router:7447", "--config", "/opt/contractflight/deploy/mpc.toml"]
