"""Which shard a buffer lives on: nginx's `hash $key consistent` (ketama), reproduced.

nginx places 160 points per server on a ring of CRC32 values: point j of server "HOST:PORT" is
crc32(HOST "\\0" PORT prev), where prev is point j-1 as 4 little-endian bytes (0 for the first).
A key goes to the first point at or after crc32(key), wrapping around. The server text is the
address exactly as written in the upstream block, which is the shard map's `address`.
tests/service/test_sharding.py checks this against a running nginx.
"""

from __future__ import annotations

import bisect
import zlib
from functools import lru_cache

from .shardmap import ShardMap

POINTS_PER_SERVER = 160  # nginx: weight * 160 (every shard has weight 1)


def _server_points(address: str) -> list[int]:
    # nginx splits at the last ':' followed only by digits (ngx_http_upstream_init_chash).
    host, _, port = address.rpartition(":")
    base = host.encode() + b"\0" + port.encode()
    points, prev = [], 0
    for _ in range(POINTS_PER_SERVER):
        prev = zlib.crc32(base + prev.to_bytes(4, "little"))
        points.append(prev)
    return points


@lru_cache(maxsize=16)
def _ring(addresses: tuple[str, ...]) -> tuple[list[int], list[int]]:
    """-> (sorted point hashes, the index of the shard owning each). nginx keeps one point per
    hash value; two servers drawing the same 32-bit point is left to chance there as here."""
    points = sorted((h, i) for i, address in enumerate(addresses) for h in _server_points(address))
    hashes: list[int] = []
    owners: list[int] = []
    for h, i in points:
        if not hashes or hashes[-1] != h:
            hashes.append(h)
            owners.append(i)
    return hashes, owners


def shard_index(shard_map: ShardMap, buffer: str) -> int:
    """The index in `shard_map.shards` of the shard that nginx sends buffer `buffer` to."""
    hashes, owners = _ring(tuple(s.address for s in shard_map.shards))
    at = bisect.bisect_left(hashes, zlib.crc32(buffer.encode()))
    return owners[at % len(hashes)]


def shard_for(shard_map: ShardMap, buffer: str) -> str:
    """The name of the shard holding buffer `buffer`."""
    return shard_map.shards[shard_index(shard_map, buffer)].name
