# Scale-out deployment: PostgreSQL, S3-compatible object storage (MinIO), one API process and two
# worker processes.  Run from the repository root:  docker compose -f docker/compose.yaml up --build
# The first API start prints the default tenant's key to its log (docker compose logs api).

x-auxetic-env: &auxetic-env
  AUXETIC_DATABASE_URL: postgres://auxetic:auxetic@postgres:5432/auxetic
  AUXETIC_ARTIFACTS_URL: s3://auxetic/artifacts
  AWS_ENDPOINT_URL: http://minio:9000
  AWS_ALLOW_HTTP: "true"
  AWS_ACCESS_KEY_ID: auxetic
  AWS_SECRET_ACCESS_KEY: auxetic-secret
  AWS_REGION: us-east-1
  RUST_LOG: info

services:
  postgres:
    image: postgres:17
    environment:
      POSTGRES_USER: auxetic
      POSTGRES_PASSWORD: auxetic
      POSTGRES_DB: auxetic
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U auxetic -d auxetic"]
      interval: 5s
      timeout: 3s
      retries: 20

  minio:
    image: minio/minio:latest
    command: server /data --console-address :9001
    environment:
      MINIO_ROOT_USER: auxetic
      MINIO_ROOT_PASSWORD: auxetic-secret
    volumes:
      - minio-data:/data
    healthcheck:
      test: ["CMD", "mc", "ready", "local"]
      interval: 5s
      timeout: 3s
      retries: 20

  # Creates the bucket once MinIO answers.
  minio-bucket:
    image: minio/mc:latest
    depends_on:
      minio:
        condition: service_healthy
    entrypoint: ["/bin/sh", "-c", "mc alias set local http://minio:9000 auxetic auxetic-secret && mc mb --ignore-existing local/auxetic"]
    restart: "no"

  # Applies migrations once before the API and workers start.
  migrate:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: auxetic:latest
    command: ["migrate"]
    environment: *auxetic-env
    depends_on:
      postgres:
        condition: service_healthy
    restart: "no"

  api:
    image: auxetic:latest
    command: ["serve", "--workers", "0"]
    environment:
      <<: *auxetic-env
      AUXETIC_LISTEN: 0.0.0.0:8080
    ports:
      - "8080:8080"
    depends_on:
      migrate:
        condition: service_completed_successfully
      minio-bucket:
        condition: service_completed_successfully
    stop_grace_period: 40s

  worker:
    image: auxetic:latest
    command: ["worker", "--workers", "1"]
    environment: *auxetic-env
    deploy:
      replicas: 2
    depends_on:
      migrate:
        condition: service_completed_successfully
      minio-bucket:
        condition: service_completed_successfully
    # Running jobs get AUXETIC_SHUTDOWN_GRACE_S (30 s) to finish, then are released to another worker.
    stop_grace_period: 40s

volumes:
  postgres-data:
  minio-data:
