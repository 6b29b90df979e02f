"""The memory service sharded by buffer: a shard map, the nginx proxy written from it, and the
ketama hash that says which shard holds a buffer (docs/sharding.md)."""

from .ketama import shard_for, shard_index
from .nginx import nginx_command, nginx_config, write_proxy_dir
from .shardmap import Proxy, Shard, ShardMap, ShardMapError, load_shard_map, split_address

__all__ = [
    "Proxy",
    "Shard",
    "ShardMap",
    "ShardMapError",
    "load_shard_map",
    "nginx_command",
    "nginx_config",
    "shard_for",
    "shard_index",
    "split_address",
    "write_proxy_dir",
]
