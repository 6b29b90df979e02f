"""Binary wire encoding: msgpack whose numeric arrays travel as raw little-endian bytes.

A numpy array becomes msgpack extension type 1 holding: dtype code (1 byte: f = float32,
i = int64), ndim (1 byte), ndim little-endian uint32 dimensions, then the raw little-endian data.
Everything else is plain msgpack, with the same field names as the JSON encoding. Decoding gives
numpy arrays where JSON gives lists; the pydantic schemas accept both.
"""

from __future__ import annotations

import struct
from typing import Any

import msgpack
import numpy as np

MSGPACK = "application/x-msgpack"
MSGPACK_TYPES = frozenset({MSGPACK, "application/msgpack", "application/vnd.msgpack"})
JSON = "application/json"

_ARRAY_EXT = 1
_DTYPES = {b"f": np.dtype("<f4"), b"i": np.dtype("<i8")}
_CODES = {np.dtype("<f4"): b"f", np.dtype("<i8"): b"i"}


class DecodeError(ValueError):
    """The body is not valid msgpack of this encoding."""


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind == "f":
            array = np.ascontiguousarray(obj, dtype="<f4")
        elif obj.dtype.kind in "iub":
            array = np.ascontiguousarray(obj, dtype="<i8")
        else:
            raise TypeError(f"cannot encode an array of dtype {obj.dtype}")
        header = _CODES[array.dtype] + struct.pack(f"<B{array.ndim}I", array.ndim, *array.shape)
        return msgpack.ExtType(_ARRAY_EXT, header + array.tobytes())
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _ext_hook(code: int, data: bytes) -> Any:
    if code != _ARRAY_EXT:
        raise DecodeError(f"unknown msgpack extension type {code}")
    if len(data) < 2 or data[:1] not in _DTYPES:
        raise DecodeError("malformed array extension")
    dtype = _DTYPES[data[:1]]
    ndim = data[1]
    offset = 2 + 4 * ndim
    if len(data) < offset:
        raise DecodeError("malformed array extension: truncated shape")
    shape = struct.unpack_from(f"<{ndim}I", data, 2)
    count = int(np.prod(shape)) if ndim else 1
    if len(data) - offset != count * dtype.itemsize:
        raise DecodeError(f"array of shape {shape} does not match its {len(data) - offset} data bytes")
    array = np.frombuffer(data, dtype=dtype, offset=offset, count=count).reshape(shape)
    return array.astype(np.float32 if dtype.kind == "f" else np.int64)


def packb(obj: Any) -> bytes:
    return msgpack.packb(obj, default=_default, use_bin_type=True)


def unpackb(data: bytes) -> Any:
    try:
        return msgpack.unpackb(data, ext_hook=_ext_hook, raw=False, strict_map_key=True)
    except DecodeError:
        raise
    except Exception as exc:  # msgpack raises several unrelated exception types
        raise DecodeError(f"malformed msgpack body: {exc}") from None
