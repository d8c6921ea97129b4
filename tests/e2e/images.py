#!/usr/bin/python3
"""Camera images in, boxes out: the float path's backbone and neck against PyTorch.

synthetic: the trained synthetic model (models/synthetic) on its validation seeds. Each frame is
  rendered (generate.py), written as six PNGs and
  1. run through the PyTorch model of train.py (backbone + neck from the checkpoint): these
     features must equal the committed val/features/<id>.npy (the validation set is reproducible
     from its seeds);
  2. run through `vedet-run --checkpoint --images` (--features-out): the C++ features must match
     PyTorch's (max|diff| / RMS <= --rtol) and its detections the PyTorch reference's on the
     committed features (val/dets_torch.json; tests/reference/compare.py's matching rule);
  3. the first frame again with --threads 1 and 2: byte-identical features (threads split output
     pixels, never a sum).

vovnet: the released backbone (VoVNetCP V-99-eSE + CPFPN, tests/reference/vovnet_ref.py) with
  random weights and BatchNorm statistics, in a checkpoint with the released keys beside a random
  2-frame decoder (make_case.py, the released configuration, a reduced random rig), stored in
  --dtype; random camera images for the current and the past frame. The C++ features must match
  PyTorch's on the same (rounded) weights, and `vedet-run --images --prev-images` must give the
  detections of `vedet-run --features --prev-features` on PyTorch's features (so the past frame's
  images reach the past frame's slot).

Run with Debian's /usr/bin/python3 (python3-torch, python3-opencv). Exit 0 when everything holds.
"""
import argparse
import json
import os
import subprocess
import sys
import time
from types import SimpleNamespace

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
SYN = os.path.join(ROOT, "models", "synthetic")
sys.path.insert(0, os.path.join(ROOT, "tests", "reference"))
sys.path.insert(0, SYN)

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

import compare  # noqa: E402
import vedet_ref as ref  # noqa: E402


def run(cmd):
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        sys.stderr.write(p.stdout + p.stderr)
        raise SystemExit(f"failed ({p.returncode}): {' '.join(cmd)}")
    return p.stdout


def write_pngs(images, directory, prefix="cam"):
    os.makedirs(directory, exist_ok=True)
    paths = []
    for i, im in enumerate(images):
        path = os.path.join(directory, f"{prefix}{i}.png")
        if not cv2.imwrite(path, np.ascontiguousarray(im)):
            raise SystemExit(f"cannot write {path}")
        paths.append(path)
    return paths


def feature_error(name, got, want, rtol, failures):
    if got.shape != want.shape:
        failures.append(f"{name}: shape {got.shape}, expected {want.shape}")
        return float("inf")
    rel, diff = compare.relative_error(got, want)
    if not rel <= rtol:
        failures.append(f"{name}: max|diff| / RMS = {rel:.3g} (max|diff| {diff:.3g}) > {rtol:g}")
    return rel


def match_detections(name, golden, dets_path, work, failures):
    """compare.py's detection rule: every golden detection above the cut is in the run."""
    gdir = os.path.join(work, "golden_" + name)
    os.makedirs(gdir, exist_ok=True)
    with open(os.path.join(gdir, "dets.json"), "w") as f:
        json.dump({"detections": golden}, f)
    opts = SimpleNamespace(score_tol=1e-4, box_tol=1e-3, yaw_tol=1e-3, margin=1e-4)
    local = []
    required, matched = compare.compare_dets(gdir, dets_path, opts, local)
    failures += [f"{name}: {x}" for x in local]
    if required == 0:
        failures.append(f"{name}: no detections to compare")
    return required, matched


def synthetic(a):
    import generate as gen
    import train as T
    torch.set_num_threads(a.threads)
    config = os.path.join(SYN, "vedet_synthetic.json")
    rig_path = os.path.join(SYN, "rig.json")
    checkpoint = os.path.join(SYN, "checkpoint.pth")
    cfg = ref.load_config(config)
    rig = ref.Rig(rig_path)
    two = cfg["frames"] == 2
    model = T.load_trained(checkpoint, cfg)
    os.makedirs(a.work, exist_ok=True)
    # The same checkpoint as a single-frame model (the decoder's weights do not depend on the
    # frame count): for the checks that need one.
    single_config = os.path.join(a.work, "single_frame.json")
    with open(config) as f:
        single = json.load(f)
    with open(single_config, "w") as f:
        json.dump(dict(single, frames=1), f)
    with open(os.path.join(SYN, "val", "dets_torch.json")) as f:
        torch_dets = {fr["id"]: fr["detections"] for fr in json.load(f)["frames"]}
    failures, worst_ref, worst_cpp, dets_total, ms = [], 0.0, 0.0, 0, []
    vedet_run = os.path.join(a.bin, "vedet-run")
    common = ["--checkpoint", checkpoint, "--config", config, "--rig", rig_path]
    first = None
    for seed in range(a.first_seed, a.first_seed + a.frames):
        fid = gen.frame_id(seed)
        _, images, _, prev, motion = gen.render_frame(seed, rig, past=two)
        with torch.no_grad():
            want = model.image_features(T.prepare_images(images[None], rig)).numpy()
        committed = np.load(os.path.join(SYN, "val", "features", fid + ".npy"))
        worst_ref = max(worst_ref, feature_error(f"{fid} PyTorch vs committed", want, committed,
                                                 a.rtol, failures))
        d = os.path.join(a.work, fid)
        pngs = write_pngs(images, d)
        past = []
        if two:
            with torch.no_grad():
                want_prev = model.image_features(T.prepare_images(prev[None], rig)).numpy()
            committed = np.load(os.path.join(SYN, "val", "prev_features", fid + ".npy"))
            worst_ref = max(worst_ref, feature_error(f"{fid} past frame, PyTorch vs committed", want_prev,
                                                     committed, a.rtol, failures))
            with open(os.path.join(d, "motion.json"), "w") as f:
                json.dump(motion, f)
            past = ["--prev-images"] + write_pngs(prev, os.path.join(d, "prev")) + \
                   ["--motion", os.path.join(d, "motion.json")]
        feats, dets = os.path.join(d, "features.npy"), os.path.join(d, "dets.json")
        t0 = time.time()
        run([vedet_run] + common + ["--images"] + pngs + past + ["--out", dets, "--features-out", feats,
                                                                 "--threads", str(a.threads)])
        ms.append(1e3 * (time.time() - t0))
        worst_cpp = max(worst_cpp, feature_error(f"{fid} C++ vs PyTorch", np.load(feats), want,
                                                 a.rtol, failures))
        required, _ = match_detections(fid, torch_dets[fid], dets, a.work, failures)
        dets_total += required
        if first is None:
            first = (d, pngs, past)
    # Thread count does not change a bit (detections included).
    d, pngs, past = first
    outs, dets_out = [], []
    for threads in (1, 2):
        f = os.path.join(d, f"features_t{threads}.npy")
        run([vedet_run] + common + ["--images"] + pngs + past + ["--out", os.path.join(d, f"dets_t{threads}.json"),
                                                                 "--features-out", f, "--threads", str(threads)])
        outs.append(open(f, "rb").read())
        dets_out.append(open(os.path.join(d, f"dets_t{threads}.json"), "rb").read())
    if dets_out[0] != dets_out[1]:
        failures.append("detections with --threads 1 and --threads 2 differ")
    if outs[0] != outs[1]:
        failures.append("features with --threads 1 and --threads 2 differ")
    # --images-dir: the same images by camera name (one a JPEG-named PNG would be wrong: PNGs).
    named = os.path.join(d, "named")
    os.makedirs(named, exist_ok=True)
    for name, png in zip(rig.names, pngs):
        dst = os.path.join(named, name + ".png")
        if not os.path.exists(dst):
            os.symlink(png, dst)
    f = os.path.join(d, "features_dir.npy")
    run([vedet_run] + common + ["--images-dir", named] + past + ["--out", os.path.join(d, "dets_dir.json"),
                                                                 "--features-out", f, "--threads", "2"])
    if open(f, "rb").read() != outs[1]:
        failures.append("--images-dir gives other features than --images with the same files")
    from tool_check import check_error
    os.remove(os.path.join(named, rig.names[3] + ".png"))
    check_error(failures, "bad input: --images-dir without one camera", vedet_run,
                common + ["--images-dir", named] + past + ["--out", os.path.join(d, "x.json")], 1,
                [named, rig.names[3]])
    check_error(failures, "bad input: --out into --images-dir's image", vedet_run,
                common + ["--images-dir", named] + past + ["--out", os.path.join(named, rig.names[0] + ".png")], 2,
                [rig.names[0] + ".png"])
    if two:
        check_error(failures, "bad input: a 2-frame model without the past frame", vedet_run,
                    common + ["--images"] + pngs + ["--out", os.path.join(d, "x.json")], 1, ["past"])
    bad_inputs(vedet_run, checkpoint, config, single_config, rig_path, pngs, past, d, failures)
    for rig_name in ("synthetic", "nuscenes-scene0061-small"):
        resize_check(a, vedet_run, checkpoint, single_config, rig_name, failures)
    print(f"{a.frames} frames: PyTorch vs committed features worst max|diff|/RMS {worst_ref:.3g}; "
          f"C++ vs PyTorch worst {worst_cpp:.3g} (rtol {a.rtol:g}); {dets_total} detections compared; "
          f"vedet-run per frame {np.median(ms):.0f} ms median (load + backbone + decoder)")
    return failures


def bad_inputs(vedet_run, checkpoint, config, single_config, rig_path, pngs, past, work, failures):
    """Bad images, configurations and checkpoints: one line naming the file and the problem,
    exit 1 (2 for bad usage). past: the --prev-images / --motion arguments a 2-frame model
    needs (empty for a single-frame one); single_config: the model as a single-frame one."""
    from tool_check import check_error
    out = os.path.join(work, "bad_dets.json")

    def args(ck=checkpoint, cfg=config, images=pngs, extra=(), with_past=True):
        return ["--checkpoint", ck, "--config", cfg, "--rig", rig_path, "--images"] + list(images) + \
               (list(past) if with_past else []) + ["--out", out] + list(extra)

    def check(name, argv, rc, needles):
        check_error(failures, "bad input: " + name, vedet_run, argv, rc, needles)

    with open(config) as f:
        cfg_json = json.load(f)
    no_backbone = os.path.join(work, "no_backbone.json")
    with open(no_backbone, "w") as f:
        json.dump({k: v for k, v in cfg_json.items() if k != "backbone"}, f)
    check("configuration without a backbone section", args(cfg=no_backbone), 1, [no_backbone, "backbone"])
    for name, section, needle in (
            ("unknown backbone kind", {"kind": "resnet50"}, "resnet50"),
            ("depthwise VoVNet spec", {"kind": "vovnet_cp", "spec": "V-19-dw-eSE", "mean": [0, 0, 0],
                                       "std": [1, 1, 1], "channel_order": "bgr"}, "V-19-dw-eSE"),
            ("unknown channel order", dict(cfg_json["backbone"], channel_order="yuv"), "yuv"),
            ("zero std", dict(cfg_json["backbone"], std=[64, 0, 64]), "std")):
        p = os.path.join(work, name.replace(" ", "_") + ".json")
        with open(p, "w") as f:
            json.dump(dict(cfg_json, backbone=section), f)
        check(name, args(cfg=p), 1, [p, needle])
    obj = torch.load(checkpoint, map_location="cpu")
    sd = obj["state_dict"]
    key = sorted(k for k in sd if k.startswith("img_backbone.") and k.endswith("running_var"))[-1]
    for name, change in (("missing backbone key", lambda d: d.pop(key)),
                         ("backbone key of the wrong shape", lambda d: d.__setitem__(key, d[key][:-1]))):
        bad = dict(obj, state_dict=type(sd)(sd))
        change(bad["state_dict"])
        p = os.path.join(work, name.replace(" ", "_") + ".pth")
        torch.save(bad, p)
        check(name, args(ck=p), 1, [p, key])
    dcn = dict(obj, state_dict=type(sd)(sd))
    dcn_key = "img_backbone.stages.2.0.conv2.conv_offset.weight"   # mmcv DCN beside a conv
    dcn["state_dict"][dcn_key] = torch.zeros(18, 8, 3, 3)
    p = os.path.join(work, "deformable.pth")
    torch.save(dcn, p)
    check("deformable convolution in the backbone", args(ck=p), 1, [p, dcn_key, "deformable"])
    check("five images for six cameras", args(images=pngs[:5]), 1, ["--images", "6 cameras"])
    small = os.path.join(work, "small.png")
    cv2.imwrite(small, np.zeros((50, 60, 3), np.uint8))
    check("image of the wrong size", args(images=[small] + pngs[1:]), 1, [small, "60x50"])
    text = os.path.join(work, "not_an_image.png")
    with open(text, "w") as f:
        f.write("not an image\n")
    check("text file as image", args(images=pngs[:2] + [text] + pngs[3:]), 1, [text])
    check("missing image", args(images=pngs[:5] + [os.path.join(work, "nope.png")]), 1, ["nope.png"])
    im = cv2.imread(pngs[0])
    for name, make, needle in (
            ("grey image", lambda p: cv2.imwrite(p, im[..., 1]), "grey"),
            ("16-bit image", lambda p: cv2.imwrite(p, im.astype(np.uint16) * 257), "16-bit"),
            ("image with alpha", lambda p: cv2.imwrite(p, np.dstack([im, im[..., :1]])), "alpha")):
        p = os.path.join(work, name.replace(" ", "_") + ".png")
        make(p)
        check(name, args(images=[p] + pngs[1:]), 1, [p, needle])
    jpg = os.path.join(work, "cam0.jpg")
    cv2.imwrite(jpg, im)
    check("JPEG image", args(images=[jpg] + pngs[1:]), 0, [])
    for src, ext, needle in ((pngs[0], "png", "truncated PNG"), (jpg, "jpg", "truncated JPEG")):
        data = open(src, "rb").read()
        p = os.path.join(work, "truncated." + ext)
        with open(p, "wb") as f:
            f.write(data[: len(data) * 2 // 3])
        check("truncated " + ext, args(images=[p] + pngs[1:]), 1, [p, needle])
    data = bytearray(open(pngs[0], "rb").read())
    data[len(data) // 2: len(data) // 2 + 64] = b"x" * 64     # complete, corrupt inside
    p = os.path.join(work, "corrupt.png")
    with open(p, "wb") as f:
        f.write(bytes(data))
    check("corrupt PNG (one line, no decoder chatter)", args(images=[p] + pngs[1:]), 1, [p])
    bmp = os.path.join(work, "cam0.bmp")
    cv2.imwrite(bmp, im)
    check("BMP image (PNG and JPEG only)", args(images=[bmp] + pngs[1:]), 1, [bmp, "not a PNG or JPEG"])
    dicom = os.path.join(ROOT, "tests", "fuzz", "regressions", "camera_image", "dicom_preamble_aborts_gdcm.bin")
    bomb = os.path.join(ROOT, "tests", "fuzz", "regressions", "camera_image", "jpeg_declares_huge_image.jpg")
    check("JPEG whose header leads to a huge image (made OpenCV allocate 538 MB)", args(images=[bomb] + pngs[1:]),
          1, [bomb, "JPEG"])
    big = os.path.join(work, "declares_40000x30000.png")
    with open(pngs[0], "rb") as f:
        data = bytearray(f.read())
    data[16:24] = (40000).to_bytes(4, "big") + (30000).to_bytes(4, "big")   # IHDR width, height
    with open(big, "wb") as f:
        f.write(bytes(data))
    check("PNG declaring 40000x30000 (refused before decoding)", args(images=[big] + pngs[1:]), 1,
          [big, "40000x30000"])
    check("DICOM preamble (aborted OpenCV's GDCM decoder)", args(images=[dicom] + pngs[1:]), 1,
          [dicom, "not a PNG or JPEG"])
    check("--images and --features", args(extra=["--features", os.path.join(SYN, "calib", "features_0.npy")]),
          2, ["--features"])
    check("--prev-images on a single-frame model",
          args(cfg=single_config, extra=["--prev-images"] + pngs, with_past=False), 1, [single_config, "single-frame"])
    check("--features-out onto an image", args(extra=["--features-out", pngs[0]]), 2, [pngs[0]])


def resize_check(a, vedet_run, checkpoint, config, rig_name, failures):
    """Original-size images: vedet-run's preparation (resize + crop) must be the released
    pipeline's, PIL's Image.resize default (bicubic) then crop: the features from the original
    images and from the PIL-prepared input-size images must be byte-identical. Also prints how
    far OpenCV's resizes (what a user might substitute) move the features."""
    from PIL import Image
    rig_path = os.path.join(SYN, "rig.json") if rig_name == "synthetic" else \
        os.path.join(ROOT, "models", "rigs", rig_name + ".json")
    rig = ref.Rig(rig_path)
    H, W = rig.original_size
    h, w = rig.input_size
    work = os.path.join(a.work, "resize_" + rig_name)
    rng = np.random.default_rng(17)
    # Texture at several scales, so that the filter's shape matters.
    originals = []
    for _ in range(rig.num_cameras):
        im = np.zeros((H, W, 3), np.float32)
        for cell, amp in ((64, 90.0), (9, 50.0), (2, 30.0)):
            coarse = rng.uniform(-amp, amp, size=(H // cell + 2, W // cell + 2, 3)).astype(np.float32)
            im += cv2.resize(coarse, (W + 2 * cell, H + 2 * cell), interpolation=cv2.INTER_CUBIC)[:H, :W]
        originals.append(np.clip(im + 128, 0, 255).astype(np.uint8))
    crop = (rig.crop_left, rig.crop_top, rig.crop_left + w, rig.crop_top + h)
    prepared = {
        "pil": [np.asarray(Image.fromarray(o).resize((rig.resized_w, rig.resized_h)).crop(crop)) for o in originals],
        "cv2_linear": [cv2.resize(o, (rig.resized_w, rig.resized_h), interpolation=cv2.INTER_LINEAR)
                       [crop[1]:crop[3], crop[0]:crop[2]] for o in originals],
        "cv2_area": [cv2.resize(o, (rig.resized_w, rig.resized_h), interpolation=cv2.INTER_AREA)
                     [crop[1]:crop[3], crop[0]:crop[2]] for o in originals],
    }
    common = ["--checkpoint", checkpoint, "--config", config, "--rig", rig_path, "--threads", str(a.threads)]

    def features(name, images):
        pngs = write_pngs(images, os.path.join(work, name))
        f = os.path.join(work, name + "_features.npy")
        run([vedet_run] + common + ["--images"] + pngs + ["--out", os.path.join(work, name + "_dets.json"),
                                                          "--features-out", f])
        return f

    original = features("original", originals)
    feats = {k: features(k, v) for k, v in prepared.items()}
    if open(original, "rb").read() != open(feats["pil"], "rb").read():
        rel, _ = compare.relative_error(np.load(original), np.load(feats["pil"]))
        failures.append(f"{rig_name}: features from the original images differ from those of the PIL-"
                        f"prepared images (max|diff|/RMS {rel:.3g}): the resize is not PIL's")
    ref_f = np.load(feats["pil"]).astype(np.float64)
    rms = np.sqrt(np.mean(ref_f ** 2))
    moved = {k: float(np.sqrt(np.mean((np.load(feats[k]) - ref_f) ** 2)) / rms) for k in ("cv2_linear", "cv2_area")}
    print(f"resize {H}x{W} -> {rig.resized_h}x{rig.resized_w}, crop to {h}x{w}: features from the original "
          f"images byte-identical to PIL's resize + crop; OpenCV instead moves them by RMS "
          f"{moved['cv2_linear']:.3g} (INTER_LINEAR), {moved['cv2_area']:.3g} (INTER_AREA) of their RMS")


def make_random_case(work, seed, input_size, backbone="V-99-eSE", dtype_name="fp32", threads=2,
                     cameras=0):
    """The released 2-frame configuration (decoder and, with backbone, its image network) with
    random weights in the released key layout on a random rig of input_size (H, W): writes
    work/case (make_case.py), work/checkpoint.pth and, for another backbone, work/config.json.
    Returns (config path, rig path, checkpoint path, torch image network, backbone section)."""
    import make_case
    import vovnet_ref as vv
    config = os.path.join(ROOT, "models", "vedet_v299_1600x640_2frame.json")
    with open(config) as f:
        cfg_json = json.load(f)
    if backbone.startswith("resnet"):
        # The released configuration's decoder on mmdet's ResNet (its ImageNet normalisation,
        # R, G, B order) and the CPFPN on layer3 and layer4.
        depth = int(backbone[len("resnet"):].split("-")[0])
        cfg_json["backbone"] = {"kind": "resnet", "depth": depth,
                                "style": "caffe" if backbone.endswith("-caffe") else "pytorch",
                                "mean": [123.675, 116.28, 103.53], "std": [58.395, 57.12, 57.375],
                                "channel_order": "rgb"}
    elif backbone != cfg_json["backbone"]["spec"]:
        cfg_json["backbone"]["spec"] = backbone  # another VoVNet spec, the released neck
    if cfg_json["backbone"] != json.load(open(config))["backbone"]:
        os.makedirs(work, exist_ok=True)
        config = os.path.join(work, "config.json")
        with open(config, "w") as f:
            json.dump(cfg_json, f)
    bb = cfg_json["backbone"]
    case = os.path.join(work, "case")
    make_case.main(["--config", config, "--rig", "random", "--out", case, "--seed", str(seed),
                    "--input-size", str(input_size[0]), str(input_size[1]), "--no-golden",
                    "--dt-form", "scalar", "--threads", str(threads)])
    rig_path = os.path.join(case, "rig.json")
    if cameras:                     # the first N cameras of the random rig (full-size runs)
        with open(rig_path) as f:
            rig_json = json.load(f)
        rig_json["cameras"] = rig_json["cameras"][:cameras]
        rig_path = os.path.join(case, f"rig_{cameras}cam.json")
        with open(rig_path, "w") as f:
            json.dump(rig_json, f)
    cfg = ref.load_config(config)
    dtype = make_case.DTYPES[dtype_name]
    gen = torch.Generator().manual_seed(seed)
    if bb["kind"] == "resnet":
        import resnet_ref
        net = resnet_ref.ImageNet(bb["depth"], cfg["embed_dims"], caffe=bb["style"] == "caffe")
    else:
        net = vv.ImageNet(bb["spec"], cfg["embed_dims"])
    net = vv.randomize_(net, gen).eval()
    with torch.no_grad():           # the reference runs on the weights as stored
        for t in net.state_dict().values():
            if t.is_floating_point():
                t.copy_(t.to(dtype).float())
    obj = torch.load(os.path.join(case, "checkpoint.pth"), map_location="cpu")
    sd = obj["state_dict"]
    for k in [k for k in sd if k.startswith(("img_backbone.", "img_neck."))]:
        del sd[k]                   # make_case's placeholder backbone keys
    for k, t in net.state_dict().items():
        sd[k] = t.to(dtype) if t.is_floating_point() else t.clone()
    checkpoint = os.path.join(work, "checkpoint.pth")
    torch.save(obj, checkpoint)
    return config, rig_path, checkpoint, net, bb


def vovnet(a):
    import vovnet_ref as vv
    torch.set_num_threads(a.threads)
    config, rig_path, checkpoint, net, bb = make_random_case(
        a.work, a.seed, a.input_size, a.backbone, a.dtype, a.threads, a.cameras)
    case = os.path.join(a.work, "case")
    rig = ref.Rig(rig_path)
    cfg = ref.load_config(config)

    rng = np.random.default_rng(a.seed)
    H, W = rig.input_size
    failures, feats_torch = [], {}
    pngs = {}
    for frame in ("cur", "prev"):
        # Smooth random scenes (blurred noise plus edges), so that the features are not flat.
        imgs = rng.integers(0, 256, size=(rig.num_cameras, H, W, 3), dtype=np.uint8)
        imgs = np.stack([cv2.GaussianBlur(im, (0, 0), 2.0) for im in imgs])
        pngs[frame] = write_pngs(imgs, os.path.join(a.work, frame))
        x = vv.prepare(imgs, bb["mean"], bb["std"], bb.get("channel_order", "bgr") == "rgb", rig.pad_size)
        with torch.no_grad():
            feats_torch[frame] = net(x).numpy()
        np.save(os.path.join(a.work, f"features_{frame}_torch.npy"), feats_torch[frame])
    expected = (rig.num_cameras, cfg["embed_dims"]) + rig.feature_size(cfg)
    if feats_torch["cur"].shape != expected:
        failures.append(f"reference features {feats_torch['cur'].shape}, expected {expected}")
    vedet_run = os.path.join(a.bin, "vedet-run")
    common = ["--checkpoint", checkpoint, "--config", config, "--rig", rig_path,
              "--motion", os.path.join(case, "motion.json"), "--threads", str(a.threads)]
    feats_cpp = os.path.join(a.work, "features_cur_cpp.npy")
    dets_images = os.path.join(a.work, "dets_images.json")
    t0 = time.time()
    out = run([vedet_run] + common + ["--images"] + pngs["cur"] + ["--prev-images"] + pngs["prev"] +
              ["--out", dets_images, "--features-out", feats_cpp])
    seconds = time.time() - t0
    rel = feature_error("C++ vs PyTorch features", np.load(feats_cpp), feats_torch["cur"], a.rtol, failures)
    dets_features = os.path.join(a.work, "dets_features.json")
    run([vedet_run] + common + ["--features", os.path.join(a.work, "features_cur_torch.npy"),
                                "--prev-features", os.path.join(a.work, "features_prev_torch.npy"),
                                "--out", dets_features])
    with open(dets_features) as f:
        golden = json.load(f)["detections"]
    required, matched = match_detections("images vs features", golden, dets_images, a.work, failures)
    rms = float(np.sqrt(np.mean(feats_torch["cur"].astype(np.float64) ** 2)))
    what = f"ResNet-{bb['depth']} ({bb['style']})" if bb["kind"] == "resnet" else bb["spec"]
    print(f"{what} + CPFPN, {a.dtype} checkpoint, {rig.num_cameras} camera(s) x 2 frames at "
          f"{H}x{W} (padded {rig.pad_size[0]}x{rig.pad_size[1]}): features RMS {rms:.3g}, C++ vs "
          f"PyTorch max|diff|/RMS {rel:.3g} (rtol {a.rtol:g}); {matched}/{required} detections of "
          f"--features matched by --images; vedet-run {seconds:.1f} s")
    print(out.strip().splitlines()[-1] if out.strip() else "")
    return failures


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mode", choices=["synthetic", "vovnet"])
    p.add_argument("--bin", required=True, help="directory of vedet-run")
    p.add_argument("--work", required=True)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--rtol", type=float, default=1e-4, help="features: max|diff| / RMS")
    p.add_argument("--frames", type=int, default=16, help="synthetic: validation frames")
    p.add_argument("--first-seed", type=int, default=1000, help="synthetic: first validation seed")
    p.add_argument("--seed", type=int, default=5, help="vovnet: weights, rig and images")
    p.add_argument("--input-size", type=int, nargs=2, default=[120, 352], metavar=("H", "W"),
                   help="vovnet: the random rig's network input (padded to 32)")
    p.add_argument("--dtype", choices=["fp32", "fp16", "bf16"], default="fp32", help="vovnet: checkpoint dtype")
    p.add_argument("--cameras", type=int, default=0, help="vovnet: keep only the rig's first N cameras")
    p.add_argument("--backbone", default="V-99-eSE",
                   choices=["V-99-eSE", "resnet18", "resnet50", "resnet50-caffe", "resnet101"],
                   help="vovnet: the released VoVNetCP, or mmdet's ResNet (rgb, ImageNet normalisation)")
    a = p.parse_args()
    os.makedirs(a.work, exist_ok=True)
    failures = synthetic(a) if a.mode == "synthetic" else vovnet(a)
    if failures:
        print(f"FAIL: {len(failures)} problem(s)")
        for line in failures[:20]:
            print("  - " + line)
        return 1
    print("OK")
    return 0


if __name__ == "__main__":
    sys.exit(main())
