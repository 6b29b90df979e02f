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
_F4, _I8 = np.dtype("<f4"), np.dtype("<i8")
_DTYPE_BY_CODE: dict[int, np.dtype] = {ord("f"): _F4, ord("i"): _I8}
# Precompiled headers: a query answer carries hundreds of small arrays, so per-array overhead counts.
_HEADERS = {ndim: struct.Struct(f"<cB{ndim}I") for ndim in range(0, 9)}


class DecodeError(ValueError):
    """The body is not valid msgpack of this encoding."""


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        kind = obj.dtype.kind
        if kind == "f":
            array, code = (obj if obj.dtype == _F4 else obj.astype(_F4)), b"f"
        elif kind in "iub":
            array, code = (obj if obj.dtype == _I8 else obj.astype(_I8)), b"i"
        else:
            raise TypeError(f"cannot encode an array of dtype {obj.dtype}")
        header = _HEADERS.get(array.ndim)
        if header is None:
            raise TypeError(f"cannot encode an array of {array.ndim} dimensions")
        return msgpack.ExtType(_ARRAY_EXT, header.pack(code, array.ndim, *array.shape) + array.tobytes())
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _ext_hook(code: int, data: bytes) -> Any:
    if code != _ARRAY_EXT:
        raise DecodeError(f"unknown msgpack extension type {code}")
    if len(data) < 2 or data[0] not in _DTYPE_BY_CODE:
        raise DecodeError("malformed array extension")
    dtype = _DTYPE_BY_CODE[data[0]]
    ndim = data[1]
    header = _HEADERS.get(ndim)
    if header is None or len(data) < header.size:
        raise DecodeError("malformed array extension: bad or truncated shape")
    shape = header.unpack_from(data)[2:]
    count = 1
    for n in shape:
        count *= n
    if len(data) - header.size != count * dtype.itemsize:
        raise DecodeError(f"array of shape {shape} does not match its {len(data) - header.size} data bytes")
    # copy(): frombuffer would give a read-only view into the message
    array = np.frombuffer(data, dtype=dtype, offset=header.size, count=count).copy()
    return array if ndim == 1 else array.reshape(shape)


def packb(obj: Any) -> bytes:
    return msgpack.packb(obj, default=_default, use_bin_type=True)


def unpackb(data: bytes) -> Any:
    try:
        return msgpack.unpackb(data, ext_hook=_ext_hook, raw=False, strict_map_key=True)
    except DecodeError:
        raise
    except Exception as exc:  # msgpack raises several unrelated exception types
        raise DecodeError(f"malformed msgpack body: {exc}") from None
