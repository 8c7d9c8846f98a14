# The advisor server on a CUDA base, for the GPU box. Build from the repository root:
#   docker build -f deploy/Dockerfile -t codriver-server .
# Not built in CI here (no Docker daemon): tests/deploy/test_containers.py checks it statically.
FROM nvidia/cuda:12.6.3-runtime-ubuntu24.04

# Ubuntu 24.04 ships Python 3.12 (codriver needs >= 3.11).
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3 python3-venv \
    && rm -rf /var/lib/apt/lists/*

# Sources only: the car side (phone_side) is not needed to serve advice.
WORKDIR /src
COPY pyproject.toml README.md ./
COPY shared ./shared
COPY advisor_server ./advisor_server
RUN python3 -m venv /opt/codriver \
    && /opt/codriver/bin/pip install --no-cache-dir ".[transformers]"

# A fixed uid, so a host can give it the TLS key: chown 10001 certs/advisor.key
RUN useradd --system --uid 10001 --home-dir /var/lib/codriver --create-home codriver
USER codriver
WORKDIR /var/lib/codriver

EXPOSE 8000
HEALTHCHECK --interval=10s --timeout=3s --start-period=30s --retries=3 \
    CMD ["python3", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=2)"]
ENTRYPOINT ["/opt/codriver/bin/codriver-server"]
CMD ["--help"]
