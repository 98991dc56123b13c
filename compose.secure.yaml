# The secure profile for compose (docs/security.md): TLS only, mutual TLS, user/password and
# the default-deny ACL. Make the profile once, for the path it has inside the containers:
#
#   antcar secure init secure/ --host 127.0.0.1 --installed-at /etc/antcar-secure
#   docker compose -f compose.yaml -f compose.secure.yaml up --build
#
# (with compose.robot.yaml too on the robot). ANTCAR_SECURE_DIR (default ./secure) is mounted
# read-only at /etc/antcar-secure (beside /etc/antcar, the read-only ./config); its keys must be
# readable by the containers' user. Every service connects as its own identity, the lab
# containers as the operator.
name: antcar

x-secure: &secure
  type: bind
  source: ${ANTCAR_SECURE_DIR:-./secure}
  target: /etc/antcar-secure
  read_only: true
  bind:
    create_host_path: false

x-tls: &tls tls/127.0.0.1:${ANTCAR_PORT:-7447}

services:
  router:
    command: ["-c", "/etc/antcar-secure/router.json5", "-l", "tls/0.0.0.0:${ANTCAR_PORT:-7447}"]
    volumes: [*secure]
  camera:
    environment: {ANTCAR_ROUTER: *tls, ANTCAR_ZENOH_CONFIG: /etc/antcar-secure/camera.json5}
    volumes: [*secure]
  pi:
    environment: {ANTCAR_ROUTER: *tls, ANTCAR_ZENOH_CONFIG: /etc/antcar-secure/pi.json5}
    volumes: [*secure]
  mushroom:
    environment: {ANTCAR_ROUTER: *tls, ANTCAR_ZENOH_CONFIG: /etc/antcar-secure/mushroom.json5}
    volumes: [*secure]
  drive:
    environment: {ANTCAR_ROUTER: *tls, ANTCAR_ZENOH_CONFIG: /etc/antcar-secure/drive.json5}
    volumes: [*secure]
  mission:
    environment: {ANTCAR_ROUTER: *tls, ANTCAR_ZENOH_CONFIG: /etc/antcar-secure/operator.json5}
    volumes: [*secure]
  recorder:
    environment: {ANTCAR_ROUTER: *tls, ANTCAR_ZENOH_CONFIG: /etc/antcar-secure/operator.json5}
    volumes: [*secure]
  monitor:
    environment: {ANTCAR_ROUTER: *tls, ANTCAR_ZENOH_CONFIG: /etc/antcar-secure/operator.json5}
    volumes: [*secure]
