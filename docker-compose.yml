# RoboMorph as a service: Postgres, Redis (persistent), a one-shot migration, the API,
# a generate worker, one GPU worker per GPU, and Flower. Secrets come from the
# environment and have no working defaults: `docker compose up` refuses to start
# without them. Copy .env.example to .env and fill it in. docs/operations.md has the rest;
# docs/reliability.md ("Security") says which secret goes where.

x-common-env: &common-env
  DATABASE_URL: postgresql+psycopg://robomorph:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}@postgres:5432/robomorph
  REDIS_URL: redis://redis:6379/0
  ROBOMORPH_ENV: production
  ROBOMORPH_API_TOKEN: ${ROBOMORPH_API_TOKEN:?set ROBOMORPH_API_TOKEN}
  ROBOMORPH_WORKER_TOKEN: ${ROBOMORPH_WORKER_TOKEN:?set ROBOMORPH_WORKER_TOKEN}
  ROBOMORPH_COORDINATOR_URL: http://api:8000
  # the allowed LLM endpoints: the API refuses runs naming others, the generate workers
  # check again before they call (both must see the same values); empty: OpenAI
  ROBOMORPH_LLM_ENDPOINTS: ${ROBOMORPH_LLM_ENDPOINTS:-}
  OPENAI_BASE_URL: ${OPENAI_BASE_URL:-}

x-gpu-worker: &gpu-worker
  image: robomorph-gpu:latest
  build:
    context: .
    dockerfile: docker/Dockerfile.gpu
  init: true
  restart: unless-stopped
  stop_grace_period: 10m  # let a running evaluation finish (warm shutdown)
  environment:
    <<: *common-env
    ROBOMORPH_JAX_CACHE: /cache/jax  # shared by the host's GPU workers: same-topology designs reuse programs
    XLA_FLAGS: --xla_gpu_triton_gemm_any=true --xla_gpu_autotune_level=0  # docs/benchmarks.md
  volumes:
    - jax-cache:/cache/jax
  depends_on:
    api:
      condition: service_healthy
    redis:
      condition: service_healthy

services:
  postgres:
    image: postgres:16
    restart: unless-stopped
    environment:
      POSTGRES_USER: robomorph
      POSTGRES_DB: robomorph
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U robomorph -d robomorph"]
      interval: 5s
      timeout: 5s
      retries: 20
      start_period: 10s

  redis:
    image: redis:7
    restart: unless-stopped
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec", "--maxmemory-policy", "noeviction"]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 20

  migrate:
    image: robomorph-api:latest
    build:
      context: .
      dockerfile: docker/Dockerfile.api
    command: ["python", "-c", "from robomorph.shared.db.engine import migrate; from robomorph.shared.settings import get_settings; migrate(get_settings().database_url)"]
    environment: *common-env
    depends_on:
      postgres:
        condition: service_healthy
    restart: "no"

  api:
    image: robomorph-api:latest
    build:
      context: .
      dockerfile: docker/Dockerfile.api
    command: ["robomorph", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment:
      <<: *common-env
      # reads need the API token or this read-only one (ROBOMORPH_ENV=production)
      ROBOMORPH_READ_TOKEN: ${ROBOMORPH_READ_TOKEN:-}
      ROBOMORPH_METRICS_ACCESS: ${ROBOMORPH_METRICS_ACCESS:-}
    ports:
      - "8000:8000"
    restart: unless-stopped
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 10
      start_period: 20s

  generate:
    image: robomorph-api:latest
    build:
      context: .
      dockerfile: docker/Dockerfile.api
    # threads, 32 LLM calls at once (docs/operations.md, "Proposals in flight")
    command: ["robomorph", "worker", "generate", "--name", "generate"]
    init: true
    restart: unless-stopped
    environment:
      <<: *common-env
      # the LLM key lives here only (and in whatever variables ROBOMORPH_LLM_ENDPOINTS
      # names, to be added here too)
      OPENAI_API_KEY: ${OPENAI_API_KEY:-}
    depends_on:
      api:
        condition: service_healthy
      redis:
        condition: service_healthy

  # One GPU worker per GPU. Inside each container its GPU is device 0. No --slots: the
  # worker takes 4 where its JAX sees the GPU (41 GPU-s per design against 169 with one
  # slot, docs/operations.md), 1 where it does not.
  gpu0:
    <<: *gpu-worker
    command: ["robomorph", "worker", "gpu", "--device", "0", "--name", "gpu0"]
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              device_ids: ["0"]
              capabilities: [gpu]

  gpu1:
    <<: *gpu-worker
    command: ["robomorph", "worker", "gpu", "--device", "0", "--name", "gpu1"]
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              device_ids: ["1"]
              capabilities: [gpu]

  flower:
    image: robomorph-api:latest
    build:
      context: .
      dockerfile: docker/Dockerfile.api
    command: ["celery", "-A", "robomorph.workers.celery_app", "flower", "--port=5555", "--basic_auth=admin:${FLOWER_PASSWORD:?set FLOWER_PASSWORD}", "--purge_offline_workers=300"]
    environment: *common-env
    ports:
      - "5555:5555"
    restart: unless-stopped
    depends_on:
      redis:
        condition: service_healthy

volumes:
  postgres-data:
  redis-data:
  jax-cache:
