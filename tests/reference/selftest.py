#!/usr/bin/python3
"""Self-checks of the PyTorch reference; standalone, exit status 1 on any failure.

    /usr/bin/python3 tests/reference/selftest.py

Where it can, a check is independent of vedet_ref.py's model code: hand-made rotations and
pixels, a band-order example worked by hand, the released model's key table (docs/checkpoints.md) typed in, and a second
implementation of the whole decoder in float64 written from the checkpoint's key names only
(plain tensor ops, no nn modules), run against the golden outputs of generated cases.
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import perf_env  # noqa: E402,F401  (before torch)

import json  # noqa: E402
import math  # noqa: E402
import shutil  # noqa: E402
import struct  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import traceback  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

import vedet_ref as ref  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
MODELS = os.path.join(ROOT, "models")
PY = "/usr/bin/python3"
CHECKS = []


def check(fn):
    CHECKS.append(fn)
    return fn


def close(a, b, tol, what=""):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    assert a.shape == b.shape, f"{what}: shape {a.shape} != {b.shape}"
    err = float(np.max(np.abs(a - b))) if a.size else 0.0
    assert err <= tol, f"{what}: max |diff| {err:.3g} > {tol:g}\n{a}\n{b}"


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def random_rotation(rng):
    q = rng.standard_normal(4)
    return ref.rotation_from_quaternion_wxyz(q)


# ---------------------------------------------------------------------------------------------
# Geometry
# ---------------------------------------------------------------------------------------------

@check
def quaternion_rule_hand_made():
    quat = ref.quaternion_wxyz_of_matrix
    close(quat(np.eye(3)), [1, 0, 0, 0], 0, "identity")
    # 180 deg about z, exact entries: every copysign reference value is 0 -> positive.
    close(quat(np.diag([-1.0, -1.0, 1.0])), [0, 0, 0, 1], 0, "180 about z, exact")
    # ... with a negative zero in m10: -0.0 - 0.0 = -0.0 is not < 0, so still positive
    # (math.copysign would give -1 here).
    M = np.diag([-1.0, -1.0, 1.0])
    M[1, 0] = -0.0
    assert math.copysign(1.0, M[1, 0] - M[0, 1]) < 0
    close(quat(M), [0, 0, 0, 1], 0, "180 about z, m10 = -0.0")
    # The same rotation built numerically: sin(pi) = 1.2e-16 makes (R^T)10 - (R^T)01 < 0, so
    # the rule gives -q of the exact case: q and -q differ, and the encoding sees the sign.
    R = rot_z(math.pi)
    close(quat(R.T), [0, 0, 0, -1], 1e-12, "180 about z from cos/sin(pi), R^T")
    close(quat(R), [0, 0, 0, 1], 1e-12, "180 about z from cos/sin(pi), R")


@check
def quaternion_of_transpose():
    # 90 deg about z: R's quaternion is (cos 45, 0, 0, sin 45); the encoding uses R^T, whose
    # quaternion is the conjugate.
    R = rot_z(math.pi / 2)
    h = math.sqrt(0.5)
    close(ref.quaternion_wxyz_of_matrix(R), [h, 0, 0, h], 1e-12, "quat(R)")
    g = ref.camera_token_geometry(np.eye(3), np.block([[R, np.zeros((3, 1))], [np.zeros((1, 3)), 1]]),
                                  (1, 1), (16, 16), [-1, -1, -1, 1, 1, 1])
    close(g[0, 3:7], [h, 0, 0, -h], 1e-12, "token quaternion = quat(R^T)")
    # Generic rotations away from 180 deg: the rule is a proper quaternion with w >= 0.
    rng = np.random.default_rng(0)
    for _ in range(20):
        M = random_rotation(rng)
        q = ref.quaternion_wxyz_of_matrix(M)
        if q[0] > 0.1:
            close(ref.rotation_from_quaternion_wxyz(q), M, 1e-9, "rule round trip")


@check
def cell_corner_rays():
    K = np.array([[800.0, 0.0, 310.0], [0.0, 790.0, 170.0], [0.0, 0.0, 1.0]])
    H, W, pad_h, pad_w = 4, 6, 64, 96
    g = ref.camera_token_geometry(K, np.eye(4), (H, W), (pad_h, pad_w), [-51.2, -51.2, -5, 51.2, 51.2, 3])

    def ray(u, v):
        d = np.linalg.solve(K, [u, v, 1.0])
        return d / np.linalg.norm(d)

    close(g[0, 7:10], ray(0, 0), 1e-12, "pixel (0,0): normalised K^-1 [0,0,1]")
    close(g[1, 7:10], ray(16, 0), 1e-12, "cell (0,1) at u = pad_w/W, no half-cell offset")
    close(g[W, 7:10], ray(0, 16), 1e-12, "cell (1,0) at v = pad_h/H")
    close(g[0, 0:3], [0.5, 0.5, 0.625], 1e-12, "centre of t = 0")
    # rotated camera: ray = R d
    R = rot_z(0.3)
    E = np.eye(4)
    E[:3, :3], E[:3, 3] = R, [10.24, -5.12, 1.0]
    g = ref.camera_token_geometry(K, E, (H, W), (pad_h, pad_w), [-51.2, -51.2, -5, 51.2, 51.2, 3])
    close(g[W + 2, 7:10], R @ ray(32, 16), 1e-12, "rotated ray")
    close(g[5, 0:3], [0.6, 0.45, 0.75], 1e-12, "centre (t - pc_min) / (pc_max - pc_min)")


@check
def token_geometry_loop_vs_vectorised():
    # An explicit per-cell loop over the -small rig's cameras, written from docs/inference.md.
    rig = ref.Rig(os.path.join(MODELS, "rigs", "nuscenes-scene0061-small.json"))
    cfg = ref.load_config(os.path.join(MODELS, "vedet_tiny_test.json"))
    H, W = rig.feature_size(cfg)
    pad_h, pad_w = rig.pad_size
    lo, hi = np.array(cfg["pc_range"][:3]), np.array(cfg["pc_range"][3:])
    for K, E in zip(rig.K, rig.E):
        g = ref.camera_token_geometry(K, E, (H, W), rig.pad_size, cfg["pc_range"])
        Minv = np.linalg.inv(K)
        M = E[:3, :3].T
        w = 0.5 * math.sqrt(max(0, 1 + M[0, 0] + M[1, 1] + M[2, 2]))
        x = 0.5 * math.sqrt(max(0, 1 + M[0, 0] - M[1, 1] - M[2, 2])) * (-1 if M[2, 1] - M[1, 2] < 0 else 1)
        y = 0.5 * math.sqrt(max(0, 1 - M[0, 0] + M[1, 1] - M[2, 2])) * (-1 if M[0, 2] - M[2, 0] < 0 else 1)
        z = 0.5 * math.sqrt(max(0, 1 - M[0, 0] - M[1, 1] + M[2, 2])) * (-1 if M[1, 0] - M[0, 1] < 0 else 1)
        for r in range(H):
            for c in range(W):
                d = Minv @ np.array([c * pad_w / W, r * pad_h / H, 1.0])
                expect = np.concatenate([(E[:3, 3] - lo) / (hi - lo), [w, x, y, z], E[:3, :3] @ d / np.linalg.norm(d)])
                close(g[r * W + c], expect, 1e-12, f"cell ({r},{c})")


@check
def resize_crop_and_intrinsics():
    # The rows of K scale by the resized image's size over the original's (ResizeCropFlipImage-
    # Full3D): 900 x 0.1875 = 168.75 truncates to 168, so the small rig's second row scales by
    # 168 / 900, not by s.
    for name, s, top, left, sx, sy in (("nuscenes-scene0061.json", 1.0, 260, 0, 1.0, 1.0),
                                       ("nuscenes-scene0061-1056x384.json", 0.66, 210, 0, 0.66, 0.66),
                                       ("nuscenes-scene0061-small.json", 0.1875, 48, 0, 0.1875, 168 / 900)):
        path = os.path.join(MODELS, "rigs", name)
        rig = ref.Rig(path)
        assert abs(rig.scale - s) < 1e-12 and rig.crop_top == top and rig.crop_left == left, \
            (name, rig.scale, rig.crop_top, rig.crop_left)
        K0 = np.array(json.load(open(path))["cameras"][0]["intrinsic"])
        expect = [[K0[0, 0] * sx, 0, K0[0, 2] * sx - left], [0, K0[1, 1] * sy, K0[1, 2] * sy - top], [0, 0, 1]]
        close(rig.K[0], expect, 1e-9, name)
    # crop_left: a wider resize than the input (s from the height)
    assert ref.resize_crop((900, 1600), (900, 1200)) == (1.0, 0, 200, 900, 1600)


@check
def small_rig_mask():
    rig = ref.Rig(os.path.join(MODELS, "rigs", "nuscenes-scene0061-small.json"))
    cfg = ref.load_config(os.path.join(MODELS, "vedet_tiny_test.json"))
    H, W = rig.feature_size(cfg)
    assert (H, W) == (8, 20) and rig.pad_size == (128, 320), (H, W, rig.pad_size)
    mask = ref.key_padding_mask((H, W), rig.pad_size, rig.input_size).reshape(H, W)
    expect = np.zeros((H, W), bool)
    expect[:, W - 1] = True
    assert (mask == expect).all(), mask.astype(int)
    for name in ("nuscenes-scene0061.json", "nuscenes-scene0061-1056x384.json"):
        r = ref.Rig(os.path.join(MODELS, "rigs", name))
        assert not ref.key_padding_mask(r.feature_size(cfg), r.pad_size, r.input_size).any(), name
    # rows too: input 100 rows padded to 128 at stride 16 -> rows 7 (v = 112 >= 100) masked
    m = ref.key_padding_mask((8, 4), (128, 64), (100, 64)).reshape(8, 4)
    assert m[7].all() and not m[:7].any()


@check
def rig_and_motion_forms_agree():
    path = os.path.join(MODELS, "rigs", "nuscenes-scene0061-small.json")
    rig_json = json.load(open(path))
    sys.path.insert(0, HERE)
    from make_case import quaternion_from_rotation, random_motion
    quat_json = json.loads(json.dumps(rig_json))
    for cam in quat_json["cameras"]:
        E = np.array(cam["cam2lidar"]["matrix"])
        cam["cam2lidar"] = {"rotation_wxyz": (-quaternion_from_rotation(E[:3, :3])).tolist(),
                            "translation": E[:3, 3].tolist()}
    cfg = ref.load_config(os.path.join(MODELS, "vedet_tiny_test.json"))
    a, b = ref.Rig(rig_json), ref.Rig(quat_json)
    for Ea, Eb in zip(a.E, b.E):
        close(Ea, Eb, 1e-6, "matrix vs rotation_wxyz cam2lidar")
    # motion: cur_from_past vs per-camera past_cam2lidar (matrix and quaternion forms)
    feats = np.zeros((6, cfg["embed_dims"], 8, 20), np.float32)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rot_z(0.05), [-2.0, 0.3, 0.01]
    m1 = {"cur_from_past": T.tolist(), "dt": 0.5}
    m2 = {"past_cam2lidar": [{"matrix": (T @ E).tolist()} for E in a.E], "dt": [0.5] * 6}
    m3 = {"past_cam2lidar": [{"rotation_wxyz": quaternion_from_rotation((T @ E)[:3, :3]).tolist(),
                              "translation": (T @ E)[:3, 3].tolist()} for E in a.E], "dt": [0.4, 0.6] * 3}
    g = [ref.decoder_inputs(cfg, a, feats, feats, m) for m in (m1, m2, m3)]
    close(g[0]["geometry"], g[1]["geometry"], 1e-12, "cur_from_past vs past matrices")
    close(g[0]["geometry"], g[2]["geometry"], 1e-6, "cur_from_past vs past quaternions")
    assert abs(g[0]["mean_dt"] - 0.5 / 3) < 1e-15 and abs(g[2]["mean_dt"] - 0.5 / 3) < 1e-15
    n = 6 * 8 * 20
    close(g[0]["geometry"][:n], ref.decoder_inputs(cfg, a, feats, feats, m1)["geometry"][:n], 0, "current")
    assert np.abs(g[0]["geometry"][n:, :7] - g[0]["geometry"][:n, :7]).max() > 0.01, "past frame did not move"
    # the generator's motion forms
    rng = np.random.default_rng(5)
    for form in ("past_matrix", "past_quat"):
        motion = random_motion(np.random.default_rng(7), a, form, "list")
        assert len(motion["past_cam2lidar"]) == 6 and len(motion["dt"]) == 6
    del rng


# ---------------------------------------------------------------------------------------------
# Encoding, correction, decode
# ---------------------------------------------------------------------------------------------

@check
def fourier_band_order():
    # bands = 3, f_max = 5: f = (1, 3, 5). A[j*3 + k] = g_j * f_k; 30 sines then 30 cosines.
    g = np.zeros((1, 10))
    g[0, 0], g[0, 1], g[0, 9] = 0.1, 0.25, -0.5
    enc = ref.fourier_encode(g, 3, 5).numpy()[0]
    assert enc.shape == (60,) and enc.dtype == np.float32
    A = np.zeros(30)
    A[0:3] = [0.1, 0.3, 0.5]
    A[3:6] = [0.25, 0.75, 1.25]
    A[27:30] = [-0.5, -1.5, -2.5]
    close(enc[:30], np.sin(np.pi * A), 1e-7, "sines")
    close(enc[30:], np.cos(np.pi * A), 1e-7, "cosines")
    close(enc[[2, 5, 29, 32, 35]], [1.0, math.sin(1.25 * math.pi), -1.0, math.cos(0.5 * math.pi), math.cos(1.25 * math.pi)],
          1e-7, "single entries")
    close(ref.fourier_frequencies(64, 8)[[0, 1, 63]], [1.0, 1 + 7 / 63, 8.0], 1e-15, "linear bands")


@check
def inverse_sigmoid_clamp():
    x = torch.tensor([-0.5, 0.0, 0.5, 1.0, 1.5, 0.25])
    y = ref.inverse_sigmoid(x).numpy()
    L = math.log(1e-5)
    close(y, [L, L, 0.0, -L, -L, math.log(0.25 / 0.75)], 1e-5, "inverse_sigmoid")


def small_cfg(**kw):
    cfg = {"classes": ["a", "b"], "max_num": 3, "post_center_range": [-10, -10, -5, 10, 10, 5]}
    cfg.update(kw)
    return cfg


@check
def topk_ties_to_lower_index():
    logits = np.array([[0.0, 1.0], [1.0, 0.0], [1.0, 1.0]], np.float32)   # flat 1, 2, 4, 5 tie
    boxes = np.zeros((3, 10), np.float32)
    boxes[:, 7] = 1.0
    dets = ref.decode(logits, boxes, small_cfg())
    assert [(d["query"], d["label_index"]) for d in dets] == [(0, 1), (1, 0), (2, 0)], dets
    assert torch.topk is not None   # torch.topk leaves tie order unspecified; we do not use it
    # more ties than max_num, larger: always the lowest flat indices
    logits = np.zeros((50, 2), np.float32)
    dets = ref.decode(logits, np.zeros((50, 10), np.float32), small_cfg(max_num=7))
    assert [d["query"] * 2 + d["label_index"] for d in dets] == list(range(7))


@check
def decode_box_fields_and_range():
    b = np.zeros((4, 10), np.float32)
    b[:, 2], b[:, 3], b[:, 5] = math.log(2.0), math.log(4.0), math.log(1.5)
    b[:, 6], b[:, 7] = 1.0, 0.0                                  # yaw = atan2(sin, cos) = pi/2
    b[0, [0, 1, 4]] = [10.0, -10.0, 5.0]                         # on the bounds: kept (inclusive)
    b[1, [0, 1, 4]] = [10.001, 0.0, 0.0]                         # outside x
    b[2, [0, 1, 4]] = [0.0, 0.0, -5.001]                         # outside z (the centre z)
    b[3, [0, 1, 4, 8, 9]] = [1.0, 2.0, 3.0, 0.5, -0.5]
    logits = np.array([[4.0, -9], [3.0, -9], [2.0, -9], [1.0, -9]], np.float32)
    dets = ref.decode(logits, b, small_cfg(max_num=4))
    assert [d["query"] for d in dets] == [0, 3], dets
    d = dets[1]
    close(d["center"], [1.0, 2.0, 3.0 - 0.75], 1e-6, "bottom centre z = cz - h/2")
    close(d["size"], [2.0, 4.0, 1.5], 1e-6, "sizes = exp")
    close([d["yaw"]], [math.pi / 2], 1e-6, "yaw")
    close(d["velocity"], [0.5, -0.5], 0, "velocity")
    assert d["label"] == "a" and abs(d["score"] - 1 / (1 + math.exp(-1))) < 1e-7
    # top max_num is taken before the range filter (fewer than max_num may remain)
    assert len(ref.decode(logits, b, small_cfg(max_num=2))) == 1


@check
def reference_correction():
    reg = torch.zeros(1, 2, 10)
    reg[0, 1, [0, 1, 4]] = torch.tensor([1.0, -1.0, 0.5])
    reg[0, :, 8:10] = torch.tensor([0.3, -0.6])
    q = torch.tensor([[0.5, 0.5, 0.5], [0.25, 0.75, 0.0]])
    pc = [-51.2, -51.2, -5.0, 51.2, 51.2, 3.0]
    box = ref.correct_boxes(reg, q, pc, mean_dt=0.5 / 3).numpy()[0]
    sig = lambda v: 1 / (1 + math.exp(-v))                       # noqa: E731
    logit = lambda p: math.log(max(p, 1e-5) / max(1 - p, 1e-5))  # noqa: E731
    close(box[0, [0, 1, 4]], [0.0, 0.0, -1.0], 1e-5, "centre of the range")
    close(box[1, [0, 1, 4]], [sig(1 + logit(0.25)) * 102.4 - 51.2, sig(-1 + logit(0.75)) * 102.4 - 51.2,
                              sig(0.5 + logit(0.0)) * 8 - 5], 1e-4, "corrected centre")
    close(box[:, 8:10], [[1.8, -3.6]] * 2, 1e-5, "velocity / mean_dt")
    close(ref.correct_boxes(reg, q, pc).numpy()[0][:, 8:10], [[0.3, -0.6]] * 2, 1e-7, "single frame: raw velocity")


# ---------------------------------------------------------------------------------------------
# Network pieces and layout
# ---------------------------------------------------------------------------------------------

@check
def mha_equals_hand_written_attention():
    torch.manual_seed(0)
    C, h, M, N = 8, 2, 3, 5
    att = ref.Attention(C, h).eval()
    with torch.no_grad():
        att.attn.in_proj_bias.normal_()
        att.attn.out_proj.bias.normal_()
    q_in, k_in, v_in = torch.randn(M, C), torch.randn(N, C), torch.randn(N, C)
    mask = torch.tensor([False, False, True, False, True])
    with torch.no_grad():
        out = att(q_in, k_in, v_in, mask)
        W, b = att.attn.in_proj_weight.double(), att.attn.in_proj_bias.double()
        Q = q_in.double() @ W[:C].T + b[:C]
        K = k_in.double() @ W[C:2 * C].T + b[C:2 * C]
        V = v_in.double() @ W[2 * C:].T + b[2 * C:]
        d = C // h
        heads = []
        for i in range(h):
            s = Q[:, i * d:(i + 1) * d] @ K[:, i * d:(i + 1) * d].T / math.sqrt(d)
            s[:, mask] = -math.inf
            heads.append(torch.softmax(s, dim=1) @ V[:, i * d:(i + 1) * d])
        expect = torch.cat(heads, 1) @ att.attn.out_proj.weight.double().T + att.attn.out_proj.bias.double()
        close(out.numpy(), expect.numpy(), 1e-5, "MHA vs softmax(QK^T/sqrt(d))V")
        v2 = v_in.clone()
        v2[mask] = 1e3
        close(att(q_in, k_in, v2, mask).numpy(), out.numpy(), 0, "masked tokens have no influence")


def spec_section7_keys(L=6, C=256, F=2048, M=900, K=10, enc=1280, hid=1920, reg=(512, 512)):
    """The key table of docs/checkpoints.md for the released model, typed in."""
    keys = {}
    for p in ("input_ray_encoding", "output_det_encoding"):
        keys[f"{p}.mlp.0.weight"], keys[f"{p}.mlp.0.bias"] = (hid, enc), (hid,)
        keys[f"{p}.mlp.2.weight"], keys[f"{p}.mlp.2.bias"] = (C, hid), (C,)
    keys["query_points"] = (M, 3)
    for l in range(L):
        base = f"det_transformer.det_decoders.layers.{l}."
        for a in (0, 1):
            keys[base + f"attentions.{a}.attn.in_proj_weight"] = (3 * C, C)
            keys[base + f"attentions.{a}.attn.in_proj_bias"] = (3 * C,)
            keys[base + f"attentions.{a}.attn.out_proj.weight"] = (C, C)
            keys[base + f"attentions.{a}.attn.out_proj.bias"] = (C,)
        keys[base + "ffns.0.layers.0.0.weight"], keys[base + "ffns.0.layers.0.0.bias"] = (F, C), (F,)
        keys[base + "ffns.0.layers.1.weight"], keys[base + "ffns.0.layers.1.bias"] = (C, F), (C,)
        for n in range(3):
            keys[base + f"norms.{n}.weight"], keys[base + f"norms.{n}.bias"] = (C,), (C,)
        keys[f"cls_branch.{l}.0.weight"], keys[f"cls_branch.{l}.0.bias"] = (K, C), (K,)
        keys[f"reg_branch.{l}.0.weight"], keys[f"reg_branch.{l}.0.bias"] = (reg[0], C), (reg[0],)
        keys[f"reg_branch.{l}.2.weight"], keys[f"reg_branch.{l}.2.bias"] = (reg[1], reg[0]), (reg[1],)
        keys[f"reg_branch.{l}.4.weight"], keys[f"reg_branch.{l}.4.bias"] = (10, reg[1]), (10,)
    keys["det_transformer.det_decoders.post_norm.weight"] = (C,)
    keys["det_transformer.det_decoders.post_norm.bias"] = (C,)
    keys["code_weights"] = (10,)
    return {"pts_bbox_head." + k: v for k, v in keys.items()}


@check
def released_state_dict_layout():
    cfg = ref.load_config(os.path.join(MODELS, "vedet_v299_1600x640_2frame.json"))
    sd = ref.VEDet(cfg).state_dict()
    expect = spec_section7_keys()
    got = {k: tuple(v.shape) for k, v in sd.items()}
    missing, extra = sorted(set(expect) - set(got)), sorted(set(got) - set(expect))
    assert not missing and not extra, f"missing {missing[:5]}, extra {extra[:5]}"
    wrong = [(k, got[k], expect[k]) for k in expect if got[k] != expect[k]]
    assert not wrong, wrong[:5]
    for branch, names in (("cls_branch", ["0.weight", "0.bias"]), ("reg_branch", ["0.weight", "4.bias"])):
        for n in names:
            ptrs = {sd[f"pts_bbox_head.{branch}.{l}.{n}"].data_ptr() for l in range(6)}
            assert len(ptrs) == 1, f"{branch}.*.{n} not one shared storage"
    sd2 = ref.VEDet(cfg, independent_heads=True).state_dict()
    assert set(sd2) == set(sd)
    ptrs = {sd2[f"pts_bbox_head.cls_branch.{l}.0.weight"].data_ptr() for l in range(6)}
    assert len(ptrs) == 6, "independent heads share storage"
    # general reg_hidden_dims / pe_hidden_dims
    cfg3 = dict(cfg, reg_hidden_dims=[64, 32, 16], pe_hidden_dims=[40, 20], num_layers=1)
    sd3 = ref.VEDet(cfg3).state_dict()
    assert tuple(sd3["pts_bbox_head.reg_branch.0.6.weight"].shape) == (10, 16)
    assert tuple(sd3["pts_bbox_head.input_ray_encoding.mlp.4.weight"].shape) == (256, 20)


# ---------------------------------------------------------------------------------------------
# Generated cases, an independent float64 decoder, checkpoint formats, compare.py
# ---------------------------------------------------------------------------------------------

def independent_decoder(sd, cfg, geometry, memory, mask, mean_dt):
    """The whole function in float64 from the key names only (docs/inference.md)."""
    P = lambda k: sd["pts_bbox_head." + k].double()   # noqa: E731
    C, Hh, L = cfg["embed_dims"], cfg["num_heads"], cfg["num_layers"]
    bands, f_max = cfg["fourier_bands"], cfg["max_frequency"]

    def gamma(g):
        f = np.linspace(1.0, f_max, bands)
        A = np.concatenate([g[:, j:j + 1] * f[None, :] for j in range(g.shape[1])], axis=1)
        return torch.from_numpy(np.concatenate([np.sin(np.pi * A), np.cos(np.pi * A)], axis=1))

    def mlp(prefix, x):
        n = len(cfg["pe_hidden_dims"]) + 1
        for i in range(n):
            x = x @ P(f"{prefix}.mlp.{2 * i}.weight").T + P(f"{prefix}.mlp.{2 * i}.bias")
            if i < n - 1:
                x = 0.5 * x * (1 + torch.erf(x / math.sqrt(2)))
        return x

    def ln(x, prefix):
        mu = x.mean(-1, keepdim=True)
        var = ((x - mu) ** 2).mean(-1, keepdim=True)
        return (x - mu) / torch.sqrt(var + 1e-5) * P(prefix + ".weight") + P(prefix + ".bias")

    def mha(prefix, q, k, v, key_mask):
        W, b = P(prefix + ".in_proj_weight"), P(prefix + ".in_proj_bias")
        Q, K, V = q @ W[:C].T + b[:C], k @ W[C:2 * C].T + b[C:2 * C], v @ W[2 * C:].T + b[2 * C:]
        d = C // Hh
        outs = []
        for i in range(Hh):
            s = Q[:, i * d:(i + 1) * d] @ K[:, i * d:(i + 1) * d].T / math.sqrt(d)
            if key_mask is not None:
                s[:, key_mask] = -math.inf
            outs.append(torch.softmax(s, 1) @ V[:, i * d:(i + 1) * d])
        return torch.cat(outs, 1) @ P(prefix + ".out_proj.weight").T + P(prefix + ".out_proj.bias")

    key_pos = mlp("input_ray_encoding", gamma(geometry))
    qpts = P("query_points")
    qg = np.zeros((len(qpts), 10))
    qg[:, :3], qg[:, 3] = qpts.numpy(), 1.0
    query_pos = mlp("output_det_encoding", gamma(qg))
    X = memory.double()
    x = torch.zeros_like(query_pos)
    outs, cls, box = [], [], []
    for l in range(L):
        base = f"det_transformer.det_decoders.layers.{l}."
        x = ln(x + mha(base + "attentions.0.attn", x + query_pos, x + query_pos, x, None), base + "norms.0")
        x = ln(x + mha(base + "attentions.1.attn", x + query_pos, X + key_pos, X, mask), base + "norms.1")
        h = torch.relu(x @ P(base + "ffns.0.layers.0.0.weight").T + P(base + "ffns.0.layers.0.0.bias"))
        x = ln(x + h @ P(base + "ffns.0.layers.1.weight").T + P(base + "ffns.0.layers.1.bias"), base + "norms.2")
        o = ln(x, "det_transformer.det_decoders.post_norm")
        outs.append(o)
        cls.append(o @ P(f"cls_branch.{l}.0.weight").T + P(f"cls_branch.{l}.0.bias"))
        r = o
        n = len(cfg["reg_hidden_dims"]) + 1
        for i in range(n):
            r = r @ P(f"reg_branch.{l}.{2 * i}.weight").T + P(f"reg_branch.{l}.{2 * i}.bias")
            if i < n - 1:
                r = torch.relu(r)
        b = r.clone()
        pc = cfg["pc_range"]
        for c, axis in ((0, 0), (1, 1), (4, 2)):
            p = qpts[:, axis].clamp(0, 1)
            ref_logit = torch.log(p.clamp(min=1e-5) / (1 - p).clamp(min=1e-5))
            b[:, c] = torch.sigmoid(r[:, c] + ref_logit) * (pc[axis + 3] - pc[axis]) + pc[axis]
        if mean_dt is not None:
            b[:, 8:10] = r[:, 8:10] / mean_dt
        box.append(b)
    return {"key_pos": key_pos, "query_pos": query_pos, "layer_out": torch.stack(outs),
            "head_cls": torch.stack(cls), "head_box": torch.stack(box)}


def make_case(out, *args):
    cmd = [PY, os.path.join(HERE, "make_case.py"), "--out", out] + list(args)
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, f"{' '.join(cmd)}\n{res.stdout}\n{res.stderr}"
    return json.load(open(os.path.join(out, "case.json")))


def run_compare(*args):
    res = subprocess.run([PY, os.path.join(HERE, "compare.py")] + list(args), capture_output=True, text=True)
    return res.returncode, res.stdout + res.stderr


TMP = tempfile.mkdtemp(prefix="vedet-ref-selftest-")
CASES = {}


def case(name):
    """Generated once, shared by the checks below."""
    if name not in CASES:
        tiny = os.path.join(MODELS, "vedet_tiny_test.json")
        small = os.path.join(MODELS, "rigs", "nuscenes-scene0061-small.json")
        args = {"fp32": ["--config", tiny, "--rig", small, "--seed", "11"],
                "fp16_st": ["--config", tiny, "--rig", "random", "--input-size", "120", "300", "--seed", "12",
                            "--dtype", "fp16", "--format", "safetensors", "--motion-form", "past_matrix"],
                "bf16_indep": ["--config", tiny, "--rig", small, "--seed", "13", "--dtype", "bf16",
                               "--independent-heads", "--motion-form", "past_quat", "--dt-form", "scalar"]}[name]
        out = os.path.join(TMP, name)
        CASES[name] = (out, make_case(out, *args))
    return CASES[name]


def golden_vs_independent(name):
    from checkpoint_io import load_state_dict
    out, info = case(name)
    cfg = ref.load_config(info["config"])
    rig = ref.Rig(info["rig"])
    prev = np.load(os.path.join(out, "prev_features.npy"))
    inputs = ref.decoder_inputs(cfg, rig, np.load(os.path.join(out, "features.npy")), prev,
                                os.path.join(out, "motion.json"))
    sd = load_state_dict(os.path.join(out, info["files"]["checkpoint"]))
    mean_dt = ref.mean_dt(os.path.join(out, "motion.json"), cfg["time_range"])
    with torch.no_grad():
        expect = independent_decoder(sd, cfg, inputs["geometry"], inputs["memory"], inputs["key_padding_mask"], mean_dt)
    figures = []
    for k, v in expect.items():
        g = np.load(os.path.join(out, "golden", k + ".npy"))
        v = v.numpy()
        assert g.shape == v.shape, (k, g.shape, v.shape)
        rel = np.abs(g - v).max() / np.sqrt(np.mean(v ** 2))
        figures.append(f"{k} {rel:.1e}")
        assert rel < 2e-5, f"{name}: golden {k} vs float64 independent: {rel:.3g}"
    # detections: independent top-k by (-score, flat index)
    scores = 1 / (1 + np.exp(-expect["head_cls"][-1].numpy().reshape(-1)))
    order = sorted(range(len(scores)), key=lambda i: (-scores[i], i))[:cfg["max_num"]]
    dets = json.load(open(os.path.join(out, "golden", "dets.json")))["detections"]
    cut = dets[-1]["score"]
    want = [divmod(i, len(cfg["classes"])) for i in order if scores[i] > cut + 1e-4]
    got = [(d["query"], d["label_index"]) for d in dets if d["score"] > cut + 1e-4]
    assert want == got, f"{name}: detections differ from the independent decode"
    print(f"       {name}: golden vs float64 independent decoder: " + ", ".join(figures))


@check
def golden_matches_independent_fp32():
    golden_vs_independent("fp32")


@check
def golden_matches_independent_fp16_safetensors():
    golden_vs_independent("fp16_st")


@check
def golden_matches_independent_bf16_independent_heads():
    golden_vs_independent("bf16_indep")


@check
def case_is_not_degenerate():
    out, info = case("fp32")
    s = info["stats"]
    for k in ("key_pos", "query_pos"):
        assert s[k]["spread_across_rows"] > 0.3, (k, s[k])
    lo = np.load(os.path.join(out, "golden", "layer_out.npy"))[-1]
    cls = np.load(os.path.join(out, "golden", "head_cls.npy"))[-1]
    spread_lo, spread_cls = np.std(lo, axis=0).mean(), np.std(cls, axis=0).mean()
    print(f"       last layer: layer_out std across queries {spread_lo:.3f}, logits {spread_cls:.3f}")
    assert spread_lo > 0.15, f"queries' outputs too similar ({spread_lo:.3f})"
    assert spread_cls > 0.5, f"logits vary too little across queries ({spread_cls:.3f})"
    n_valid = info["tokens"] - info["masked_tokens"]
    for key, n_eff in info["calibration_median_participation"].items():
        limit = 0.3 * (n_valid if "cross" in key else 40)     # make_case aims at 1/8 and 1/4
        assert n_eff <= limit, f"{key}: attention close to uniform ({n_eff:.1f} effective keys)"
    assert info["masked_tokens"] == 2 * 6 * 8, info["masked_tokens"]


@check
def checkpoint_pth_layout():
    out, info = case("fp32")
    obj = torch.load(os.path.join(out, "checkpoint.pth"), map_location="cpu")
    assert set(obj) == {"meta", "state_dict", "optimizer"} and obj["meta"]["epoch"] == 24
    sd = obj["state_dict"]
    assert any(k.startswith("img_backbone.") for k in sd) and any(k.startswith("img_neck.") for k in sd)
    assert sd["img_backbone.stem.stem_1/norm.num_batches_tracked"].dtype == torch.int64
    ptrs = {sd[f"pts_bbox_head.reg_branch.{l}.0.weight"].data_ptr() for l in range(2)}
    assert len(ptrs) == 1, "shared heads lost their shared storage in the file"
    assert all(v.dtype == torch.float32 for k, v in sd.items() if k.startswith("pts_bbox_head."))
    assert hasattr(sd, "_metadata")
    _, info3 = case("bf16_indep")
    sd3 = torch.load(os.path.join(CASES["bf16_indep"][0], "checkpoint.pth"), map_location="cpu")["state_dict"]
    assert all(v.dtype == torch.bfloat16 for v in sd3.values() if v.is_floating_point())
    a, b = sd3["pts_bbox_head.cls_branch.0.0.weight"], sd3["pts_bbox_head.cls_branch.1.0.weight"]
    assert a.data_ptr() != b.data_ptr() and not torch.equal(a, b), "independent heads are not independent"


@check
def checkpoint_safetensors_layout():
    out, info = case("fp16_st")
    path = os.path.join(out, "checkpoint.safetensors")
    raw = open(path, "rb").read()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n])
    assert n % 8 == 0
    end = 0
    for k, v in header.items():
        if k == "__metadata__":
            continue
        begin, stop = v["data_offsets"]
        assert begin == end, f"{k}: not contiguous"
        size = {"F16": 2, "F32": 4, "BF16": 2, "I64": 8}[v["dtype"]] * int(np.prod(v["shape"], dtype=np.int64))
        assert stop - begin == size, k
        end = stop
        if k.startswith("pts_bbox_head."):
            assert v["dtype"] == "F16", (k, v["dtype"])
    assert 8 + n + end == len(raw), "trailing or missing bytes"
    assert header["img_backbone.stem.stem_1/norm.num_batches_tracked"] == {"dtype": "I64", "shape": [],
                                                                           "data_offsets": header["img_backbone.stem.stem_1/norm.num_batches_tracked"]["data_offsets"]}
    keys = {k for k in header if k.startswith("pts_bbox_head.")}
    cfg = ref.load_config(info["config"])
    assert keys == set(ref.VEDet(cfg).state_dict()), "key set differs from the model's"
    rig = json.load(open(os.path.join(out, "rig.json")))
    assert len(rig["cameras"]) == 6 and all("rotation_wxyz" in c["cam2lidar"] for c in rig["cameras"])


@check
def deterministic_from_seed():
    out, info = case("fp32")
    again = os.path.join(TMP, "fp32_again")
    make_case(again, "--config", info["config"], "--rig", info["rig"], "--seed", "11")
    for f in ("features.npy", "prev_features.npy", "golden/layer_out.npy", "golden/head_box.npy"):
        assert np.array_equal(np.load(os.path.join(out, f)), np.load(os.path.join(again, f))), f
    assert open(os.path.join(out, "golden/dets.json")).read() == open(os.path.join(again, "golden/dets.json")).read()
    assert open(os.path.join(out, "motion.json")).read() == open(os.path.join(again, "motion.json")).read()


@check
def cli_reproduces_golden_and_compare_judges():
    out, info = case("bf16_indep")
    run = os.path.join(TMP, "run")
    cmd = [PY, os.path.join(HERE, "vedet_ref.py"), "--checkpoint", os.path.join(out, "checkpoint.pth"),
           "--config", info["config"], "--rig", info["rig"], "--features", os.path.join(out, "features.npy"),
           "--prev-features", os.path.join(out, "prev_features.npy"), "--motion", os.path.join(out, "motion.json"),
           "--out", os.path.join(run, "dets.json"), "--dump", run]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    golden = os.path.join(out, "golden")
    rc, text = run_compare("--golden", golden, "--dump", run, "--dets", os.path.join(run, "dets.json"), "--rtol", "0")
    assert rc == 0, text
    # a perturbed tensor fails
    lo = np.load(os.path.join(run, "layer_out.npy"))
    lo[1, 3, 5] += 3e-4 * np.sqrt(np.mean(lo ** 2))
    np.save(os.path.join(run, "layer_out.npy"), lo)
    rc, text = run_compare("--golden", golden, "--dump", run)
    assert rc == 1 and "layer_out" in text, text
    shutil.copy(os.path.join(golden, "layer_out.npy"), os.path.join(run, "layer_out.npy"))
    # a small perturbation of the metres channels passes (whole-tensor scale), of sin does not
    hb = np.load(os.path.join(golden, "head_box.npy"))
    hb2 = hb.copy()
    hb2[..., 6] += 5e-4
    np.save(os.path.join(run, "head_box.npy"), hb2)
    rc, text = run_compare("--golden", golden, "--dump", run)
    assert rc == 1 and "sin" in text, text
    np.save(os.path.join(run, "head_box.npy"), hb)
    # wrong shape
    np.save(os.path.join(run, "query_pos.npy"), np.load(os.path.join(golden, "query_pos.npy"))[:-1])
    rc, text = run_compare("--golden", golden, "--dump", run)
    assert rc == 1 and "shape" in text, text
    shutil.copy(os.path.join(golden, "query_pos.npy"), os.path.join(run, "query_pos.npy"))
    # detections: a dropped top detection, a moved box, an extra one
    dets = json.load(open(os.path.join(golden, "dets.json")))
    for mutate, word in ((lambda d: d.pop(0), "missing"),
                         (lambda d: d[0]["center"].__setitem__(0, d[0]["center"][0] + 0.01), "center"),
                         (lambda d: d[0].__setitem__("query", (d[0]["query"] + 1) % 40), "not in the golden")):
        bad = json.loads(json.dumps(dets))
        mutate(bad["detections"])
        json.dump(bad, open(os.path.join(run, "bad.json"), "w"))
        rc, text = run_compare("--golden", golden, "--dump", run, "--dets", os.path.join(run, "bad.json"))
        assert rc == 1 and word in text, text
    rc, text = run_compare("--golden", golden, "--dump", run, "--dets", os.path.join(run, "dets.json"))
    assert rc == 0, text


def main():
    torch.set_num_threads(os.cpu_count())
    passed = failed = 0
    try:
        for fn in CHECKS:
            try:
                fn()
                passed += 1
                print(f"ok     {fn.__name__}")
            except Exception as e:   # noqa: BLE001  (report every failing check)
                failed += 1
                print(f"FAIL   {fn.__name__}: {e}")
                traceback.print_exc(limit=3)
    finally:
        shutil.rmtree(TMP, ignore_errors=True)
    print(f"{passed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
