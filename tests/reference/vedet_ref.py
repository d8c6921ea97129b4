#!/usr/bin/python3
"""PyTorch reference of the VEDet decoder: the yardstick of vedet-rt's float path.

Written from the function in docs/inference.md (the authors' released inference, and the
project's choices where it is open). Read top to bottom: rig and image geometry, token and query geometry
(float64), Fourier encoding, the network (torch.nn, float32), reference correction, decode.

Every dimension comes from the model configuration JSON (models/*.json) or the rig; the only
constants are D0 = 10 (length of the geometry vector) and CODE_SIZE = 10 (the box code), both
fixed by their definitions.

As a command line tool it is a PyTorch `vedet-run`:

    /usr/bin/python3 tests/reference/vedet_ref.py --checkpoint CKPT --config CFG --rig RIG \
        --features F.npy [--prev-features P.npy --motion M.json] [--out DETS.json] [--dump DIR]
"""

import argparse
import json
import math
import os
import sys
from collections import OrderedDict

_HERE = os.path.dirname(os.path.abspath(__file__))
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)
import perf_env  # noqa: E402,F401  (speed only: OpenBLAS kernel choice, malloc; before torch)

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch import nn  # noqa: E402

D0 = 10          # geometry channels: centre(3), quaternion(4), ray(3)
CODE_SIZE = 10   # box code: cx, cy, w, l, cz, h, sin, cos, vx, vy


def load_json(path_or_obj):
    if isinstance(path_or_obj, (str, os.PathLike)):
        with open(path_or_obj) as f:
            return json.load(f)
    return path_or_obj


def load_config(path_or_obj):
    cfg = load_json(path_or_obj)
    if cfg["embed_dims"] % cfg["num_heads"] != 0:
        raise ValueError("embed_dims must be a multiple of num_heads")
    if cfg["frames"] not in (1, 2):
        raise ValueError("frames must be 1 or 2")
    return cfg


# ----------------------------------------------------------------------------------------------
# Rig: intrinsics as used by the network, cam2lidar extrinsics, image sizes (all float64)
# ----------------------------------------------------------------------------------------------

def rotation_from_quaternion_wxyz(q):
    """Standard unit-quaternion -> rotation matrix, after normalising q to unit length."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def extrinsic_matrix(entry):
    """A cam2lidar entry of a rig or motion JSON -> 4x4 float64.

    Either {"matrix": 4x4} or {"rotation_wxyz": [w, x, y, z], "translation": [x, y, z]}."""
    if "matrix" in entry:
        E = np.asarray(entry["matrix"], dtype=np.float64)
        if E.shape != (4, 4):
            raise ValueError("cam2lidar matrix must be 4x4")
        return E
    E = np.eye(4)
    E[:3, :3] = rotation_from_quaternion_wxyz(entry["rotation_wxyz"])
    E[:3, 3] = np.asarray(entry["translation"], dtype=np.float64)
    return E


def resize_crop(original_size, input_size):
    """Test-time image preparation (ResizeCropFlipImageFull3D._sample_augmentation, training
    False, bot_pct_lim (0, 0)): returns (s, crop_top, crop_left, resized_h, resized_w)."""
    H_o, W_o = original_size
    H_in, W_in = input_size
    s = max(H_in / H_o, W_in / W_o)
    resized_w, resized_h = int(W_o * s), int(H_o * s)
    crop_top = resized_h - H_in
    crop_left = int((resized_w - W_in) / 2)
    return s, crop_top, crop_left, resized_h, resized_w


class Rig:
    """Cameras of one frame with K as used by the network (after resize and crop)."""

    def __init__(self, rig_json):
        rig = load_json(rig_json)
        self.name = rig.get("name", "")
        self.original_size = tuple(int(v) for v in rig["original_size"])
        self.input_size = tuple(int(v) for v in rig["input_size"])
        div = int(rig.get("pad_divisor", 32))
        self.pad_size = tuple(int(math.ceil(v / div) * div) for v in self.input_size)
        self.scale, self.crop_top, self.crop_left, self.resized_h, self.resized_w = \
            resize_crop(self.original_size, self.input_size)
        # The released ResizeCropFlipImageFull3D scales K's first row by resized_w / W_o and its
        # second by resized_h / H_o (the PIL image's size over the original's), then the crop
        # shifts cx, cy (docs/inference.md, "Image geometry").
        sx = self.resized_w / self.original_size[1]
        sy = self.resized_h / self.original_size[0]
        A = np.array([[sx, 0.0, -self.crop_left],
                      [0.0, sy, -self.crop_top],
                      [0.0, 0.0, 1.0]])
        self.names, self.K, self.E = [], [], []
        for cam in rig["cameras"]:
            self.names.append(cam.get("name", ""))
            self.K.append(A @ np.asarray(cam["intrinsic"], dtype=np.float64))
            self.E.append(extrinsic_matrix(cam["cam2lidar"]))

    @property
    def num_cameras(self):
        return len(self.K)

    def feature_size(self, cfg):
        stride = cfg["feature_stride"]
        pad_h, pad_w = self.pad_size
        if pad_h % stride or pad_w % stride:
            raise ValueError("padded input size is not a multiple of feature_stride")
        return pad_h // stride, pad_w // stride


# ----------------------------------------------------------------------------------------------
# Geometry (float64)
# ----------------------------------------------------------------------------------------------

def copysign_nonneg_zero(a, b):
    """a's magnitude, negative only when b < 0 (so b = -0.0 gives +a, unlike math.copysign)."""
    return -a if b < 0 else a


def quaternion_wxyz_of_matrix(M):
    """The released code's matrix -> quaternion rule (docs/inference.md). Called with M = R^T."""
    m = np.asarray(M, dtype=np.float64)
    w = 0.5 * math.sqrt(max(0.0, 1 + m[0, 0] + m[1, 1] + m[2, 2]))
    x = copysign_nonneg_zero(0.5 * math.sqrt(max(0.0, 1 + m[0, 0] - m[1, 1] - m[2, 2])), m[2, 1] - m[1, 2])
    y = copysign_nonneg_zero(0.5 * math.sqrt(max(0.0, 1 - m[0, 0] + m[1, 1] - m[2, 2])), m[0, 2] - m[2, 0])
    z = copysign_nonneg_zero(0.5 * math.sqrt(max(0.0, 1 - m[0, 0] - m[1, 1] + m[2, 2])), m[1, 0] - m[0, 1])
    return np.array([w, x, y, z])


def camera_token_geometry(K, E, feature_size, pad_size, pc_range):
    """g = [centre(3), quat(4), ray(3)] for every feature cell (row-major), shape [H*W, 10]."""
    H, W = feature_size
    pad_h, pad_w = pad_size
    R, t = E[:3, :3], E[:3, 3]
    pc_min, pc_max = np.asarray(pc_range[:3], np.float64), np.asarray(pc_range[3:], np.float64)

    r, c = np.meshgrid(np.arange(H, dtype=np.float64), np.arange(W, dtype=np.float64), indexing="ij")
    u = c * pad_w / W          # cell corner: no half-cell offset
    v = r * pad_h / H
    pixels = np.stack([u, v, np.ones_like(u)], axis=-1).reshape(-1, 3)
    d = pixels @ np.linalg.inv(K).T
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    ray = d @ R.T

    centre = (t - pc_min) / (pc_max - pc_min)
    quat = quaternion_wxyz_of_matrix(R.T)
    n = H * W
    return np.concatenate([np.broadcast_to(centre, (n, 3)), np.broadcast_to(quat, (n, 4)), ray], axis=1)


def key_padding_mask(feature_size, pad_size, input_size):
    """True for padded cells: floor(r*pad_h/H) >= H_in or floor(c*pad_w/W) >= W_in. [H*W] bool."""
    H, W = feature_size
    pad_h, pad_w = pad_size
    H_in, W_in = input_size
    rows = (np.arange(H) * pad_h) // H >= H_in
    cols = (np.arange(W) * pad_w) // W >= W_in
    return (rows[:, None] | cols[None, :]).reshape(-1)


def query_geometry(query_points):
    """[q(3), 1, 0, 0, 0, 0, 0, 0]: identity quaternion, zero ray (the default view)."""
    q = np.asarray(query_points, dtype=np.float64)
    g = np.zeros((len(q), D0))
    g[:, 0:3] = q
    g[:, 3] = 1.0
    return g


def fourier_frequencies(bands, f_max):
    """Linear bands f_k = 1 + k*(f_max-1)/(bands-1) (= linspace(1, f_max, bands))."""
    if bands == 1:
        return np.array([1.0])
    return 1.0 + np.arange(bands, dtype=np.float64) * (f_max - 1.0) / (bands - 1)


def fourier_encode(g, bands, f_max, dtype=torch.float32):
    """gamma(g): A[j*bands + k] = g_j * f_k; [sin(pi*A), cos(pi*A)]. Computed in float64,
    rounded to float32 once (the network's input). Returns a tensor [N, 2*D0*bands] of dtype
    (float32; float64 only for measuring the float32 rounding of the whole function)."""
    g = torch.as_tensor(np.ascontiguousarray(g), dtype=torch.float64)
    f = torch.as_tensor(fourier_frequencies(bands, f_max))
    A = (g[:, :, None] * f[None, None, :]).reshape(g.shape[0], -1)
    A = math.pi * A
    return torch.cat([torch.sin(A), torch.cos(A)], dim=1).to(dtype)


# ----------------------------------------------------------------------------------------------
# Past frame (2-frame models)
# ----------------------------------------------------------------------------------------------

def past_extrinsics(motion, rig):
    """Past cameras' cam2lidar in the current lidar frame, 4x4 float64 each."""
    motion = load_json(motion)
    if "cur_from_past" in motion:
        T = np.asarray(motion["cur_from_past"], dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError("cur_from_past must be 4x4")
        return [T @ E for E in rig.E]
    if "past_cam2lidar" in motion:
        past = [extrinsic_matrix(e) for e in motion["past_cam2lidar"]]
        if len(past) != rig.num_cameras:
            raise ValueError("past_cam2lidar needs one entry per camera")
        return past
    raise ValueError("motion needs cur_from_past or past_cam2lidar")


def mean_dt(motion, time_range, num_cameras=None):
    """mean_i(dt_i) / time_range; dt (t_current_image - t_past_image, seconds) is one number
    or one per camera."""
    dt = load_json(motion)["dt"]
    dt = [float(dt)] if isinstance(dt, (int, float)) else [float(v) for v in dt]
    if num_cameras is not None and len(dt) not in (1, num_cameras):
        raise ValueError(f"dt has {len(dt)} values for {num_cameras} cameras")
    return (sum(dt) / len(dt)) / time_range


# ----------------------------------------------------------------------------------------------
# The network (float32). Module names give the official state_dict layout (docs/checkpoints.md).
# ----------------------------------------------------------------------------------------------

class PositionalMLP(nn.Module):
    """`input_ray_encoding` / `output_det_encoding`: Linear, GELU, [Linear, GELU]..., Linear."""

    def __init__(self, in_dim, hidden_dims, out_dim):
        super().__init__()
        layers, d = [], in_dim
        for h in hidden_dims:
            layers += [nn.Linear(d, h), nn.GELU()]   # GELU: exact erf form
            d = h
        layers.append(nn.Linear(d, out_dim))
        self.mlp = nn.Sequential(*layers)

    def forward(self, x):
        return self.mlp(x)


class Attention(nn.Module):
    """mmcv's MultiheadAttention wrapper: the torch module sits under `attn`."""

    def __init__(self, embed_dims, num_heads):
        super().__init__()
        self.attn = nn.MultiheadAttention(embed_dims, num_heads, dropout=0.0, batch_first=True)

    def forward(self, query, key, value, key_padding_mask=None):
        # Unbatched [tokens, C] in and out; key_padding_mask True = token ignored (score -inf).
        mask = None if key_padding_mask is None else key_padding_mask[None]
        out, _ = self.attn(query[None], key[None], value[None],
                           key_padding_mask=mask, need_weights=False)
        return out[0]


class FFN(nn.Module):
    """mmcv FFN: layers[0] = (Linear, ReLU, Dropout), layers[1] = Linear."""

    def __init__(self, embed_dims, ffn_dims):
        super().__init__()
        self.layers = nn.Sequential(
            nn.Sequential(nn.Linear(embed_dims, ffn_dims), nn.ReLU(), nn.Dropout(0.0)),
            nn.Linear(ffn_dims, embed_dims))

    def forward(self, x):
        return self.layers(x)


class DecoderLayer(nn.Module):
    """Post-norm DETR decoder layer: self-attn, norm, cross-attn, norm, FFN, norm."""

    def __init__(self, embed_dims, num_heads, ffn_dims):
        super().__init__()
        self.attentions = nn.ModuleList([Attention(embed_dims, num_heads), Attention(embed_dims, num_heads)])
        self.ffns = nn.ModuleList([FFN(embed_dims, ffn_dims)])
        self.norms = nn.ModuleList([nn.LayerNorm(embed_dims, eps=1e-5) for _ in range(3)])

    def forward(self, x, query_pos, key, memory, key_padding_mask):
        q = x + query_pos
        x = self.norms[0](x + self.attentions[0](q, q, x))
        x = self.norms[1](x + self.attentions[1](x + query_pos, key, memory, key_padding_mask))
        x = self.norms[2](x + self.ffns[0](x))
        return x


class Decoder(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        C = cfg["embed_dims"]
        self.layers = nn.ModuleList([DecoderLayer(C, cfg["num_heads"], cfg["ffn_dims"])
                                     for _ in range(cfg["num_layers"])])
        self.post_norm = nn.LayerNorm(C, eps=1e-5)   # one LayerNorm shared by all layers

    def forward(self, query_pos, memory, key_pos, key_padding_mask):
        """Returns o_l = post_norm(x_l) for every layer, [L, M, C]; x_l (not o_l) feeds l+1."""
        key = memory + key_pos
        x = torch.zeros_like(query_pos)            # query content starts at zero
        outputs = []
        for layer in self.layers:
            x = layer(x, query_pos, key, memory, key_padding_mask)
            outputs.append(self.post_norm(x))
        return torch.stack(outputs)


class Transformer(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        self.det_decoders = Decoder(cfg)


def make_reg_branch(embed_dims, hidden_dims):
    layers, d = [], embed_dims
    for h in hidden_dims:
        layers += [nn.Linear(d, h), nn.ReLU()]
        d = h
    layers.append(nn.Linear(d, CODE_SIZE))
    return nn.Sequential(*layers)


class VEDetHead(nn.Module):
    """`pts_bbox_head`: PE MLPs, query points, decoder, class and box heads.

    Heads: one module shared by all layers (nn.ModuleList([head] * L), as trained and released:
    the state_dict then holds the same storage under every layer index), or, with
    independent_heads=True, one per layer."""

    def __init__(self, cfg, independent_heads=False):
        super().__init__()
        C, L = cfg["embed_dims"], cfg["num_layers"]
        num_classes = len(cfg["classes"])
        enc_dims = 2 * D0 * cfg["fourier_bands"]
        self.bands, self.f_max = cfg["fourier_bands"], cfg["max_frequency"]

        self.input_ray_encoding = PositionalMLP(enc_dims, cfg["pe_hidden_dims"], C)
        self.output_det_encoding = PositionalMLP(enc_dims, cfg["pe_hidden_dims"], C)
        self.query_points = nn.Parameter(torch.rand(cfg["num_query"], 3))
        self.det_transformer = Transformer(cfg)

        def cls_head():
            return nn.Sequential(nn.Linear(C, num_classes))

        def reg_head():
            return make_reg_branch(C, cfg["reg_hidden_dims"])

        if independent_heads:
            self.cls_branch = nn.ModuleList([cls_head() for _ in range(L)])
            self.reg_branch = nn.ModuleList([reg_head() for _ in range(L)])
        else:
            self.cls_branch = nn.ModuleList([cls_head()] * L)
            self.reg_branch = nn.ModuleList([reg_head()] * L)
        # Training-only loss weights; kept for the key layout, unused at inference.
        self.register_buffer("code_weights", torch.tensor([1.0] * 8 + [0.2] * (CODE_SIZE - 8)))

    def query_pos(self):
        g = query_geometry(self.query_points.detach().double().numpy())
        return self.output_det_encoding(fourier_encode(g, self.bands, self.f_max, self.query_points.dtype))

    def forward(self, memory, token_encoding, key_padding_mask):
        """memory [N, C] image features; token_encoding [N, 2*D0*bands] = gamma(g) of every
        token; key_padding_mask [N] bool. Returns key_pos, query_pos, layer_out [L, M, C],
        cls [L, M, classes] and the raw box code reg [L, M, 10] (before the correction)."""
        key_pos = self.input_ray_encoding(token_encoding)
        query_pos = self.query_pos()
        layer_out = self.det_transformer.det_decoders(query_pos, memory, key_pos, key_padding_mask)
        cls = torch.stack([self.cls_branch[l](o) for l, o in enumerate(layer_out)])
        reg = torch.stack([self.reg_branch[l](o) for l, o in enumerate(layer_out)])
        return {"key_pos": key_pos, "query_pos": query_pos, "layer_out": layer_out, "cls": cls, "reg": reg}


class VEDet(nn.Module):
    """Wrapper so that state_dict keys carry the official `pts_bbox_head.` prefix."""

    def __init__(self, cfg, independent_heads=False):
        super().__init__()
        self.pts_bbox_head = VEDetHead(cfg, independent_heads)


# ----------------------------------------------------------------------------------------------
# Reference correction and decode
# ----------------------------------------------------------------------------------------------

def inverse_sigmoid(x, eps=1e-5):
    x = x.clamp(min=0, max=1)
    return torch.log(x.clamp(min=eps) / (1 - x).clamp(min=eps))


def correct_boxes(reg, query_points, pc_range, mean_dt=None):
    """Raw box code [L, M, 10] -> cx, cy (m), log w, log l, cz (m), log h, sin, cos, vx, vy."""
    box = reg.clone()
    ref_logit = inverse_sigmoid(query_points)
    for code_index, axis in ((0, 0), (1, 1), (4, 2)):
        b = torch.sigmoid(reg[..., code_index] + ref_logit[:, axis])
        box[..., code_index] = b * (pc_range[axis + 3] - pc_range[axis]) + pc_range[axis]
    if mean_dt is not None:
        box[..., 8:10] = reg[..., 8:10] / mean_dt
    return box


def decode(cls_logits, boxes, cfg):
    """Last layer's logits [M, classes] and corrected boxes [M, 10] -> detections (dicts)."""
    classes = cfg["classes"]
    K = len(classes)
    scores = torch.sigmoid(torch.as_tensor(cls_logits)).reshape(-1).numpy()   # flat m*K + k
    order = np.argsort(-scores, kind="stable")[:cfg["max_num"]]   # ties: lower flat index first
    lo = np.asarray(cfg["post_center_range"][:3], np.float64)
    hi = np.asarray(cfg["post_center_range"][3:], np.float64)
    boxes = np.asarray(boxes, dtype=np.float64)
    dets = []
    for index in order:
        m, k = divmod(int(index), K)
        b = boxes[m]
        centre = np.array([b[0], b[1], b[4]])
        if not (np.all(centre >= lo) and np.all(centre <= hi)):
            continue
        w, l, h = math.exp(b[2]), math.exp(b[3]), math.exp(b[5])
        dets.append({"label": classes[k], "label_index": k, "score": float(scores[index]), "query": m,
                     "center": [b[0], b[1], b[4] - h / 2], "size": [w, l, h],
                     "yaw": math.atan2(b[6], b[7]), "velocity": [b[8], b[9]]})
    return dets


# ----------------------------------------------------------------------------------------------
# Putting it together
# ----------------------------------------------------------------------------------------------

def decoder_inputs(cfg, rig, features, prev_features=None, motion=None):
    """Tokens in (frame, camera, row, column) order, current frame first.

    Returns memory [N, C] float32, geometry [N, 10] float64, token_encoding float32,
    key_padding_mask [N] bool, and mean_dt (None for single-frame models)."""
    H, W = rig.feature_size(cfg)
    expected = (rig.num_cameras, cfg["embed_dims"], H, W)
    frames = [(np.asarray(features), rig.E)]
    dt = None
    if cfg["frames"] == 2:
        if prev_features is None or motion is None:
            raise ValueError("a 2-frame model needs prev_features and motion")
        frames.append((np.asarray(prev_features), past_extrinsics(motion, rig)))
        dt = mean_dt(motion, cfg["time_range"], rig.num_cameras)
    memory, geometry, mask = [], [], []
    cam_mask = key_padding_mask((H, W), rig.pad_size, rig.input_size)
    for feats, extrinsics in frames:
        if feats.shape != expected:
            raise ValueError(f"features shape {feats.shape}, expected {expected}")
        memory.append(torch.from_numpy(np.ascontiguousarray(feats, dtype=np.float32))
                      .permute(0, 2, 3, 1).reshape(-1, cfg["embed_dims"]))
        for K, E in zip(rig.K, extrinsics):
            geometry.append(camera_token_geometry(K, E, (H, W), rig.pad_size, cfg["pc_range"]))
            mask.append(cam_mask)
    geometry = np.concatenate(geometry)
    return {"memory": torch.cat(memory).contiguous(),
            "geometry": geometry,
            "token_encoding": fourier_encode(geometry, cfg["fourier_bands"], cfg["max_frequency"]),
            "key_padding_mask": torch.from_numpy(np.concatenate(mask)),
            "mean_dt": dt}


@torch.no_grad()
def run_reference(model, cfg, inputs):
    """All dumped tensors (numpy, the model's dtype: float32) and the detections."""
    head = model.pts_bbox_head if isinstance(model, VEDet) else model
    head.eval()
    out = head(inputs["memory"], inputs["token_encoding"], inputs["key_padding_mask"])
    box = correct_boxes(out["reg"], head.query_points.detach(), cfg["pc_range"], inputs["mean_dt"])
    tensors = {"key_pos": out["key_pos"], "query_pos": out["query_pos"], "layer_out": out["layer_out"],
               "head_cls": out["cls"], "head_box": box}
    tensors = {k: v.detach().contiguous().numpy() for k, v in tensors.items()}
    dets = decode(tensors["head_cls"][-1], tensors["head_box"][-1], cfg)
    return tensors, dets


def inputs_in_float64(inputs, cfg):
    """The same decoder inputs in float64 (the encoding not rounded to float32), for a
    model.double() run that measures how much float32 rounding moves this case's outputs."""
    out = dict(inputs)
    out["memory"] = inputs["memory"].double()
    out["token_encoding"] = fourier_encode(inputs["geometry"], cfg["fourier_bands"], cfg["max_frequency"],
                                           torch.float64)
    return out


def write_outputs(tensors, dets, dump_dir=None, dets_path=None):
    if dump_dir:
        os.makedirs(dump_dir, exist_ok=True)
        for name, value in tensors.items():
            np.save(os.path.join(dump_dir, name + ".npy"), value.astype(np.float32))
    if dets_path:
        with open(dets_path, "w") as f:
            json.dump({"precision": "float", "detections": dets}, f, indent=1)


def load_model(checkpoint_path, cfg):
    """A checkpoint (.pth or .safetensors) into a float32 model with one head per layer (this
    loads shared and per-layer heads alike, as docs/inference.md says)."""
    from checkpoint_io import load_state_dict
    sd = load_state_dict(checkpoint_path)
    prefix = "pts_bbox_head."
    head_sd = OrderedDict((k[len(prefix):], v.float()) for k, v in sd.items() if k.startswith(prefix))
    model = VEDet(cfg, independent_heads=True)
    head = model.pts_bbox_head
    # Training-only loss weights, 10 per decoded view (30 in a checkpoint trained with two
    # virtual views): not part of the inference function, whatever their length.
    head_sd["code_weights"] = head.code_weights.clone()
    expected = head.state_dict()
    for key, value in expected.items():
        if key not in head_sd:
            raise KeyError(f"{checkpoint_path}: missing key {prefix}{key}")
        if tuple(head_sd[key].shape) != tuple(value.shape):
            raise ValueError(f"{checkpoint_path}: {prefix}{key} has shape {tuple(head_sd[key].shape)}, "
                             f"expected {tuple(value.shape)}")
    unknown = sorted(set(head_sd) - set(expected))
    if unknown:
        raise KeyError(f"{checkpoint_path}: unknown key {prefix}{unknown[0]}")
    head.load_state_dict(head_sd, strict=True)
    return model.eval()


def main(argv=None):
    p = argparse.ArgumentParser(description="PyTorch reference run of the VEDet decoder")
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--config", required=True)
    p.add_argument("--rig", required=True)
    p.add_argument("--features", required=True)
    p.add_argument("--prev-features")
    p.add_argument("--motion")
    p.add_argument("--out", help="detections JSON")
    p.add_argument("--dump", help="directory for the dumped tensors")
    p.add_argument("--threads", type=int, default=os.cpu_count())
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    try:
        cfg = load_config(a.config)
        rig = Rig(a.rig)
        model = load_model(a.checkpoint, cfg)
        prev = np.load(a.prev_features) if a.prev_features else None
        inputs = decoder_inputs(cfg, rig, np.load(a.features), prev, a.motion)
        tensors, dets = run_reference(model, cfg, inputs)
        write_outputs(tensors, dets, a.dump, a.out)
    except (OSError, ValueError, KeyError, TypeError) as e:
        print(f"vedet_ref: {e}", file=sys.stderr)
        return 1
    print(f"{len(dets)} detections" + (f" -> {a.out}" if a.out else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
