"""OpenVINO on the exported decoder (bench/peers/onnx_export.py): fp32 (the ONNX file read as
is, inference precision pinned to f32: OpenVINO's CPU plugin otherwise runs bf16 where the CPU
has it), and int8 by NNCF's post-training quantisation (nncf.quantize, model type TRANSFORMER,
calibrated on the decoder inputs of the calibration frames). Runs in the peers' virtual
environment (scripts/compare_peers.sh creates it).

usage:
  build/peers-venv/bin/python bench/peers/ov_decoder.py quantize --dir DIR --out decoder_ov_int8.xml
  build/peers-venv/bin/python bench/peers/ov_decoder.py time --dir DIR --model decoder.onnx \\
      --label fp32 [--threads 1 2] [--repeats 3]
  build/peers-venv/bin/python bench/peers/ov_decoder.py run-frames --dir DIR --model M --label L

time prints one JSON line per thread count (median and range of --repeats runs after one
warm-up; the largest difference of the outputs from PyTorch's over their RMS); run-frames
writes DIR/out_<label>/<frame>.npz for every DIR/frames/<frame>.npz (2 threads).
"""

import argparse
import glob
import json
import os
import sys

import numpy as np
import openvino as ov

from peer_timing import check_and_time

INPUTS = ("memory", "token_encoding", "key_padding_mask")


def compiled(path, threads):
    core = ov.Core()
    return core.compile_model(core.read_model(path), "CPU", {
        "INFERENCE_NUM_THREADS": threads, "PERFORMANCE_HINT": "LATENCY",
        "INFERENCE_PRECISION_HINT": "f32"})


def outputs(model, feed):
    r = model(feed)
    return {o.get_any_name(): r[o] for o in model.outputs}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mode", choices=["quantize", "time", "run-frames"])
    p.add_argument("--dir", required=True)
    p.add_argument("--model", default="decoder.onnx")
    p.add_argument("--out")
    p.add_argument("--label", default="fp32")
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args(argv)
    name = f"OpenVINO {ov.__version__.split('-')[0]} {a.label}"

    if a.mode == "quantize":
        import nncf
        # Only the decoder's inputs (a 2-frame model's files also hold mean_dt).
        calib = [{k: x[k] for k in INPUTS} for x in
                 (np.load(f) for f in sorted(glob.glob(os.path.join(a.dir, "calib_*.npz"))))]
        model = ov.Core().read_model(os.path.join(a.dir, a.model))
        q = nncf.quantize(model, nncf.Dataset(calib), model_type=nncf.ModelType.TRANSFORMER,
                          subset_size=len(calib))
        ov.save_model(q, os.path.join(a.dir, a.out))
        print(json.dumps({"nncf": nncf.__version__, "openvino": ov.__version__,
                          "calibration_frames": len(calib), "out": a.out}))
        return 0

    path = os.path.join(a.dir, a.model)
    if a.mode == "run-frames":
        model = compiled(path, 2)
        out_dir = os.path.join(a.dir, "out_" + a.label)
        os.makedirs(out_dir, exist_ok=True)
        names = sorted(f for f in os.listdir(os.path.join(a.dir, "frames")) if f.endswith(".npz"))
        for f in names:
            x = np.load(os.path.join(a.dir, "frames", f))
            got = outputs(model, {k: x[k] for k in INPUTS})
            np.savez(os.path.join(out_dir, f), cls=got["cls"], reg=got["reg"])
        print(json.dumps({"peer": name, "frames": len(names), "out": out_dir}))
        return 0

    x = np.load(os.path.join(a.dir, "inputs.npz"))
    feed = {k: x[k] for k in INPUTS}
    want = np.load(os.path.join(a.dir, "reference.npz"))
    for t in a.threads:
        model = compiled(path, t)
        check_and_time(name, t, lambda: outputs(model, feed), want, a.repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
