# Smoke stack for a machine with a registry: the server built from this repository
# (docker/Dockerfile, tokens required), then one-shot clients in other containers: REST (curl
# image) and gRPC (grpcurl image, which has no shell: one call per service). The data path
# (motors, cycles, jobs, RUL) is exercised by tests/docker.rs against the scratch image.
#
#   docker compose -f docker/compose.yaml build
#   docker compose -f docker/compose.yaml run --rm smoke      # exits 0 when every check passed
#   docker compose -f docker/compose.yaml down --volumes
#
# `run smoke` first starts the server (until its HEALTHCHECK, `motor-phm healthcheck`, reports
# healthy), then smoke-rest and smoke-grpc-health (each must exit 0), then smoke itself.
# Ports are published on 127.0.0.1 only.
#
# The test suite does not use this file: tests/docker.rs builds docker/Dockerfile.scratch from
# a prebuilt static binary and needs no registry.
name: motor-phm

services:
  server:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    environment:
      HTTP_ADDR: 0.0.0.0:8080
      GRPC_ADDR: 0.0.0.0:50051
      DATABASE_URL: sqlite:///data/motor-phm.db
      MAX_CONCURRENT_JOBS: "2"
      JOB_QUEUE_CAPACITY: "64"
      BODY_LIMIT_BYTES: "16777216"
      GRPC_MAX_MESSAGE_BYTES: "16777216"
      SHUTDOWN_GRACE_SECS: "10"
    ports:
      - "127.0.0.1:8080:8080"
      - "127.0.0.1:50051:50051"
    volumes:
      - phm-data:/data
    # SIGTERM → graceful drain (in-flight requests finish, running fits are re-queued).
    stop_signal: SIGTERM
    stop_grace_period: 20s
    healthcheck:
      # No shell or curl in the image: the binary asks its own /healthz.
      test: ["CMD", "/usr/local/bin/motor-phm", "healthcheck", "--timeout-ms", "4000"]
      interval: 5s
      timeout: 5s
      start_period: 10s
      retries: 5

  # REST: health, OpenAPI, and that the API refuses a caller without a token (the server
  # prints its first admin token once in its log: `docker compose logs server`; more with
  # `motor-phm token create`). The curl image runs as a non-root user and installs nothing.
  smoke-rest:
    image: curlimages/curl:8.11.1
    depends_on:
      server:
        condition: service_healthy
    entrypoint: ["/bin/sh", "-c"]
    command:
      - |
        set -eu
        curl -fsS http://server:8080/healthz
        curl -fsS http://server:8080/v1/openapi.json >/dev/null
        status=$$(curl -sS -o /dev/null -w '%{http_code}' http://server:8080/v1/motors)
        test "$$status" = 401 || { echo "GET /v1/motors without a token answered $$status, not 401"; exit 1; }
        echo rest smoke ok

  # gRPC health service (the grpcurl image is FROM scratch: its entrypoint is grpcurl).
  smoke-grpc-health:
    image: fullstorydev/grpcurl:v1.9.1
    depends_on:
      server:
        condition: service_healthy
    command: ["-plaintext", "-d", '{"service": "motor_phm.v1.MotorPhm"}', "server:50051", "grpc.health.v1.Health/Check"]

  # gRPC server reflection (no proto file needed): the service and its methods.
  smoke:
    image: fullstorydev/grpcurl:v1.9.1
    depends_on:
      smoke-rest:
        condition: service_completed_successfully
      smoke-grpc-health:
        condition: service_completed_successfully
    command: ["-plaintext", "server:50051", "describe", "motor_phm.v1.MotorPhm"]

volumes:
  phm-data:
