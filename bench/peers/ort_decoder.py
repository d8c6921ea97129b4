"""Time an ONNX export of the decoder (bench/peers/onnx_export.py) in ONNX Runtime, after
checking its outputs against PyTorch's on the same inputs. Runs in the peers' virtual
environment (scripts/compare_peers.sh creates it), not in the tests.

usage:
  build/peers-venv/bin/python bench/peers/ort_decoder.py --dir DIR [--threads 1 2] [--repeats N]
      [--model decoder.onnx] [--label fp32] [--run-frames]

--run-frames: instead of timing, run every DIR/frames/<name>.npz (2 threads) and write the
outputs to DIR/out_<label>/<name>.npz (cls, reg), for the accuracy of the peer.

Prints one JSON line per thread count: the median and range of --repeats runs after one
warm-up, and the largest difference of the class logits and the box code from PyTorch's,
relative to their RMS. Sessions use ORT_ENABLE_ALL (ONNX Runtime's default graph optimisation:
constant folding, node fusions such as LayerNorm and GELU), the CPU execution provider, one
session per thread count with intra_op_num_threads set and inter-op parallelism off.
"""

import argparse
import json
import os
import sys

import numpy as np
import onnxruntime as ort

from peer_timing import check_and_time


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dir", required=True, help="onnx_export.py's output directory")
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--label", default="fp32")
    p.add_argument("--model", default="decoder.onnx", help="file in --dir to run")
    p.add_argument("--run-frames", action="store_true")
    a = p.parse_args(argv)
    path = os.path.join(a.dir, a.model)

    def session(threads):
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
        so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        return ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])

    if a.run_frames:
        sess = session(2)
        out_dir = os.path.join(a.dir, "out_" + a.label)
        os.makedirs(out_dir, exist_ok=True)
        names = sorted(f for f in os.listdir(os.path.join(a.dir, "frames")) if f.endswith(".npz"))
        for f in names:
            x = dict(np.load(os.path.join(a.dir, "frames", f)))
            out = sess.run(None, {i.name: x[i.name] for i in sess.get_inputs()})
            got = dict(zip([o.name for o in sess.get_outputs()], out))
            np.savez(os.path.join(out_dir, f), cls=got["cls"], reg=got["reg"])
        print(json.dumps({"peer": f"ONNX Runtime {ort.__version__} {a.label}", "frames": len(names),
                          "out": out_dir}))
        return 0
    inputs = dict(np.load(os.path.join(a.dir, "inputs.npz")))
    want = np.load(os.path.join(a.dir, "reference.npz"))
    for t in a.threads:
        sess = session(t)
        feed = {i.name: inputs[i.name] for i in sess.get_inputs()}
        names = [o.name for o in sess.get_outputs()]
        check_and_time(f"ONNX Runtime {ort.__version__} {a.label}", t,
                       lambda: dict(zip(names, sess.run(None, feed))), want, a.repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
