"""Where the synthetic model's frames live on disk, as the C++ tools are told about them (no
heavy imports: the tests use this beside the tools).

Features (export_val.py): DIR/features/<id>.npy, and for a 2-frame model DIR/prev_features/<id>.npy
and DIR/motion/<id>.json; calibration DIR/features_<i>.npy [+ prev_features_<i>.npy, motion_<i>.json].
Camera images (generate.py write_frame_dir, --png with --past): DIR/<camera name>.png [+
DIR/prev/<camera name>.png, DIR/motion.json].
"""
import glob
import os


def past_args(features_path):
    """--prev-features and --motion of a 2-frame frame: DIR/features/<id>.npy has its past
    frame in DIR/prev_features/<id>.npy and its motion in DIR/motion/<id>.json."""
    root, name = os.path.split(os.path.dirname(features_path))[0], os.path.basename(features_path)
    prev = os.path.join(root, "prev_features", name)
    if not os.path.exists(prev):
        return []
    return ["--prev-features", prev, "--motion", os.path.join(root, "motion", os.path.splitext(name)[0] + ".json")]


def calib_args(calib_dir):
    """vedet-convert's calibration arguments for DIR (export's calib/ layout), both model kinds."""
    feats = sorted(glob.glob(os.path.join(calib_dir, "features_*.npy")),
                   key=lambda p: int(p.rsplit("_", 1)[1].split(".")[0]))
    args = ["--calib"] + feats
    prev = [os.path.join(calib_dir, "prev_" + os.path.basename(p)) for p in feats]
    if feats and all(os.path.exists(p) for p in prev):
        args += ["--calib-prev"] + prev + ["--calib-motion"] + [
            os.path.join(calib_dir, "motion_" + os.path.basename(p).split("_", 1)[1].replace(".npy", ".json"))
            for p in feats]
    return args


def frame_dir_args(directory):
    """The command-line arguments naming a write_frame_dir directory: vedet-run and vedet-drift
    take --images-dir [--prev-images-dir --motion]; for vedet-convert see calib_dir_args."""
    args = ["--images-dir", directory]
    if os.path.exists(os.path.join(directory, "motion.json")):
        args += ["--prev-images-dir", os.path.join(directory, "prev"), "--motion", os.path.join(directory, "motion.json")]
    return args


def calib_dir_args(directories):
    """vedet-convert's calibration arguments for write_frame_dir directories."""
    args = ["--calib-images"] + list(directories)
    if directories and os.path.exists(os.path.join(directories[0], "motion.json")):
        args += ["--calib-prev-images"] + [os.path.join(d, "prev") for d in directories]
        args += ["--calib-motion"] + [os.path.join(d, "motion.json") for d in directories]
    return args
