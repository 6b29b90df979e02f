"""The shard proxy's nginx config, written from the shard map.

Routing: a request that acts on one buffer goes to the shard its name hashes to (`hash ...
consistent`, ketama), and only there. The name is the `{name}` of /v1/buffers/{name}/...,
read from the raw request line (the line nginx forwards), or, for the two routes that carry it
in the body (POST /v1/buffers, POST /v1/buffers/import), the X-Scorecard-Buffer header that
the SDK sends; the shard checks that header against the body. No server is ever marked down
(max_fails=0) and no request is retried elsewhere (proxy_next_upstream off): while a shard
does not answer, its buffers get a 503 from the proxy, never another shard's answer.

Routes about every shard: GET /v1/buffers (the buffers of all shards, by name) and /readyz
(ready when every shard is) are answered by shards.js (njs) asking each shard. /shards/{name}/
reaches one shard directly (its /metrics, its own list); the rest (/healthz, /v1/whoami, the
console's files, the OpenAPI pages) are the same on every shard and go to any that answers.
"""

from __future__ import annotations

import json
from importlib.resources import files
from pathlib import Path

from ..schemas import BUFFER_HEADER, NAME_PATTERN
from .shardmap import ShardMap

JS_MODULE = "shards.js"
MODULES_PATH = Path("/usr/lib/nginx/modules")  # Debian's nginx and the nginx.org images alike
NAME = NAME_PATTERN.removeprefix("^").removesuffix("$")
HEADER_VAR = "$http_" + BUFFER_HEADER.lower().replace("-", "_")

# Buffer names need no escaping, so a name in the raw line is the name the shard decodes.
ROUTING_MAPS = f"""\
    # The buffer a request acts on; "" when none (then the request is refused below).
    map "$request_method $request_uri" $scorecard_buffer {{
        "~^POST /v1/buffers(/import)?(\\?.*)?$" $scorecard_header_buffer;
        "~^[A-Z]+ /v1/buffers/(?<path_buffer>{NAME})([/?].*)?$" $path_buffer;
        default "";
    }}
    map {HEADER_VAR} $scorecard_header_buffer {{
        "~^{NAME}$" {HEADER_VAR};
        default "";
    }}"""


def _error(code: str, message: str, field: str | None = None) -> str:
    """A JSON error body in the service's shape, as an nginx string (variables allowed)."""
    body = json.dumps({"error": {"code": code, "message": message, "field": field}})
    if "'" in body:
        raise ValueError(f"an nginx error body cannot hold a single quote: {body}")
    return f"'{body}'"


NO_BUFFER = _error("no_buffer_name", f"the shard proxy routes by buffer: POST /v1/buffers and POST "
                   f"/v1/buffers/import need the {BUFFER_HEADER} header (the name of the buffer; the SDK sends it), "
                   "the other routes a plain buffer name in /v1/buffers/{name}", BUFFER_HEADER)  # fmt: skip
SHARD_DOWN = _error("shard_unavailable", "shard $scorecard_upstream_shard does not answer; retry later")
PER_SHARD_METRICS = _error("per_shard", "metrics are per shard: GET /shards/{name}/metrics")


def _proxy_headers(indent: str) -> str:
    lines = ["proxy_set_header Host $http_host;", "proxy_set_header Connection \"\";",
             "proxy_set_header X-Forwarded-For $proxy_add_x_forwarded_for;",
             "proxy_set_header X-Forwarded-Proto $scheme;"]  # fmt: skip
    return "\n".join(indent + line for line in lines)


def nginx_config(shard_map: ShardMap, source: str = "the shard map", modules: Path = MODULES_PATH) -> str:
    """nginx.conf for the shard proxy. Paths in it are under nginx's prefix (`-p DIR`) or beside
    the config (shards.js): run `nginx -p DIR/ -c DIR/nginx.conf -g 'daemon off;'`."""
    shards, proxy = shard_map.shards, shard_map.proxy
    servers = "\n".join(f"        server {s.address} max_fails=0;" for s in shards)
    per_shard = "\n".join(
        f"    upstream scorecard_shard_{i} {{\n        server {s.address} max_fails=0;\n        keepalive 8;\n    }}"
        for i, s in enumerate(shards)
    )
    names = "\n".join(f'        "{s.address}" {s.name};' for s in shards)
    headers = _proxy_headers(" " * 12)
    direct = "\n".join(
        f"""\
        location /shards/{s.name}/ {{
            proxy_pass http://scorecard_shard_{i}/;
{headers}
            error_page 502 504 = @shard_down;
        }}
        location /_scorecard/shard/{s.name}/ {{
            internal;  # the njs fan-out asks each shard in JSON, whatever the client accepts
            proxy_pass http://scorecard_shard_{i}/;
{headers}
            proxy_set_header Accept application/json;
            subrequest_output_buffer_size 16m;
        }}"""
        for i, s in enumerate(shards)
    )
    # Both ways in to a buffer (its path, or the header of a create or import) go to its shard.
    routed = f"""\
            if ($scorecard_buffer = "") {{
                return 400 {NO_BUFFER};
            }}
            proxy_pass http://scorecard_buffers;
{headers}
            proxy_set_header {BUFFER_HEADER} $scorecard_buffer;
            error_page 502 504 = @shard_down;"""
    access = "access_log /dev/stdout;" if proxy.access_log else "access_log off;"
    return f"""\
# The Scorecard shard proxy, written by `scorecard shards nginx-config` from {source}:
# change the shard map and write it again rather than editing this file.
# Run: nginx -p DIR/ -c DIR/nginx.conf -g 'daemon off;'  (relative paths are under DIR)
worker_processes {proxy.workers};
pid nginx.pid;
error_log stderr warn;
load_module {modules / "ngx_http_js_module.so"};

events {{
    worker_connections 4096;
}}

http {{
    {access}
    default_type application/json;
    client_body_temp_path client_body_temp;
    proxy_temp_path proxy_temp;
    fastcgi_temp_path fastcgi_temp;
    uwsgi_temp_path uwsgi_temp;
    scgi_temp_path scgi_temp;
    # No temporary files: request bodies stream to the shard and answers stay in memory, so a
    # worker that has dropped root's rights never writes under the prefix.
    client_max_body_size {proxy.max_body};
    proxy_request_buffering off;
    proxy_max_temp_file_size 0;
    proxy_http_version 1.1;
    proxy_next_upstream off;
    js_import scorecard from {JS_MODULE};

{ROUTING_MAPS}
    # A shard's name for the 503 below; nginx reports the address it dialled, so an address
    # given by host name shows as its IP there.
    map $upstream_addr $scorecard_upstream_shard {{
{names}
        default $upstream_addr;
    }}

    upstream scorecard_buffers {{
        hash $scorecard_buffer consistent;
{servers}
        keepalive 64;
    }}
{per_shard}
    upstream scorecard_any {{
{chr(10).join(f"        server {s.address};" for s in shards)}
        keepalive 8;
    }}

    server {{
        listen {proxy.listen};
        set $scorecard_shards "{" ".join(s.name for s in shards)}";

        location /v1/buffers/ {{
{routed}
        }}
        location = /v1/buffers {{
            if ($request_method ~ ^(GET|HEAD)$) {{
                rewrite ^ /_scorecard/buffers last;
            }}
{routed}
        }}
        location = /_scorecard/buffers {{
            internal;
            js_content scorecard.buffers;
        }}
        location = /readyz {{
            js_content scorecard.ready;
        }}
        location = /metrics {{
            return 404 {PER_SHARD_METRICS};
        }}
{direct}
        location / {{
            proxy_pass http://scorecard_any;
{headers}
            proxy_next_upstream error timeout;
        }}
        location @shard_down {{
            add_header Retry-After 1 always;
            return 503 {SHARD_DOWN};
        }}
    }}
}}
"""


def js_module() -> bytes:
    return files("scorecard.service.sharding").joinpath(JS_MODULE).read_bytes()


def write_proxy_dir(shard_map: ShardMap, directory: Path, source: str = "the shard map") -> Path:
    """Write nginx.conf and shards.js into `directory` (made if missing); -> the config's path."""
    directory.mkdir(parents=True, exist_ok=True)
    (directory / JS_MODULE).write_bytes(js_module())
    conf = directory / "nginx.conf"
    conf.write_text(nginx_config(shard_map, source))
    return conf


def nginx_command(nginx: str, directory: Path) -> list[str]:
    """The foreground nginx over a directory written by `write_proxy_dir`."""
    return [nginx, "-p", f"{directory}/", "-c", str(directory / "nginx.conf"), "-g", "daemon off;"]
