#!/usr/bin/python3
"""Generate one deterministic test case (random weights, inputs and the golden outputs).

usage:
  /usr/bin/python3 tests/reference/make_case.py --config CFG.json --rig RIG.json|random \
      --out DIR --seed N [--dtype fp32|fp16|bf16] [--format pth|safetensors] \
      [--independent-heads] [--no-golden] [--input-size H W] \
      [--motion-form cur_from_past|past_matrix|past_quat] [--dt-form list|scalar] [--fp64-check]
      [--calib-frames N]

writes into DIR:
  checkpoint.pth | checkpoint.safetensors   mmcv-style checkpoint, official key layout
  features.npy                              float32 [cameras, C, H, W]
  prev_features.npy, motion.json            2-frame configs only
  rig.json                                  with --rig random
  golden/key_pos.npy query_pos.npy layer_out.npy head_cls.npy head_box.npy dets.json
  case.json                                 what was made, from what, and tensor statistics
  calib/features_I.npy (prev_features_I.npy, motion_I.json)
                                            --calib-frames: N more frames for int8 calibration,
                                            from their own random stream (distinct from the
                                            test frame, same distribution)

The golden outputs are computed by vedet_ref.py from the checkpoint as written (so fp16/bf16
weights are the rounded ones, upcast to float32).

Random weights: torch's default init, then made non-degenerate on this case's inputs, layer by
layer (calibrate_): each head of a query attends to 1/8 of the tokens (cross) or 1/4 of the
queries (self) by participation ratio, with query-specific preferences (the common part of q
is removed); attention and FFN outputs get an RMS comparable to the residual stream's; the PE
outputs RMS 1; LayerNorm affine parameters and attention biases are random (a swapped
weight/bias is caught); the class logits have std 2 and mean -3, the box code a plausible
spread (sizes around car size). --fp64-check records in case.json how far the float32 golden is
from a float64 evaluation (about 1e-5 max|diff|/RMS for the shipped configurations).
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import perf_env  # noqa: E402,F401  (before torch: OpenBLAS kernel choice, malloc settings)

import argparse
import json
import math
import time
from collections import OrderedDict

import numpy as np
import torch
import torch.nn.functional as F

import vedet_ref as ref                       # noqa: E402
from checkpoint_io import save_safetensors   # noqa: E402

CAMERA_NAMES = ["CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT"]
DTYPES = {"fp32": torch.float32, "fp16": torch.float16, "bf16": torch.bfloat16}


# ----------------------------------------------------------------------------------------------
# Small geometry helpers (standard conventions, independent of the released code's quaternion rule)
# ----------------------------------------------------------------------------------------------

def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def quaternion_from_rotation(R):
    """Shepperd's method: a unit quaternion (w, x, y, z) of R, any sign."""
    tr = np.trace(R)
    if tr > 0:
        s = 2 * math.sqrt(1 + tr)
        q = [s / 4, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2 * math.sqrt(1 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, s / 4, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2 * math.sqrt(1 - R[0, 0] + R[1, 1] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, s / 4, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2 * math.sqrt(1 - R[0, 0] - R[1, 1] + R[2, 2])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, s / 4]
    q = np.array(q)
    return q / np.linalg.norm(q)


def random_rig(rng, input_size, seed):
    """Six cameras around the car, nuScenes-like: camera x right, y down, z forward."""
    cam_to_lidar_axes = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=np.float64)
    yaws = [0, -55, 55, 180, 110, -110]
    cameras = []
    for i, (name, yaw) in enumerate(zip(CAMERA_NAMES, yaws)):
        yaw = math.radians(yaw + rng.uniform(-3, 3))
        R = rot_z(yaw) @ rot_y(math.radians(rng.uniform(-2, 2))) @ rot_x(math.radians(rng.uniform(-2, 2))) \
            @ cam_to_lidar_axes
        q = quaternion_from_rotation(R) * (1 if rng.random() < 0.5 else -1)   # either sign
        radius = rng.uniform(0.5, 1.5)
        t = [radius * math.cos(yaw), radius * math.sin(yaw), rng.uniform(-0.4, -0.2)]
        f = rng.uniform(790, 810) if name == "CAM_BACK" else rng.uniform(1250, 1270)
        K = [[f, 0.0, 800 + rng.normal(0, 15)], [0.0, f, 470 + rng.normal(0, 20)], [0.0, 0.0, 1.0]]
        cameras.append({"name": name, "intrinsic": K,
                        "cam2lidar": {"rotation_wxyz": q.tolist(), "translation": t}})
    return {"name": f"random-seed{seed}", "original_size": [900, 1600], "input_size": list(input_size),
            "pad_divisor": 32, "cameras": cameras}


def random_motion(rng, rig, form, dt_form):
    """A small ego motion: a few degrees of yaw, 1-3 m of translation, dt around 0.5 s."""
    T = np.eye(4)
    T[:3, :3] = rot_z(math.radians(rng.uniform(-4, 4))) @ rot_y(math.radians(rng.uniform(-0.3, 0.3))) \
        @ rot_x(math.radians(rng.uniform(-0.3, 0.3)))
    T[:3, 3] = [-rng.uniform(1, 3), rng.uniform(-0.5, 0.5), rng.uniform(-0.05, 0.05)]
    dt = [0.5 + rng.uniform(-0.02, 0.02) for _ in range(rig.num_cameras)]
    motion = {}
    if form == "cur_from_past":
        motion["cur_from_past"] = T.tolist()
    else:
        # Per-camera poses: each camera's motion scaled to its own dt (constant velocity).
        past = []
        for E, dti in zip(rig.E, dt):
            Ti = np.eye(4)
            Ti[:3, :3] = T[:3, :3]
            Ti[:3, 3] = T[:3, 3] * dti / np.mean(dt)
            P = Ti @ E
            if form == "past_matrix":
                past.append({"matrix": P.tolist()})
            else:
                past.append({"rotation_wxyz": quaternion_from_rotation(P[:3, :3]).tolist(),
                             "translation": P[:3, 3].tolist()})
        motion["past_cam2lidar"] = past
    motion["dt"] = float(np.mean(dt)) if dt_form == "scalar" else dt
    return motion


# ----------------------------------------------------------------------------------------------
# Random, non-degenerate weights
# ----------------------------------------------------------------------------------------------

def spread(y):
    """Std across rows (queries / tokens) of the centred values."""
    return (y - y.mean(0, keepdim=True)).pow(2).mean().sqrt().item()


@torch.no_grad()
def randomize_(head):
    """Random values where torch's default init gives constants (LayerNorm 1/0, MHA biases 0)."""
    for module in head.modules():
        if isinstance(module, torch.nn.LayerNorm):
            module.weight.copy_(1 + 0.1 * torch.randn_like(module.weight))
            module.bias.copy_(0.1 * torch.randn_like(module.bias))
        if isinstance(module, torch.nn.MultiheadAttention):
            module.in_proj_bias.copy_(0.1 * torch.randn_like(module.in_proj_bias))
            module.out_proj.bias.copy_(0.1 * torch.randn_like(module.out_proj.bias))
    head.query_points.copy_(0.05 + 0.9 * torch.rand_like(head.query_points))


# Targets of the calibration. Attention: the median participation ratio 1/sum(p^2) (how many
# keys a head of a query effectively attends to) is a share of the keys. Sharper attention
# needs larger scores, and the float32 rounding of the keys then moves the softmax more: with
# these shares the float32 golden stays within ~1e-5 (max|diff| / RMS) of a float64
# evaluation for the shipped configurations (make_case --fp64-check records the figure),
# a margin of ~10 under compare.py's default rtol of 1e-4. Sublayer outputs are scaled to an
# RMS comparable to the residual stream's (LayerNorm output, RMS ~1).
SELF_NEFF_SHARE = 1 / 4
CROSS_NEFF_SHARE = 1 / 8
SELF_OUT_RMS = 0.5       # self-attention averages the queries' content: partly a common offset
SUBLAYER_OUT_RMS = 1.0


def rms(y):
    return y.pow(2).mean().sqrt().item()


@torch.no_grad()
def tune_attention_(mha, query, key, value, mask, n_eff_target, out_rms_target, sample):
    """Scale the q and k projections so the median participation ratio over (head, query) is
    n_eff_target, then the output projection so the output (without bias) has RMS
    out_rms_target. Measured on a sample of queries. Returns the achieved median."""
    C, h = mha.embed_dim, mha.num_heads
    d = C // h
    W, b = mha.in_proj_weight, mha.in_proj_bias
    qs = query[sample]
    # A part of q common to all queries would give every query the same preferred keys;
    # the query bias removes it, so attention is query-specific.
    b[:C] -= F.linear(qs, W[:C], b[:C]).mean(0)
    q = F.linear(qs, W[:C], b[:C]).view(len(qs), h, d).transpose(0, 1)
    k = F.linear(key, W[C:2 * C], b[C:2 * C]).view(len(key), h, d).transpose(0, 1)
    v = F.linear(value, W[2 * C:], b[2 * C:]).view(len(value), h, d).transpose(0, 1)
    s = q @ k.transpose(1, 2) / math.sqrt(d)
    if mask is not None:
        s = s.masked_fill(mask[None, None, :], float("-inf"))

    def n_eff(log_f2):
        p = torch.softmax(s * math.exp(log_f2), dim=-1)
        return (1.0 / (p * p).sum(-1)).median().item()

    lo, hi = math.log(1 / 64), math.log(64)        # scaling q and k by f scales scores by f^2
    for _ in range(16):
        mid = 0.5 * (lo + hi)
        if n_eff(mid) > n_eff_target:
            lo = mid
        else:
            hi = mid
    log_f2 = 0.5 * (lo + hi)
    f = math.exp(0.5 * log_f2)
    W[:2 * C] *= f
    b[:2 * C] *= f
    p = torch.softmax(s * math.exp(log_f2), dim=-1)
    a = (p @ v).transpose(0, 1).reshape(len(qs), C)
    # The value bias passes through the softmax average unchanged (the same for every query),
    # so amplifying the output projection would turn it into a large common offset: keep its
    # contribution W_o b_v as small as it was.
    current = rms(F.linear(a - b[2 * C:], mha.out_proj.weight))
    if current > 1e-6:      # layer 0 self-attention: the value x is 0 for every query
        mha.out_proj.weight *= out_rms_target / current
        b[2 * C:] /= out_rms_target / current
    return n_eff(log_f2)


@torch.no_grad()
def tune_heads_(cls_head, reg_head, o):
    """Class logits: std 2 across queries, mean -3. Box code: a plausible spread per channel."""
    lin = cls_head[0]
    lin.weight *= 2.0 / spread(F.linear(o, lin.weight))
    lin.bias.copy_(-3.0 - F.linear(o, lin.weight).mean(0) + 0.3 * torch.randn_like(lin.bias))
    last = reg_head[-1]
    hidden = reg_head[:-1](o)
    y = F.linear(hidden, last.weight)
    #                 cx   cy   log w       log l       cz   log h       sin  cos  vx   vy
    target_std = torch.tensor([0.5, 0.5, 0.2, 0.2, 0.4, 0.2, 1.0, 1.0, 0.3, 0.3])
    target_mean = torch.tensor([0.0, 0.0, math.log(1.9), math.log(4.3), 0.0, math.log(1.6), 0.0, 0.0, 0.0, 0.0])
    std = (y - y.mean(0)).pow(2).mean(0).sqrt()
    last.weight *= (target_std / std)[:, None]
    last.bias.copy_(target_mean - F.linear(hidden, last.weight).mean(0))


@torch.no_grad()
def calibrate_(head, inputs, independent_heads):
    """Make the random model non-degenerate, layer by layer, on this case's inputs."""
    memory, enc, mask = inputs["memory"], inputs["token_encoding"], inputs["key_padding_mask"]
    report = {}
    step = max(1, len(enc) // 8192)
    for mlp, x in ((head.input_ray_encoding.mlp, enc[::step]), (head.output_det_encoding.mlp, None)):
        if x is None:
            x = ref.fourier_encode(ref.query_geometry(head.query_points.double().numpy()), head.bands, head.f_max)
        scale = rms(mlp(x))                               # PE output RMS 1
        mlp[-1].weight /= scale
        mlp[-1].bias /= scale
    key_pos = head.input_ray_encoding(enc)
    query_pos = head.query_pos()
    key = memory + key_pos
    M = len(query_pos)
    x = torch.zeros_like(query_pos)
    some_queries = torch.linspace(0, M - 1, min(M, 32)).round().long()
    n_valid = int((~mask).sum())
    decoder = head.det_transformer.det_decoders
    outputs = []
    for l, layer in enumerate(decoder.layers):
        q = x + query_pos
        report[f"layer{l}.self_n_eff"] = tune_attention_(
            layer.attentions[0].attn, q, q, x, None, max(2.0, M * SELF_NEFF_SHARE), SELF_OUT_RMS, some_queries)
        x = layer.norms[0](x + layer.attentions[0](q, q, x))
        report[f"layer{l}.cross_n_eff"] = tune_attention_(
            layer.attentions[1].attn, x + query_pos, key, memory, mask, max(2.0, n_valid * CROSS_NEFF_SHARE),
            SUBLAYER_OUT_RMS, some_queries)
        x = layer.norms[1](x + layer.attentions[1](x + query_pos, key, memory, mask))
        ffn_out = layer.ffns[0].layers[1]
        ffn_out.weight *= SUBLAYER_OUT_RMS / rms(F.linear(layer.ffns[0].layers[0](x), ffn_out.weight))
        x = layer.norms[2](x + layer.ffns[0](x))
        outputs.append(decoder.post_norm(x))
        if independent_heads:
            tune_heads_(head.cls_branch[l], head.reg_branch[l], outputs[-1])
    if not independent_heads:      # one head for all layers: tuned on all layers' outputs
        tune_heads_(head.cls_branch[0], head.reg_branch[0], torch.cat(outputs))
    return report


# ----------------------------------------------------------------------------------------------
# The checkpoint
# ----------------------------------------------------------------------------------------------

def checkpoint_state_dict(model, cfg, dtype):
    """OrderedDict like mmcv's: a few backbone / neck tensors, then the decoder head. Floating
    tensors in `dtype`; tensors shared in the model (the heads) stay shared."""
    C = cfg["embed_dims"]
    sd = OrderedDict()
    sd["img_backbone.stem.stem_1/conv.weight"] = 0.1 * torch.randn(8, 3, 3, 3)
    sd["img_backbone.stem.stem_1/norm.weight"] = 1 + 0.1 * torch.randn(8)
    sd["img_backbone.stem.stem_1/norm.bias"] = 0.1 * torch.randn(8)
    sd["img_backbone.stem.stem_1/norm.running_mean"] = 0.1 * torch.randn(8)
    sd["img_backbone.stem.stem_1/norm.running_var"] = 0.5 + torch.rand(8)
    sd["img_backbone.stem.stem_1/norm.num_batches_tracked"] = torch.tensor(84000, dtype=torch.int64)
    sd["img_neck.lateral_convs.0.conv.weight"] = 0.1 * torch.randn(C, 8, 1, 1)
    sd["img_neck.lateral_convs.0.conv.bias"] = 0.1 * torch.randn(C)
    head_sd = model.state_dict()
    converted = {}
    for key, t in head_sd.items():
        ident = (t.data_ptr(), tuple(t.shape), tuple(t.stride()))
        if ident not in converted:
            converted[ident] = t.to(dtype) if t.is_floating_point() else t
        sd[key] = converted[ident]
    for key in list(sd):
        if not key.startswith("pts_bbox_head.") and sd[key].is_floating_point():
            sd[key] = sd[key].to(dtype)
    # mmcv keeps the module versions of state_dict() in _metadata; so do we.
    metadata = OrderedDict((k, v) for k, v in head_sd._metadata.items())
    for k in ("img_backbone", "img_backbone.stem", "img_neck", "img_neck.lateral_convs"):
        metadata[k] = {"version": 1}
    sd._metadata = metadata
    return sd


def save_checkpoint(sd, path, fmt, cfg, seed):
    if fmt == "safetensors":
        save_safetensors(sd, path, metadata={"format": "pt", "source": "vedet-rt tests/reference/make_case.py",
                                             "seed": seed})
        return
    meta = {"mmdet_version": "2.24.1", "mmdet3d_version": "1.0.0rc4", "mmcv_version": "1.5.0",
            "CLASSES": tuple(cfg["classes"]), "epoch": 24, "iter": 84000,
            "time": "Sat Jan  7 03:14:15 2023", "seed": seed,
            "config": "# generated by vedet-rt tests/reference/make_case.py\n" + json.dumps(cfg),
            "hook_msgs": {"last_ckpt": f"work_dirs/{cfg['name']}/epoch_24.pth"}}
    optimizer = {"state": {}, "param_groups": [
        {"lr": 2e-4, "betas": (0.9, 0.999), "eps": 1e-8, "weight_decay": 0.01, "amsgrad": False,
         "initial_lr": 2e-4, "params": list(range(len(sd)))}]}
    torch.save({"meta": meta, "state_dict": sd, "optimizer": optimizer}, path)


# ----------------------------------------------------------------------------------------------

def float64_figures(model, cfg, inputs, tensors):
    """max|golden - float64| / RMS(float64) per tensor (head_box: the worst code channel)."""
    t64, _ = ref.run_reference(model.double(), cfg, ref.inputs_in_float64(inputs, cfg))
    model.float()
    figures = {}
    for name, g in tensors.items():
        e = t64[name]
        if name == "head_box":
            figures[name] = max(float(np.abs(g[..., c] - e[..., c]).max() / np.sqrt(np.mean(e[..., c] ** 2)))
                                for c in range(e.shape[-1]))
        else:
            figures[name] = float(np.abs(g - e).max() / np.sqrt(np.mean(e ** 2)))
    return figures


def tensor_stats(tensors, cfg):
    stats = {}
    for name, t in tensors.items():
        flat = t.reshape(-1, t.shape[-1])
        stats[name] = {"shape": list(t.shape), "rms": float(np.sqrt(np.mean(t.astype(np.float64) ** 2))),
                       "spread_across_rows": float(np.sqrt(np.mean((flat - flat.mean(0)) ** 2)))}
    last = tensors["head_cls"][-1]
    stats["last_layer_logit_std"] = float(last.std())
    stats["head_box_channel_rms"] = [float(v) for v in np.sqrt(np.mean(tensors["head_box"][-1].astype(np.float64) ** 2, 0))]
    return stats


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", required=True)
    p.add_argument("--rig", required=True, help="rig JSON, or 'random'")
    p.add_argument("--out", required=True)
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--dtype", choices=sorted(DTYPES), default="fp32")
    p.add_argument("--format", choices=["pth", "safetensors"], default="pth")
    p.add_argument("--independent-heads", action="store_true")
    p.add_argument("--no-golden", action="store_true")
    p.add_argument("--input-size", type=int, nargs=2, default=[640, 1600], metavar=("H", "W"),
                   help="input size of a random rig (default 640 1600)")
    p.add_argument("--motion-form", choices=["cur_from_past", "past_matrix", "past_quat"], default="cur_from_past")
    p.add_argument("--dt-form", choices=["list", "scalar"], default="list")
    p.add_argument("--fp64-check", action="store_true",
                   help="also evaluate the model in float64 and record in case.json how far the float32 "
                        "golden is from it (the noise floor any float32 implementation shares)")
    p.add_argument("--threads", type=int, default=os.cpu_count())
    p.add_argument("--calib-frames", type=int, default=0)
    a = p.parse_args(argv)

    t0 = time.time()
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    rng = np.random.default_rng(a.seed)
    os.makedirs(a.out, exist_ok=True)
    cfg = ref.load_config(a.config)

    if a.rig == "random":
        rig_path = os.path.join(a.out, "rig.json")
        with open(rig_path, "w") as f:
            json.dump(random_rig(rng, a.input_size, a.seed), f, indent=1)
    else:
        rig_path = a.rig
    rig = ref.Rig(rig_path)
    H, W = rig.feature_size(cfg)
    shape = (rig.num_cameras, cfg["embed_dims"], H, W)

    files = {"rig": os.path.abspath(rig_path)}
    features = rng.standard_normal(shape, dtype=np.float32)
    np.save(os.path.join(a.out, "features.npy"), features)
    files["features"] = "features.npy"
    prev_features = motion = None
    if cfg["frames"] == 2:
        prev_features = rng.standard_normal(shape, dtype=np.float32)
        motion = random_motion(rng, rig, a.motion_form, a.dt_form)
        np.save(os.path.join(a.out, "prev_features.npy"), prev_features)
        with open(os.path.join(a.out, "motion.json"), "w") as f:
            json.dump(motion, f, indent=1)
        files["prev_features"], files["motion"] = "prev_features.npy", "motion.json"
    inputs = ref.decoder_inputs(cfg, rig, features, prev_features, motion)

    if a.calib_frames:
        cdir = os.path.join(a.out, "calib")
        os.makedirs(cdir, exist_ok=True)
        crng = np.random.default_rng([a.seed, 0xCA11B])
        for i in range(a.calib_frames):
            np.save(os.path.join(cdir, f"features_{i}.npy"), crng.standard_normal(shape, dtype=np.float32))
            if cfg["frames"] == 2:
                np.save(os.path.join(cdir, f"prev_features_{i}.npy"),
                        crng.standard_normal(shape, dtype=np.float32))
                with open(os.path.join(cdir, f"motion_{i}.json"), "w") as f:
                    json.dump(random_motion(crng, rig, a.motion_form, a.dt_form), f, indent=1)
        files["calib"] = {"frames": a.calib_frames, "dir": "calib"}

    model = ref.VEDet(cfg, independent_heads=a.independent_heads).eval()
    randomize_(model.pts_bbox_head)
    calibration = calibrate_(model.pts_bbox_head, inputs, a.independent_heads)
    sd = checkpoint_state_dict(model, cfg, DTYPES[a.dtype])
    ckpt_name = "checkpoint." + a.format
    save_checkpoint(sd, os.path.join(a.out, ckpt_name), a.format, cfg, a.seed)
    files["checkpoint"] = ckpt_name
    t_weights = time.time() - t0

    case = {"config": os.path.abspath(a.config), "rig": os.path.abspath(rig_path), "seed": a.seed,
            "dtype": a.dtype, "format": a.format, "independent_heads": a.independent_heads,
            "motion_form": a.motion_form if motion else None, "dt_form": a.dt_form if motion else None,
            "mean_dt": inputs["mean_dt"], "feature_size": [H, W], "tokens": int(len(inputs["memory"])),
            "masked_tokens": int(inputs["key_padding_mask"].sum()), "files": files,
            "calibration_median_participation": calibration,
            "command": " ".join(["/usr/bin/python3", "tests/reference/make_case.py"] + (argv or sys.argv[1:]))}

    if not a.no_golden:
        # The golden outputs come from the checkpoint as written (rounded weights for fp16/bf16).
        golden_model = ref.load_model(os.path.join(a.out, ckpt_name), cfg)
        tensors, dets = ref.run_reference(golden_model, cfg, inputs)
        gdir = os.path.join(a.out, "golden")
        ref.write_outputs(tensors, dets, gdir, os.path.join(gdir, "dets.json"))
        files["golden"] = {k: "golden/" + k + ".npy" for k in tensors}
        files["golden"]["dets"] = "golden/dets.json"
        case["stats"] = tensor_stats(tensors, cfg)
        case["detections"] = len(dets)
        case["score_range"] = [dets[-1]["score"], dets[0]["score"]] if dets else None
        if a.fp64_check:
            case["float32_vs_float64"] = float64_figures(golden_model, cfg, inputs, tensors)
    case["seconds"] = {"weights_and_checkpoint": round(t_weights, 2), "total": round(time.time() - t0, 2)}
    with open(os.path.join(a.out, "case.json"), "w") as f:
        json.dump(case, f, indent=1)
    print(f"case {a.out}: {cfg['name']}, {case['tokens']} tokens ({case['masked_tokens']} masked), "
          f"{case.get('detections', 0)} detections, {case['seconds']['total']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
