# imulab: the dashboard on its built-in demo, as a container.
#   docker build -t imulab .
#   docker run -p 127.0.0.1:8000:8000 -v imulab-data:/data imulab
#   docker run -p 8000:8000 -e IMULAB_TOKEN=<secret> -e IMULAB_ALLOWED_HOSTS=imu.lan imulab
# Inside the container the server binds 0.0.0.0: without IMULAB_TOKEN, `imulab serve` prints a
# warning at start that anyone reaching the port can read, upload and delete datasets. Requests
# naming a host other than localhost / 127.0.0.1 / [::1] / IMULAB_ALLOWED_HOSTS get 400.
# Stage 1 builds the wheel with the C core; stage 2 is a slim runtime running as a non-root user.
# scripts/test runs the same wheel build and the same `imulab serve` smoke test in CI.

FROM python:3.11-slim-bookworm AS build
RUN apt-get update \
    && apt-get install -y --no-install-recommends gcc libc6-dev cmake ninja-build \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY pyproject.toml README.md ./
COPY csrc/ csrc/
COPY backend/ backend/
COPY frontend/ frontend/
RUN pip wheel --no-cache-dir --no-deps -w /wheels .

FROM python:3.11-slim-bookworm AS runtime
RUN useradd --create-home --uid 10001 imulab \
    && mkdir -p /data \
    && chown imulab:imulab /data
COPY --from=build /wheels /wheels
RUN pip install --no-cache-dir /wheels/*.whl \
    && rm -rf /wheels
USER 10001:10001
ENV IMULAB_DATA_DIR=/data
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health', timeout=4)"]
CMD ["imulab", "serve", "--host", "0.0.0.0", "--port", "8000", "--data-dir", "/data"]
