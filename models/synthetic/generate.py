#!/usr/bin/python3
"""Synthetic surround-camera scenes for training a small VEDet: deterministic from a seed.

A scene is a flat textured ground plane (z = GROUND_Z in the lidar frame, as nuScenes' lidar
sits ~1.84 m above the road) with objects of the ten nuScenes classes: boxes of class-typical
size, placed at random within the class's evaluation range, random yaw, a velocity along the
heading for movable classes. Each of the six cameras of the rig (models/synthetic/rig.json: the
real nuScenes scene-0061 calibration, images at 1/5 scale) is rendered with OpenCV: sky, the
textured ground (ray-plane intersection per pixel), then the objects' visible faces (back-face
culling, near-plane clipping) painted far to near (occlusion by depth order), each class with
its own colour, Lambertian shading from a random sun, the front face light and the rear face
dark (so the heading is visible), per-pixel noise. The ground truth is the boxes in the lidar
frame (vedet-eval's GT JSON: centre x, y, z_bottom, size w, l, h, yaw, velocity vx, vy, label)
of the objects that are visible (at least MIN_VISIBLE_PIXELS pixels over all cameras).

Conventions (those of the project's detections JSON and tools/bev_picture.cc): the length l
lies along the heading (cos yaw, sin yaw), the width w across it; z of `center` is the bottom.
Velocity is the object's own motion (zero for parked objects), in lidar axes.

Optionally a past frame PAST_DT = 0.5 s earlier: the ego vehicle moved (forward speed and yaw
rate drawn from the seed) and so did the objects (pos - v*dt); the past cameras are the rig's
cameras moved by cur_from_past, written as the motion JSON of docs/formats.md.

usage:
  /usr/bin/python3 models/synthetic/generate.py --seed 1000 --preview /tmp/preview.png
  /usr/bin/python3 models/synthetic/generate.py --seed 1000 --png DIR
      DIR/<CAMERA_NAME>.png: the first frame's camera images (BGR, network input size)
  /usr/bin/python3 models/synthetic/generate.py --seed 1000 --count 4 --out DIR [--past]
      DIR/gt.json (all frames, vedet-eval's GT format), DIR/<id>/images.npy uint8
      [6, H, W, 3] (BGR), DIR/<id>/prev_images.npy + motion.json with --past

Import: make_scene(seed), render(scene, rig), gt_detections(scene), frame_id(seed).
"""

import argparse
import json
import math
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(REPO, "tests", "reference"))
import vedet_ref as ref  # noqa: E402  (Rig: K as used by the network, cam2lidar)

import cv2  # noqa: E402

DEFAULT_RIG = os.path.join(HERE, "rig.json")

CLASSES = ["car", "truck", "construction_vehicle", "bus", "trailer", "barrier",
           "motorcycle", "bicycle", "pedestrian", "traffic_cone"]

# Per class: mean size (w, l, h) as nuScenes' class means, relative share of the objects, the
# farthest placement (metres from the lidar; a little under vedet-eval's class range of
# 50 / 40 / 30 m), probability of moving and speed range (m/s), base colour (BGR).
CLASS_SPEC = {
    "car":                  dict(size=(1.95, 4.62, 1.73), share=0.16, max_dist=46, p_move=0.6, speed=(2, 12), bgr=(200, 70, 30)),
    "truck":                dict(size=(2.52, 6.93, 2.84), share=0.09, max_dist=46, p_move=0.5, speed=(2, 10), bgr=(160, 160, 20)),
    "construction_vehicle": dict(size=(2.82, 6.37, 3.19), share=0.08, max_dist=46, p_move=0.2, speed=(0.5, 3), bgr=(20, 210, 230)),
    "bus":                  dict(size=(2.95, 11.19, 3.49), share=0.08, max_dist=46, p_move=0.5, speed=(2, 10), bgr=(40, 30, 200)),
    "trailer":              dict(size=(2.92, 12.28, 3.87), share=0.08, max_dist=46, p_move=0.3, speed=(2, 8), bgr=(150, 40, 110)),
    "barrier":              dict(size=(2.51, 0.50, 0.99), share=0.10, max_dist=27, p_move=0.0, speed=(0, 0), bgr=(225, 225, 225)),
    "motorcycle":           dict(size=(0.77, 2.11, 1.46), share=0.09, max_dist=37, p_move=0.6, speed=(2, 10), bgr=(200, 40, 210)),
    "bicycle":              dict(size=(0.60, 1.70, 1.28), share=0.09, max_dist=37, p_move=0.6, speed=(1, 6), bgr=(50, 180, 40)),
    "pedestrian":           dict(size=(0.67, 0.73, 1.77), share=0.13, max_dist=37, p_move=0.7, speed=(0.5, 2), bgr=(60, 100, 150)),
    "traffic_cone":         dict(size=(0.41, 0.42, 1.08), share=0.10, max_dist=27, p_move=0.0, speed=(0, 0), bgr=(0, 120, 255)),
}

GROUND_Z = -1.84          # road height in the lidar frame (metres)
MIN_DIST = 4.0            # nearest object centre, plus the object's footprint radius
NUM_OBJECTS = (20, 32)    # inclusive range per scene
SIZE_JITTER = 0.08        # log-normal sigma per dimension
MIN_VISIBLE_PIXELS = 6    # objects seen by fewer pixels (all cameras) are not in the GT
PAST_DT = 0.5             # seconds between the past and the current frame
NEAR = 0.05               # near-plane distance for clipping (metres, camera z)
SHIFT = 4                 # fixed-point bits of the polygon vertices for cv2.fillPoly
# Per-camera colour response (--camera-response): each camera of a real rig has its own sensor
# and white balance, so the six images differ in colour cast. The released decoder's query
# content is a sum of image-feature values (its positions enter only the attention weights),
# so the ego-frame heading (yaw relative to the viewing ray + the ray's azimuth) is decodable
# only if the features say which camera they come from; with six identical cameras they cannot.
# Gains (B, G, R) per camera index: a chroma shift of CAMERA_CAST at hue 60 degrees * index.
CAMERA_CAST = 0.10


def camera_gains(index):
    h = math.radians(60.0 * index)
    u = np.array([-0.5, -0.5, 1.0]) / math.sqrt(1.5)       # towards red (B, G, R)
    v = np.array([-1.0, 1.0, 0.0]) / math.sqrt(2.0)        # towards green, away from blue
    return 1.0 + CAMERA_CAST * (math.cos(h) * u + math.sin(h) * v)


def frame_id(seed):
    return f"syn{seed:07d}"


# ----------------------------------------------------------------------------------------------
# Scene
# ----------------------------------------------------------------------------------------------

def make_scene(seed, past=False):
    """Everything random about one frame, from np.random.default_rng(seed)."""
    rng = np.random.default_rng(seed)
    names = list(CLASS_SPEC)
    share = np.array([CLASS_SPEC[n]["share"] for n in names])
    share /= share.sum()
    n_obj = int(rng.integers(NUM_OBJECTS[0], NUM_OBJECTS[1] + 1))
    objects = []
    attempts = 0
    while len(objects) < n_obj and attempts < 2000:
        attempts += 1
        cls = names[int(rng.choice(len(names), p=share))]
        spec = CLASS_SPEC[cls]
        size = np.array(spec["size"]) * np.exp(rng.normal(0, SIZE_JITTER, 3))
        radius = 0.5 * math.hypot(size[0], size[1])
        lo = MIN_DIST + radius
        dist = rng.uniform(lo, max(lo + 1.0, spec["max_dist"]))
        ang = rng.uniform(-math.pi, math.pi)
        xy = np.array([dist * math.cos(ang), dist * math.sin(ang)])
        if any(np.linalg.norm(xy - o["xy"]) < radius + o["radius"] + 0.3 for o in objects):
            continue
        yaw = rng.uniform(-math.pi, math.pi)
        speed = rng.uniform(*spec["speed"]) if rng.random() < spec["p_move"] else 0.0
        colour = np.clip(np.array(spec["bgr"], np.float64) * rng.uniform(0.85, 1.15) +
                         rng.normal(0, 8, 3), 0, 255)
        objects.append(dict(label=cls, xy=xy, radius=radius, size=size, yaw=yaw,
                            z_bottom=GROUND_Z, velocity=speed * np.array([math.cos(yaw), math.sin(yaw)]),
                            colour=colour))
    sun_az, sun_el = rng.uniform(-math.pi, math.pi), rng.uniform(math.radians(25), math.radians(70))
    scene = dict(seed=seed, objects=objects,
                 sun=np.array([math.cos(sun_el) * math.cos(sun_az), math.cos(sun_el) * math.sin(sun_az),
                               math.sin(sun_el)]),
                 brightness=rng.uniform(0.75, 1.2),
                 ground_grey=rng.uniform(80, 125), ground_tint=rng.normal(0, 6, 3),
                 sky=np.array([rng.uniform(190, 240), rng.uniform(160, 210), rng.uniform(110, 160)]),
                 texture_seed=int(rng.integers(1, 2**31 - 1)), noise_seed=int(rng.integers(1, 2**31 - 1)))
    if past:
        speed = rng.uniform(0, 10) if rng.random() < 0.8 else 0.0   # ego forward speed (lidar +y)
        yaw_rate = rng.normal(0, 0.1)
        dyaw = -yaw_rate * PAST_DT
        c, s = math.cos(dyaw), math.sin(dyaw)
        T = np.eye(4)                                  # cur_from_past: past lidar -> current lidar
        T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
        T[:3, 3] = [0.0, -speed * PAST_DT, 0.0]
        scene["cur_from_past"] = T
        scene["dt"] = PAST_DT
    return scene


def gt_detections(scene, visible_pixels=None):
    """The scene's boxes in vedet-eval's GT format (objects seen by too few pixels dropped)."""
    dets = []
    for i, o in enumerate(scene["objects"]):
        if visible_pixels is not None and visible_pixels[i] < MIN_VISIBLE_PIXELS:
            continue
        d = {"label": o["label"], "center": [float(o["xy"][0]), float(o["xy"][1]), float(o["z_bottom"])],
             "size": [float(v) for v in o["size"]], "yaw": float(o["yaw"]),
             "velocity": [float(v) for v in o["velocity"]]}
        if visible_pixels is not None:
            d["visible_pixels"] = int(visible_pixels[i])
        dets.append(d)
    return dets


# ----------------------------------------------------------------------------------------------
# Rendering
# ----------------------------------------------------------------------------------------------

def _hash01(ix, iy, seed):
    """Deterministic value noise in [0, 1) of integer lattice coordinates (int64 arrays)."""
    h = (ix * 73856093) ^ (iy * 19349663) ^ seed
    h = (h ^ (h >> 13)) * 1274126177
    h = h ^ (h >> 16)
    return (h & 0xFFFF).astype(np.float64) / 65536.0


def _smooth_noise(x, y, scale, seed):
    """Bilinear value noise with lattice spacing `scale` metres."""
    gx, gy = x / scale, y / scale
    ix, iy = np.floor(gx).astype(np.int64), np.floor(gy).astype(np.int64)
    fx, fy = gx - ix, gy - iy
    fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    v00, v10 = _hash01(ix, iy, seed), _hash01(ix + 1, iy, seed)
    v01, v11 = _hash01(ix, iy + 1, seed), _hash01(ix + 1, iy + 1, seed)
    return (v00 * (1 - fx) + v10 * fx) * (1 - fy) + (v01 * (1 - fx) + v11 * fx) * fy


_RAY_CACHE = {}


def _camera_rays(K, E, size):
    """Unit lidar-frame ray of every pixel (pixel centres at integer coordinates, as cv2 draws
    and as K projects), cached per camera."""
    key = (K.tobytes(), E.tobytes(), tuple(size))
    if key not in _RAY_CACHE:
        H, W = size
        v, u = np.meshgrid(np.arange(H, dtype=np.float64), np.arange(W, dtype=np.float64), indexing="ij")
        pix = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3)
        rays = pix @ np.linalg.inv(K).T @ E[:3, :3].T
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        if len(_RAY_CACHE) > 64:
            _RAY_CACHE.clear()
        _RAY_CACHE[key] = rays
    return _RAY_CACHE[key]


def _background(scene, K, E, size):
    """Sky and textured ground for one camera, float64 BGR [H, W, 3]."""
    H, W = size
    rays = _camera_rays(K, E, size)
    t = E[:3, 3]
    dz = rays[:, 2]
    ground = dz < -1e-4
    lam = np.where(ground, (GROUND_Z - t[2]) / np.where(ground, dz, -1.0), np.inf)
    ground &= lam < 400
    out = np.empty((H * W, 3))
    # sky: brighter towards the horizon
    elev = np.clip(dz, 0, 1)[:, None]
    out[:] = scene["sky"] * (1 - 0.35 * elev)
    px = t[0] + lam[ground] * rays[ground, 0]
    py = t[1] + lam[ground] * rays[ground, 1]
    ts = scene["texture_seed"]
    coarse = _smooth_noise(px, py, 4.0, ts) - 0.5
    fine = _smooth_noise(px, py, 0.7, ts + 17) - 0.5
    tiles = _hash01(np.floor(px / 2.0).astype(np.int64), np.floor(py / 2.0).astype(np.int64), ts + 5) - 0.5
    d = lam[ground]
    fade = np.exp(-d / 25.0)                                  # fine detail fades with distance
    grey = scene["ground_grey"] + 40 * coarse + (22 * fine + 14 * tiles) * fade
    g = grey[:, None] + scene["ground_tint"][None]
    haze = 1 - np.exp(-d / 120.0)
    g = g * (1 - haze[:, None]) + (scene["sky"] * 0.8)[None] * haze[:, None]
    out[ground] = g
    return out.reshape(H, W, 3)


# corners: index = 4*top + 2*left + front; local (a, b, c) = (+-l/2 along heading, +-w/2 left, z)
_FACES = [  # (corner indices in order around the face, outward normal in (f, s, z) coordinates, kind)
    ((1, 3, 7, 5), (1, 0, 0), "front"),
    ((0, 4, 6, 2), (-1, 0, 0), "back"),
    ((2, 6, 7, 3), (0, 1, 0), "side"),
    ((0, 1, 5, 4), (0, -1, 0), "side"),
    ((4, 5, 7, 6), (0, 0, 1), "top"),
]


def box_corners(o):
    """8 corners in the lidar frame, [8, 3], index = 4*top + 2*left + front."""
    w, l, h = o["size"]
    c, s = math.cos(o["yaw"]), math.sin(o["yaw"])
    f, left = np.array([c, s, 0.0]), np.array([-s, c, 0.0])
    base = np.array([o["xy"][0], o["xy"][1], o["z_bottom"]])
    pts = []
    for i in range(8):
        a = 0.5 * l if i & 1 else -0.5 * l
        b = 0.5 * w if i & 2 else -0.5 * w
        z = h if i & 4 else 0.0
        pts.append(base + a * f + b * left + np.array([0, 0, z]))
    return np.array(pts)


def _clip_near(poly):
    """Sutherland-Hodgman clip of a polygon (camera frame, [n, 3]) against z >= NEAR."""
    out = []
    n = len(poly)
    for i in range(n):
        p, q = poly[i], poly[(i + 1) % n]
        pin, qin = p[2] >= NEAR, q[2] >= NEAR
        if pin:
            out.append(p)
        if pin != qin:
            a = (NEAR - p[2]) / (q[2] - p[2])
            out.append(p + a * (q - p))
    return np.array(out)


def _face_colour(o, kind, normal_lidar, scene):
    shade = 0.5 + 0.5 * max(0.0, float(normal_lidar @ scene["sun"]))
    col = o["colour"] * shade
    if kind == "front":
        col = 0.55 * col + 0.45 * 255.0          # light front (heading visible)
    elif kind == "back":
        col = 0.45 * col                          # dark rear
    elif kind == "top":
        col = np.minimum(col * 1.1, 255.0)
    return col * scene["brightness"]


def render(scene, rig, extrinsics=None, objects=None, with_ids=False, camera_response=False):
    """Images of all cameras, uint8 [cameras, H_in, W_in, 3] BGR, at the network input size with
    the intrinsics as used (rig.K). extrinsics: cam2lidar per camera (default the rig's; the past
    frame passes its moved cameras); objects: default the scene's. With with_ids also the
    number of visible pixels of every object (summed over the cameras); with camera_response
    each camera's own colour gains (camera_gains)."""
    H, W = rig.input_size
    extrinsics = rig.E if extrinsics is None else extrinsics
    objects = scene["objects"] if objects is None else objects
    corners = [box_corners(o) for o in objects]
    noise_rng = np.random.default_rng(scene["noise_seed"] + (0 if extrinsics is rig.E else 1))
    images = np.empty((len(extrinsics), H, W, 3), np.uint8)
    visible = np.zeros(len(objects), np.int64)
    for ci, (K, E) in enumerate(zip(rig.K, extrinsics)):
        img = _background(scene, K, E, (H, W))
        ids = np.full((H, W), -1, np.int32) if with_ids else None
        cam_from_lidar = np.linalg.inv(E)
        cam_pos = E[:3, 3]
        order = sorted(range(len(objects)), key=lambda i: -np.linalg.norm(objects[i]["xy"] - cam_pos[:2]))
        for i in order:
            o, P = objects[i], corners[i]
            Pc = P @ cam_from_lidar[:3, :3].T + cam_from_lidar[:3, 3]
            if np.all(Pc[:, 2] < NEAR):
                continue
            c, s = math.cos(o["yaw"]), math.sin(o["yaw"])
            axes = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])   # f, left, up
            for idx, nrm, kind in _FACES:
                n_l = np.asarray(nrm, np.float64) @ axes
                centre = P[list(idx)].mean(0)
                if n_l @ (centre - cam_pos) >= 0:        # back face
                    continue
                poly = _clip_near(Pc[list(idx)])
                if len(poly) < 3:
                    continue
                uv = poly @ K.T
                uv = uv[:, :2] / uv[:, 2:3]
                if uv[:, 0].max() < -1 or uv[:, 0].min() > W or uv[:, 1].max() < -1 or uv[:, 1].min() > H:
                    continue
                pts = np.round(np.clip(uv, -1e6, 1e6) * (1 << SHIFT)).astype(np.int32)[None]
                col = _face_colour(o, kind, n_l, scene)
                cv2.fillPoly(img, pts, tuple(float(v) for v in col), lineType=cv2.LINE_AA, shift=SHIFT)
                if with_ids:
                    cv2.fillPoly(ids, pts, int(i), lineType=cv2.LINE_8, shift=SHIFT)
        if with_ids:
            vis = ids[ids >= 0]
            visible += np.bincount(vis, minlength=len(objects))
        if camera_response:
            img *= camera_gains(ci)[None, None]
        img += 3.0 * noise_rng.standard_normal(img.shape, dtype=np.float32)
        images[ci] = np.clip(np.round(img), 0, 255).astype(np.uint8)
    return (images, visible) if with_ids else images


def camera_response_of(cfg):
    """Whether a model configuration was trained on images with per-camera colour gains."""
    return bool((cfg.get("synthetic_scenes") or {}).get("camera_response", False))


def render_frame(seed, rig, past=False, camera_response=False):
    """(scene, images, gt detections, prev_images, motion) of one seed; the last two None
    without past. The past frame is rendered in the current lidar frame with the moved cameras
    (cur_from_past * cam2lidar, what the model is told through the motion JSON) and the objects
    where they were PAST_DT earlier: ground texture and objects stay consistent in the world."""
    scene = make_scene(seed, past=past)
    images, visible = render(scene, rig, with_ids=True, camera_response=camera_response)
    gt = gt_detections(scene, visible)
    if not past:
        return scene, images, gt, None, None
    T = scene["cur_from_past"]
    past_E = [T @ E for E in rig.E]
    objs = [dict(o, xy=o["xy"] - o["velocity"] * scene["dt"]) for o in scene["objects"]]
    prev = render(scene, rig, extrinsics=past_E, objects=objs, camera_response=camera_response)
    motion = {"cur_from_past": T.tolist(), "dt": scene["dt"]}
    return scene, images, gt, prev, motion


def preview(images, names, path, gt=None):
    """2 x 3 mosaic: front-left, front, front-right / back-left, back, back-right."""
    layout = [["CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT"], ["CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT"]]
    rows = []
    for row in layout:
        tiles = []
        for name in row:
            im = images[names.index(name)].copy()
            cv2.putText(im, name, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
            tiles.append(cv2.copyMakeBorder(im, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=(0, 0, 0)))
        rows.append(np.concatenate(tiles, 1))
    cv2.imwrite(path, np.concatenate(rows, 0))


def write_pngs(images, names, directory, quiet=False):
    """One PNG per camera, DIR/<name>.png, exactly the rendered images (uint8 BGR at the network
    input size); prints the paths in rig order unless quiet."""
    os.makedirs(directory, exist_ok=True)
    for i, (im, name) in enumerate(zip(images, names)):
        path = os.path.join(directory, f"{name or f'camera{i}'}.png")
        if not cv2.imwrite(path, im):
            raise SystemExit(f"generate.py: cannot write {path}")
        if not quiet:
            print(path)


def write_past(prev, motion, names, directory):
    """The past frame beside a frame's PNGs: DIR/prev/<camera name>.png and DIR/motion.json
    (written to a temporary name and renamed: never half-written)."""
    write_pngs(prev, names, os.path.join(directory, "prev"), quiet=True)
    tmp = os.path.join(directory, "motion.json.tmp")
    with open(tmp, "w") as f:
        json.dump(motion, f, indent=1)
    os.replace(tmp, os.path.join(directory, "motion.json"))


def write_frame_dir(seed, rig, directory, past=False, camera_response=False):
    """One frame as the tools read it from camera images: DIR/<camera name>.png and, with past,
    the frame PAST_DT earlier as DIR/prev/<camera name>.png with DIR/motion.json. Files already
    there are kept (the rendering is deterministic). Returns the GT detections."""
    _, images, gt, prev, motion = render_frame(seed, rig, past=past, camera_response=camera_response)
    if not os.path.exists(os.path.join(directory, rig.names[-1] + ".png")):
        write_pngs(images, rig.names, directory, quiet=True)
    if past and not os.path.exists(os.path.join(directory, "motion.json")):
        write_past(prev, motion, rig.names, directory)
    return gt


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--count", type=int, default=1, help="frames with seeds seed .. seed+count-1")
    p.add_argument("--rig", default=DEFAULT_RIG)
    p.add_argument("--out", help="directory for images.npy per frame and gt.json")
    p.add_argument("--past", action="store_true", help="also the past frame (0.5 s earlier) and motion.json")
    p.add_argument("--preview", help="PNG mosaic of the first frame's six images")
    p.add_argument("--png", metavar="DIR",
                   help="the first frame's camera images as DIR/<CAMERA_NAME>.png (paths printed in rig order); "
                        "with --past also the past frame's as DIR/prev/<CAMERA_NAME>.png and DIR/motion.json")
    p.add_argument("--camera-response", action="store_true",
                   help="each camera its own colour gains (models trained with it have "
                        "\"synthetic_scenes\": {\"camera_response\": true} in their configuration)")
    a = p.parse_args(argv)
    rig = ref.Rig(a.rig)
    frames = []
    for k in range(a.count):
        seed = a.seed + k
        scene, images, gt, prev, motion = render_frame(seed, rig, past=a.past, camera_response=a.camera_response)
        frames.append({"id": frame_id(seed), "detections": gt})
        if a.out:
            d = os.path.join(a.out, frame_id(seed))
            os.makedirs(d, exist_ok=True)
            np.save(os.path.join(d, "images.npy"), images)
            if prev is not None:
                np.save(os.path.join(d, "prev_images.npy"), prev)
                with open(os.path.join(d, "motion.json"), "w") as f:
                    json.dump(motion, f, indent=1)
        if a.preview and k == 0:
            preview(images, rig.names, a.preview)
            if prev is not None:
                root, ext = os.path.splitext(a.preview)
                preview(prev, rig.names, root + "_past" + ext)
        if a.png and k == 0:
            if prev is not None:
                write_past(prev, motion, rig.names, a.png)
            write_pngs(images, rig.names, a.png)
        counts = {}
        for d in gt:
            counts[d["label"]] = counts.get(d["label"], 0) + 1
        print(f"{frame_id(seed)}: {len(scene['objects'])} objects, {len(gt)} visible: "
              + ", ".join(f"{c} {counts[c]}" for c in CLASSES if c in counts))
    if a.out:
        with open(os.path.join(a.out, "gt.json"), "w") as f:
            json.dump({"frames": frames}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
