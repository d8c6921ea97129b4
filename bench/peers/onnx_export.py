#!/usr/bin/python3
"""Export the PyTorch reference decoder (tests/reference/vedet_ref.py) to ONNX, as a user of
ONNX Runtime or OpenVINO would: a plain torch.onnx.export of the head's forward.

usage:
  /usr/bin/python3 bench/peers/onnx_export.py --config CFG.json --rig RIG.json \\
      --checkpoint CKPT --features F.npy [--prev-features P.npy --motion M.json] --out DIR

  (and optionally --calib F... [--calib-prev P... --calib-motion M...], --frames F...)

Writes DIR/decoder.onnx, DIR/inputs.npz (memory [N, C], token_encoding [N, E],
key_padding_mask [N]: the decoder's inputs for this frame, built by the reference from the
features, the rig and the motion) and DIR/reference.npz (PyTorch fp32 outputs on them: cls
[L, M, classes] and the raw box code reg [L, M, 10]), so that a runtime's outputs can be checked
against PyTorch before it is timed. With --calib, DIR/calib_<i>.npz: the decoder inputs of each
calibration frame (for a peer's own int8 calibration); with --frames, DIR/frames/<name>.npz for
each frame (the file name without .npy), for a peer's accuracy on them.

The graph is what the reference's VEDetHead.forward computes: the token positional-encoding
MLP over every token of both frames, the query positional encoding (constant: folded), the six
layers and the heads of every layer. The box correction and the top-k decode (elementwise and a
sort, outside the graph) are left out, for every runtime alike. Opset 17 (LayerNorm as one op).
"""

import argparse
import json
import os
import sys
import warnings

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "tests", "reference"))
import perf_env  # noqa: E402,F401  (removes the OpenBLAS variables before torch loads)

import numpy as np  # noqa: E402
import torch  # noqa: E402

import vedet_ref as ref  # noqa: E402
sys.path.insert(0, os.path.join(HERE, "..", "..", "models", "synthetic"))
import layout  # noqa: E402


class HeadGraph(torch.nn.Module):
    def __init__(self, head):
        super().__init__()
        self.head = head

    def forward(self, memory, token_encoding, key_padding_mask):
        out = self.head(memory, token_encoding, key_padding_mask)
        return out["cls"], out["reg"]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", required=True)
    p.add_argument("--rig", required=True)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--features", required=True)
    p.add_argument("--prev-features")
    p.add_argument("--motion")
    p.add_argument("--out", required=True)
    p.add_argument("--calib", nargs="*", default=[])
    p.add_argument("--calib-prev", nargs="*", default=[])
    p.add_argument("--calib-motion", nargs="*", default=[])
    p.add_argument("--frames", nargs="*", default=[],
                   help="evaluated frames' features; a 2-frame model's past frames and motions are found "
                        "beside them (models/synthetic/val's layout: ../prev_features/, ../motion/)")
    a = p.parse_args(argv)

    cfg = ref.load_config(a.config)
    rig = ref.Rig(a.rig)
    prev = np.load(a.prev_features) if a.prev_features else None
    motion = json.load(open(a.motion)) if a.motion else None
    inputs = ref.decoder_inputs(cfg, rig, np.load(a.features), prev, motion)
    head = ref.load_model(a.checkpoint, cfg).pts_bbox_head.eval()
    graph = HeadGraph(head).eval()
    args = (inputs["memory"], inputs["token_encoding"], inputs["key_padding_mask"])
    with torch.no_grad():
        cls, reg = graph(*args)
    os.makedirs(a.out, exist_ok=True)
    path = os.path.join(a.out, "decoder.onnx")
    tmp = path + ".tmp"
    with warnings.catch_warnings():
        # The query encoding is computed from the parameters in numpy: a constant of the graph.
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        with torch.no_grad():
            torch.onnx.export(graph, args, tmp, opset_version=17, do_constant_folding=True,
                              input_names=["memory", "token_encoding", "key_padding_mask"],
                              output_names=["cls", "reg"])
    os.replace(tmp, path)
    np.savez(os.path.join(a.out, "inputs.npz"), memory=args[0].numpy(),
             token_encoding=args[1].numpy(), key_padding_mask=args[2].numpy())
    np.savez(os.path.join(a.out, "reference.npz"), cls=cls.numpy(), reg=reg.numpy())

    def save_inputs(path, features, prev_path=None, motion_path=None):
        x = ref.decoder_inputs(cfg, rig, np.load(features),
                               np.load(prev_path) if prev_path else None,
                               json.load(open(motion_path)) if motion_path else None)
        extra = {} if x["mean_dt"] is None else {"mean_dt": np.float64(x["mean_dt"])}
        np.savez(path, memory=x["memory"].numpy(), token_encoding=x["token_encoding"].numpy(),
                 key_padding_mask=x["key_padding_mask"].numpy(), **extra)

    for i, f in enumerate(a.calib):
        two = cfg["frames"] == 2
        save_inputs(os.path.join(a.out, f"calib_{i}.npz"), f, a.calib_prev[i] if two else None,
                    a.calib_motion[i] if two else None)
    if a.frames:
        os.makedirs(os.path.join(a.out, "frames"), exist_ok=True)
        for f in a.frames:
            name = os.path.splitext(os.path.basename(f))[0]
            past = layout.past_args(f)          # 2-frame: DIR/../prev_features/, DIR/../motion/
            if cfg["frames"] == 2 and not past:
                raise SystemExit(f"onnx_export: {f}: a 2-frame model needs its past frame (prev_features/)")
            save_inputs(os.path.join(a.out, "frames", name + ".npz"), f, *(past[1::2] if past else ()))
    print(json.dumps({"onnx": path, "bytes": os.path.getsize(path), "torch": torch.__version__,
                      "tokens": int(args[0].shape[0]), "queries": cfg["num_query"],
                      "layers": cfg["num_layers"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
