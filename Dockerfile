# Every AntCar image, one target each; build from the repository root:
#   docker build --target mushroom -t antcar/mushroom:dev .
# Targets: camera, pi, mushroom, drive (the four services) and lab (the mission runner:
# experiments and the demo mission against a running stack, `antcar demo --attach`).
# compose.yaml builds each service's image from its target.
#
# EXTRAS picks a package's optional dependencies where an image has a choice:
#   camera  EXTRAS=sim (default) adds the renderer (numba, scipy) and the world-file readers
#           (trimesh, pycollada) for the simulated stack; the robot image is built with
#           EXTRAS="" (compose.robot.yaml) and needs /dev/video0.
#   drive   EXTRAS="" (default) is the simulated drive; the robot image is built with EXTRAS=hw
#           (smbus2 for the PCA9685 on /dev/i2c-1, evdev for a gamepad on /dev/input/*).
#
# Each image is built in three kinds of stage:
#   <target>-deps  a venv with the image's third-party packages, resolved from the
#                  pyproject.toml files alone (pip installs through empty placeholders of our
#                  packages and drops them at once), so that a code change reuses this layer;
#   wheels         our six packages as wheels (the only stage that copies the sources), and
#                  the script that installs them;
#   <target>       the runtime: the venv and the image's wheels only, no sources, pip cache or
#                  compiler, run by a non-root user.

# --- the dependencies of each image ---------------------------------------------------------
FROM python:3.11-slim AS deps
COPY shared/pyproject.toml /src/shared/
COPY services/camera/pyproject.toml /src/camera/
COPY services/pi/pyproject.toml /src/pi/
COPY services/mushroom/pyproject.toml /src/mushroom/
COPY services/drive/pyproject.toml /src/drive/
COPY lab/pyproject.toml /src/lab/
COPY docker/install-deps /usr/local/bin/

FROM deps AS camera-deps
ARG EXTRAS=sim
RUN --mount=type=cache,target=/root/.cache/pip install-deps shared "camera${EXTRAS:+[$EXTRAS]}"

FROM deps AS pi-deps
RUN --mount=type=cache,target=/root/.cache/pip install-deps shared pi

FROM deps AS mushroom-deps
RUN --mount=type=cache,target=/root/.cache/pip install-deps shared mushroom

FROM deps AS drive-deps
ARG EXTRAS=""
# evdev ships no wheels: compiling it needs a C compiler and headers, which stay in this stage.
# (Python.h is part of the official image; the python3-dev fallback is for bases without it.)
RUN if [ "$EXTRAS" = hw ]; then \
      headers=$(python -c 'import os, sysconfig; \
print("" if os.path.exists(sysconfig.get_path("include") + "/Python.h") else "python3-dev")') \
      && apt-get update -qq \
      && apt-get install -y -qq --no-install-recommends gcc libc6-dev linux-libc-dev $headers; \
    fi
RUN --mount=type=cache,target=/root/.cache/pip install-deps shared "drive${EXTRAS:+[$EXTRAS]}"

FROM deps AS lab-deps
RUN --mount=type=cache,target=/root/.cache/pip \
    install-deps shared "camera[sim]" "pi[plot]" mushroom drive lab

# --- our packages as wheels -------------------------------------------------------------------
FROM python:3.11-slim AS wheels
COPY shared /src/shared
COPY services/camera /src/camera
COPY services/pi /src/pi
COPY services/mushroom /src/mushroom
COPY services/drive /src/drive
COPY lab /src/lab
RUN --mount=type=cache,target=/root/.cache/pip \
    python -m pip wheel -q --no-deps --wheel-dir /wheels /src/shared /src/camera /src/pi \
      /src/mushroom /src/drive /src/lab
COPY docker/install-wheels /wheels/

# --- the runtime every image starts from ------------------------------------------------------
FROM python:3.11-slim AS runtime
RUN groupadd --system --gid 10001 antcar \
 && useradd --system --uid 10001 --gid antcar --create-home antcar \
 && install -d -o antcar -g antcar /var/lib/antcar
COPY config/antcar.toml config/zenoh-client.json5 /etc/antcar/
ENV PATH=/opt/antcar/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    ANTCAR_CONFIG=/etc/antcar/antcar.toml \
    ANTCAR_ZENOH_CONFIG=/etc/antcar/zenoh-client.json5
WORKDIR /var/lib/antcar

# --- the images -------------------------------------------------------------------------------
# Each: its venv, its wheels, the user it runs as, a health check (healthy = the service's
# liveliness token is on the bus; the router has no REST plugin to ask) and its command.

FROM runtime AS camera
COPY --from=camera-deps /opt/antcar /opt/antcar
RUN --mount=type=bind,from=wheels,source=/wheels,target=/wheels \
    /wheels/install-wheels shared camera
# numba caches compiled renderer kernels beside the sources by default, which the non-root
# user cannot write in /opt.
ENV NUMBA_CACHE_DIR=/tmp/numba
USER antcar
HEALTHCHECK --interval=60s --timeout=10s --start-period=120s --start-interval=3s \
  CMD antcar status --timeout 2 | grep -qx "${ANTCAR_ROBOT:-antcar}/camera"
CMD ["python", "-m", "antcar_camera", "--backend", "sim"]

FROM runtime AS pi
COPY --from=pi-deps /opt/antcar /opt/antcar
RUN --mount=type=bind,from=wheels,source=/wheels,target=/wheels \
    /wheels/install-wheels shared pi
USER antcar
HEALTHCHECK --interval=60s --timeout=10s --start-period=120s --start-interval=3s \
  CMD antcar status --timeout 2 | grep -qx "${ANTCAR_ROBOT:-antcar}/pi"
# A nest set by command is kept in /var/lib/antcar, where compose mounts the `nest` volume.
CMD ["python", "-m", "antcar_pi", "--backend", "sim", "--set", "pi.state_dir=/var/lib/antcar"]

# numpy and the shared library only (no opencv, pyproj or filterpy), so the same image runs on
# the Pi or on an offboard machine.
FROM runtime AS mushroom
COPY --from=mushroom-deps /opt/antcar /opt/antcar
RUN --mount=type=bind,from=wheels,source=/wheels,target=/wheels \
    /wheels/install-wheels shared mushroom
USER antcar
HEALTHCHECK --interval=60s --timeout=10s --start-period=120s --start-interval=3s \
  CMD antcar status --timeout 2 | grep -qx "${ANTCAR_ROBOT:-antcar}/mushroom"
# The learned memory goes to /var/lib/antcar, where compose mounts the `memory` volume.
CMD ["python", "-m", "antcar_mushroom", "--set", "mushroom.memory_path=/var/lib/antcar/memory.acmb"]

FROM runtime AS drive
COPY --from=drive-deps /opt/antcar /opt/antcar
RUN --mount=type=bind,from=wheels,source=/wheels,target=/wheels \
    /wheels/install-wheels shared drive
USER antcar
HEALTHCHECK --interval=60s --timeout=10s --start-period=120s --start-interval=3s \
  CMD antcar status --timeout 2 | grep -qx "${ANTCAR_ROBOT:-antcar}/drive"
# Python handles SIGTERM (compose stop) by writing neutral before it exits; compose runs it
# under an init (`init: true`) so that the signal reaches it.
CMD ["python", "-m", "antcar_drive", "--backend", "sim"]

FROM runtime AS lab
COPY --from=lab-deps /opt/antcar /opt/antcar
RUN --mount=type=bind,from=wheels,source=/wheels,target=/wheels \
    /wheels/install-wheels shared camera pi mushroom drive lab
RUN install -d -o antcar -g antcar /out
COPY docker/as-out-owner /usr/local/bin/
# The mission may run as any uid (the owner of compose's ./out), which has no home: matplotlib
# and numba get writable cache folders.
ENV MPLCONFIGDIR=/tmp/matplotlib \
    NUMBA_CACHE_DIR=/tmp/numba
WORKDIR /out
# Started as root (compose's default), the entry point runs the command as the owner of /out,
# so that the results can be written there and stay the owner's.
ENTRYPOINT ["as-out-owner"]
CMD ["antcar", "demo", "--attach", "--out", "/out"]
