# Written by `scorecard shards compose` from docker/shards.yaml: change the shard map and write it again.
# docker compose -f THIS_FILE up -d   (from its folder's parent: the build context is ..)
# Put API keys in docker/keys.yaml (see README, "API keys") before starting.
services:
  proxy:
    image: nginx:stable
    command: ["nginx", "-p", "/tmp/", "-c", "/etc/scorecard/nginx.conf", "-g", "daemon off;"]
    ports:
      - "127.0.0.1:8750:8750"
    volumes:
      - ./nginx.sharded.conf:/etc/scorecard/nginx.conf:ro
      - ../src/scorecard/service/sharding/shards.js:/etc/scorecard/shards.js:ro
    depends_on:
      memory-0:
        condition: service_healthy
      memory-1:
        condition: service_healthy
    restart: unless-stopped
  memory-0:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: scorecard-memory:latest
    entrypoint: ["python", "-m", "scorecard.service", "--host", "0.0.0.0", "--port", "8750", "--data-dir", "/data", "--shard", "shard-0", "--keys-file", "/run/secrets/scorecard_keys"]
    volumes:
      - scorecard-data-shard-0:/data
    secrets:
      - scorecard_keys
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8750/readyz', timeout=2).status == 200 else 1)"]
      interval: 10s
      timeout: 3s
      start_period: 20s
      retries: 3
    restart: unless-stopped
  memory-1:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: scorecard-memory:latest
    entrypoint: ["python", "-m", "scorecard.service", "--host", "0.0.0.0", "--port", "8750", "--data-dir", "/data", "--shard", "shard-1", "--keys-file", "/run/secrets/scorecard_keys"]
    volumes:
      - scorecard-data-shard-1:/data
    secrets:
      - scorecard_keys
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8750/readyz', timeout=2).status == 200 else 1)"]
      interval: 10s
      timeout: 3s
      start_period: 20s
      retries: 3
    restart: unless-stopped

volumes:
  scorecard-data-shard-0:
  scorecard-data-shard-1:

secrets:
  scorecard_keys:
    file: ./keys.yaml
