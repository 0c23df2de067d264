#!/usr/bin/env python3
"""Seal a safetensors file: record the SHA-256 of every tensor and metadata string.

seg3d refuses a weights file whose tensor data no longer matches the digests recorded in its
metadata (``seg3d_tensor_sha256``: a JSON object, sorted keys, from each tensor name and each
``__metadata__.KEY`` to the lowercase hex SHA-256 of the stored bytes). Every script here that
writes a safetensors file calls :func:`seal` on it right after ``save_file``.

The layout is the one ``weights-convert``'s ``sealed_bytes`` writes (crates/seg3d-convert/src/sealed.rs),
byte for byte: the header holds ``__metadata__`` first with its keys sorted (so several keys
no longer make the bytes vary from run to run, as safetensors' own writer does), then the
tensors in the order of their data, padded with spaces to a multiple of 8; the data region is
left as it is. So a fixture regenerated here equals the committed one, and
``weights-convert FILE FILE --force`` leaves a file sealed here unchanged.

    python3 tests/reference/sealed_safetensors.py FILE [FILE ...]   # seal in place

Needs only the Python standard library.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import sys
from pathlib import Path

DIGEST_KEY = "seg3d_tensor_sha256"


def _dumps(value) -> str:
    # serde_json's compact form: no spaces, raw UTF-8, keys as given
    return json.dumps(value, separators=(",", ":"), ensure_ascii=False)


def sealed_bytes(buf: bytes, metadata: dict | None = None) -> bytes:
    """``buf`` (a safetensors file) with ``metadata`` (default: the file's own, less any old
    digests) and the digests of every tensor and metadata string."""
    (n,) = struct.unpack("<Q", buf[:8])
    header = json.loads(buf[8:8 + n])
    data = buf[8 + n:]
    file_meta = header.pop("__metadata__", None) or {}
    meta = dict(file_meta if metadata is None else metadata)
    meta.pop(DIGEST_KEY, None)
    tensors = sorted(header.items(), key=lambda kv: tuple(kv[1]["data_offsets"]))
    end = max((info["data_offsets"][1] for _, info in tensors), default=0)
    if end != len(data):
        raise ValueError(f"the tensors cover {end} bytes of a {len(data)}-byte data region")
    digests = {name: hashlib.sha256(data[info["data_offsets"][0]:info["data_offsets"][1]]).hexdigest()
               for name, info in tensors}
    for key, value in meta.items():
        digests[f"__metadata__.{key}"] = hashlib.sha256(value.encode("utf-8")).hexdigest()
    meta[DIGEST_KEY] = _dumps(dict(sorted(digests.items())))
    head = '{"__metadata__":' + _dumps(dict(sorted(meta.items())))
    for name, info in tensors:
        a, b = info["data_offsets"]
        shape = ",".join(str(d) for d in info["shape"])
        head += f',{_dumps(name)}:{{"dtype":{_dumps(info["dtype"])},"shape":[{shape}],"data_offsets":[{a},{b}]}}'
    head += "}"
    head_bytes = head.encode("utf-8")
    head_bytes += b" " * (-len(head_bytes) % 8)
    return struct.pack("<Q", len(head_bytes)) + head_bytes + data


def seal(path) -> None:
    """Rewrites the safetensors file at ``path`` sealed (through a temporary file and a rename)."""
    path = Path(path)
    out = sealed_bytes(path.read_bytes())
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    tmp.write_bytes(out)
    os.replace(tmp, path)


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for p in sys.argv[1:]:
        seal(p)
        print(f"sealed {p}")
