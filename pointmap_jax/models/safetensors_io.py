"""The safetensors file format (Hugging Face / LeRobot weights) read and written with numpy.

Layout: an 8-byte little-endian header length N, N bytes of JSON {name: {"dtype", "shape", "data_offsets":
[begin, end]}, optional "__metadata__": {str: str}}, then the raw little-endian tensor bytes (offsets relative
to the end of the header). bfloat16 is read and written through `ml_dtypes` (a JAX dependency).
"""

import json
import pathlib
import struct

import ml_dtypes
import numpy as np

_DTYPES = {
    "F64": np.dtype("<f8"), "F32": np.dtype("<f4"), "F16": np.dtype("<f2"), "BF16": np.dtype(ml_dtypes.bfloat16),
    "I64": np.dtype("<i8"), "I32": np.dtype("<i4"), "I16": np.dtype("<i2"), "I8": np.dtype("i1"),
    "U8": np.dtype("u1"), "BOOL": np.dtype("?"),
}  # fmt: skip
_NAMES = {v: k for k, v in _DTYPES.items()}


def read_header(path: str | pathlib.Path) -> tuple[dict, int]:
    """(header {name: {"dtype", "shape", "data_offsets"}}, byte offset of the data) of a .safetensors file."""
    path = pathlib.Path(path)
    with path.open("rb") as f:
        raw = f.read(8)
        if len(raw) < 8:
            raise ValueError(f"{path} is not a safetensors file (shorter than its 8-byte header length).")
        (length,) = struct.unpack("<Q", raw)
        if length > path.stat().st_size - 8:
            raise ValueError(f"{path}: header length {length} exceeds the file size; the file is truncated.")
        header = json.loads(f.read(length))
    header.pop("__metadata__", None)
    return header, 8 + length


def load(path: str | pathlib.Path) -> dict[str, np.ndarray]:
    """{name: array} of every tensor in the file (memory-mapped, read-only)."""
    path = pathlib.Path(path)
    header, start = read_header(path)
    data = np.memmap(path, np.uint8, mode="r")
    out = {}
    for name, entry in header.items():
        if entry["dtype"] not in _DTYPES:
            raise ValueError(f"{path}: tensor {name!r} has unsupported dtype {entry['dtype']}.")
        dtype = _DTYPES[entry["dtype"]]
        begin, end = entry["data_offsets"]
        count = int(np.prod(entry["shape"], dtype=np.int64))
        if end - begin != count * dtype.itemsize or start + end > data.size:
            raise ValueError(f"{path}: tensor {name!r} does not fit its offsets (truncated or corrupt file).")
        out[name] = data[start + begin : start + end].view(dtype).reshape(entry["shape"])
    return out


def save(path: str | pathlib.Path, tensors: dict[str, np.ndarray], metadata: dict[str, str] | None = None) -> None:
    """Writes {name: array} (C-contiguous copies, in sorted name order, as Hugging Face's writer does)."""
    header: dict = {"__metadata__": dict(metadata)} if metadata else {}
    blobs, offset = [], 0
    for name in sorted(tensors):
        array = np.ascontiguousarray(tensors[name])
        if array.dtype not in _NAMES:
            raise ValueError(f"tensor {name!r}: dtype {array.dtype} cannot be written to safetensors.")
        blob = array.astype(array.dtype.newbyteorder("<"), copy=False).tobytes()
        header[name] = {"dtype": _NAMES[array.dtype], "shape": list(array.shape),
                        "data_offsets": [offset, offset + len(blob)]}  # fmt: skip
        blobs.append(blob)
        offset += len(blob)
    encoded = json.dumps(header, separators=(",", ":")).encode()
    encoded += b" " * (-len(encoded) % 8)  # the data starts 8-byte aligned
    with pathlib.Path(path).open("wb") as f:
        f.write(struct.pack("<Q", len(encoded)))
        f.write(encoded)
        for blob in blobs:
            f.write(blob)
