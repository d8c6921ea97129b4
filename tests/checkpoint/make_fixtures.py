#!/usr/bin/python3
"""Writes the checkpoint-reader test fixtures, and what the C++ reader must make of them.

Usage: /usr/bin/python3 make_fixtures.py OUT_DIR

OUT_DIR/manifest.json holds
  "readable": {file: {key: {"shape": [...], "values": raw_file}}}
      every tensor the reader must return, with its values as torch (or numpy) computes
      them, converted to float32, in C order, little-endian, in OUT_DIR/raw_file;
  "refusals": {file: text}
      files the reader must refuse, with a piece of the one-line message it must give.
Nothing here comes from the C++ reader: the expected values are torch's own.
"""
import collections
import io
import json
import os
import pickle
import shutil
import struct
import sys
import zipfile

import numpy as np
import torch

OUT = sys.argv[1]
readable = {}
refusals = {}


def path(name):
    return os.path.join(OUT, name)


def expect(file_name, tensors):
    """Records what the reader must return for file_name: {key: tensor or ndarray}."""
    entries = {}
    for i, (key, value) in enumerate(tensors.items()):
        if isinstance(value, torch.Tensor):
            value = value.detach().to(torch.float32).contiguous().numpy()
        value = np.array(value, dtype="<f4", order="C")  # (ascontiguousarray would make 0-d arrays 1-d)
        raw = "%s.%d.f32" % (file_name, i)
        with open(path(raw), "wb") as f:
            f.write(value.tobytes())
        entries[key] = {"shape": list(value.shape), "values": raw}
    readable[file_name] = entries


def refuse(file_name, message_part):
    refusals[file_name] = message_part


def write_bytes(name, data):
    with open(path(name), "wb") as f:
        f.write(data)


def write_zip(name, entries, compression=zipfile.ZIP_STORED):
    with zipfile.ZipFile(path(name), "w", compression=compression) as z:
        for entry_name, data in entries.items():
            z.writestr(entry_name, data)


# ---------------------------------------------------------------------------------------
# Real torch.save files
# ---------------------------------------------------------------------------------------

def mmcv_state_dict():
    inf, nan = float("inf"), float("nan")
    sd = collections.OrderedDict()
    sd["backbone.conv1.weight"] = torch.randn(4, 3, 3, 3)
    sd["backbone.bn1.num_batches_tracked"] = torch.tensor(17)  # int64, as BatchNorm saves it
    sd["neck.lateral.weight"] = torch.randn(5, 7).half()
    sd["neck.lateral.bias"] = torch.randn(6, 2).to(torch.bfloat16)
    sd["head.scale64"] = torch.randn(3, dtype=torch.float64)
    tied = torch.randn(2, 3)  # one tensor under two keys
    sd["head.embed.weight"] = tied
    sd["head.proj.weight"] = tied
    base = torch.randn(20)  # two slices of one storage
    sd["slice.first"] = base[2:7]
    sd["slice.second"] = base[10:18].view(2, 4)
    sd["transposed"] = torch.randn(3, 5).t()  # saved with strides (1, 5)
    sd["strided"] = torch.randn(4, 6, 5).permute(2, 0, 1)[1:, :, ::2]
    sd["scalar"] = torch.tensor(2.5)
    sd["half.slice"] = torch.randn(10).half()[3:9]
    sd["half.specials"] = torch.tensor([0.0, -0.0, 1e-7, 6e-5, 65504.0, inf, -inf, nan]).half()
    sd["bf16.specials"] = torch.tensor([0.0, -0.0, 1e-40, 3e38, inf, -inf, nan]).to(torch.bfloat16)
    sd["param"] = torch.nn.Parameter(torch.randn(3))
    sd["empty"] = torch.zeros(0, 4)
    sd["pts_bbox_head.query_points"] = torch.randn(600, 3)
    sd._metadata = collections.OrderedDict([("", {"version": 1}), ("backbone", {"version": 2})])
    return sd


def optimizer_state():
    model = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.BatchNorm1d(4))
    optimizer = torch.optim.AdamW(model.parameters(), lr=2e-4)
    model(torch.randn(5, 3)).sum().backward()
    optimizer.step()
    return optimizer.state_dict()


class ConfigDict(dict):
    """Like mmcv's ConfigDict: a dict subclass, pickled with NEWOBJ, SETITEMS and BUILD."""


class HookState:
    """Some other object of a class the reader cannot know."""

    def __init__(self):
        self.priority = "NORMAL"
        self.interval = 1


def mmcv_meta():
    config = ConfigDict(type="VEDet", num_query=600)
    config.extra_attribute = [1, 2]
    return {
        "cfg": config,
        "hook": HookState(),
        "mmcv_version": "1.7.0",
        "config": 'model = dict(type="VEDet")\nlr = 2e-4\n',
        "epoch": 24,
        "iter": 84000,
        "lr": 2e-4,
        "CLASSES": ("car", "truck", "pedestrian"),
        "hook_msgs": {"last_ckpt": "work_dirs/epoch_24.pth", "best": {"mAP": 0.5, "steps": [1, 2, (3, 4)]}},
        "none": None,
        "flag": True,
        "seed": 2 ** 80,  # beyond int64
        "negative": -(2 ** 40),
        "raw": b"\x00\x01\x02",
        "tags": {"a", "b"},
        "np_float": np.float64(0.5),
        "np_int": np.int64(3),
        "np_array": np.arange(6, dtype=np.float32).reshape(2, 3),
    }


def make_torch_files():
    torch.manual_seed(0)
    sd = mmcv_state_dict()
    checkpoint = {"meta": mmcv_meta(), "state_dict": sd, "optimizer": optimizer_state()}
    torch.save(checkpoint, path("mmcv.pth"))
    expect("mmcv.pth", sd)
    # Protocol 4 uses STACK_GLOBAL, MEMOIZE, FRAME, SHORT_BINBYTES, EMPTY_SET/ADDITEMS.
    torch.save(checkpoint, path("mmcv_protocol4.pth"), pickle_protocol=4)
    expect("mmcv_protocol4.pth", sd)

    # A bare state dict, as model.state_dict() returns it, with two non-tensor entries.
    model = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.BatchNorm1d(4))
    model(torch.randn(5, 3))  # updates the running stats and num_batches_tracked
    bare = model.state_dict()
    expected = collections.OrderedDict(bare)
    bare["not_a_tensor"] = 3
    bare["a_string"] = "x"
    torch.save(bare, path("bare.pth"))
    expect("bare.pth", expected)

    # A plain dict instead of an OrderedDict.
    plain = {"x": torch.randn(2, 2), "y": torch.randn(3).half()}
    torch.save(plain, path("bare_dict.pth"))
    expect("bare_dict.pth", plain)

    # The same entries, deflated (torch writes them stored; other tools may not).
    with zipfile.ZipFile(path("bare.pth")) as src:
        entries = {info.filename: src.read(info.filename) for info in src.infolist()}
    write_zip("deflated.pth", entries, zipfile.ZIP_DEFLATED)
    expect("deflated.pth", expected)

    # Format by content, not extension.
    shutil.copyfile(path("bare.pth"), path("torch_named.safetensors"))
    expect("torch_named.safetensors", expected)

    # Pre-1.6 format.
    torch.save(plain, path("legacy.pth"), _use_new_zipfile_serialization=False)
    refuse("legacy.pth", "legacy (pre-zip) torch.save format is not supported")


# ---------------------------------------------------------------------------------------
# Truncated and damaged torch.save files
# ---------------------------------------------------------------------------------------

def entry_data_offset(raw, info):
    """Where an entry's data starts: after its local header, name and extra field."""
    name_len, extra_len = struct.unpack("<HH", raw[info.header_offset + 26:info.header_offset + 30])
    return info.header_offset + 30 + name_len + extra_len


def make_damaged_torch_files():
    with open(path("mmcv.pth"), "rb") as f:
        raw = f.read()
    z = zipfile.ZipFile(path("mmcv.pth"))
    pkl = z.getinfo("mmcv/data.pkl")
    storages = [i for i in z.infolist() if "/data/" in i.filename]
    biggest = max(storages, key=lambda i: i.file_size)
    cuts = {
        "truncated_in_pickle.pth": entry_data_offset(raw, pkl) + pkl.file_size // 2,
        "truncated_in_storage.pth": entry_data_offset(raw, biggest) + biggest.file_size // 2,
        "truncated_in_central_directory.pth": z.start_dir + 20,
        "truncated_in_end_record.pth": len(raw) - 10,
        "truncated_after_magic.pth": 4,
    }
    for name, cut in cuts.items():
        write_bytes(name, raw[:cut])
        refuse(name, "cannot read the zip archive")

    # One flipped byte inside a storage record: the CRC catches it.
    flipped = bytearray(raw)
    flipped[entry_data_offset(raw, biggest) + 5] ^= 0x40
    write_bytes("storage_crc_error.pth", bytes(flipped))
    refuse("storage_crc_error.pth", "CRC error")

    write_zip("no_data_pkl.pth", {"archive/version": b"3\n", "archive/data/0": b"\0" * 16})
    refuse("no_data_pkl.pth", "no <folder>/data.pkl")
    write_bytes("text.pth", b"this is a text file,\nnot a checkpoint\n")
    refuse("text.pth", "not a torch.save zip archive or a safetensors file")
    write_bytes("empty.pth", b"")
    refuse("empty.pth", "empty file")


# ---------------------------------------------------------------------------------------
# Crafted torch.save archives: chosen pickles and storage records
# ---------------------------------------------------------------------------------------

class FakeStorage:
    """Stands for a storage; pickled as torch's persistent id ('storage', type, key, location, numel)."""

    def __init__(self, key, numel, storage_type=torch.FloatStorage, pid=None):
        self.key, self.numel, self.storage_type, self.pid = key, numel, storage_type, pid


class FakeTensor:
    """Pickles as torch does a tensor, with any offset, size and stride."""

    def __init__(self, storage, offset, size, stride):
        self.storage, self.offset, self.size, self.stride = storage, offset, tuple(size), tuple(stride)

    def __reduce__(self):
        return (torch._utils._rebuild_tensor_v2,
                (self.storage, self.offset, self.size, self.stride, False, collections.OrderedDict()))


class FakeCall:
    """Pickles as a call of any function, e.g. one of torch's we do not read."""

    def __init__(self, function, args):
        self.function, self.args = function, args

    def __reduce__(self):
        return (self.function, self.args)


class TorchLikePickler(pickle.Pickler):
    def persistent_id(self, obj):
        if isinstance(obj, FakeStorage):
            if obj.pid is not None:
                return obj.pid
            return ("storage", obj.storage_type, obj.key, "cpu", obj.numel)
        return None


def torch_like_pickle(obj):
    buffer = io.BytesIO()
    TorchLikePickler(buffer, protocol=2).dump(obj)
    return buffer.getvalue()


def write_crafted(name, data_pkl, records=None, extra=None):
    entries = {"archive/data.pkl": data_pkl, "archive/version": b"3\n"}
    for key, data in (records or {}).items():
        entries["archive/data/" + key] = data
    entries.update(extra or {})
    write_zip(name, entries)


def floats(n):
    return np.arange(n, dtype="<f4").tobytes()


def make_crafted_torch_files():
    # A well-formed one first, so the refusals below fail for their own reason.
    storage = FakeStorage("0", 12)
    values = np.arange(12, dtype="<f4")
    write_crafted("crafted_ok.pth",
                  torch_like_pickle(collections.OrderedDict(
                      [("w", FakeTensor(storage, 1, (3, 2), (1, 4))), ("v", FakeTensor(storage, 11, (), ()))])),
                  {"0": floats(12)},
                  {"archive/byteorder": b"little", "archive/.data/serialization_id": b"1234"})  # as torch 2.x
    expect("crafted_ok.pth", {
        "w": np.lib.stride_tricks.as_strided(values[1:], (3, 2), (4, 16)),
        "v": values[11].reshape(()),
    })

    def tensor_file(name, message_part, tensor, records=None, extra=None):
        write_crafted(name, torch_like_pickle({"state_dict": collections.OrderedDict([("t", tensor)])}),
                      {"0": floats(12)} if records is None else records, extra)
        refuse(name, message_part)

    s12 = FakeStorage("0", 12)
    tensor_file("negative_size.pth", "negative size", FakeTensor(s12, 0, (-1, 3), (3, 1)))
    tensor_file("negative_stride.pth", "negative stride", FakeTensor(s12, 0, (3,), (-1,)))
    tensor_file("negative_offset.pth", "negative storage offset", FakeTensor(s12, -2, (3,), (1,)))
    tensor_file("numel_overflow.pth", "overflows its element count",
                FakeTensor(s12, 0, (2 ** 40, 2 ** 40), (2 ** 40, 1)))
    tensor_file("beyond_storage.pth", "beyond its storage", FakeTensor(s12, 0, (4, 4), (4, 1)))
    tensor_file("offset_beyond_storage.pth", "beyond its storage", FakeTensor(s12, 10, (3,), (1,)))
    tensor_file("overlapping_view.pth", "overlapping views are not supported", FakeTensor(s12, 0, (1000,), (0,)))
    tensor_file("size_not_ints.pth", "holds a non-int", FakeTensor(s12, 0, (2.5,), (1,)))
    tensor_file("missing_record.pth", "storage record 'archive/data/7' is missing",
                FakeTensor(FakeStorage("7", 12), 0, (12,), (1,)))
    tensor_file("record_too_small.pth", "holds 8 bytes, but its storage needs 48 (12 x float32)",
                FakeTensor(s12, 0, (12,), (1,)), {"0": floats(2)})
    tensor_file("huge_storage_numel.pth", "holds 48 bytes, but its storage needs 4398046511104",
                FakeTensor(FakeStorage("0", 2 ** 40), 0, (2,), (1,)))
    tensor_file("storage_bytes_overflow.pth", "overflows its byte size",
                FakeTensor(FakeStorage("0", 2 ** 62), 0, (2,), (1,)))
    tensor_file("unsupported_storage_type.pth", "unsupported storage type torch.ComplexFloatStorage",
                FakeTensor(FakeStorage("0", 6, torch.ComplexFloatStorage), 0, (6,), (1,)))
    tensor_file("bad_persistent_id.pth", "persistent id is not",
                FakeTensor(FakeStorage("0", 12, pid=("storage", "torch.FloatStorage")), 0, (12,), (1,)))
    tensor_file("big_endian.pth", "'big'-endian; only little-endian is supported",
                FakeTensor(s12, 0, (12,), (1,)), extra={"archive/byteorder": b"big"})
    tensor_file("newline_in_key.pth", "storage record 'archive/data/0\\nkey' is missing",
                FakeTensor(FakeStorage("0\nkey", 12), 0, (12,), (1,)))
    tensor_file("quantized_tensor.pth", "torch._utils._rebuild_qtensor() object, which cannot be read",
                FakeCall(torch._utils._rebuild_qtensor, (1, 2)))

    two_views = collections.OrderedDict([("a", FakeTensor(FakeStorage("0", 12), 0, (12,), (1,))),
                                         ("b", FakeTensor(FakeStorage("0", 6), 0, (6,), (1,)))])
    write_crafted("storage_described_twice.pth", torch_like_pickle(two_views), {"0": floats(12)})
    refuse("storage_described_twice.pth", "storage '0' is described twice")

    write_crafted("top_level_list.pth", torch_like_pickle([1, 2]))
    refuse("top_level_list.pth", "the checkpoint holds a list, not a dict")
    write_crafted("no_tensors.pth", torch_like_pickle({"model": {"w": 1}, "meta": {}}))
    refuse("no_tensors.pth", "no tensors found")
    write_crafted("state_dict_not_dict.pth", torch_like_pickle({"state_dict": [1, 2]}))
    refuse("state_dict_not_dict.pth", "'state_dict' is a list, not a dict")

    # Hand-assembled pickles: each breaks the pickle machine in one way.
    hand_made = {
        # PROTO 2, EMPTY_DICT, BINPUT 0, then EXT1 at byte 5.
        "opcode_ext1.pth": (b"\x80\x02}q\x00\x82\x01.",
                            "unsupported pickle opcode 0x82 (EXT1) at byte 5 of archive/data.pkl"),
        "opcode_persid.pth": (b"\x80\x02P0\n.", "unsupported pickle opcode 0x50 (PERSID) at byte 2 of archive/data.pkl"),
        "opcode_unknown.pth": (b"\x80\x02}\xff.", "unknown pickle opcode 0xff at byte 3 of archive/data.pkl"),
        "stack_underflow.pth": (b"\x80\x02a.", "pickle stack underflow (APPEND at byte 2 of archive/data.pkl)"),
        # The list is below the MARK, so APPEND has nothing to append.
        "underflow_past_mark.pth": (b"\x80\x02](a.", "pickle stack underflow (APPEND at byte 4 of archive/data.pkl)"),
        "memo_not_set.pth": (b"\x80\x02}q\x00h\x05.", "memo index 5 is not set (BINGET at byte 5 of archive/data.pkl)"),
        "memo_long_not_set.pth": (b"\x80\x02}q\x00j\xff\xff\xff\xff.",
                                  "memo index 4294967295 is not set (LONG_BINGET at byte 5 of archive/data.pkl)"),
        "no_stop.pth": (b"\x80\x02}q\x00", "pickle data ends at byte 5 of archive/data.pkl without a STOP opcode"),
        "string_too_long.pth": (b"\x80\x02X\xff\x00\x00\x00ab.",
                                "pickle data is truncated: 255 bytes needed, 3 left (BINUNICODE at byte 2"),
        "string8_huge.pth": (b"\x80\x02\x8d" + struct.pack("<Q", 2 ** 63) + b"ab.",
                             "pickle data is truncated: 9223372036854775808 bytes needed"),
        "no_mark.pth": (b"\x80\x02K\x01t.", "no MARK on the pickle stack (TUPLE at byte 4"),
        "odd_setitems.pth": (b"\x80\x02}(K\x01u.", "odd number of items for a dict (SETITEMS at byte 6"),
        "append_to_int.pth": (b"\x80\x02K\x01K\x02a.", "cannot append to an int (APPEND at byte 6"),
        "global_unterminated.pth": (b"\x80\x02ctorch", "GLOBAL name is not terminated by a newline"),
        "reduce_args_not_tuple.pth": (b"\x80\x02ccollections\nOrderedDict\nK\x01R.",
                                      "call arguments are an int, not a tuple (REDUCE at byte"),
        "protocol_6.pth": (b"\x80\x06}.", "pickle protocol 6 is not supported"),
        "empty_pickle.pth": (b"", "pickle data ends at byte 0 of archive/data.pkl without a STOP opcode"),
    }
    for name, (data_pkl, message_part) in hand_made.items():
        write_crafted(name, data_pkl)
        refuse(name, message_part)


# ---------------------------------------------------------------------------------------
# safetensors, written by hand (the safetensors package is not installed)
# ---------------------------------------------------------------------------------------

def safetensors_bytes(tensors, metadata=None):
    """tensors: {name: (dtype name, torch tensor)}; returns the file's bytes."""
    header, blobs, offset = {}, [], 0
    for name, (dtype, t) in tensors.items():
        if dtype == "F32":
            data = t.to(torch.float32).numpy().astype("<f4").tobytes()
        elif dtype == "F16":
            data = t.to(torch.float16).numpy().astype("<f2").tobytes()
        elif dtype == "BF16":
            data = t.to(torch.bfloat16).view(torch.int16).numpy().astype("<i2").tobytes()
        elif dtype == "F64":
            data = t.to(torch.float64).numpy().astype("<f8").tobytes()
        elif dtype == "I64":
            data = t.to(torch.int64).numpy().astype("<i8").tobytes()
        else:
            raise ValueError(dtype)
        header[name] = {"dtype": dtype, "shape": list(t.shape), "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    if metadata is not None:
        header["__metadata__"] = metadata
    return raw_safetensors(header, b"".join(blobs))


def raw_safetensors(header, data, header_length=None):
    text = (json.dumps(header) if isinstance(header, dict) else header).encode()
    text += b" " * (-len(text) % 8)  # the reference writer pads the header to 8 bytes
    length = len(text) if header_length is None else header_length
    return struct.pack("<Q", length) + text + data


def rounded(dtype, t):
    """What the file holds after storing t as dtype."""
    return {"F32": t.to(torch.float32), "F16": t.half(), "BF16": t.to(torch.bfloat16),
            "F64": t.double(), "I64": t.to(torch.int64)}[dtype]


def write_safetensors(name, tensors, metadata=None):
    write_bytes(name, safetensors_bytes(tensors, metadata))
    expect(name, {key: rounded(dtype, t) for key, (dtype, t) in tensors.items()})


def make_safetensors_files():
    torch.manual_seed(1)
    inf, nan = float("inf"), float("nan")
    f32 = collections.OrderedDict([
        ("pts_bbox_head.query_points", ("F32", torch.randn(600, 3))),
        ("backbone.conv1.weight", ("F32", torch.randn(4, 3, 3, 3))),
        ("scalar", ("F32", torch.tensor(1.5))),
        ("empty", ("F32", torch.zeros(0, 3))),
    ])
    write_safetensors("fp32.safetensors", f32, {"format": "pt"})
    write_safetensors("fp16.safetensors", collections.OrderedDict([
        ("neck.weight", ("F16", torch.randn(8, 5))),
        ("neck.bias", ("F16", torch.randn(8))),
        ("specials", ("F16", torch.tensor([0.0, -0.0, 1e-7, 6e-5, 65504.0, inf, -inf, nan]))),
    ]))
    write_safetensors("mixed.safetensors", collections.OrderedDict([
        ("bf16", ("BF16", torch.randn(3, 4))),
        ("f64", ("F64", torch.randn(5))),
        ("count", ("I64", torch.tensor(17))),
    ]), {"format": "pt", "note": "mixed dtypes"})
    # Format by content, not extension.
    shutil.copyfile(path("fp32.safetensors"), path("safetensors_named.pth"))
    expect("safetensors_named.pth", {key: t for key, (_, t) in f32.items()})

    good = {"w": {"dtype": "F32", "shape": [2, 2], "data_offsets": [0, 16]}}
    data16 = floats(4)

    def bad(name, message_part, header, data=data16, header_length=None):
        write_bytes(name, raw_safetensors(header, data, header_length))
        refuse(name, message_part)

    real_length = len(raw_safetensors(good, b"")) - 8
    bad("st_header_length_past_end.safetensors", "safetensors header length %d exceeds the" % (real_length + 1000),
        good, header_length=real_length + 1000)
    bad("st_header_length_huge.safetensors", "safetensors header length 18446744073709551615 exceeds the",
        good, header_length=2 ** 64 - 1)
    bad("st_header_length_short.safetensors", "safetensors header is not valid JSON", good, header_length=5)
    bad("st_invalid_json.safetensors", "safetensors header is not valid JSON", '{"w": {"dtype":\n "F32",')
    bad("st_offsets_past_end.safetensors", "data_offsets [0, 1000] are outside the 16-byte data section",
        {"w": {"dtype": "F32", "shape": [250], "data_offsets": [0, 1000]}})
    bad("st_offsets_reversed.safetensors", "data_offsets [12, 4] are outside",
        {"w": {"dtype": "F32", "shape": [2], "data_offsets": [12, 4]}})
    bad("st_offsets_wrong_size.safetensors", "data_offsets [0, 12] do not hold its shape",
        {"w": {"dtype": "F32", "shape": [2, 2], "data_offsets": [0, 12]}})
    bad("st_offsets_negative.safetensors", "data_offsets begin is negative",
        {"w": {"dtype": "F32", "shape": [1], "data_offsets": [-4, 0]}})
    bad("st_numel_overflow.safetensors", "overflows its element count",
        {"w": {"dtype": "F32", "shape": [2 ** 40, 2 ** 40], "data_offsets": [0, 16]}})
    bad("st_bytes_overflow.safetensors", "do not hold its shape",
        {"w": {"dtype": "F32", "shape": [2 ** 62], "data_offsets": [0, 16]}})
    bad("st_negative_dimension.safetensors", "shape dimension is negative",
        {"w": {"dtype": "F32", "shape": [-1, 4], "data_offsets": [0, 16]}})
    bad("st_unknown_dtype.safetensors", "tensor 'w' has unsupported dtype 'Q4'",
        {"w": {"dtype": "Q4", "shape": [4], "data_offsets": [0, 16]}})
    bad("st_fp8_dtype.safetensors", "tensor 'w' has unsupported dtype 'F8_E4M3'",
        {"w": {"dtype": "F8_E4M3", "shape": [16], "data_offsets": [0, 16]}})
    bad("st_missing_offsets.safetensors", "has no [begin, end] data_offsets",
        {"w": {"dtype": "F32", "shape": [4]}})
    bad("st_overlap.safetensors", "tensors 'a' and 'b' overlap in the data section",
        {"a": {"dtype": "F32", "shape": [3], "data_offsets": [0, 12]},
         "b": {"dtype": "F32", "shape": [2], "data_offsets": [8, 16]}})
    bad("st_metadata_not_strings.safetensors", "__metadata__ value 'epoch' is not a string",
        {"__metadata__": {"epoch": 3}, **good})
    bad("st_entry_not_object.safetensors", "tensor 'w' is not described by a JSON object", {"w": [1, 2]})
    write_bytes("st_too_short.safetensors", struct.pack("<Q", 1)[:5])
    refuse("st_too_short.safetensors", "not a torch.save zip archive or a safetensors file")


def main():
    shutil.rmtree(OUT, ignore_errors=True)
    os.makedirs(OUT)
    make_torch_files()
    make_damaged_torch_files()
    make_crafted_torch_files()
    make_safetensors_files()
    # Written last: its presence means every fixture is complete.
    with open(path("manifest.json"), "w") as f:
        json.dump({"readable": readable, "refusals": refusals}, f, indent=1, sort_keys=True)


if __name__ == "__main__":
    main()
