"""Checkpoint files of the reference: mmcv-style .pth (torch.save) and hand-written .safetensors.

safetensors layout: 8-byte little-endian header length n, n bytes of JSON header
{"__metadata__": {...}, key: {"dtype": "F32"|"F16"|"BF16"|"I64"|..., "shape": [...],
"data_offsets": [begin, end]}, ...} (padded with spaces to a multiple of 8), then the raw
little-endian tensor bytes; offsets are relative to the end of the header. Tensors that share
storage in the model are simply written once under each key.
"""

import json
import struct
from collections import OrderedDict

import numpy as np
import torch

_ST_DTYPES = {
    torch.float32: "F32", torch.float16: "F16", torch.bfloat16: "BF16", torch.float64: "F64",
    torch.int64: "I64", torch.int32: "I32", torch.int16: "I16", torch.int8: "I8", torch.uint8: "U8",
    torch.bool: "BOOL",
}
_ST_TORCH = {v: k for k, v in _ST_DTYPES.items()}


def _tensor_bytes(t):
    t = t.detach().contiguous().cpu()
    if t.dtype == torch.bfloat16:           # numpy has no bfloat16: go through int16 bits
        return t.view(torch.int16).numpy().tobytes()
    return t.numpy().tobytes()


def save_safetensors(state_dict, path, metadata=None):
    header, blobs, offset = OrderedDict(), [], 0
    if metadata:
        header["__metadata__"] = {str(k): str(v) for k, v in metadata.items()}
    for key, t in state_dict.items():
        data = _tensor_bytes(t)
        header[key] = {"dtype": _ST_DTYPES[t.dtype], "shape": list(t.shape),
                       "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    text = json.dumps(header, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(text)))
        f.write(text)
        for data in blobs:
            f.write(data)


def load_safetensors(path):
    with open(path, "rb") as f:
        raw = f.read()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n].decode("utf-8"))
    body = memoryview(raw)[8 + n:]
    out = OrderedDict()
    for key, info in header.items():
        if key == "__metadata__":
            continue
        begin, end = info["data_offsets"]
        dtype = _ST_TORCH[info["dtype"]]
        if dtype == torch.bfloat16:
            arr = np.frombuffer(body[begin:end], dtype=np.int16).copy()
            t = torch.from_numpy(arr).view(torch.bfloat16)
        else:
            np_dtype = torch.empty(0, dtype=dtype).numpy().dtype
            t = torch.from_numpy(np.frombuffer(body[begin:end], dtype=np_dtype).copy())
        out[key] = t.reshape(info["shape"])
    return out


def load_state_dict(path):
    """The state_dict of a .pth (mmcv dict with "state_dict", or a bare state_dict) or a
    .safetensors file."""
    if str(path).endswith(".safetensors"):
        return load_safetensors(path)
    obj = torch.load(path, map_location="cpu")
    return obj["state_dict"] if isinstance(obj, dict) and "state_dict" in obj else obj
