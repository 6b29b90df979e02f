"""A docker compose file for a shard map: nginx's image as the proxy and one memory service per
shard, each with its own volume. The map's addresses are the services' names on the compose
network (`memory-0:8750`), their data dirs the mount point of each volume (`/data`, the image's)."""

from __future__ import annotations

import json
import re

from .shardmap import ShardMap, ShardMapError, split_address

NGINX_IMAGE = "nginx:stable"  # nginx.org's image: it ships the njs module that nginx.conf loads
KEYS = "/run/secrets/scorecard_keys"
_SERVICE = re.compile(r"^[a-z0-9][a-z0-9_-]*$")


def _flow(items: list[str]) -> str:
    return "[" + ", ".join(json.dumps(i) for i in items) + "]"


def compose_file(shard_map: ShardMap, nginx_conf: str, js_module: str, source: str = "the shard map") -> str:
    """The compose file; `nginx_conf` and `js_module` are paths relative to the compose file
    (the config `scorecard shards nginx-config` wrote, and sharding/shards.js)."""
    if shard_map.keys_file is not None:
        raise ShardMapError(f"keys_file: in compose every shard reads the keys secret ({KEYS}, from ./keys.yaml); "
                            "leave keys_file out of this shard map")  # fmt: skip
    for shard in shard_map.shards:
        if not _SERVICE.match(shard.host):
            raise ShardMapError(f"shards.{shard.name}.address: {shard.host!r} must be a compose service name "
                                "(lower-case letters, digits, '-', '_'), e.g. memory-0:8750")  # fmt: skip
    _, listen_port = split_address(shard_map.proxy.listen)
    lines = [
        f"# Written by `scorecard shards compose` from {source}: change the shard map and write it again.",
        "# docker compose -f THIS_FILE up -d   (from its folder's parent: the build context is ..)",
        '# Put API keys in docker/keys.yaml (see README, "API keys") before starting.',
        "services:",
        "  proxy:",
        f"    image: {NGINX_IMAGE}",
        "    command: " + _flow(["nginx", "-p", "/tmp/", "-c", "/etc/scorecard/nginx.conf", "-g", "daemon off;"]),
        "    ports:",
        f'      - "127.0.0.1:{listen_port}:{listen_port}"',
        "    volumes:",
        f"      - {nginx_conf}:/etc/scorecard/nginx.conf:ro",
        f"      - {js_module}:/etc/scorecard/shards.js:ro",
        "    depends_on:",
    ]
    for shard in shard_map.shards:
        lines += [f"      {shard.host}:", "        condition: service_healthy"]
    lines.append("    restart: unless-stopped")
    for shard in shard_map.shards:
        host, port = shard.host, shard.port
        serve = ["python", "-m", "scorecard.service", "--host", "0.0.0.0", "--port", str(port),
                 "--data-dir", str(shard.data_dir), "--shard", shard.name, "--keys-file", KEYS]  # fmt: skip
        probe = ("import urllib.request,sys; sys.exit(0 if urllib.request.urlopen("
                 f"'http://127.0.0.1:{port}/readyz', timeout=2).status == 200 else 1)")  # fmt: skip
        lines += [
            f"  {host}:",
            "    build:",
            "      context: ..",
            "      dockerfile: docker/Dockerfile",
            "    image: scorecard-memory:latest",
            "    entrypoint: " + _flow(serve),
            "    volumes:",
            f"      - scorecard-data-{shard.name}:{shard.data_dir}",
            "    secrets:",
            "      - scorecard_keys",
            "    healthcheck:",
            "      test: " + _flow(["CMD", "python", "-c", probe]),
            "      interval: 10s",
            "      timeout: 3s",
            "      start_period: 20s",
            "      retries: 3",
            "    restart: unless-stopped",
        ]
    lines += ["", "volumes:"] + [f"  scorecard-data-{s.name}:" for s in shard_map.shards]
    lines += ["", "secrets:", "  scorecard_keys:", "    file: ./keys.yaml", ""]
    return "\n".join(lines)
