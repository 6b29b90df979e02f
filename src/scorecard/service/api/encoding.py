"""Content negotiation: JSON by default, msgpack with raw float32 arrays when asked.

Request bodies are read here (with a size limit) and validated by the shared pydantic schema
whatever the encoding; responses are encoded by orjson (numpy-aware) or by the msgpack codec.
"""

from __future__ import annotations

import json
from typing import Any, TypeVar

import orjson
from fastapi import Request, Response
from pydantic import BaseModel

from .. import codec
from .errors import ApiError

M = TypeVar("M", bound=BaseModel)
_JSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY


def _media_type(header: str | None) -> str:
    return (header or "").split(";", 1)[0].strip().lower()


async def read_body(request: Request, max_bytes: int) -> bytes:
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > max_bytes:
        raise ApiError(413, "too_large", f"request body of {declared} bytes exceeds the {max_bytes}-byte limit")
    chunks, total = [], 0
    async for chunk in request.stream():
        total += len(chunk)
        if total > max_bytes:
            raise ApiError(413, "too_large", f"request body exceeds the {max_bytes}-byte limit")
        chunks.append(chunk)
    return b"".join(chunks)


def decode(body: bytes, content_type: str | None) -> Any:
    media = _media_type(content_type)
    if media in codec.MSGPACK_TYPES:
        try:
            return codec.unpackb(body)
        except codec.DecodeError as exc:
            raise ApiError(400, "malformed_body", str(exc)) from None
    if media in ("", "application/json") or media.endswith("+json"):
        if not body:
            raise ApiError(400, "malformed_body", "empty request body; expected a JSON object")
        try:
            return orjson.loads(body)
        except orjson.JSONDecodeError as exc:
            # NaN/Infinity literals are not JSON, but sloppy clients send them: parse leniently so
            # validation can answer 422 naming the field instead of a bare syntax error.
            try:
                return json.loads(body)
            except (ValueError, UnicodeDecodeError, RecursionError):
                raise ApiError(400, "malformed_body", f"malformed JSON body: {exc}") from None
    raise ApiError(415, "unsupported_media_type",
                   f"Content-Type {media!r} is not supported; use {codec.JSON} or {codec.MSGPACK}")  # fmt: skip


async def read_model(request: Request, model: type[M], max_bytes: int) -> M:
    data = decode(await read_body(request, max_bytes), request.headers.get("content-type"))
    if not isinstance(data, dict):
        raise ApiError(400, "malformed_body", f"expected an object at the top level, got {type(data).__name__}")
    # Strict: a wire value must have its schema type (no 0 for false, "5" for 5, true for 1.0).
    return model.model_validate(data, strict=True)


def wants_msgpack(request: Request) -> bool:
    accept = request.headers.get("accept", "")
    return any(_media_type(part) in codec.MSGPACK_TYPES for part in accept.split(","))


def respond(request: Request, payload: Any, status: int = 200) -> Response:
    if wants_msgpack(request):
        return Response(codec.packb(payload), status_code=status, media_type=codec.MSGPACK)
    return Response(orjson.dumps(payload, option=_JSON_OPTIONS), status_code=status, media_type=codec.JSON)
