# A GPU box serving a fleet: the zenoh router (mutual TLS, access control), a vLLM
# OpenAI-compatible engine with a small VLM, and codriver-server between them.
#   deploy/make-certs.sh -d deploy/certs -s gpu-box.lan router advisor operator car-01 car-02
#   cp deploy/server.env.example deploy/server.env   # then fill in the secrets
#   docker compose -f deploy/compose.yaml up -d
# Not run in CI here (no Docker, no GPU): tests/deploy/test_containers.py checks it statically.
name: codriver

services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/etc/zenoh/router.json5"]
    volumes:
      - ./zenoh/router-mtls.json5:/etc/zenoh/router.json5:ro
      - ./certs:/etc/codriver/tls:ro
    ports:
      - "7447:7447/tcp"
    # The image is Alpine with nothing to speak TLS: a LISTEN socket on 7447 (hex 1D17, state 0A)
    # shows zenohd is up without enabling its REST plugin, which would bypass access control.
    healthcheck:
      test: ["CMD-SHELL", "grep -Eq ':1D17 [0-9A-F]+:[0-9A-F]{4} 0A' /proc/net/tcp /proc/net/tcp6"]
      interval: 10s
      timeout: 3s
      retries: 3
    restart: unless-stopped

  vlm:
    image: vllm/vllm-openai:v0.12.0
    entrypoint: ["vllm", "serve"]
    # 8001, not vLLM's default 8000, which codriver-server's HTTP API uses.
    command:
      - Qwen/Qwen2.5-VL-3B-Instruct
      - --served-model-name=qwen2.5-vl-3b
      - --port=8001
      - --max-model-len=8192
      - --limit-mm-per-prompt={"image":1}
      - --enable-prefix-caching
      - --gpu-memory-utilization=0.85
    env_file: [server.env]  # VLLM_API_KEY: vLLM refuses requests without it when set
    volumes:
      - hf-cache:/root/.cache/huggingface
    ipc: host  # tensor parallelism across GPUs shares memory through /dev/shm
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: all
              capabilities: [gpu]
    healthcheck:
      test: ["CMD", "python3", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8001/health', timeout=2)"]
      interval: 10s
      timeout: 3s
      retries: 3
      start_period: 600s  # the first start downloads the model
    restart: unless-stopped

  advisor:
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    image: codriver-server:local
    command:
      - --mode=client
      - --zenoh-config=/etc/codriver/zenoh/server.json5
      - --server-id=advisor-1
      - --backend=openai
      - --base-url=http://vlm:8001/v1
      - --model=qwen2.5-vl-3b
      - --api-key-env=VLLM_API_KEY
      - --http=0.0.0.0:8000
    env_file: [server.env]  # CODRIVER_TOKEN, VLLM_API_KEY
    volumes:
      - ./zenoh/server-mtls.json5:/etc/codriver/zenoh/server.json5:ro
      - ./certs/ca.pem:/etc/codriver/tls/ca.pem:ro
      - ./certs/advisor.pem:/etc/codriver/tls/advisor.pem:ro
      - ./certs/advisor.key:/etc/codriver/tls/advisor.key:ro
    ports:
      - "8000:8000"
    healthcheck:
      test: ["CMD", "python3", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=2)"]
      interval: 10s
      timeout: 3s
      retries: 3
    depends_on:
      router:
        condition: service_healthy
      vlm:
        condition: service_healthy
    restart: unless-stopped

volumes:
  hf-cache:
