# A course server: nginx (deploy/nginx.conf, unchanged) in front of two upslab instances built from
# the Dockerfile, at http://HOST:8080/upslab/.
#
#   docker compose -f deploy/compose.yaml up --build -d
#
# The three containers share one network namespace (app1's), so nginx reaches the instances on
# 127.0.0.1:8001 and 127.0.0.1:8002 exactly as in nginx.conf and as tests/deploy/test_nginx.py runs
# them; the instances and their loopback 3D-view servers are never published, only nginx's 8080.
# More instances: add app3 (UPSLAB_PORT 8003) and 127.0.0.1:8003 in nginx.conf (see its comments).
# Not run here (no Docker engine on the development machines); the same topology is tested with
# real processes by tests/deploy/test_nginx.py.

x-app: &app
  image: upslab:latest
  restart: unless-stopped
  stop_grace_period: 10s
  environment: &env
    UPSLAB_HOST: 127.0.0.1
    UPSLAB_LOG_LEVEL: warning
    # Worker processes per instance: the host's cores divided by the instances (both share it):
    # 1 for two cores; e.g. `UPSLAB_COMPUTE_PROCESSES=4 docker compose ... up` on eight.
    UPSLAB_COMPUTE_PROCESSES: ${UPSLAB_COMPUTE_PROCESSES:-1}
    # With one worker process each: moves computed in the instance itself, new geometries in the
    # worker (docs/deployment.md, "Instances sharing a host"); false with several workers each.
    UPSLAB_POINTS_IN_PROCESS: ${UPSLAB_POINTS_IN_PROCESS:-true}
    # The page's origin as students type it, when it is not the Host nginx forwards:
    # UPSLAB_ALLOWED_ORIGINS: '["https://course.example.org"]'

services:
  app1:
    <<: *app
    build:
      context: ..
      dockerfile: Dockerfile
    environment:
      <<: *env
      UPSLAB_PORT: "8001"
      UPSLAB_INSTANCE_ID: app1
    ports:
      - "8080:8080"   # nginx's port: nginx lives in this container's network namespace

  app2:
    <<: *app
    network_mode: "service:app1"
    depends_on: [app1]
    environment:
      <<: *env
      UPSLAB_PORT: "8002"
      UPSLAB_INSTANCE_ID: app2

  nginx:
    image: nginx:1.22
    restart: unless-stopped
    network_mode: "service:app1"
    depends_on:
      app1: { condition: service_healthy }
      app2: { condition: service_healthy }
    volumes:
      - ./nginx.conf:/etc/nginx/nginx.conf:ro
