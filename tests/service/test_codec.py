"""The binary encoding: arrays round-trip exactly; malformed extensions are DecodeErrors."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from scorecard.service import codec


def test_round_trip_keeps_values_shapes_and_dtypes() -> None:
    doc = {
        "f": np.linspace(-1, 1, 12, dtype=np.float32).reshape(3, 4),
        "i": np.arange(5),
        "empty": np.zeros((0, 7), np.float32),
        "scalar": np.float32(2.5),
        "nested": [{"x": np.ones(3, np.float64)}],
        "text": "ok",
    }
    out = codec.unpackb(codec.packb(doc))
    np.testing.assert_array_equal(out["f"], doc["f"])
    assert out["f"].dtype == np.float32 and out["i"].dtype == np.int64
    assert out["empty"].shape == (0, 7) and out["scalar"] == 2.5 and out["text"] == "ok"
    assert out["nested"][0]["x"].dtype == np.float32  # float64 travels as float32
    out["f"][0, 0] = 9.0  # decoded arrays are writable copies, not views into the message


@pytest.mark.parametrize(
    "payload",
    [b"f", b"f\x02\x01", b"x\x01\x01\x00\x00\x00", b"f\x09" + b"\x00" * 40, b"f\x01\x02\x00\x00\x00abc"],
)
def test_malformed_arrays_are_rejected(payload: bytes) -> None:
    with pytest.raises(codec.DecodeError):
        codec.unpackb(msgpack.packb({"q": msgpack.ExtType(1, payload)}))


def test_unknown_extension_and_garbage() -> None:
    with pytest.raises(codec.DecodeError, match="extension type 7"):
        codec.unpackb(msgpack.packb(msgpack.ExtType(7, b"")))
    with pytest.raises(codec.DecodeError):
        codec.unpackb(b"\xc1")
    with pytest.raises(TypeError):
        codec.packb({"c": np.array(["a"])})
