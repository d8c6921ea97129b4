"""vedet-rt from Python: load a converted int8 model (or the float path), run frames from numpy
arrays, convert checkpoints, measure drift, evaluate.

    import numpy as np, vedet
    m = vedet.Model("model.vdet")
    dets = m.run(np.load("features.npy"), np.load("prev.npy"), vedet.load_motion("motion.json"))
    for d in dets[:5]:
        print(d["label"], round(d["score"], 3), d["center"])

Detections are dicts: label (class name), label_index, score, query, center (x, y, z of the
box bottom, lidar frame, metres), size (w, l, h), yaw (radians), velocity (vx, vy in m/s);
`detections_array` turns a list of them into a numpy structured array. Every failure on a
file raises vedet.Error with one line naming the file; a bad array raises ValueError. Formats:
docs/formats.md; the manifest: docs/nuscenes.md.
"""
from __future__ import annotations

import json
import os
from typing import Any, Dict, Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np

from . import _vedet

Error = _vedet.Error
Detection = Dict[str, Any]
PathLike = Union[str, "os.PathLike[str]"]

__all__ = ["Error", "Model", "FloatModel", "Motion", "load_motion", "convert", "drift", "evaluate",
           "load_manifest", "detections_array", "version", "__version__"]


def version() -> str:
    """The library's version and git commit, e.g. "0.1.0 (git 0123456789ab)"."""
    return _vedet.version()


__version__ = version().split(" ")[0]


class Motion:
    """The past frame of a 2-frame model: each past camera's extrinsic in the current lidar
    frame (past_cam2lidar, [cameras, 4, 4]) and t_current - t_past per camera (dt, seconds)."""

    def __init__(self, past_cam2lidar: np.ndarray, dt: Union[float, Sequence[float]]):
        self.past_cam2lidar = np.ascontiguousarray(past_cam2lidar, dtype=np.float64)
        if self.past_cam2lidar.ndim != 3 or self.past_cam2lidar.shape[1:] != (4, 4):
            raise ValueError("past_cam2lidar must have shape [cameras, 4, 4]")
        n = self.past_cam2lidar.shape[0]
        self.dt = [float(dt)] * n if np.isscalar(dt) else [float(x) for x in dt]

    @classmethod
    def from_ego_motion(cls, cur_from_past: np.ndarray, cam2lidar: np.ndarray,
                        dt: Union[float, Sequence[float]]) -> "Motion":
        """The past cameras from the ego motion between the frames: cur_from_past [4, 4] (the past
        lidar frame -> the current one) times each camera's cam2lidar ([cameras, 4, 4], e.g.
        Model.cam2lidar)."""
        t = np.asarray(cur_from_past, dtype=np.float64)
        return cls(np.einsum("ij,cjk->cik", t, np.asarray(cam2lidar, dtype=np.float64)), dt)

    def __repr__(self) -> str:
        return f"Motion({self.past_cam2lidar.shape[0]} cameras, mean dt {np.mean(self.dt):.3f} s)"


def load_motion(path: PathLike, cam2lidar: Optional[np.ndarray] = None) -> Motion:
    """A motion file (docs/formats.md), read by the C++ reader the tools use. Its cur_from_past
    form needs the rig's cam2lidar ([cameras, 4, 4], e.g. Model.cam2lidar)."""
    past, dt = _vedet.load_motion(os.fspath(path), None if cam2lidar is None else np.asarray(cam2lidar, dtype=np.float64))
    return Motion(past, dt)


class _Runner:
    _impl: Any

    @property
    def info(self) -> Dict[str, Any]:
        """The model's configuration and run-time facts (cameras, feature size, kernels, threads)."""
        return self._impl.info()

    @property
    def input_shape(self) -> Tuple[int, int, int, int]:
        """[cameras, C, H, W] of the features run() takes."""
        i = self.info
        return (i["cameras"], i["embed_dims"], i["feat_h"], i["feat_w"])

    def run(self, features: np.ndarray, prev_features: Optional[np.ndarray] = None,
            motion: Optional[Motion] = None) -> List[Detection]:
        """Decodes one frame. features: float32 [cameras, C, H, W] (other dtypes are converted);
        2-frame models also take the past frame's features and its Motion. Detections in
        descending score."""
        if motion is None:
            return self._impl.run(features, prev_features, None, [])
        return self._impl.run(features, prev_features, motion.past_cam2lidar, motion.dt)

    def run_manifest(self, manifest: PathLike, samples: Optional[Sequence[str]] = None
                     ) -> Iterator[Tuple[str, List[Detection]]]:
        """Every frame of a manifest (docs/nuscenes.md), or those of `samples`: yields (id,
        detections) frame by frame, reading each frame's features files."""
        m = load_manifest(manifest)
        by_id = {f["id"]: f for f in m["frames"]}
        for sid in (samples if samples is not None else [f["id"] for f in m["frames"]]):
            if sid not in by_id:
                raise Error(f"{manifest}: has no frame '{sid}'")
            f = by_id[sid]
            cur = np.load(f["features"])
            if self.info["frames"] == 2:
                p = f.get("past")
                if not p or not p["features"]:
                    raise Error(f"{manifest}: frame '{sid}' has no past frame features")
                yield sid, self.run(cur, np.load(p["features"]), Motion(p["past_cam2lidar"], p["dt"]))
            else:
                yield sid, self.run(cur)


class Model(_Runner):
    """An int8 model file (.vdet, from vedet-convert or vedet.convert) with one session.
    threads 0: all cores; backend "auto" (the best this CPU runs) or one vedet-run
    --list-backends prints."""

    def __init__(self, path: PathLike, threads: int = 0, backend: str = "auto"):
        self.path = os.fspath(path)
        self._impl = _vedet.Int8Model(self.path, threads, backend)

    @property
    def cam2lidar(self) -> np.ndarray:
        """The rig the model was converted for: [cameras, 4, 4] camera -> lidar."""
        return np.stack([c["cam2lidar"] for c in self.info["cameras_rig"]])

    def run_images(self, images: Sequence[np.ndarray], prev_images: Optional[Sequence[np.ndarray]] = None,
                   motion: Optional[Motion] = None) -> List[Detection]:
        """Decodes one frame from camera images through the model's int8 image network (a model
        converted with --calib-images; info["images"]): one per camera in rig order, uint8
        [H, W, 3] in B, G, R order (as cv2.imread gives them), at the rig's original size
        (resized and cropped as the released test pipeline does) or at its input size; 2-frame
        models also take the past frame's images and its Motion."""
        cur = [np.ascontiguousarray(i, dtype=np.uint8) for i in images]
        prev = None if prev_images is None else [np.ascontiguousarray(i, dtype=np.uint8) for i in prev_images]
        if motion is None:
            return self._impl.run_images(cur, prev, None, [])
        return self._impl.run_images(cur, prev, np.asarray(motion.past_cam2lidar, dtype=np.float64), motion.dt)

    def __repr__(self) -> str:
        i = self.info
        return f"vedet.Model({self.path!r}, {i['backend']} kernels, {i['threads']} threads)"


class FloatModel(_Runner):
    """The float path (the yardstick int8 is measured against), from a checkpoint, a model
    configuration and a rig. kernels: auto, generic, avx2 or avx512."""

    def __init__(self, checkpoint: PathLike, config: PathLike, rig: PathLike, threads: int = 0,
                 kernels: str = "auto", images: bool = False):
        """images=True also loads the checkpoint's image backbone and neck (the configuration's
        backbone section), for features_from_images."""
        self._impl = _vedet.FloatModel(os.fspath(checkpoint), os.fspath(config), os.fspath(rig),
                                       threads, kernels, images)

    def features_from_images(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """Camera images, one per camera in rig order, uint8 [H, W, 3] in B, G, R order (as
        cv2.imread gives them), at the rig's original size (resized and cropped as the released
        test pipeline does) or at its input size -> the features [cameras, C, H, W] float32 that
        run() takes. Needs images=True."""
        return self._impl.features_from_images([np.ascontiguousarray(i, dtype=np.uint8) for i in images])

    def __repr__(self) -> str:
        return f"vedet.FloatModel({self.info['kernels']} kernels, {self.info['threads']} threads)"


def convert(checkpoint: PathLike, config: PathLike, rig: PathLike, out: PathLike,
            calib: Sequence[PathLike], calib_prev: Sequence[PathLike] = (),
            calib_motion: Sequence[PathLike] = (), method: str = "mse", threads: int = 0,
            qk_bits: int = 13, weight_rounding: str = "gptq",
            int16: Sequence[str] = ("box-hidden",), smooth: float = 0.0) -> str:
    """vedet-convert: calibrates the checkpoint on the calibration frames' features files and
    writes the int8 model to `out` (atomically; never over an input). Returns the summary
    vedet-convert prints. The options are vedet-convert's (docs/quantization.md)."""
    f = lambda xs: [os.fspath(x) for x in xs]  # noqa: E731
    return _vedet.convert(os.fspath(checkpoint), os.fspath(config), os.fspath(rig), os.fspath(out),
                          f(calib), f(calib_prev), f(calib_motion), method, threads, qk_bits,
                          weight_rounding, list(int16), smooth)


def drift(model: PathLike, checkpoint: PathLike, config: PathLike, rig: PathLike,
          features: PathLike, prev_features: PathLike = "", motion: PathLike = "",
          threads: int = 0) -> Dict[str, Any]:
    """vedet-drift: the int8 model against the float path on one frame; the dict vedet-drift
    --json writes (per-tensor SQNR and cosine, detection agreement)."""
    return json.loads(_vedet.drift_json(os.fspath(model), os.fspath(checkpoint), os.fspath(config),
                                        os.fspath(rig), os.fspath(features), os.fspath(prev_features),
                                        os.fspath(motion), threads))


def evaluate(gt: PathLike, pred: PathLike, frame: str = "", manifest: PathLike = "") -> Dict[str, Any]:
    """vedet-eval: nuScenes detection metrics (mAP, TP errors, NDS, per class) of predictions
    against ground truth, in the project's or the devkit's forms (docs/evaluation.md)."""
    return json.loads(_vedet.evaluate_json(os.fspath(gt), os.fspath(pred), frame, os.fspath(manifest)))


def load_manifest(path: PathLike) -> Dict[str, Any]:
    """A frame manifest, checked, with every path resolved (docs/nuscenes.md)."""
    return _vedet.load_manifest(os.fspath(path))


DETECTION_DTYPE = np.dtype([("label", "i4"), ("score", "f4"), ("query", "i4"), ("center", "f4", 3),
                            ("size", "f4", 3), ("yaw", "f4"), ("velocity", "f4", 2)])


def detections_array(dets: Sequence[Detection]) -> np.ndarray:
    """Detections as a numpy structured array (DETECTION_DTYPE; label is the class index)."""
    a = np.zeros(len(dets), dtype=DETECTION_DTYPE)
    for i, d in enumerate(dets):
        a[i] = (d["label_index"], d["score"], d["query"], d["center"], d["size"], d["yaw"], d["velocity"])
    return a
