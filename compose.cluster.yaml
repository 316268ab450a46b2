# Studies on a Ray cluster, all on this machine: added to compose.yaml, it builds the cluster
# image (EXTRAS=cluster, tag pa10-servo:cluster) and runs a Ray head, Ray workers and the server,
# whose `ray` study backend connects to the head through Ray Client (ray://ray-head:10001).
#   export RAY_AUTH_TOKEN=$(python3 -c 'import secrets; print(secrets.token_hex(32))')
#   docker compose -f compose.yaml -f compose.cluster.yaml up -d --build [--scale ray-worker=2]
# then a study with "backend": "ray" (POST /api/studies, or the dashboard's study form).
# Ray (2.5x and later) requires a token on every node and client: RAY_AUTH_TOKEN, the same
# everywhere (put it in .env next to this file to keep it). The dashboard and live view are
# published as in compose.yaml; the Ray ports stay inside the compose network.
# On one machine this shows the wiring; more CPUs come from workers on other machines (README.md,
# "Docker": the same image with `ray start --address=HEAD:6379 --block` and --network host).

x-ray-node: &ray-node
  image: pa10-servo:cluster  # built by the service pa10-servo below (compose then pulls nothing)
  environment:
    - RAY_AUTH_TOKEN=${RAY_AUTH_TOKEN:?set RAY_AUTH_TOKEN (see compose.cluster.yaml)}
  # Ray's object store lives in /dev/shm (64 MB by default in a container) when it fits there,
  # else in files under /tmp (slower; Ray warns): a 1 GB /dev/shm and a 500 MB object store,
  # room for the results of many runs in flight (a 60 s run at 1 kHz is ~25 MB).
  shm_size: 1gb
  # The image's own check asks the server's /api/health, which a Ray node does not serve: here
  # the check is that the node's cluster answers (the head's GCS).
  healthcheck:
    test: ["CMD", "ray", "health-check", "--address", "ray-head:6379"]
    interval: 30s
    timeout: 20s
    start_period: 60s
    retries: 3
  restart: unless-stopped

services:
  ray-head:
    <<: *ray-node
    # The head runs tasks too (all its CPUs, or --num-cpus=N); 10001 is Ray Client's port.
    command: ["ray", "start", "--head", "--port=6379", "--ray-client-server-port=10001",
              "--object-store-memory=500000000", "--block"]

  ray-worker:
    <<: *ray-node
    command: ["ray", "start", "--address=ray-head:6379", "--object-store-memory=500000000",
              "--block"]
    depends_on:
      ray-head:
        condition: service_healthy

  pa10-servo:
    image: pa10-servo:cluster
    build:
      context: .
      args:
        EXTRAS: cluster
    environment:
      - PA10_SERVO_RAY_ADDRESS=ray://ray-head:10001
      - RAY_AUTH_TOKEN=${RAY_AUTH_TOKEN:?set RAY_AUTH_TOKEN (see compose.cluster.yaml)}
    depends_on:
      ray-head:
        condition: service_healthy
