"""API keys with roles: agent < curator < admin.

Keys come from a YAML keys file and/or the SCORECARD_API_KEYS variable. A key may be given in
clear or as ``sha256:<hex digest>`` so the file need not hold secrets. With no keys at all,
every request is an anonymous admin, which the server allows only on loopback.
"""

from __future__ import annotations

import hashlib
import hmac
from dataclasses import dataclass
from pathlib import Path
from typing import get_args

import yaml

from .schemas import Role

ROLE_RANK = {"agent": 0, "curator": 1, "admin": 2}


@dataclass(frozen=True)
class Principal:
    name: str
    role: Role

    def allows(self, role: Role) -> bool:
        return ROLE_RANK[self.role] >= ROLE_RANK[role]


ANONYMOUS_ADMIN = Principal("anonymous", "admin")


class KeyringError(ValueError):
    """The keys file or variable is malformed."""


class Keyring:
    def __init__(self, entries: list[tuple[str, Role, str]] | None = None) -> None:
        # Stored as sha256 digests; compared in constant time.
        self._entries: list[tuple[bytes, Principal]] = []
        for name, role, secret in entries or []:
            self.add(name, role, secret)

    def add(self, name: str, role: str, secret: str) -> None:
        if role not in get_args(Role):
            raise KeyringError(f"key {name!r}: unknown role {role!r} (expected agent, curator or admin)")
        if not secret:
            raise KeyringError(f"key {name!r}: empty key")
        if secret.startswith("sha256:"):
            try:
                digest = bytes.fromhex(secret[len("sha256:") :])
            except ValueError:
                raise KeyringError(f"key {name!r}: sha256 digest is not hex") from None
            if len(digest) != 32:
                raise KeyringError(f"key {name!r}: sha256 digest must be 64 hex characters")
        else:
            digest = hashlib.sha256(secret.encode()).digest()
        self._entries.append((digest, Principal(name, role)))  # type: ignore[arg-type]

    @property
    def empty(self) -> bool:
        return not self._entries

    def __len__(self) -> int:
        return len(self._entries)

    def authenticate(self, presented: str) -> Principal | None:
        digest = hashlib.sha256(presented.encode()).digest()
        found = None
        for stored, principal in self._entries:
            if hmac.compare_digest(stored, digest):
                found = principal
        return found

    @classmethod
    def load(cls, keys_file: Path | None, env_value: str | None) -> Keyring:
        ring = cls()
        if keys_file is not None:
            try:
                doc = yaml.safe_load(Path(keys_file).read_text())
            except (OSError, yaml.YAMLError) as exc:
                raise KeyringError(f"cannot read keys file {keys_file}: {exc}") from None
            items = doc.get("keys") if isinstance(doc, dict) else None
            if not isinstance(items, list):
                raise KeyringError(f"{keys_file}: expected a top-level 'keys:' list")
            for i, item in enumerate(items):
                if not isinstance(item, dict) or not {"name", "role", "key"} <= item.keys():
                    raise KeyringError(f"{keys_file}: keys[{i}] needs name, role and key")
                ring.add(str(item["name"]), str(item["role"]), str(item["key"]))
        if env_value:
            for i, triple in enumerate(part.strip() for part in env_value.split(",") if part.strip()):
                role, sep1, rest = triple.partition(":")
                name, sep2, secret = rest.partition(":")
                if not (sep1 and sep2):
                    raise KeyringError(f"SCORECARD_API_KEYS item {i}: expected role:name:key")
                ring.add(name, role, secret)
        return ring
