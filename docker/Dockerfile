# The Scorecard memory service. Build from the repository root:
#   docker build -f docker/Dockerfile -t scorecard-memory .
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    SCORECARD_DATA_DIR=/data

RUN useradd --create-home --uid 10001 scorecard \
    && mkdir -p /data && chown scorecard:scorecard /data

WORKDIR /app
COPY pyproject.toml README.md ./
# The whole package is built (one distribution), with the service's extra and `fast` (numba,
# the compiled top-K: the product path): no torch or pymunk in the image, which the service
# never imports. `scorecard[service]` alone stays lean and runs the numpy top-K, with the same
# results.
COPY src ./src
RUN pip install '.[service,fast]'

USER scorecard
VOLUME ["/data"]
EXPOSE 8750

# Without API keys the server refuses a non-loopback bind: mount a keys file and pass
# --keys-file, or set SCORECARD_API_KEYS.
# Ready, not just alive: /readyz answers 503 until every buffer is loaded back from /data.
HEALTHCHECK --interval=10s --timeout=3s --start-period=20s --retries=3 \
    CMD python -c "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8750/readyz', timeout=2).status == 200 else 1)"

# The service's own entry point (`python -m scorecard.service`), not the `scorecard` CLI.
ENTRYPOINT ["python", "-m", "scorecard.service", "--host", "0.0.0.0", "--port", "8750", "--data-dir", "/data"]
