"""LiteRT (formerly TensorFlow Lite) on the PyTorch reference decoder (tests/reference/vedet_ref.py):
converted by litert-torch (torch.export, then the LiteRT converter; no TensorFlow), run by the
LiteRT interpreter with its default XNNPACK delegate, fp32 and dynamic int8 (ai-edge-quantizer:
int8 per-channel weights of the FULLY_CONNECTED ops, activations quantised per call by the
kernel). Runs in the PyTorch 2 environment (build/torch2-venv, scripts/compare_peers.sh creates
it), not in the tests.

usage:
  build/torch2-venv/bin/python bench/peers/litert_decoder.py convert --dir DIR --config CFG.json \\
      --checkpoint CKPT
  build/torch2-venv/bin/python bench/peers/litert_decoder.py time --dir DIR [--variants fp32 int8] \\
      [--threads 1 2] [--repeats 3]
  build/torch2-venv/bin/python bench/peers/litert_decoder.py run-frames --dir DIR --variant int8 \\
      [--label litert_int8]

DIR is bench/peers/onnx_export.py's output (inputs.npz, reference.npz, frames/). convert writes
DIR/decoder_fp32.tflite and DIR/decoder_int8_fc.tflite from the checkpoint: the module is the one
onnx_export.py exports (the token positional-encoding MLP, the layers, every layer's heads), with
the query positional encoding computed once and held as a constant (the reference computes it in
numpy, which torch.export cannot trace; the ONNX export folds it to a constant as well).

Only FULLY_CONNECTED is quantised: ai-edge-quantizer's dynamic_wi8_afp32 recipe (every op type it
supports) also quantises the BATCH_MATMULs that have a constant operand (the first layer's
self-attention, whose query content starts at zero), and the decoder's outputs under XNNPACK are
then NaN.

time prints one JSON line per variant and thread count (bench/peers/peer_timing.py: median and
range of --repeats runs after one warm-up, the largest difference of the outputs from
reference.npz over their RMS); one interpreter per thread count with num_threads set, which the
XNNPACK delegate uses. The script checks that the delegate took the graph and prints how many
nodes it left to LiteRT's own kernels to stderr. run-frames writes DIR/out_<label>/<frame>.npz
(cls, reg) for every DIR/frames/<frame>.npz (2 threads), for bench/peers/peer_accuracy.py.
"""

import argparse
import contextlib
import json
import os
import sys
from collections import Counter

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "tests", "reference"))

INPUTS = ("memory", "token_encoding", "key_padding_mask")
FILES = {"fp32": "decoder_fp32.tflite", "int8": "decoder_int8_fc.tflite"}
LABELS = {"fp32": "fp32 (XNNPACK)", "int8": "dynamic int8 (FULLY_CONNECTED)"}


def parse(argv):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mode", choices=["convert", "time", "run-frames"])
    p.add_argument("--dir", required=True, help="onnx_export.py's output directory")
    p.add_argument("--config", help="convert")
    p.add_argument("--checkpoint", help="convert")
    p.add_argument("--variants", nargs="+", choices=sorted(FILES), default=["fp32", "int8"], help="time")
    p.add_argument("--variant", choices=sorted(FILES), default="int8", help="run-frames")
    p.add_argument("--label", help="run-frames: output directory DIR/out_<label> (litert_<variant>)")
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args(argv)
    if a.mode == "convert" and not (a.config and a.checkpoint):
        p.error("convert needs --config and --checkpoint")
    return a


def convert(a):
    import numpy as np
    import torch
    import litert_torch
    import vedet_ref as ref
    from ai_edge_quantizer import qtyping, quantizer

    class Graph(torch.nn.Module):
        """onnx_export.HeadGraph's forward with the query encoding as a buffer."""

        def __init__(self, head):
            super().__init__()
            self.head = head
            with torch.no_grad():
                self.register_buffer("query_pos", head.query_pos().detach().clone())

        def forward(self, memory, token_encoding, key_padding_mask):
            h = self.head
            key_pos = h.input_ray_encoding(token_encoding)
            out = h.det_transformer.det_decoders(self.query_pos, memory, key_pos, key_padding_mask)
            cls = torch.stack([h.cls_branch[l](o) for l, o in enumerate(out)])
            reg = torch.stack([h.reg_branch[l](o) for l, o in enumerate(out)])
            return cls, reg

    cfg = ref.load_config(a.config)
    graph = Graph(ref.load_model(a.checkpoint, cfg).pts_bbox_head).eval()
    x = np.load(os.path.join(a.dir, "inputs.npz"))
    args = tuple(torch.from_numpy(x[k]) for k in INPUTS)
    fp32 = os.path.join(a.dir, FILES["fp32"])
    # Both tools print progress to stdout: keep it one JSON line.
    with torch.no_grad(), contextlib.redirect_stdout(sys.stderr):
        litert_torch.convert(graph, args).export(fp32)
    # Dynamic int8 (channelwise int8 weights, MinMax; no calibration) of FULLY_CONNECTED only.
    qt = quantizer.Quantizer(fp32)
    qt.add_dynamic_config(regex=".*", operation_name=qtyping.TFLOperationName.FULLY_CONNECTED, num_bits=8)
    int8 = os.path.join(a.dir, FILES["int8"])
    with contextlib.redirect_stdout(sys.stderr):
        qt.quantize().export_model(int8, overwrite=True)
    print(json.dumps({"litert_torch": version("litert-torch"), "ai_edge_quantizer": version("ai-edge-quantizer"),
                      "fp32": fp32, "fp32_bytes": os.path.getsize(fp32), "int8": int8,
                      "int8_bytes": os.path.getsize(int8), "int8_ops": quantised_ops(int8)}))
    return 0


def version(dist):
    from importlib.metadata import version as v
    return v(dist)


def quantised_ops(path):
    """{op: [ops with an int8 constant input, ops]} of the weighted op types in the model."""
    from ai_edge_litert import interpreter as li
    it = li.Interpreter(model_path=path,
                        experimental_op_resolver_type=li.OpResolverType.BUILTIN_WITHOUT_DEFAULT_DELEGATES)
    int8 = {t["index"] for t in it.get_tensor_details() if t["dtype"].__name__ == "int8"}
    n = {}
    for op in it._get_ops_details():  # the only listing of the graph's nodes the Python API has
        if op["op_name"] in ("FULLY_CONNECTED", "BATCH_MATMUL", "CONV_2D"):
            c = n.setdefault(op["op_name"], [0, 0])
            c[0] += any(i in int8 for i in op["inputs"])
            c[1] += 1
    return n


def interpreter(path, threads):
    """The LiteRT interpreter as ai-edge-litert creates it by default (op resolver AUTO: the
    builtin kernels plus the default XNNPACK delegate), with num_threads = threads."""
    from ai_edge_litert import interpreter as li
    it = li.Interpreter(model_path=path, num_threads=threads)
    it.allocate_tensors()   # the default delegate is applied here
    # The node list keeps the replaced nodes and appends one DELEGATE node per partition; the
    # nodes LiteRT's kernels still run are those producing a tensor a partition or the graph
    # reads that no partition produces.
    nodes = it._get_ops_details()
    delegates = [n for n in nodes if n["op_name"] == "DELEGATE"]
    if not delegates:
        sys.exit(f"litert_decoder: the XNNPACK delegate took no node of {path}")
    made = {int(t) for n in delegates for t in n["outputs"]}
    producer = {int(t): n for n in nodes if n["op_name"] != "DELEGATE" for t in n["outputs"]}
    todo = [d["index"] for d in it.get_output_details()] + [int(t) for n in delegates for t in n["inputs"]]
    left, seen = Counter(), set()
    while todo:
        t = todo.pop()
        n = producer.get(t)
        if t in made or n is None or n["index"] in seen:
            continue
        seen.add(n["index"])
        left[n["op_name"]] += 1
        todo += [int(i) for i in n["inputs"] if i >= 0]
    return it, len(nodes) - len(delegates), len(delegates), left


def main(argv=None):
    a = parse(argv)
    import perf_env  # noqa: F401  (malloc settings; before the runtimes load)
    if a.mode == "convert":
        return convert(a)
    import numpy as np
    from peer_timing import check_and_time

    name = f"LiteRT {version('ai-edge-litert')}"

    def runner(it):
        # litert-torch names the signature's tensors by position: args_<i> (the forward's
        # arguments), output_<i> (the returned tuple: cls, reg).
        run = it.get_signature_runner()
        ins = {f"args_{i}": k for i, k in enumerate(INPUTS)}
        if set(run.get_input_details()) != set(ins) or set(run.get_output_details()) != {"output_0", "output_1"}:
            sys.exit(f"litert_decoder: unexpected signature {it.get_signature_list()}")

        def call(x):
            y = run(**{n: x[k] for n, k in ins.items()})
            return {"cls": y["output_0"], "reg": y["output_1"]}
        return call

    if a.mode == "run-frames":
        it = interpreter(os.path.join(a.dir, FILES[a.variant]), 2)[0]
        run = runner(it)
        out_dir = os.path.join(a.dir, "out_" + (a.label or f"litert_{a.variant}"))
        os.makedirs(out_dir, exist_ok=True)
        names = sorted(f for f in os.listdir(os.path.join(a.dir, "frames")) if f.endswith(".npz"))
        for f in names:
            y = run(np.load(os.path.join(a.dir, "frames", f)))
            np.savez(os.path.join(out_dir, f), cls=y["cls"], reg=y["reg"])
        print(json.dumps({"peer": f"{name} {LABELS[a.variant]}", "frames": len(names), "out": out_dir}))
        return 0

    x = dict(np.load(os.path.join(a.dir, "inputs.npz")))
    want = np.load(os.path.join(a.dir, "reference.npz"))
    for variant in a.variants:
        path = os.path.join(a.dir, FILES[variant])
        for t in a.threads:
            it, nodes, parts, left = interpreter(path, t)
            print(f"litert_decoder: {FILES[variant]}, {t} thr: {nodes} nodes, {parts} XNNPACK "
                  f"partition(s); left to LiteRT's kernels: " +
                  (", ".join(f"{n} {k}" for k, n in sorted(left.items())) or "none"), file=sys.stderr)
            run = runner(it)
            check_and_time(f"{name} {LABELS[variant]}", t, lambda: run(x), want, a.repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
