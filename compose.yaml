# pa10-servo as a service: `docker compose up -d` (or `podman compose up -d`), then
# http://127.0.0.1:8000/ (dashboard, REST API) and http://127.0.0.1:8080/ (live view).
# Both ports are published on this machine's loopback only. Runs are kept in the named
# volume pa10-data (`docker compose down` keeps it; `down -v` deletes it).
# Set PA10_SERVO_TOKEN in the shell (or in a .env file next to this one) to require
# `Authorization: Bearer <token>` for every change through the REST API.
services:
  pa10-servo:
    build:  # a mapping, so that compose.cluster.yaml's build args merge into it (podman-compose)
      context: .  # `docker compose build --build-arg EXTRAS=cluster` adds Ray
    image: pa10-servo
    ports:
      - "127.0.0.1:8000:8000"
      - "127.0.0.1:8080:8080"
    environment:
      - PA10_SERVO_TOKEN
    volumes:
      - pa10-data:/data
    healthcheck:
      test: >-
        python -c "import urllib.request;
        urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=4)"
      interval: 30s
      timeout: 5s
      start_period: 30s
      retries: 3
    restart: unless-stopped

volumes:
  pa10-data:
