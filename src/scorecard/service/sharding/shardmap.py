"""The shard map: which `scorecard serve` processes hold the buffers, and where the proxy listens.

One small YAML file, validated here, from which the proxy's nginx config, the compose file and
the local fleet (`scorecard shards run`) are all made:

    proxy:
      listen: 127.0.0.1:8750
    shards:
      - {name: a, address: 127.0.0.1:8751, data_dir: data/shard-a}
      - {name: b, address: 127.0.0.1:8752, data_dir: data/shard-b}
    keys_file: keys.yaml        # optional: every shard reads the same keys

Relative paths are read from the shard map's own folder. A shard's address is written into
the nginx config exactly as given, and nginx hashes that text: changing an address (even
`127.0.0.1` for `localhost`) moves buffers between shards.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from ..schemas import NAME_PATTERN

_HOST = re.compile(r"^(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9][A-Za-z0-9.\-]*)$")


def split_address(address: str) -> tuple[str, int]:
    """'host:port' -> (host, port); the host may be a name, an IPv4 or a bracketed IPv6 address."""
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or not _HOST.match(host):
        raise ValueError(f"{address!r} is not host:port (e.g. 127.0.0.1:8751 or memory-a:8750)")
    if not 0 < int(port) < 65536:
        raise ValueError(f"{address!r}: port {port} is outside 1-65535")
    return host.strip("[]"), int(port)


Address = Annotated[str, Field(description="host:port, as nginx is to reach it")]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Shard(_Model):
    name: str = Field(pattern=NAME_PATTERN, description="Names the shard in /shards/{name}/ and its responses.")
    address: Address
    data_dir: Path = Field(description="The shard's own store (relative: to the shard map's folder).")

    @field_validator("address")
    @classmethod
    def _address(cls, value: str) -> str:
        split_address(value)
        return value

    @property
    def host(self) -> str:
        return split_address(self.address)[0]

    @property
    def port(self) -> int:
        return split_address(self.address)[1]


class Proxy(_Model):
    listen: Address = "127.0.0.1:8750"
    workers: int = Field(default=1, ge=1, le=64, description="nginx worker processes.")
    access_log: bool = Field(default=False, description="Log every request to nginx's stdout.")
    max_body: str = Field(
        default="64m",
        pattern=r"^[0-9]+[kKmMgG]?$",
        description="Largest request body (nginx size); at least the shards' max_body_bytes.",
    )

    @field_validator("listen")
    @classmethod
    def _listen(cls, value: str) -> str:
        split_address(value)
        return value


class ShardMap(_Model):
    proxy: Proxy = Proxy()
    shards: list[Shard] = Field(min_length=1)
    keys_file: Path | None = Field(default=None, description="API keys file every shard reads.")

    @model_validator(mode="after")
    def _distinct(self) -> ShardMap:
        seen: dict[str, set[object]] = {"name": set(), "address": set(), "data_dir": set()}
        for i, shard in enumerate(self.shards):
            # Two shards on one host must not open the same store (in containers, /data twice is fine).
            for label, value, shown in (("name", shard.name, shard.name), ("address", shard.address, shard.address),
                                        ("data_dir", (shard.host, shard.data_dir), str(shard.data_dir))):  # fmt: skip
                if value in seen[label]:
                    where = "data_dir on one host" if label == "data_dir" else label
                    raise ValueError(f"shards[{i}].{label}: two shards share the {where} {shown!r}")
                seen[label].add(value)
        return self

    def shard(self, name: str) -> Shard:
        for shard in self.shards:
            if shard.name == name:
                return shard
        raise KeyError(f"no shard {name!r} in the shard map (shards: {', '.join(s.name for s in self.shards)})")

    def resolved(self, base: Path) -> ShardMap:
        """The same map with relative data dirs and keys file read from `base`."""
        shards = [s.model_copy(update={"data_dir": base / s.data_dir}) for s in self.shards]
        keys = None if self.keys_file is None else base / self.keys_file
        return self.model_copy(update={"shards": shards, "keys_file": keys})


class ShardMapError(ValueError):
    """The shard map file is missing, not YAML, or not a valid shard map (the message names the field)."""


def load_shard_map(path: Path) -> ShardMap:
    """Read and validate a shard map; relative paths in it are resolved from its folder."""
    try:
        doc = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ShardMapError(f"cannot read the shard map {path}: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise ShardMapError(f"{path}: not YAML: {exc}") from None
    try:
        shard_map = ShardMap.model_validate(doc)
    except ValidationError as exc:
        first = exc.errors()[0]
        field = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in first["loc"]).lstrip(".")
        message = str(first["msg"]).removeprefix("Value error, ")
        raise ShardMapError(f"{path}: {field}: {message}" if field else f"{path}: {message}") from None
    return shard_map.resolved(path.parent)
