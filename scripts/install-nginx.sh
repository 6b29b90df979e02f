#!/usr/bin/env bash
# Debian's nginx and its njs module for the shard proxy (`scorecard shards run`, the sharding
# tests); installs only what is missing (needs root; the apt lists are refreshed once, before
# installing). Where systemd runs, the package also starts its own nginx on port 80: the tests
# and `scorecard shards run` do not use it; they run their own nginx on their own port.
set -euo pipefail
missing=()
[ -x /usr/sbin/nginx ] || missing+=(nginx)
[ -f /usr/lib/nginx/modules/ngx_http_js_module.so ] || missing+=(libnginx-mod-http-js)
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
if [ "$(id -u)" -ne 0 ]; then
  echo "the shard proxy needs: ${missing[*]} (run as root: apt-get install -y ${missing[*]})" >&2
  exit 1
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -q
apt-get install -y -q "${missing[@]}"
