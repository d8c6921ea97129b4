#!/usr/bin/python3
"""Train a small VEDet on the synthetic scenes of generate.py (CPU, ~40 min on 2 busy cores).

Model: a small ResNet-like image backbone (`img_backbone`, strides 2..32) and an FPN-like neck
(`img_neck`, strides 8/16/32 merged at stride 16, `embed_dims` channels), then the VEDet head
of tests/reference/vedet_ref.py (`pts_bbox_head`: the very modules the reference and the C++
checkpoint reader use, so the saved state_dict has the official key layout). The head's forward
is re-written here batched (same modules, same arithmetic; checked against vedet_ref's
unbatched forward by `--selftest`) and with differentiable query points.

Loss as the released VEDet head: per decoder layer (auxiliary losses on every layer) a
Hungarian matching (scipy linear_sum_assignment) with cost 2 * focal classification cost +
0.25 * the loss's weighted L1 of the box code (the released assigner's align_with_loss; with
--legacy-match the unweighted L1 of the first 8 channels), then sigmoid focal loss (alpha 0.25,
gamma 2, weight 2) over all queries and L1 box loss (weight 0.25, code weights 1 x 8 and 0.2 for
velocity) on the matched ones, both normalised by the number of GT boxes. The box code is the
one the head predicts: cx, cy (metres, after the reference correction), log w, log l, cz
(metres, the box centre), log h, sin yaw, cos yaw, vx, vy; a 2-frame model's velocity channels
divided by mean_dt (the released with_time), so the loss is in m/s.

--frames 2 (the default): the current frame and the one 0.5 s earlier (generate.py's past
frame), 12 "cameras" of tokens, the past cameras moved into the current lidar frame as the
motion JSON says (vedet_ref.decoder_inputs: exactly what the C++ paths read).
--virtual-views V: viewpoint-equivariance training as the released code does it (V = 2 in its
configuration): per sample V virtual frames (a rotation about the vertical by pi * U(-1, 1), a
translation in [-0.6, 0.6] x [-1, 1] x [-0.3, 0] m); the learned queries are also decoded in
each, their points moved into that frame and their geometry carrying its pose (quaternion,
translation) instead of the identity, in self-attention blocks of their own; their boxes (the
GT moved into the frame) enter the matching and the loss with code weights 0.2 (velocity
0.04); only the ego view's classification is used. Inference decodes the ego view alone: the
checkpoint has the released layout (code_weights of 10 (V + 1) entries).

Two stages. 1 (joint, --steps): backbone, neck and head on frames rendered on the fly by a
DataLoader worker (frame i from seed TRAIN_SEED_BASE + i; validation / calibration seeds are
far below, see SEEDS), plus a training-only dense head on the image features (AuxDenseHead:
heatmap of projected box centres, depth, size, relative yaw; not saved) for a direct backbone
signal; lr warm-up then constant. 2 (decoder, --decoder-steps): backbone and neck frozen in
eval mode, their features of --cache-frames further training frames cached, the head trained
on them; cosine decay. AdamW, gradient clipping. Optional (off by default, tried and found
worse): denoising queries (--dn-groups) and a cell-offset auxiliary target (--aux-offset).
The full training state is saved to --work every --save-minutes (atomic rename); --resume
continues from it; the end of stage 1 is kept (train_state_stage1.pth, --resume-stage2).

usage:
  /usr/bin/python3 models/synthetic/train.py --selftest
  nohup nice -n 10 /usr/bin/python3 models/synthetic/train.py --steps 1000 --cache-frames 3000 \
      --decoder-steps 6000 --dn-groups 0 --threads 1 --work /tmp/vedet-syn-train \
      --out models/synthetic > /tmp/vedet-syn-train.log 2>&1 &
  (same command with --resume after an interruption; these are also the defaults)

writes into --out: checkpoint.pth (mmcv-style dict: meta, state_dict, optimizer param groups;
img_backbone.*, img_neck.*, pts_bbox_head.*) and vedet_synthetic.json (the configuration).
"""

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(REPO, "tests", "reference"))
sys.path.insert(0, HERE)
import perf_env  # noqa: E402,F401  (before torch)

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from collections import OrderedDict  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402
from torch import nn  # noqa: E402
from scipy.optimize import linear_sum_assignment  # noqa: E402

import vedet_ref as ref  # noqa: E402
from make_case import checkpoint_state_dict  # noqa: E402
import generate as gen  # noqa: E402

# Seeds: disjoint ranges. Validation 1000..1999 (the committed set: 1000..1000+N-1), calibration
# 2000..2999, a larger evaluation set 3000..3999 (export_val.py --eval-frames, not committed),
# training frames TRAIN_SEED_BASE + i.
SEEDS = {"val": 1000, "calib": 2000, "eval": 3000}
TRAIN_SEED_BASE = 1_000_000

CONFIG = OrderedDict([
    ("name", "vedet_synthetic"),
    ("embed_dims", 64), ("num_layers", 3), ("num_heads", 2), ("ffn_dims", 256),
    ("num_query", 300),
    ("classes", gen.CLASSES),
    ("fourier_bands", 32), ("max_frequency", 8),
    ("pe_hidden_dims", [256]), ("reg_hidden_dims", [128, 128]),
    ("pc_range", [-51.2, -51.2, -5.0, 51.2, 51.2, 3.0]),
    ("post_center_range", [-61.2, -61.2, -10.0, 61.2, 61.2, 10.0]),
    ("max_num", 300),
    ("frames", 1), ("time_range", 3.0),
    ("feature_stride", 16),
])

PIXEL_MEAN, PIXEL_STD = 128.0, 64.0       # uint8 BGR -> network input; padding is 0 afterwards
PIXEL_MEAN_INT, PIXEL_STD_INT = int(PIXEL_MEAN), int(PIXEL_STD)   # as the configuration writes them
BACKBONE_WIDTHS = (24, 32, 64, 128, 160)


def write_config(path, cfg=CONFIG):
    """models/*.json style: one key (or short group) per line."""
    c = dict(cfg)
    j = lambda v: json.dumps(v)  # noqa: E731
    text = ("{\n"
            f'  "name": {j(c["name"])},\n'
            f'  "embed_dims": {c["embed_dims"]}, "num_layers": {c["num_layers"]}, '
            f'"num_heads": {c["num_heads"]}, "ffn_dims": {c["ffn_dims"]},\n'
            f'  "num_query": {c["num_query"]},\n'
            f'  "classes": {j(c["classes"][:5])[:-1]},\n'
            f'              {j(c["classes"][5:])[1:]},\n'
            f'  "fourier_bands": {c["fourier_bands"]}, "max_frequency": {c["max_frequency"]},\n'
            f'  "pe_hidden_dims": {j(c["pe_hidden_dims"])}, "reg_hidden_dims": {j(c["reg_hidden_dims"])},\n'
            f'  "pc_range": {j(c["pc_range"])},\n'
            f'  "post_center_range": {j(c["post_center_range"])},\n'
            f'  "max_num": {c["max_num"]},\n'
            f'  "frames": {c["frames"]}, "time_range": {c["time_range"]},\n'
            f'  "feature_stride": {c["feature_stride"]},\n'
            '  "box_yaw": "heading",\n'
            f'  "backbone": {{"kind": "synthetic", "widths": {j(list(BACKBONE_WIDTHS))},\n'
            f'               "mean": {j([PIXEL_MEAN_INT] * 3)}, "std": {j([PIXEL_STD_INT] * 3)}, '
            '"channel_order": "bgr"}' +
            (f',\n  "synthetic_scenes": {j(c["synthetic_scenes"])}' if "synthetic_scenes" in c else "") +
            "\n}\n")
    parsed = json.loads(text)
    assert {k: parsed[k] for k in c} == json.loads(json.dumps(c))
    with open(path, "w") as f:
        f.write(text)


# ----------------------------------------------------------------------------------------------
# Image backbone and neck
# ----------------------------------------------------------------------------------------------

class ConvBN(nn.Sequential):
    def __init__(self, cin, cout, stride=1, k=3, relu=True):
        layers = [nn.Conv2d(cin, cout, k, stride, k // 2, bias=False), nn.BatchNorm2d(cout)]
        if relu:
            layers.append(nn.ReLU(inplace=True))
        super().__init__(*layers)


class BasicBlock(nn.Module):
    def __init__(self, ch):
        super().__init__()
        self.conv1 = ConvBN(ch, ch)
        self.conv2 = ConvBN(ch, ch, relu=False)

    def forward(self, x):
        return F.relu(x + self.conv2(self.conv1(x)))


class Backbone(nn.Module):
    """stem /2, then four strided stages to /4, /8, /16, /32."""

    def __init__(self, widths=BACKBONE_WIDTHS):
        super().__init__()
        self.stem = ConvBN(3, widths[0], 2)
        # /4: the strided conv only (the high-resolution block would cost a fifth of the
        # backbone); /8, /16, /32: strided conv + residual block.
        self.stages = nn.ModuleList(
            nn.Sequential(ConvBN(widths[i], widths[i + 1], 2), *([BasicBlock(widths[i + 1])] if i else []))
            for i in range(4))
        self.widths = widths

    def forward(self, x):
        x = self.stem(x)
        outs = []
        for stage in self.stages:
            x = stage(x)
            outs.append(x)
        return outs[1:]          # strides 8, 16, 32


class Neck(nn.Module):
    """FPN-like merge at stride 16: lateral 1x1 of /16, upsampled lateral of /32, strided 3x3 of
    /8, summed, then a 3x3 output conv to embed_dims channels."""

    def __init__(self, in_widths, out_ch):
        super().__init__()
        c8, c16, c32 = in_widths
        self.down_convs = nn.ModuleList([nn.Conv2d(c8, out_ch, 3, 2, 1)])
        self.lateral_convs = nn.ModuleList([nn.Conv2d(c16, out_ch, 1), nn.Conv2d(c32, out_ch, 1)])
        self.fpn_convs = nn.ModuleList([nn.Conv2d(out_ch, out_ch, 3, 1, 1)])

    def forward(self, feats):
        f8, f16, f32 = feats
        x = self.lateral_convs[0](f16)
        x = x + F.interpolate(self.lateral_convs[1](f32), size=x.shape[-2:], mode="nearest")
        x = x + self.down_convs[0](f8)
        return self.fpn_convs[0](F.relu(x))


class AuxDenseHead(nn.Module):
    """Training only (not in the checkpoint): per feature cell a class heatmap of the projected
    box centres (CenterNet-style focal loss) and, at the centre cells, the box as one camera
    sees it (log depth, log w, log l, log h, sin and cos of the yaw relative to the viewing
    ray, offset of the centre within the cell). Gives the image backbone a direct signal from the first step on; the decoder never
    sees this head."""

    def __init__(self, ch, num_classes, n_box, hidden=64):
        super().__init__()
        self.body = nn.Sequential(nn.Conv2d(ch, hidden, 3, 1, 1), nn.ReLU(inplace=True))
        self.heat = nn.Conv2d(hidden, num_classes, 1)
        self.box = nn.Conv2d(hidden, n_box, 1)
        nn.init.constant_(self.heat.bias, -math.log((1 - 0.01) / 0.01))

    def forward(self, feats):
        h = self.body(feats)
        return self.heat(h), self.box(h)


# Auxiliary box channels: log z, log w, log l, log h, sin a, cos a [, du, dv with --aux-offset]
# [, sin yaw, cos yaw with --aux-ego]; with --aux-ego two more output channels, the ray map.
AUX_BOX_WEIGHTS = torch.tensor([1.0, 0.5, 0.5, 0.5, 0.5, 0.5, 1.0, 1.0, 1.0, 1.0])
AUX_RAY_WEIGHT = 0.5


def aux_channels(offset=False, ego=False):
    """Output channels of the auxiliary box branch: the peak channels, plus the ray map's 2."""
    return 6 + 2 * offset + 4 * ego


def ray_azimuth_map(rig, feature_size, stride):
    """[cams, 2, H, W]: sin and cos of the lidar-frame azimuth of the ray through each feature
    cell's centre (what a token must know to turn a camera-relative heading into the ego
    frame's)."""
    H, W = feature_size
    out = np.zeros((rig.num_cameras, 2, H, W), np.float32)
    v, u = np.meshgrid((np.arange(H) + 0.5) * stride, (np.arange(W) + 0.5) * stride, indexing="ij")
    pix = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3)
    for ci, (Kc, E) in enumerate(zip(rig.K, rig.E)):
        d = (pix @ np.linalg.inv(Kc).T) @ E[:3, :3].T
        phi = np.arctan2(d[:, 1], d[:, 0]).reshape(H, W)
        out[ci, 0], out[ci, 1] = np.sin(phi), np.cos(phi)
    return out


def dense_targets(gt, rig, feature_size, stride, offset=False, ego=False):
    """Per camera: heatmap [cams, K, H, W] (Gaussian around the cell of each projected box
    centre, 1 at that cell); the centre cells as [n, 10 (+2 +2)] rows (cam, row, col, class,
    log z, log w, log l, log h, sin a, cos a [, du, dv] [, sin yaw, cos yaw]), a = yaw - azimuth
    of the ray to the box, (du, dv) (only with offset) the projected centre's offset from the
    cell centre in cells, yaw (only with ego) the lidar-frame heading."""
    H, W = feature_size
    K = len(gen.CLASSES)
    heat = np.zeros((rig.num_cameras, K, H, W), np.float32)
    peaks = []
    rr, cc = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")
    H_in, W_in = rig.input_size
    for d in gt:
        k = gen.CLASSES.index(d["label"])
        w, l, h = d["size"]
        p = np.array([d["center"][0], d["center"][1], d["center"][2] + h / 2, 1.0])
        for ci, (Kc, E) in enumerate(zip(rig.K, rig.E)):
            pc = np.linalg.solve(E, p)[:3]
            if pc[2] < 0.5:
                continue
            u, v = Kc[0, 0] * pc[0] / pc[2] + Kc[0, 2], Kc[1, 1] * pc[1] / pc[2] + Kc[1, 2]
            if not (0 <= u < W_in and 0 <= v < H_in):
                continue
            r, c = int(v // stride), int(u // stride)
            extent = Kc[0, 0] * max(w, l) / pc[2] / stride          # rough size in cells
            sigma = max(0.5, extent / 6)
            g = np.exp(-((rr - r) ** 2 + (cc - c) ** 2) / (2 * sigma * sigma))
            heat[ci, k] = np.maximum(heat[ci, k], g)
            heat[ci, k, r, c] = 1.0
            alpha = d["yaw"] - math.atan2(p[1] - E[1, 3], p[0] - E[0, 3])
            row = (ci, r, c, k, math.log(pc[2]), math.log(w), math.log(l), math.log(h),
                   math.sin(alpha), math.cos(alpha))
            row = row + ((u / stride - c - 0.5, v / stride - r - 0.5) if offset else ())
            peaks.append(row + ((math.sin(d["yaw"]), math.cos(d["yaw"])) if ego else ()))
    return heat, np.array(peaks, np.float32).reshape(-1, 10 + 2 * offset + 2 * ego)


def dense_loss(heat_logits, box, heat_t, peaks, ray_t=None):
    """CenterNet focal loss (alpha 2, beta 4) over all cells, normalised by the number of peaks,
    plus the weighted L1 of the box channels at the peaks; with ray_t ([cams, 2, H, W], the
    last two box channels) also the L1 of the ray map at every cell."""
    ray_loss = 0.0
    if ray_t is not None:
        ray = box[:, -2:]
        box = box[:, :-2]
        reps = ray.shape[0] // ray_t.shape[0]
        ray_loss = AUX_RAY_WEIGHT * (ray - ray_t.repeat(reps, 1, 1, 1)).abs().sum(1).mean()
    p = heat_logits.sigmoid().clamp(1e-4, 1 - 1e-4)
    pos = heat_t.eq(1).float()
    pos_loss = -(p.log() * (1 - p).pow(2) * pos).sum()
    neg_loss = -((1 - p).log() * p.pow(2) * (1 - heat_t).pow(4) * (1 - pos)).sum()
    n = max(1.0, float(pos.sum()))
    loss_heat = (pos_loss + neg_loss) / n
    if len(peaks):
        idx = peaks[:, :3].long()
        pred = box[idx[:, 0], :, idx[:, 1], idx[:, 2]]
        loss_box = ((pred - peaks[:, 4:]).abs() * AUX_BOX_WEIGHTS[:pred.shape[1]]).sum(1).mean()
    else:
        loss_box = box.sum() * 0
    return loss_heat, loss_box + ray_loss


class SyntheticVEDet(nn.Module):
    """img_backbone + img_neck + pts_bbox_head (vedet_ref.VEDetHead, shared heads)."""

    def __init__(self, cfg):
        super().__init__()
        self.img_backbone = Backbone()
        self.img_neck = Neck(self.img_backbone.widths[2:], cfg["embed_dims"])
        self.pts_bbox_head = ref.VEDetHead(cfg)

    def image_features(self, images):
        """images [B*cams, 3, pad_h, pad_w] -> [B*cams, C, H, W] (the features .npy layout)."""
        return self.img_neck(self.img_backbone(images))


def prepare_images(images_u8, rig):
    """uint8 [..., cams, H_in, W_in, 3] -> float [N*cams, 3, pad_h, pad_w], padded with 0."""
    x = torch.from_numpy(np.ascontiguousarray(images_u8)).float()
    x = (x - PIXEL_MEAN) / PIXEL_STD
    x = x.reshape(-1, *x.shape[-3:]).permute(0, 3, 1, 2)
    pad_h, pad_w = rig.pad_size
    return F.pad(x, (0, pad_w - x.shape[-1], 0, pad_h - x.shape[-2]))


# ----------------------------------------------------------------------------------------------
# The head, batched (training): same modules and arithmetic as vedet_ref.VEDetHead.forward
# ----------------------------------------------------------------------------------------------

def encode_geometry(head, g, dtype=torch.float32):
    """gamma(g) of query geometry g [..., 10] in torch, differentiable (vedet_ref computes the
    same in float64 and rounds once; the difference is float32 rounding)."""
    f = torch.as_tensor(ref.fourier_frequencies(head.bands, head.f_max), dtype=g.dtype)
    A = math.pi * (g[..., :, None] * f).flatten(-2)
    return torch.cat([torch.sin(A), torch.cos(A)], -1).to(dtype)


def encode_points(head, q, dtype=torch.float32):
    """gamma([q, 1, 0 x 6]) of normalised points q [..., 3]: the ego view's query geometry
    (identity quaternion, zero translation)."""
    g = torch.cat([q, torch.ones_like(q[..., :1]), torch.zeros(*q.shape[:-1], ref.D0 - 4, dtype=q.dtype)], -1)
    return encode_geometry(head, g, dtype)


def query_encoding(head, dtype=torch.float32):
    return encode_points(head, head.query_points, dtype)


def head_forward_batched(head, memory, token_encoding, key_padding_mask, dn_points=None, dn_group=0,
                         view_geometry=None):
    """memory [B, N, C]; token_encoding [N, E] (one rig for the batch) or [B, N, E] (per sample:
    2-frame models, whose past cameras move); key_padding_mask [N] -> cls [L, B, Q, K], reg
    [L, B, Q, 10] (raw box code). Q = M learned queries, plus (training only) either denoising
    queries at dn_points [B, D, 3] (normalised) in groups of dn_group, or the queries of virtual
    views (viewpoint equivariance), view_geometry [B, V*M, 10]: the learned queries in each
    virtual view's frame with that view's pose. The learned (ego) queries cannot attend to the
    extra ones and the groups / views not to each other, so the ego queries compute exactly what
    they compute without them (the inference function)."""
    B = memory.shape[0]
    M = head.query_points.shape[0]
    key_pos = head.input_ray_encoding(token_encoding)
    if key_pos.dim() == 2:
        key_pos = key_pos[None]
    query_pos = head.output_det_encoding(query_encoding(head))[None].expand(B, -1, -1)
    attn_mask = None
    assert dn_points is None or view_geometry is None, "denoising and virtual views are exclusive"
    if dn_points is not None or view_geometry is not None:
        if dn_points is not None:
            extra = encode_points(head, dn_points)
            group = dn_group
        else:
            extra = encode_geometry(head, view_geometry)
            group = M
        query_pos = torch.cat([query_pos, head.output_det_encoding(extra)], 1)
        Q = query_pos.shape[1]
        attn_mask = torch.zeros(Q, Q, dtype=torch.bool)
        attn_mask[:M, M:] = True
        for s0 in range(M, Q, group):
            if view_geometry is not None:          # views are decoded independently (block mask)
                attn_mask[s0:s0 + group, :M] = True
            attn_mask[s0:s0 + group, M:s0] = True
            attn_mask[s0:s0 + group, s0 + group:] = True
    key = memory + key_pos
    mask = key_padding_mask[None].expand(B, -1)
    dec = head.det_transformer.det_decoders
    x = torch.zeros_like(query_pos)
    cls, reg = [], []
    for l, layer in enumerate(dec.layers):
        q = x + query_pos
        x = layer.norms[0](x + layer.attentions[0].attn(q, q, x, attn_mask=attn_mask, need_weights=False)[0])
        x = layer.norms[1](x + layer.attentions[1].attn(x + query_pos, key, memory, key_padding_mask=mask,
                                                         need_weights=False)[0])
        x = layer.norms[2](x + layer.ffns[0](x))
        o = dec.post_norm(x)
        cls.append(head.cls_branch[l](o))
        reg.append(head.reg_branch[l](o))
    return torch.stack(cls), torch.stack(reg)


def correct_boxes_batched(reg, points, pc_range, mean_dt=None):
    """ref.correct_boxes for a batch: reg [L, B, Q, 10] raw code; points [Q, 3] (shared) or
    [B, Q, 3] (per sample) normalised reference points; mean_dt None (single frame) or [B]
    (2 frames: the velocity channels are divided by it, as the released head does)."""
    box = reg.clone()
    logit = ref.inverse_sigmoid(points)
    if logit.dim() == 2:
        logit = logit[None]
    for code_index, axis in ((0, 0), (1, 1), (4, 2)):
        b = torch.sigmoid(reg[..., code_index] + logit[None, ..., axis])
        box[..., code_index] = b * (pc_range[axis + 3] - pc_range[axis]) + pc_range[axis]
    if mean_dt is not None:
        box[..., 8:10] = reg[..., 8:10] / mean_dt[None, :, None, None]
    return box


# Viewpoint equivariance (training only): virtual views as the released code samples them
# (ComputeMultiviewTargets.sample_virtual_cam, use_virtual=True): a rotation about the vertical
# by pi * U(-1, 1) and a translation uniform in these ranges (metres, lidar axes).
VIRTUAL_XYZ_RANGES = ((-0.6, 0.6), (-1.0, 1.0), (-0.3, 0.0))
VIRTUAL_WEIGHT = 0.2           # code weight of a virtual view's box (velocity: 0.2 of that)


def code_weights_for(views):
    """[1 x 8, 0.2 x 2] for the ego view, then per virtual view 0.2 x 8, 0.04 x 2 (the released
    2-view configuration's code_weights)."""
    w = [1.0] * 8 + [0.2] * 2
    for _ in range(views):
        w += [VIRTUAL_WEIGHT] * 8 + [0.2 * VIRTUAL_WEIGHT] * 2
    return torch.tensor(w)


def sample_virtual_views(rng, batch, views):
    """psi [B, V] (rotation about z), t [B, V, 3] (metres): each virtual frame's pose in the
    ego (lidar) frame, cam2lidar-like: p_lidar = R(psi) p_view + t."""
    psi = math.pi * rng.uniform(-1.0, 1.0, (batch, views))
    lo = np.array([r[0] for r in VIRTUAL_XYZ_RANGES])
    hi = np.array([r[1] for r in VIRTUAL_XYZ_RANGES])
    t = lo + (hi - lo) * rng.uniform(size=(batch, views, 3))
    return psi, t


def virtual_view_geometry(head, psi, t, pc_range):
    """The learned query points (differentiable) in every virtual frame, R^T (p - t),
    normalised as the released get_mtv_points_local does (divider + 1e-6), with the view's pose
    appended as its add_pose_info does: [q(3), quaternion of R^T (4, vedet_ref's rule), t (3,
    metres)]. Returns geometry [B, V*M, 10] and the normalised points [B, V*M, 3]."""
    B, V = psi.shape
    M = head.query_points.shape[0]
    lo = torch.tensor(pc_range[:3], dtype=torch.float32)
    span = torch.tensor(pc_range[3:], dtype=torch.float32) - lo
    p = head.query_points * span + lo                                  # [M, 3] metres
    c = torch.from_numpy(np.cos(psi)).float()[..., None]
    s_ = torch.from_numpy(np.sin(psi)).float()[..., None]
    tt = torch.from_numpy(t).float()
    d = p[None, None] - tt[:, :, None]                                  # [B, V, M, 3]
    local = torch.stack([c * d[..., 0] + s_ * d[..., 1], -s_ * d[..., 0] + c * d[..., 1], d[..., 2]], -1)
    qn = (local - lo) / (span + 1e-6)
    pose = np.zeros((B, V, 7))
    for b in range(B):
        for v in range(V):
            cp, sp = math.cos(psi[b, v]), math.sin(psi[b, v])
            R = np.array([[cp, -sp, 0.0], [sp, cp, 0.0], [0.0, 0.0, 1.0]])
            pose[b, v, :4] = ref.quaternion_wxyz_of_matrix(R.T)
            pose[b, v, 4:] = t[b, v]
    pose = torch.from_numpy(pose).float()[:, :, None].expand(B, V, M, 7)
    g = torch.cat([qn, pose], -1)
    return g.reshape(B, V * M, ref.D0), qn.reshape(B, V * M, 3)


def view_targets(code, psi, t):
    """Box code targets [n, 10] in the ego frame -> the same boxes in a virtual frame (psi, t):
    centre R^T (c - t), heading - psi, velocity R^T v; sizes unchanged."""
    cp, sp = math.cos(psi), math.sin(psi)
    dx, dy, dz = code[:, 0] - t[0], code[:, 1] - t[1], code[:, 4] - t[2]
    out = code.clone()
    out[:, 0] = cp * dx + sp * dy
    out[:, 1] = -sp * dx + cp * dy
    out[:, 4] = dz
    out[:, 6] = code[:, 6] * cp - code[:, 7] * sp          # sin(heading - psi)
    out[:, 7] = code[:, 7] * cp + code[:, 6] * sp          # cos(heading - psi)
    out[:, 8] = cp * code[:, 8] + sp * code[:, 9]
    out[:, 9] = -sp * code[:, 8] + cp * code[:, 9]
    return out


def make_denoising(targets, groups, pc_range, rng, xy_noise, z_noise):
    """Denoising queries (training only): per sample `groups` copies of every GT centre, moved
    by up to xy_noise metres (uniform in the disk) and z_noise metres, normalised. Returns
    points [B, groups*D, 3], the GT index of each (-1: padding) and the group size D."""
    D = max(len(t[0]) for t in targets)
    if D == 0 or groups == 0:
        return None, None, 0
    lo, hi = np.array(pc_range[:3]), np.array(pc_range[3:])
    pts = np.full((len(targets), groups * D, 3), 0.5, np.float32)
    gt_index = np.full((len(targets), groups * D), -1, np.int64)
    for b, (labels, code) in enumerate(targets):
        n = len(labels)
        c = code[:, [0, 1, 4]].numpy().astype(np.float64)
        for g in range(groups):
            r = xy_noise * np.sqrt(rng.random(n))
            th = rng.uniform(-math.pi, math.pi, n)
            d = np.stack([r * np.cos(th), r * np.sin(th), rng.uniform(-z_noise, z_noise, n)], 1)
            pts[b, g * D:g * D + n] = (c + d - lo) / (hi - lo)
            gt_index[b, g * D:g * D + n] = np.arange(n)
    return torch.from_numpy(pts), torch.from_numpy(gt_index), D


def denoising_loss(cls, box, targets, gt_index, code_weights):
    """Direct (unmatched) loss of the denoising queries: focal over their classes, L1 box."""
    L, B, Q, K = cls.shape
    valid = gt_index >= 0
    n = max(1, int(valid.sum()))
    cls_t = torch.zeros(B, Q, K)
    tgt = torch.zeros(B, Q, ref.CODE_SIZE)
    for b, (labels, code) in enumerate(targets):
        v = valid[b]
        cls_t[b, v, labels[gt_index[b, v]]] = 1.0
        tgt[b, v] = code[gt_index[b, v]]
    total = cls.new_zeros(())
    for l in range(L):
        loss_cls = (torchvision_free_focal(cls[l], cls_t) * valid[..., None]).sum() / n
        loss_box = ((box[l] - tgt).abs() * code_weights * valid[..., None]).sum() / n
        total = total + W_CLS * loss_cls + W_BOX * loss_box
    return total


def flatten_memory(feats, batch):
    """[B*cams, C, H, W] -> [B, cams*H*W, C] in (camera, row, column) token order."""
    n, C, H, W = feats.shape
    return feats.view(batch, n // batch, C, H, W).permute(0, 1, 3, 4, 2).reshape(batch, -1, C)


# ----------------------------------------------------------------------------------------------
# Targets, matching, loss
# ----------------------------------------------------------------------------------------------

def gt_targets(gt):
    """GT detections -> (labels [n] int64, box code [n, 10]: cx, cy, log w, log l, cz (centre),
    log h, sin, cos, vx, vy)."""
    labels = np.array([gen.CLASSES.index(d["label"]) for d in gt], np.int64)
    code = np.zeros((len(gt), ref.CODE_SIZE), np.float32)
    for i, d in enumerate(gt):
        w, l, h = d["size"]
        code[i] = [d["center"][0], d["center"][1], math.log(w), math.log(l), d["center"][2] + h / 2,
                   math.log(h), math.sin(d["yaw"]), math.cos(d["yaw"]), d["velocity"][0], d["velocity"][1]]
    return labels, code


FOCAL_ALPHA, FOCAL_GAMMA = 0.25, 2.0
W_CLS, W_BOX = 2.0, 0.25


def focal_cost(logits, labels):
    p = logits.sigmoid()
    neg = -(1 - p + 1e-12).log() * (1 - FOCAL_ALPHA) * p.pow(FOCAL_GAMMA)
    pos = -(p + 1e-12).log() * FOCAL_ALPHA * (1 - p).pow(FOCAL_GAMMA)
    return pos[:, labels] - neg[:, labels]


@torch.no_grad()
def hungarian(logits, boxes, labels, code, code_weights, legacy_match=False):
    """One sample, one layer: (query indices, gt indices). The box cost is the loss's weighted
    L1 over every channel and view (the released assigner's align_with_loss=True); legacy_match:
    the unweighted L1 of the first 8 channels (align_with_loss=False; how the committed
    single-frame checkpoint was trained)."""
    if len(labels) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if legacy_match:
        box_cost = torch.cdist(boxes[:, :8], code[:, :8], p=1)
    else:
        box_cost = torch.cdist(boxes * code_weights, code * code_weights, p=1)
    cost = W_CLS * focal_cost(logits, labels) + W_BOX * box_cost
    rows, cols = linear_sum_assignment(cost.numpy())
    return rows, cols


def detection_loss(cls, box, targets, code_weights, legacy_match=False):
    """cls [L, B, M, K] logits (ego view), box [L, B, M, 10 (V+1)] corrected code of the ego
    view and of the V virtual views, targets per sample (labels tensor, code tensor [n, 10 (V+1)]).
    Returns total loss and per-layer statistics (the centre error of the ego view)."""
    L, B, M, K = cls.shape
    num_gt = max(1, sum(len(t[0]) for t in targets))
    total = cls.new_zeros(())
    stats = []
    for l in range(L):
        cls_t = torch.zeros(B, M, K)
        pred, tgt = [], []
        for b, (labels, code) in enumerate(targets):
            rows, cols = hungarian(cls[l, b].detach(), box[l, b].detach(), labels, code, code_weights,
                                   legacy_match)
            cls_t[b, rows, labels[cols]] = 1.0
            pred.append(box[l, b, rows])
            tgt.append(code[cols])
        loss_cls = torchvision_free_focal(cls[l], cls_t).sum() / num_gt
        pred, tgt = torch.cat(pred), torch.cat(tgt)
        l1 = (pred - tgt).abs() * code_weights
        loss_box = l1.sum() / num_gt
        total = total + W_CLS * loss_cls + W_BOX * loss_box
        with torch.no_grad():
            centre_err = (pred[:, :2] - tgt[:, :2]).norm(dim=1).mean().item() if len(pred) else 0.0
        stats.append((loss_cls.item(), loss_box.item(), centre_err))
    return total, stats


def torchvision_free_focal(logits, targets):
    """Sigmoid focal loss (as torchvision.ops.sigmoid_focal_loss, reduction none)."""
    p = logits.sigmoid()
    ce = F.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    p_t = p * targets + (1 - p) * (1 - targets)
    loss = ce * (1 - p_t).pow(FOCAL_GAMMA)
    return loss * (FOCAL_ALPHA * targets + (1 - FOCAL_ALPHA) * (1 - targets))


# ----------------------------------------------------------------------------------------------
# Data
# ----------------------------------------------------------------------------------------------

class SceneStream(torch.utils.data.IterableDataset):
    """Training frames start, start+1, ... (seed TRAIN_SEED_BASE + index), rendered on the fly.
    With frames=2 the images are the current then the past cameras (12), and the motion JSON
    of the past frame comes along."""

    def __init__(self, rig_path, start, feature_size, stride, offset=False, frames=1, ego=False,
                 camera_response=False):
        self.rig_path, self.start = rig_path, start
        self.feature_size, self.stride, self.offset = feature_size, stride, offset
        self.frames, self.ego, self.camera_response = frames, ego, camera_response

    def __iter__(self):
        import cv2
        cv2.setNumThreads(1)
        torch.set_num_threads(1)
        rig = ref.Rig(self.rig_path)
        i = self.start
        while True:
            _, images, gt, prev, motion = gen.render_frame(TRAIN_SEED_BASE + i, rig, past=self.frames == 2,
                                                           camera_response=self.camera_response)
            if self.frames == 2:
                images = np.concatenate([images, prev])
            labels, code = gt_targets(gt)
            heat, peaks = dense_targets(gt, rig, self.feature_size, self.stride, self.offset, self.ego)
            yield images, labels, code, heat, peaks, motion
            i += 1


def collate(batch):
    """images [B, frames*cams, H, W, 3] uint8, targets per frame, heatmaps [B*cams, K, H, W]
    (current cameras), peaks [n, 10] with the camera index made global (b*cams + cam), motions
    (None for single-frame)."""
    cams = batch[0][3].shape[0]
    peaks = []
    for b, item in enumerate(batch):
        pk = item[4].copy()
        pk[:, 0] += b * cams
        peaks.append(pk)
    return (np.stack([b[0] for b in batch]),
            [(torch.from_numpy(b[1]), torch.from_numpy(b[2])) for b in batch],
            torch.from_numpy(np.concatenate([b[3] for b in batch])),
            torch.from_numpy(np.concatenate(peaks)),
            [b[5] for b in batch])


class TokenEncoder:
    """gamma(g) of every key token, as vedet_ref.decoder_inputs computes it: the current cameras
    (fixed rig, computed once) and, for 2-frame models, the past cameras of each sample (moved
    by its cur_from_past), plus mean_dt per sample."""

    def __init__(self, cfg, rig):
        self.cfg, self.rig = cfg, rig
        self.H, self.W = rig.feature_size(cfg)
        single = dict(cfg, frames=1)
        dummy = np.zeros((rig.num_cameras, cfg["embed_dims"], self.H, self.W), np.float32)
        inp = ref.decoder_inputs(single, rig, dummy)
        self.current = inp["token_encoding"]
        self.key_padding_mask = torch.cat([inp["key_padding_mask"]] * cfg["frames"])

    def __call__(self, motions):
        """-> token_encoding ([N, E] shared, or [B, N, E]), mean_dt (None or [B])."""
        if self.cfg["frames"] == 1:
            return self.current, None
        enc, dts = [], []
        for m in motions:
            past = ref.past_extrinsics(m, self.rig)
            g = np.concatenate([ref.camera_token_geometry(K, E, (self.H, self.W), self.rig.pad_size,
                                                          self.cfg["pc_range"]) for K, E in zip(self.rig.K, past)])
            enc.append(torch.cat([self.current, ref.fourier_encode(g, self.cfg["fourier_bands"],
                                                                    self.cfg["max_frequency"])]))
            dts.append(ref.mean_dt(m, self.cfg["time_range"], self.rig.num_cameras))
        return torch.stack(enc), torch.tensor(dts, dtype=torch.float32)


# ----------------------------------------------------------------------------------------------
# Model setup, checkpoint
# ----------------------------------------------------------------------------------------------

def init_model(cfg, seed):
    torch.manual_seed(seed)
    model = SyntheticVEDet(cfg)
    head = model.pts_bbox_head
    rng = np.random.default_rng(seed)
    with torch.no_grad():
        # Query points (normalised lidar coordinates): spread over the disk the objects live in
        # (uniform in distance, 3..47 m, as the objects), z at a typical box centre.
        pc = cfg["pc_range"]
        M = cfg["num_query"]
        r = rng.uniform(3.0, 47.0, M)
        a = rng.uniform(-math.pi, math.pi, M)
        xyz = np.stack([r * np.cos(a), r * np.sin(a), gen.GROUND_Z + rng.uniform(0.4, 1.6, M)], 1)
        q = (xyz - np.array(pc[:3])) / (np.array(pc[3:]) - np.array(pc[:3]))
        head.query_points.copy_(torch.from_numpy(q).float())
        # Focal-loss prior (p = 0.01) and box code bias: sizes of a mid-size object.
        head.cls_branch[0][-1].bias.fill_(-math.log((1 - 0.01) / 0.01))
        last = head.reg_branch[0][-1]
        last.weight.mul_(0.1)
        last.bias.zero_()
        last.bias[2], last.bias[3], last.bias[5] = math.log(1.5), math.log(3.0), math.log(1.7)
        last.bias[7] = 0.5
    return model


def export_state_dict(model, cfg):
    """The mmcv-style state_dict (make_case.checkpoint_state_dict: float32, shared heads kept
    shared, _metadata) of the whole model, without make_case's placeholder backbone tensors."""
    own = model.state_dict()
    sd = checkpoint_state_dict(model, cfg, torch.float32)
    for key in list(sd):
        if key not in own:
            del sd[key]
    sd._metadata = OrderedDict((k, v) for k, v in own._metadata.items())
    return sd


def save_mmcv_checkpoint(model, cfg, path, meta_extra, lr, weight_decay):
    sd = export_state_dict(model, cfg)
    meta = {"CLASSES": tuple(cfg["classes"]), "config": json.dumps(cfg),
            "source": "vedet-rt models/synthetic/train.py (synthetic scenes of generate.py)"}
    meta.update(meta_extra)
    optimizer = {"state": {}, "param_groups": [
        {"lr": lr, "betas": (0.9, 0.999), "eps": 1e-8, "weight_decay": weight_decay, "amsgrad": False,
         "initial_lr": lr, "params": list(range(len(sd)))}]}
    tmp = path + ".tmp"
    torch.save({"meta": meta, "state_dict": sd, "optimizer": optimizer}, tmp)
    os.replace(tmp, path)


def load_trained(checkpoint_path, cfg):
    """A checkpoint.pth of this script -> SyntheticVEDet in eval mode (backbone, neck, head)."""
    obj = torch.load(checkpoint_path, map_location="cpu")
    sd = obj["state_dict"] if "state_dict" in obj else obj
    model = SyntheticVEDet(cfg)
    cw = sd.get("pts_bbox_head.code_weights")
    if cw is not None:                       # 10 (V + 1) entries when trained with virtual views
        model.pts_bbox_head.code_weights = torch.zeros(cw.shape)
    model.load_state_dict(OrderedDict((k, v.float() if v.is_floating_point() else v) for k, v in sd.items()))
    return model.eval()


# ----------------------------------------------------------------------------------------------
# Self-test: the batched training forward equals vedet_ref's unbatched forward
# ----------------------------------------------------------------------------------------------

@torch.no_grad()
def selftest(rig_path):
    """The batched training forward against vedet_ref's unbatched inference forward, for the
    single-frame and the 2-frame model; extra (denoising, virtual-view) queries leave the ego
    queries unchanged; the virtual-view box targets against the box corners moved by the view's
    pose; the state_dict's key prefixes."""
    rig = ref.Rig(rig_path)
    worst = 0.0

    def compare(name, a, e):
        nonlocal worst
        d = ((a - e).abs().max() / e.abs().max()).item()
        worst = max(worst, d)
        print(f"{name}: max|batched - vedet_ref| / max|vedet_ref| = {d:.2e}")

    frames_data = [gen.render_frame(SEEDS["val"] + k, rig, past=True) for k in range(2)]
    targets = [tuple(torch.from_numpy(v) for v in gt_targets(fd[2])) for fd in frames_data]
    for frames in (1, 2):
        cfg = dict(CONFIG, frames=frames)
        model = init_model(cfg, 0).eval()
        head = model.pts_bbox_head
        imgs = np.stack([np.concatenate([fd[1], fd[3]]) if frames == 2 else fd[1] for fd in frames_data])
        motions = [fd[4] for fd in frames_data]
        feats = model.image_features(prepare_images(imgs, rig))
        H, W = rig.feature_size(cfg)
        assert feats.shape == (2 * frames * rig.num_cameras, cfg["embed_dims"], H, W), feats.shape
        memory = flatten_memory(feats, 2)
        tokens = TokenEncoder(cfg, rig)
        tok, mdt = tokens(motions)
        cls, reg = head_forward_batched(head, memory, tok, tokens.key_padding_mask)
        box = correct_boxes_batched(reg, head.query_points, cfg["pc_range"], mdt)
        C = rig.num_cameras
        for b in range(2):
            f = feats[b * frames * C:(b + 1) * frames * C].numpy()
            if frames == 2:
                inp = ref.decoder_inputs(cfg, rig, f[:C], f[C:], motions[b])
            else:
                inp = ref.decoder_inputs(cfg, rig, f)
            assert torch.equal(inp["memory"], memory[b]) and torch.equal(inp["key_padding_mask"],
                                                                          tokens.key_padding_mask)
            out = model.pts_bbox_head(inp["memory"], inp["token_encoding"], inp["key_padding_mask"])
            ebox = ref.correct_boxes(out["reg"], head.query_points, cfg["pc_range"], inp["mean_dt"])
            for name, x, e in (("cls", cls[:, b], out["cls"]), ("box", box[:, b], ebox)):
                compare(f"{frames} frame(s), sample {b} {name}", x, e)
        # Extra queries (denoising groups, or virtual views) must not change the ego queries.
        M = cfg["num_query"]
        dn_pts, _, dn_group = make_denoising(targets, 2, cfg["pc_range"], np.random.default_rng(0), 2.5, 0.5)
        psi, t = sample_virtual_views(np.random.default_rng(1), 2, 2)
        view_geom, _ = virtual_view_geometry(head, psi, t, cfg["pc_range"])
        for name, kw in (("denoising", dict(dn_points=dn_pts, dn_group=dn_group)),
                         ("virtual views", dict(view_geometry=view_geom))):
            cls1, reg1 = head_forward_batched(head, memory, tok, tokens.key_padding_mask, **kw)
            d = max(((cls1[:, :, :M] - cls).abs().max() / cls.abs().max()).item(),
                    ((reg1[:, :, :M] - reg).abs().max() / reg.abs().max()).item())
            print(f"{frames} frame(s), with {cls1.shape[2] - M} {name} queries: ego queries change by {d:.2e}")
            worst = max(worst, d)
    # A virtual view's box target is the GT box seen from that view: its corners (generate.py's
    # box_corners of the target box) equal the ego box's corners moved by R^T (p - t).
    gt = frames_data[0][2]
    code = targets[0][1]
    corner_err = 0.0
    for v in range(2):
        vc = view_targets(code, psi[0, v], t[0, v])
        cp, sp = math.cos(psi[0, v]), math.sin(psi[0, v])
        R = np.array([[cp, -sp, 0.0], [sp, cp, 0.0], [0.0, 0.0, 1.0]])
        for d, row in zip(gt, vc.double().numpy()):
            ego = gen.box_corners(dict(size=d["size"], yaw=d["yaw"], xy=np.array(d["center"][:2]),
                                       z_bottom=d["center"][2]))
            moved = (ego - t[0, v]) @ R
            h = math.exp(row[5])
            local = gen.box_corners(dict(size=[math.exp(row[2]), math.exp(row[3]), h],
                                         yaw=math.atan2(row[6], row[7]), xy=row[:2], z_bottom=row[4] - h / 2))
            corner_err = max(corner_err, float(np.abs(local - moved).max()))
            vel = R.T @ np.array([d["velocity"][0], d["velocity"][1], 0.0])
            corner_err = max(corner_err, float(np.abs(vel[:2] - row[8:10]).max()))
    print(f"virtual-view targets: largest corner / velocity difference {corner_err:.2e} m")
    # --aux-ego targets: the ray map at each box centre's cell points where the box centre is
    # seen from that camera (within the cell's angular size), and the lidar-frame heading is the
    # camera-relative one plus that azimuth.
    H, W = rig.feature_size(dict(CONFIG, frames=1))
    stride = CONFIG["feature_stride"]
    ray_t = ray_azimuth_map(rig, (H, W), stride)
    _, peaks = dense_targets(gt, rig, (H, W), stride, offset=True, ego=True)
    ray_err = heading_err = 0.0
    for row in peaks.astype(np.float64):
        cam, r, c = int(row[0]), int(row[1]), int(row[2])
        d = min(gt, key=lambda d: abs(math.sin(d["yaw"]) - row[12]) + abs(math.cos(d["yaw"]) - row[13]))
        E = rig.E[cam]
        seen = math.atan2(d["center"][1] - E[1, 3], d["center"][0] - E[0, 3])
        diff = lambda x, y: abs((x - y + math.pi) % (2 * math.pi) - math.pi)  # noqa: E731
        ray_err = max(ray_err, diff(math.atan2(ray_t[cam, 0, r, c], ray_t[cam, 1, r, c]), seen))
        heading_err = max(heading_err, diff(math.atan2(row[8], row[9]) + seen, math.atan2(row[12], row[13])))
    gains = np.array([gen.camera_gains(i) for i in range(rig.num_cameras)])
    gains_distinct = min(np.abs(gains[i] - gains[j]).max() for i in range(len(gains)) for j in range(i))
    print(f"dense targets: {len(peaks)} centre cells, ray map vs box azimuth {ray_err:.3f} rad (cell ~0.09), "
          f"relative + azimuth vs lidar-frame heading {heading_err:.1e} rad; camera gains "
          f"{gains.min():.3f}..{gains.max():.3f}, pairwise >= {gains_distinct:.3f}")
    cfg = dict(CONFIG, frames=2)
    model = init_model(cfg, 0)
    model.pts_bbox_head.code_weights = code_weights_for(2)
    sd = export_state_dict(model, cfg)
    prefixes = sorted({k.split(".")[0] for k in sd})
    print("state_dict prefixes:", prefixes, len(sd), "keys,",
          sum(v.numel() for v in model.parameters()), "parameters; code_weights",
          tuple(sd["pts_bbox_head.code_weights"].shape))
    ok = (worst < 1e-4 and corner_err < 1e-4 and ray_err < 0.09 and heading_err < 1e-5 and len(peaks) > 10
          and 0.85 < gains.min() and gains.max() < 1.15 and gains_distinct > 0.05 and prefixes == ["img_backbone", "img_neck", "pts_bbox_head"]
          and sd["pts_bbox_head.code_weights"].shape == (30,))
    print("selftest", "passed" if ok else "FAILED")
    return 0 if ok else 1


# ----------------------------------------------------------------------------------------------
# Training
# ----------------------------------------------------------------------------------------------

def batch_head_loss(head, cfg, tokens, memory, targets, motions, step, a):
    """The head's Hungarian detection loss (and the denoising queries' loss when enabled) on one
    batch of flattened image features; both stages train the head with it. With virtual views
    (a.virtual_views), the queries are also decoded in that many random virtual frames per
    sample (one matching for all views: the ego classification and the box of every view,
    weighted by head.code_weights). Random draws from (a.seed, step): reproducible on resume."""
    pc_range = cfg["pc_range"]
    code_weights = head.code_weights
    token_encoding, mdt = tokens(motions)
    dn_pts, dn_idx, dn_group = make_denoising(targets, a.dn_groups, pc_range,
                                              np.random.default_rng([a.seed, 7, step]), a.dn_xy, a.dn_z)
    B, M, V = len(targets), cfg["num_query"], a.virtual_views
    view_geom = None
    if V:
        psi, t = sample_virtual_views(np.random.default_rng([a.seed, 11, step]), B, V)
        view_geom, view_pts = virtual_view_geometry(head, psi, t, pc_range)
    cls, reg = head_forward_batched(head, memory, token_encoding, tokens.key_padding_mask, dn_pts, dn_group,
                                    view_geom)
    box = correct_boxes_batched(reg[:, :, :M], head.query_points, pc_range, mdt)
    if V:
        L = reg.shape[0]
        vbox = correct_boxes_batched(reg[:, :, M:], view_pts, pc_range, mdt)
        vbox = vbox.view(L, B, V, M, ref.CODE_SIZE).permute(0, 1, 3, 2, 4).reshape(L, B, M, V * ref.CODE_SIZE)
        box = torch.cat([box, vbox], -1)
        targets = [(labels, torch.cat([code] + [view_targets(code, psi[b, v], t[b, v]) for v in range(V)], 1))
                   for b, (labels, code) in enumerate(targets)]
    loss, stats = detection_loss(cls[:, :, :M], box, targets, code_weights, a.legacy_match)
    if dn_pts is not None:
        loss = loss + denoising_loss(cls[:, :, M:], correct_boxes_batched(reg[:, :, M:], dn_pts, pc_range, mdt),
                                     targets, dn_idx, code_weights[:ref.CODE_SIZE])
    return loss, stats


def lr_at(step, a):
    """Stage 1 (joint): linear warm-up, then constant. Stage 2 (decoder on cached features):
    a short warm-up, then cosine decay to min_lr_ratio."""
    if step < a.steps:
        return a.lr * (0.1 + 0.9 * min(1.0, step / a.warmup))
    s = step - a.steps
    if s < a.decoder_warmup:
        return a.decoder_lr * (0.1 + 0.9 * s / a.decoder_warmup)
    t = (s - a.decoder_warmup) / max(1, a.decoder_steps - a.decoder_warmup)
    return a.decoder_lr * (a.min_lr_ratio + (1 - a.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * min(1.0, t))))


def save_state(path, step, history, a, **parts):
    tmp = path + ".tmp"
    state = {"step": step, "args": vars(a), "history": history}
    state.update({k: v.state_dict() for k, v in parts.items() if v is not None})
    torch.save(state, tmp)
    os.replace(tmp, path)


def make_optimizer(params_named, lr, weight_decay):
    decay, no_decay = [], []
    for name, p in params_named:
        (no_decay if p.ndim <= 1 or name.endswith("query_points") else decay).append(p)
    return torch.optim.AdamW([{"params": decay, "weight_decay": weight_decay},
                              {"params": no_decay, "weight_decay": 0.0}], lr=lr)


@torch.no_grad()
def build_feature_cache(model, rig, cfg, a, path):
    """Stage 2's data: the frozen backbone + neck (eval mode, as exported) on cache_frames new
    training frames (seeds after stage 1's), float16 features [F, cams, C, H, W] + targets."""
    model.img_backbone.eval()
    model.img_neck.eval()
    H, W = rig.feature_size(cfg)
    start = a.steps * a.batch
    loader = torch.utils.data.DataLoader(SceneStream(a.rig, start, (H, W), cfg["feature_stride"],
                                                     frames=cfg["frames"],
                                                     camera_response=a.camera_response),
                                         batch_size=4, collate_fn=collate, num_workers=a.workers,
                                         prefetch_factor=4 if a.workers else 2)
    feats, targets, motions = [], [], []
    t0 = time.time()
    for images, tg, _, _, mo in loader:
        f = model.image_features(prepare_images(images, rig))
        feats.append(f.view(len(tg), cfg["frames"] * rig.num_cameras, *f.shape[1:]).half())
        targets += tg
        motions += mo
        if len(targets) % 400 == 0:
            print(f"feature cache: {len(targets)}/{a.cache_frames} frames, {time.time() - t0:.0f} s", flush=True)
        if len(targets) >= a.cache_frames:
            break
    cache = {"features": torch.cat(feats)[:a.cache_frames], "targets": targets[:a.cache_frames],
             "motions": motions[:a.cache_frames],
             "seeds": [TRAIN_SEED_BASE + start, TRAIN_SEED_BASE + start + a.cache_frames - 1]}
    torch.save(cache, path + ".tmp")
    os.replace(path + ".tmp", path)
    return cache


def train(a):
    torch.set_num_threads(a.threads)
    cfg = dict(CONFIG, frames=a.frames)
    if a.camera_response:
        cfg["synthetic_scenes"] = {"camera_response": True}
    rig = ref.Rig(a.rig)
    os.makedirs(a.work, exist_ok=True)
    os.makedirs(a.out, exist_ok=True)
    total_steps = a.steps + a.decoder_steps
    model = init_model(cfg, a.seed)
    head = model.pts_bbox_head
    # The checkpoint keeps the code weights the loss used: 10 (V + 1) with V virtual views (the
    # released layout), 10 without.
    head.code_weights = code_weights_for(a.virtual_views)
    aux = AuxDenseHead(cfg["embed_dims"], len(cfg["classes"]), aux_channels(a.aux_offset, a.aux_ego))
    opt1 = make_optimizer(list(model.named_parameters()) + list(aux.named_parameters()), a.lr, a.weight_decay)
    opt2 = make_optimizer(list(head.named_parameters()), a.decoder_lr, a.weight_decay)
    state_path = os.path.join(a.work, "train_state.pth")
    cache_path = os.path.join(a.work, "feature_cache.pth")
    step, history = 0, []
    if a.resume_stage2:
        state_path_in = os.path.join(a.work, "train_state_stage1.pth")
    else:
        state_path_in = state_path
    if (a.resume or a.resume_stage2) and os.path.exists(state_path_in):
        st = torch.load(state_path_in, map_location="cpu")
        model.load_state_dict(st["model"])
        aux.load_state_dict(st["aux"])
        opt1.load_state_dict(st["opt1"])
        if "opt2" in st:
            opt2.load_state_dict(st["opt2"])
        step, history = st["step"], st["history"]
        print(f"resumed from {state_path_in} at step {step}", flush=True)

    # Decoder inputs of the fixed rig: token encodings (per sample for the past cameras) and the
    # key padding mask.
    H, W = rig.feature_size(cfg)
    tokens = TokenEncoder(cfg, rig)
    kpm = tokens.key_padding_mask
    print(f"training: {cfg['frames']} frame(s), {a.virtual_views} virtual views; stage 1 (joint) {a.steps} steps "
          f"of {a.batch} frames, lr {a.lr}; stage 2 (decoder on {a.cache_frames} cached frames) {a.decoder_steps} "
          f"steps of {a.decoder_batch}, lr {a.decoder_lr}; {sum(p.numel() for p in model.parameters())} "
          f"parameters, tokens {len(kpm)} ({int(kpm.sum())} masked)", flush=True)

    t_start = time.time()
    elapsed_before = history[-1]["elapsed"] if history else 0.0
    last_save = time.time()
    start_step = step
    acc = []

    def log_and_save(step, lr, stage):
        nonlocal acc, last_save
        if step % a.log_every == 0 or step in (a.steps, total_steps):
            m = np.mean(acc, 0)
            acc = []
            elapsed = elapsed_before + time.time() - t_start
            rec = {"step": step, "stage": stage, "lr": lr, "loss": float(m[0]), "last_cls": float(m[1]),
                   "last_box": float(m[2]), "last_centre_err_m": float(m[3]), "grad_norm": float(m[4]),
                   "aux_heat": float(m[5]), "aux_box": float(m[6]), "elapsed": elapsed}
            history.append(rec)
            print(f"step {step:6d} s{stage} lr {lr:.2e} loss {m[0]:7.3f} cls {m[1]:.3f} box {m[2]:6.3f} "
                  f"centre_err {m[3]:5.2f} m gnorm {m[4]:6.1f} aux {m[5]:.3f} {m[6]:.3f}  {elapsed / 60:6.1f} min "
                  f"({(time.time() - t_start) / (step - start_step):.2f} s/step)", flush=True)
        if time.time() - last_save > a.save_minutes * 60 or step in (a.steps, total_steps):
            save_state(state_path, step, history, a, model=model, aux=aux, opt1=opt1,
                       opt2=opt2 if step > a.steps else None)
            save_mmcv_checkpoint(model, cfg, os.path.join(a.work, "checkpoint_latest.pth"),
                                 {"iter": step, "seed": a.seed}, a.lr, a.weight_decay)
            last_save = time.time()
            print(f"saved {state_path} at step {step}", flush=True)

    def head_loss(memory, targets, motions, step):
        return batch_head_loss(head, cfg, tokens, memory, targets, motions, step, a)

    # ---- stage 1: backbone, neck, head and the auxiliary dense head together, live frames
    if step < a.steps:
        model.train()
        aux.train()
        stream = SceneStream(a.rig, step * a.batch, (H, W), cfg["feature_stride"], a.aux_offset, cfg["frames"],
                             a.aux_ego, a.camera_response)
        ray_t = torch.from_numpy(ray_azimuth_map(rig, (H, W), cfg["feature_stride"])) if a.aux_ego else None
        loader = torch.utils.data.DataLoader(stream, batch_size=a.batch, collate_fn=collate, num_workers=a.workers,
                                             prefetch_factor=4 if a.workers else 2)
        for images, targets, heat_t, peaks, motions in loader:
            lr = lr_at(step, a)
            for g in opt1.param_groups:
                g["lr"] = lr
            feats = model.image_features(prepare_images(images, rig))
            loss, stats = head_loss(flatten_memory(feats, len(targets)), targets, motions, step)
            # The dense head sees the current cameras (its targets are the current boxes).
            current = feats.view(len(targets), cfg["frames"], rig.num_cameras, *feats.shape[1:])[:, 0]
            heat, abox = aux(current.flatten(0, 1))
            l_heat, l_abox = dense_loss(heat, abox, heat_t, peaks, ray_t)
            loss = loss + a.aux_weight * (l_heat + l_abox)
            opt1.zero_grad(set_to_none=True)
            loss.backward()
            gnorm = torch.nn.utils.clip_grad_norm_(list(model.parameters()) + list(aux.parameters()), a.clip).item()
            opt1.step()
            step += 1
            acc.append((loss.item(), *stats[-1], gnorm, l_heat.item(), l_abox.item()))
            log_and_save(step, lr, 1)
            if step >= a.steps:
                break
        del loader
        # The end of stage 1, kept (stage 2 can be re-run from it with --resume-stage2).
        save_state(os.path.join(a.work, "train_state_stage1.pth"), step, history, a, model=model, aux=aux, opt1=opt1)

    # ---- stage 2: backbone and neck frozen (eval mode); the head on cached features
    if step < total_steps:
        for p in list(model.img_backbone.parameters()) + list(model.img_neck.parameters()):
            p.requires_grad_(False)
        if os.path.exists(cache_path):
            cache = torch.load(cache_path)
            print(f"feature cache {cache_path}: {len(cache['targets'])} frames", flush=True)
        else:
            cache = build_feature_cache(model, rig, cfg, a, cache_path)
        feats_all, targets_all, motions_all = cache["features"], cache["targets"], cache["motions"]
        n = len(targets_all)
        head.train()
        while step < total_steps:
            pos = (step - a.steps) * a.decoder_batch
            epoch, off = divmod(pos, n)
            perm = np.random.default_rng([a.seed, epoch]).permutation(n)
            idx = perm[off:off + a.decoder_batch]
            if len(idx) < a.decoder_batch:       # wrap into the next epoch
                idx = np.concatenate([idx, np.random.default_rng([a.seed, epoch + 1]).permutation(n)
                                      [:a.decoder_batch - len(idx)]])
            lr = lr_at(step, a)
            for g in opt2.param_groups:
                g["lr"] = lr
            f = feats_all[torch.from_numpy(idx)].float()
            memory = flatten_memory(f.flatten(0, 1), len(idx))
            targets = [targets_all[i] for i in idx]
            loss, stats = head_loss(memory, targets, [motions_all[i] for i in idx], step)
            opt2.zero_grad(set_to_none=True)
            loss.backward()
            gnorm = torch.nn.utils.clip_grad_norm_(head.parameters(), a.clip).item()
            opt2.step()
            step += 1
            acc.append((loss.item(), *stats[-1], gnorm, 0.0, 0.0))
            log_and_save(step, lr, 2)

    total_minutes = (history[-1]["elapsed"] if history else 0.0) / 60
    model.eval()
    save_mmcv_checkpoint(model, cfg, os.path.join(a.out, "checkpoint.pth"),
                         {"iter": step, "seed": a.seed,
                          "train_frames_stage1": a.steps * a.batch, "train_frames_stage2_cache": a.cache_frames,
                          "train_seeds": [TRAIN_SEED_BASE, TRAIN_SEED_BASE + a.steps * a.batch + a.cache_frames - 1],
                          "train_minutes": round(total_minutes, 1),
                          "command": "train.py " + " ".join(sys.argv[1:])}, a.decoder_lr, a.weight_decay)
    write_config(os.path.join(a.out, "vedet_synthetic.json"), cfg)
    with open(os.path.join(a.work, "history.json"), "w") as f:
        json.dump(history, f, indent=1)
    print(f"done: {step} steps, {total_minutes:.1f} min; wrote {a.out}/checkpoint.pth and vedet_synthetic.json",
          flush=True)


def bench(a):
    """Seconds per training step of each stage on fixed inputs (one stage-1 batch of rendered
    frames, random stage-2 features), --bench-steps steps after two warm-up steps: which torch
    trains faster here. Prints one JSON line."""
    torch.set_num_threads(a.threads)
    cfg = dict(CONFIG, frames=a.frames)
    rig = ref.Rig(a.rig)
    model = init_model(cfg, a.seed)
    head = model.pts_bbox_head
    head.code_weights = code_weights_for(a.virtual_views)
    H, W = rig.feature_size(cfg)
    aux = AuxDenseHead(cfg["embed_dims"], len(cfg["classes"]), 6)
    stream = iter(SceneStream(a.rig, 0, (H, W), cfg["feature_stride"], frames=cfg["frames"]))
    images, targets, heat_t, peaks, motions = collate([next(stream) for _ in range(a.batch)])
    tokens = TokenEncoder(cfg, rig)
    V = a.virtual_views

    def head_loss(memory, tg, mo, step):
        return batch_head_loss(head, cfg, tokens, memory, tg, mo, step, a)[0]

    opt1 = make_optimizer(list(model.named_parameters()) + list(aux.named_parameters()), a.lr, a.weight_decay)
    opt2 = make_optimizer(list(head.named_parameters()), a.decoder_lr, a.weight_decay)
    feats2 = torch.randn(a.decoder_batch, cfg["frames"] * rig.num_cameras, cfg["embed_dims"], H, W)
    rep_targets = (targets * a.decoder_batch)[:a.decoder_batch]
    rep_motions = (motions * a.decoder_batch)[:a.decoder_batch]
    times = {1: [], 2: []}
    model.train()
    for step in range(a.bench_steps + 2):
        t0 = time.perf_counter()
        feats = model.image_features(prepare_images(images, rig))
        loss = head_loss(flatten_memory(feats, len(targets)), targets, motions, step)
        cur = feats.view(len(targets), cfg["frames"], rig.num_cameras, *feats.shape[1:])[:, 0]
        heat, abox = aux(cur.flatten(0, 1))
        loss = loss + sum(dense_loss(heat, abox, heat_t, peaks))
        opt1.zero_grad(set_to_none=True)
        loss.backward()
        opt1.step()
        t1 = time.perf_counter()
        loss = head_loss(flatten_memory(feats2.flatten(0, 1), a.decoder_batch), rep_targets, rep_motions, step)
        opt2.zero_grad(set_to_none=True)
        loss.backward()
        opt2.step()
        t2 = time.perf_counter()
        if step >= 2:
            times[1].append(t1 - t0)
            times[2].append(t2 - t1)
    print(json.dumps({"torch": torch.__version__, "python": sys.version.split()[0], "threads": a.threads,
                      "frames": a.frames, "virtual_views": V, "steps": a.bench_steps,
                      "stage1_s_per_step": {"median": float(np.median(times[1])), "min": min(times[1]),
                                            "max": max(times[1])},
                      "stage2_s_per_step": {"median": float(np.median(times[2])), "min": min(times[2]),
                                            "max": max(times[2])}}), flush=True)
    return 0


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rig", default=gen.DEFAULT_RIG)
    p.add_argument("--out", default=HERE, help="where checkpoint.pth and vedet_synthetic.json go")
    p.add_argument("--work", default="/tmp/vedet-syn-train", help="training state, latest checkpoint, history")
    p.add_argument("--steps", type=int, default=1000, help="stage 1 (joint training) steps")
    p.add_argument("--batch", type=int, default=2, help="stage 1 frames per step")
    p.add_argument("--lr", type=float, default=6e-4, help="stage 1 learning rate (after warm-up)")
    p.add_argument("--warmup", type=int, default=200)
    p.add_argument("--cache-frames", type=int, default=3000, help="stage 2: frames of cached features")
    p.add_argument("--decoder-steps", type=int, default=6000, help="stage 2 (decoder only) steps")
    p.add_argument("--decoder-batch", type=int, default=8)
    p.add_argument("--decoder-lr", type=float, default=4e-4)
    p.add_argument("--decoder-warmup", type=int, default=100)
    p.add_argument("--min-lr-ratio", type=float, default=0.02)
    p.add_argument("--dn-groups", type=int, default=0,
                   help="groups of denoising queries per frame (training only, both stages; 0: off)")
    p.add_argument("--dn-xy", type=float, default=2.5, help="denoising: largest centre shift in x, y (m)")
    p.add_argument("--dn-z", type=float, default=0.5, help="denoising: largest centre shift in z (m)")
    p.add_argument("--weight-decay", type=float, default=0.01)
    p.add_argument("--clip", type=float, default=35.0)
    p.add_argument("--seed", type=int, default=0, help="initialisation seed")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads (1: on a shared, busy machine OpenMP's spinning threads waste "
                        "most of their time; one thread was ~6x faster per step)")
    p.add_argument("--workers", type=int, default=1, help="DataLoader processes rendering frames")
    p.add_argument("--log-every", type=int, default=25)
    p.add_argument("--save-minutes", type=float, default=4.0)
    p.add_argument("--aux-weight", type=float, default=1.0,
                   help="stage 1: weight of the training-only dense loss on the image features")
    p.add_argument("--aux-offset", action="store_true",
                   help="auxiliary head also regresses the centre's offset within its cell")
    p.add_argument("--aux-ego", action="store_true",
                   help="stage 1: the dense head also regresses the lidar-frame heading at the box centres and "
                        "the lidar-frame azimuth of every cell's ray")
    p.add_argument("--camera-response", action="store_true",
                   help="render every camera with its own colour gains (generate.py --camera-response); "
                        "the configuration then says so")
    p.add_argument("--resume", action="store_true", help="continue from --work's train_state.pth")
    p.add_argument("--resume-stage2", action="store_true",
                   help="start stage 2 afresh from --work's train_state_stage1.pth (and its feature cache)")
    p.add_argument("--frames", type=int, choices=(1, 2), default=2,
                   help="2: the current and the 0.5 s earlier frame (the released model's temporal input)")
    p.add_argument("--virtual-views", type=int, default=0,
                   help="viewpoint-equivariance training: virtual views decoded per sample (released: 2)")
    p.add_argument("--legacy-match", action="store_true",
                   help="match on the unweighted L1 of the first 8 box channels (align_with_loss=False), "
                        "as the committed single-frame checkpoint was trained; default: the released "
                        "assigner's weighted L1 over every channel and view")
    p.add_argument("--selftest", action="store_true")
    p.add_argument("--bench-steps", type=int, default=0,
                   help="time this many training steps of each stage on fixed inputs (JSON line) and exit")
    a = p.parse_args(argv)
    if a.selftest:
        torch.set_num_threads(a.threads)
        return selftest(a.rig)
    if a.bench_steps:
        return bench(a)
    train(a)
    return 0


if __name__ == "__main__":
    sys.exit(main())
