# Scale-out mode (docs/scaling.md): API processes that only queue, `grader worker` replicas that grade, PostgreSQL
# (the record), Redis (the broker), images in the database (no shared disk).
#   GRADER_INSTRUCTOR_TOKEN=$(openssl rand -hex 32) docker compose up --build --scale worker=4
# Every API replica and worker must share the instructor token, the database and the broker; the API upgrades
# the schema at start, the workers wait for it.
x-grader-env: &grader-env
  GRADER_DATABASE_URL: postgresql+psycopg://grader:grader@postgres:5432/grader
  GRADER_BROKER_URL: redis://redis:6379/0
  GRADER_IMAGE_STORE: database
  GRADER_LOG_FORMAT: json
  GRADER_INSTRUCTOR_TOKEN: ${GRADER_INSTRUCTOR_TOKEN:?set GRADER_INSTRUCTOR_TOKEN (shared by every API process)}

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: grader
      POSTGRES_PASSWORD: grader
      POSTGRES_DB: grader
    volumes: [pgdata:/var/lib/postgresql/data]
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "grader"]
      interval: 2s
      retries: 30

  redis:
    image: redis:7
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec"]  # a restart keeps the queue
    volumes: [redisdata:/data]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 2s
      retries: 30

  api:
    build: .
    environment:
      <<: *grader-env
    ports: ["8000:8000"]
    depends_on:
      postgres: {condition: service_healthy}
      redis: {condition: service_healthy}
    healthcheck:
      test: ["CMD", ".venv/bin/python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz')"]
      interval: 5s
      retries: 30

  worker:
    build: .
    command: [".venv/bin/grader", "worker"]
    environment:
      <<: *grader-env
      GRADER_WORKERS: "2"          # sandboxed grading processes per replica (about one per CPU)
    deploy:
      replicas: 2
    stop_grace_period: 90s         # SIGTERM: grades in progress finish (GRADER_TIMEOUT_S is 60)
    depends_on:
      api: {condition: service_healthy}

volumes:
  pgdata:
  redisdata:
