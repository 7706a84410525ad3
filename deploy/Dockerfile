# The coopsearch image: one image for the netsim, the agents and the coordinator.
#
# Built offline: everything is installed from the wheelhouse in the build context (see
# deploy/image/build.py, which `make image` runs), so the build needs no network. Works with
# the legacy builder. BASE_IMAGE is any image with python3 (3.11) on PATH, e.g. the Debian
# base that `make base-image` builds from Debian's packages.
ARG BASE_IMAGE=python:3.11-slim

FROM ${BASE_IMAGE} AS build
COPY wheelhouse /wheelhouse
RUN python3 -m venv /opt/coopsearch \
 && /opt/coopsearch/bin/pip install --no-index --no-cache-dir --find-links /wheelhouse coopsearch dumb-init \
 && find /opt/coopsearch -name '__pycache__' -prune -exec rm -rf {} +

FROM ${BASE_IMAGE}
ARG VERSION=unknown
ARG WIRE_VERSION=unknown
ARG SOURCE_HASH=unknown
LABEL org.coopsearch.version="${VERSION}" \
      org.coopsearch.wire="${WIRE_VERSION}" \
      org.coopsearch.source="${SOURCE_HASH}"
RUN useradd --uid 10001 --user-group --create-home --shell /usr/sbin/nologin coopsearch
COPY --from=build /opt/coopsearch /opt/coopsearch
ENV PATH=/opt/coopsearch/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    MPLCONFIGDIR=/tmp/matplotlib
USER coopsearch
WORKDIR /home/coopsearch
# dumb-init is PID 1: signals reach Python, and zombies are reaped.
ENTRYPOINT ["dumb-init", "--", "coopsearch"]
CMD ["--help"]
# Every 30 s (a Python start each time); a deployment that waits on it sets its own interval.
HEALTHCHECK --interval=30s --timeout=3s --start-period=20s --retries=3 CMD ["python", "-m", "netsim.health"]
