# delaygcs: one image for every role of the SITL stack (simulator, proxy, GCS/API, mission client).
#
#   docker build -f docker/Dockerfile -t delaygcs:local .            (from the repository root)
#   docker run --rm -p 127.0.0.1:8000:8000 -p 127.0.0.1:14550:14550/udp delaygcs:local
#
# BASE is any Debian-like image with Python >= 3.11 and its venv module: the official
# python:3.11-slim by default; the project's compose test passes a locally built Debian image.
ARG BASE=python:3.11-slim

# ---- deps stage: a virtual environment with the runtime dependencies at the versions of the
# repository's lock (requirements-lock.txt), from pyproject.toml and the lock alone, so source
# edits reuse this layer (no compilers needed: every dependency ships manylinux wheels)
FROM ${BASE} AS deps
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
COPY pyproject.toml requirements-lock.txt /src/
RUN python3 -m venv /opt/delaygcs \
 && /opt/delaygcs/bin/pip install -q -c /src/requirements-lock.txt pip \
 && python3 -c "import tomllib; d = tomllib.load(open('/src/pyproject.toml', 'rb')); \
print('\n'.join(d['project']['dependencies']))" > /tmp/requirements.txt \
 && /opt/delaygcs/bin/pip install -q -c /src/requirements-lock.txt -r /tmp/requirements.txt \
 && /opt/delaygcs/bin/pip uninstall -q -y setuptools

# ---- wheel stage: the delaygcs wheel, built with the project's build-system requirements at
# the lock's versions (bench/ is a folder of the repository, not part of the package)
FROM ${BASE} AS wheel
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
COPY pyproject.toml requirements-lock.txt /src/
RUN python3 -m venv /opt/build \
 && python3 -c "import tomllib; d = tomllib.load(open('/src/pyproject.toml', 'rb')); \
print('\n'.join(d['build-system']['requires']))" > /tmp/build-requirements.txt \
 && /opt/build/bin/pip install -q -c /src/requirements-lock.txt pip \
 && /opt/build/bin/pip install -q -c /src/requirements-lock.txt -r /tmp/build-requirements.txt
COPY README.md LICENSE /src/
COPY gcs /src/gcs
COPY vehicle_sim /src/vehicle_sim
COPY api /src/api
RUN /opt/build/bin/pip wheel -q --no-deps --no-build-isolation -w /wheels /src

# ---- runtime stage: the base, a non-root user, the venv and the wheel
FROM ${BASE}
RUN useradd --system --uid 10001 --user-group --create-home --home-dir /home/delaygcs \
        --shell /usr/sbin/nologin delaygcs \
 && mkdir -p /data /logs \
 && chown delaygcs:delaygcs /data /logs
COPY --from=deps /opt/delaygcs /opt/delaygcs
COPY --from=wheel /wheels /tmp/wheels
# the wheel, then pip itself goes: nothing that builds or installs is left in the image
RUN /opt/delaygcs/bin/pip install -q --no-deps --no-index --no-cache-dir /tmp/wheels/*.whl \
 && /opt/delaygcs/bin/pip uninstall -q -y pip \
 && rm -rf /tmp/wheels
COPY docker/mission_client.py /opt/delaygcs/share/mission_client.py
ENV PATH=/opt/delaygcs/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    MPLCONFIGDIR=/tmp/matplotlib \
    MPLBACKEND=Agg
USER delaygcs
WORKDIR /data
# 8000: HTTP API and live viewer; 14550/udp: MAVLink (vehicles, QGroundControl, MAVProxy)
EXPOSE 8000 14550/udp
# the GCS answers GET /health; compose gives the simulator and mission roles their own checks
HEALTHCHECK --interval=5s --timeout=3s --start-period=30s --retries=5 \
    CMD ["python", "-c", "import urllib.request as u; u.urlopen('http://127.0.0.1:8000/health', timeout=3)"]
ENTRYPOINT ["delaygcs"]
CMD ["serve", "--listen", "udpin:0.0.0.0:14550", "--host", "0.0.0.0", "--port", "8000", \
     "--data-dir", "/data"]
