# AntCar with Docker Compose (the README's "Docker" section is the guide).
#
#   docker compose up --build        the simulated stack: router, the four services and the
#                                    demo mission, whose report goes to ./out
#   docker compose -f compose.yaml -f compose.robot.yaml up -d router camera pi drive mushroom
#                                    on the robot, with the hardware mapped
#   compose.offboard.yaml            the mushroom service alone on another machine
#   docker compose --profile record up -d recorder     record every topic (antcar record)
#   docker compose --profile monitor up -d monitor     the live view in a browser (port 8080)
#
# Every image is a target of the one Dockerfile at the root. Every container uses the host's
# network: zenoh endpoints are explicit (no multicast scouting), and the build machines have no
# bridge network. Settings come from the environment (or an
# .env file beside this one):
#   ANTCAR_ROBOT  robot name in every key expression (default antcar)
#   ANTCAR_PORT   the router's TCP port (default 7447)
#   ANTCAR_TAG    image tag (default dev)
#   ANTCAR_OUT    where the mission writes its report (default ./out; must exist)
#   ANTCAR_UID, ANTCAR_GID   who the mission runs as (default: the owner of ANTCAR_OUT, so
#                            that the results are written there and stay theirs)
#   ANTCAR_DATA_DIR          the data kit with the simulated worlds (default ../shared/data)
#   ANTCAR_MONITOR_PORT      the monitor's HTTP port (default 8080)
name: antcar

x-client: &client
  network_mode: host
  # An init as PID 1 forwards `docker compose stop`'s SIGTERM to Python, which shuts the
  # service down cleanly (the drive writes neutral first).
  init: true
  depends_on: [router]
  stop_grace_period: 10s

x-client-env: &client-env
  ANTCAR_ROBOT: ${ANTCAR_ROBOT:-antcar}
  ANTCAR_ROUTER: tcp/127.0.0.1:${ANTCAR_PORT:-7447}
  ANTCAR_ZENOH_CONFIG: /etc/antcar/zenoh-client.json5
  ANTCAR_CONFIG: /etc/antcar/antcar.toml

# The configuration is mounted, not baked in, so that an edit needs a restart but no rebuild.
x-config: &config ./config:/etc/antcar:ro

x-data: &data
  type: bind
  source: ${ANTCAR_DATA_DIR:-../shared/data}
  target: /data
  read_only: true
  bind:
    create_host_path: false

x-out: &out
  type: bind
  source: ${ANTCAR_OUT:-./out}
  target: /out
  bind:
    create_host_path: false

services:
  router:
    # Pinned to the zenoh version of the eclipse-zenoh wheel the services use (1.10).
    image: eclipse/zenoh:1.10.2
    network_mode: host
    init: true
    command: ["-c", "/etc/zenoh/router.json5", "-l", "tcp/0.0.0.0:${ANTCAR_PORT:-7447}"]
    volumes:
      - ./deploy/zenoh-router.json5:/etc/zenoh/router.json5:ro

  camera:
    <<: *client
    build: {context: ., target: camera, network: host}
    image: antcar/camera:${ANTCAR_TAG:-dev}
    environment:
      <<: *client-env
      ANTCAR_DATA: /data
    volumes:
      - *config
      - *data

  pi:
    <<: *client
    build: {context: ., target: pi, network: host}
    image: antcar/pi:${ANTCAR_TAG:-dev}
    environment: *client-env
    volumes:
      - *config
      - nest:/var/lib/antcar

  mushroom:
    <<: *client
    build: {context: ., target: mushroom, network: host}
    image: antcar/mushroom:${ANTCAR_TAG:-dev}
    environment: *client-env
    volumes:
      - *config
      - memory:/var/lib/antcar

  drive:
    <<: *client
    build: {context: ., target: drive, network: host}
    image: antcar/drive:${ANTCAR_TAG:-dev}
    environment: *client-env
    volumes:
      - *config

  mission:
    network_mode: host
    init: true
    build: {context: ., target: lab, network: host}
    image: antcar/lab:${ANTCAR_TAG:-dev}
    # Root by default: the image's entry point then runs the mission as the owner of ANTCAR_OUT.
    user: "${ANTCAR_UID:-0}:${ANTCAR_GID:-0}"
    command: ["antcar", "demo", "--attach", "--out", "/out"]
    environment:
      <<: *client-env
      ANTCAR_DATA: /data
    volumes:
      - *config
      - *data
      - *out
    # Healthy = the service's liveliness token is up (see the HEALTHCHECK of each image).
    depends_on:
      camera: {condition: service_healthy}
      pi: {condition: service_healthy}
      mushroom: {condition: service_healthy}
      drive: {condition: service_healthy}

  # `docker compose --profile record up -d recorder`: every topic into $ANTCAR_OUT/run-<UTC>.mcap
  # until `docker compose stop recorder` (SIGTERM: the file is closed cleanly).
  recorder:
    <<: *client
    image: antcar/lab:${ANTCAR_TAG:-dev}
    build: {context: ., target: lab, network: host}
    profiles: [record]
    # As the mission: root by default, and the entry point records as the owner of ANTCAR_OUT.
    user: "${ANTCAR_UID:-0}:${ANTCAR_GID:-0}"
    command: ["antcar", "record", "--out", "/out/run-%Y%m%dT%H%M%SZ.mcap"]
    environment: *client-env
    volumes:
      - *config
      - *out

  # `docker compose --profile monitor up -d monitor`: the live view on http://<host>:8080/
  monitor:
    <<: *client
    image: antcar/lab:${ANTCAR_TAG:-dev}
    build: {context: ., target: lab, network: host}
    profiles: [monitor]
    command: ["antcar", "monitor", "--host", "0.0.0.0", "--port", "${ANTCAR_MONITOR_PORT:-8080}"]
    environment: *client-env
    volumes:
      - *config

volumes:
  memory: {}   # the mushroom body's learned views, kept across restarts
  nest: {}     # the nest position the pi service was told, kept across restarts
