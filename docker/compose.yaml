# Integration-test stack: the server built from this repository, plus a one-shot client that
# waits for it and exercises REST (health, create motor, OpenAPI) and gRPC (health, reflection)
# from another container.
#
#   docker compose -f docker/compose.yaml up --build --abort-on-container-exit --exit-code-from smoke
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
      - "8080:8080"
      - "50051:50051"
    volumes:
      - phm-data:/data
    # SIGTERM → graceful drain (in-flight uploads finish, running jobs are re-queued).
    stop_signal: SIGTERM
    stop_grace_period: 20s
    healthcheck:
      # distroless has no shell or curl: the smoke service checks health from outside.
      disable: true

  smoke:
    image: fullstorydev/grpcurl:v1.9.1-alpine
    depends_on:
      - server
    volumes:
      - ../tests/data:/fixtures:ro
    entrypoint: ["/bin/sh", "-c"]
    command:
      - |
        set -eu
        apk add --no-cache curl >/dev/null
        for i in $$(seq 1 60); do curl -fsS http://server:8080/healthz && break; sleep 1; done
        curl -fsS http://server:8080/v1/openapi.json >/dev/null
        curl -fsS -X POST -H 'content-type: application/json' --data @/fixtures/case3_motor.json http://server:8080/v1/motors
        curl -fsS http://server:8080/v1/motors
        grpcurl -plaintext server:50051 list
        grpcurl -plaintext -d '{"service": "motor_phm.v1.MotorPhm"}' server:50051 grpc.health.v1.Health/Check
        grpcurl -plaintext -d '{"motor_id": 1}' server:50051 motor_phm.v1.MotorPhm/GetMotor
        echo smoke ok

volumes:
  phm-data:
