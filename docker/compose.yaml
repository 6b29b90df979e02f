# docker compose -f docker/compose.yaml up -d
# Put API keys in docker/keys.yaml (see README, "API keys") before starting.
services:
  memory:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: scorecard-memory:latest
    command: ["--keys-file", "/run/secrets/scorecard_keys"]
    ports:
      - "127.0.0.1:8750:8750"
    volumes:
      - scorecard-data:/data
    secrets:
      - scorecard_keys
    restart: unless-stopped

volumes:
  scorecard-data:

secrets:
  scorecard_keys:
    file: ./keys.yaml
