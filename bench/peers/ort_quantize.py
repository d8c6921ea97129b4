"""ONNX Runtime's own post-training int8 quantisation of the exported decoder, as its
documentation prescribes: quant_pre_process (shape inference and graph optimisation), then
quantize_static in the QDQ format with per-channel symmetric int8 weights and int8
activations, calibrated (MinMax) on the decoder inputs of the calibration frames. Runs in the
peers' virtual environment (scripts/compare_peers.sh creates it).

usage:
  build/peers-venv/bin/python bench/peers/ort_quantize.py --model decoder.onnx \\
      --calib DIR/calib_*.npz --out decoder_int8.onnx [--method minmax|entropy|percentile]
      [--ops MatMul Gemm]   (only these operator types; default: every type ORT quantises)
"""

import argparse
import json
import os
import sys
import tempfile

import numpy as np
import onnxruntime
from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat,
                                      QuantType, quantize_static)
from onnxruntime.quantization.shape_inference import quant_pre_process


class Frames(CalibrationDataReader):
    """The decoder's inputs of each calibration file (a 2-frame model's files also hold mean_dt,
    which the graph does not take)."""
    def __init__(self, paths, names):
        self.paths = list(paths)
        self.names = names

    def get_next(self):
        if not self.paths:
            return None
        x = np.load(self.paths.pop(0))
        return {k: x[k] for k in self.names}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True)
    p.add_argument("--calib", nargs="+", required=True, help="decoder inputs (.npz), one per frame")
    p.add_argument("--out", required=True)
    p.add_argument("--method", default="minmax", choices=["minmax", "entropy", "percentile"])
    p.add_argument("--ops", nargs="*", default=None)
    a = p.parse_args(argv)
    method = {"minmax": CalibrationMethod.MinMax, "entropy": CalibrationMethod.Entropy,
              "percentile": CalibrationMethod.Percentile}[a.method]
    with tempfile.TemporaryDirectory(dir=os.path.dirname(os.path.abspath(a.out))) as tmp:
        pre = os.path.join(tmp, "pre.onnx")
        quant_pre_process(a.model, pre, skip_symbolic_shape=True)  # static shapes
        q = os.path.join(tmp, "q.onnx")
        names = [i.name for i in onnxruntime.InferenceSession(
            a.model, providers=["CPUExecutionProvider"]).get_inputs()]
        quantize_static(pre, q, Frames(a.calib, names), quant_format=QuantFormat.QDQ, per_channel=True,
                        activation_type=QuantType.QInt8, weight_type=QuantType.QInt8,
                        calibrate_method=method, op_types_to_quantize=a.ops,
                        extra_options={"ActivationSymmetric": False, "WeightSymmetric": True})
        os.replace(q, a.out)
    print(json.dumps({"onnxruntime": onnxruntime.__version__, "out": a.out,
                      "calibration_frames": len(a.calib), "method": a.method,
                      "ops": a.ops or "all",
                      "format": "QDQ, per-channel int8 weights, int8 activations"}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
