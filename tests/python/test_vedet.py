#!/usr/bin/env python3
"""The Python module against the tools on the int8 tests' tiny model and case: the same
detections as vedet-run (int8 and float path), the same model bytes as vedet-convert, the
same metrics as vedet-eval and drift as vedet-drift; errors as vedet.Error / ValueError naming
the problem; the manifest loop equal to vedet-run --manifest.

usage: PYTHONPATH=build/python test_vedet.py --bin DIR --fixture DIR --work DIR [--manifest-case DIR]
"""
import argparse
import json
import os
import subprocess
import sys
import unittest

import numpy as np

import vedet

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
CONFIG = os.path.join(ROOT, "models", "vedet_tiny_test.json")
RIG = os.path.join(ROOT, "models", "rigs", "nuscenes-scene0061-small.json")
SYN = os.path.join(ROOT, "models", "synthetic", "val")
A = None


def load_json(path):
    with open(path) as f:
        return json.load(f)


def read_bytes(path):
    with open(path, "rb") as f:
        return f.read()


def tool(name, *args):
    p = subprocess.run([os.path.join(A.bin, name), *args], capture_output=True, text=True)
    if p.returncode != 0:
        raise AssertionError(f"{name} {' '.join(args)}: {p.stderr}")
    return p


def case(name):
    return os.path.join(A.fixture, "case", name)


class Int8(unittest.TestCase):
    def setUp(self):
        self.m = vedet.Model(os.path.join(A.fixture, "tiny.vdet"), threads=1)
        self.motion = vedet.load_motion(case("motion.json"), self.m.cam2lidar)

    def test_same_detections_as_vedet_run(self):
        out = os.path.join(A.work, "run_int8.json")
        tool("vedet-run", "--model", os.path.join(A.fixture, "tiny.vdet"), "--features", case("features.npy"),
             "--prev-features", case("prev_features.npy"), "--motion", case("motion.json"), "--out", out,
             "--threads", "1")
        want = load_json(out)["detections"]
        got = self.m.run(np.load(case("features.npy")), np.load(case("prev_features.npy")), self.motion)
        self.assertGreater(len(want), 10)
        self.assertEqual(len(got), len(want))
        for g, w in zip(got, want):
            self.assertEqual(g["label"], w["label"])
            self.assertEqual(g["query"], w["query"])
            # Both float32 values; vedet-run's JSON prints them with full precision.
            self.assertEqual(np.float32(g["score"]), np.float32(w["score"]))
            np.testing.assert_array_equal(np.float32(g["center"]), np.float32(w["center"]))
            np.testing.assert_array_equal(np.float32(g["velocity"]), np.float32(w["velocity"]))
        a = vedet.detections_array(got)
        self.assertEqual(a.shape, (len(got),))
        self.assertEqual(a["label"][0], got[0]["label_index"])

    def test_float64_and_fortran_arrays_are_converted(self):
        f = np.load(case("features.npy"))
        p = np.load(case("prev_features.npy"))
        ref = self.m.run(f, p, self.motion)
        self.assertEqual(self.m.run(np.asfortranarray(f.astype(np.float64)), p, self.motion), ref)

    def test_bad_arrays_raise_value_error(self):
        f = np.load(case("features.npy"))
        with self.assertRaisesRegex(ValueError, r"features has shape \[6, 32, 8, 19\], expected \[6, 32, 8, 20\]"):
            self.m.run(f[..., :19], f, self.motion)
        with self.assertRaisesRegex(ValueError, "needs prev_features and motion"):
            self.m.run(f)
        with self.assertRaisesRegex(ValueError, "dt must have 6 values"):
            self.m.run(f, f, vedet.Motion(self.motion.past_cam2lidar, [0.5] * 5))
        bad = f.copy()
        bad[0, 0, 0, 0] = np.nan
        with self.assertRaisesRegex(vedet.Error, "features"):
            self.m.run(bad, f, self.motion)

    def test_bad_files_raise_vedet_error_naming_the_file(self):
        with self.assertRaisesRegex(vedet.Error, "^/nonexistent.vdet: "):
            vedet.Model("/nonexistent.vdet")
        with self.assertRaisesRegex(vedet.Error, "backend"):
            vedet.Model(os.path.join(A.fixture, "tiny.vdet"), backend="no-such")

    def test_load_motion_is_the_tools_reader(self):
        # cur_from_past composed with the rig: past = T @ cam2lidar, camera by camera (numpy).
        j = load_json(case("motion.json"))
        want = np.einsum("ij,cjk->cik", np.array(j["cur_from_past"]), self.m.cam2lidar)
        np.testing.assert_allclose(self.motion.past_cam2lidar, want, rtol=0, atol=1e-12)
        # The past_cam2lidar form needs no rig, and gives those matrices back exactly.
        path = os.path.join(A.work, "motion_past.json")
        with open(path, "w") as f:
            json.dump({"past_cam2lidar": [{"matrix": m.tolist()} for m in want], "dt": 0.5}, f)
        m = vedet.load_motion(path)
        np.testing.assert_array_equal(m.past_cam2lidar, want)
        self.assertEqual(list(m.dt), [0.5] * len(want))
        # Refusals are the C++ reader's one line naming the file.
        with self.assertRaisesRegex(vedet.Error, "^" + case("motion.json") + ": .*cur_from_past"):
            vedet.load_motion(case("motion.json"))
        bad = os.path.join(A.work, "motion_bad.json")
        with open(bad, "w") as f:
            f.write('{"past_cam2lidar": [], "dt": 0.5}')
        with self.assertRaisesRegex(vedet.Error, "^" + bad + ": "):
            vedet.load_motion(bad)

    def test_info(self):
        i = self.m.info
        self.assertEqual(self.m.input_shape, (6, 32, 8, 20))
        self.assertEqual(i["frames"], 2)
        self.assertEqual(len(i["classes"]), 10)
        self.assertIn("git", vedet.version())


class FloatPath(unittest.TestCase):
    def test_same_detections_as_vedet_run(self):
        out = os.path.join(A.work, "run_float.json")
        tool("vedet-run", "--checkpoint", case("checkpoint.pth"), "--config", CONFIG, "--rig", RIG,
             "--features", case("features.npy"), "--prev-features", case("prev_features.npy"),
             "--motion", case("motion.json"), "--out", out)
        want = load_json(out)["detections"]
        fm = vedet.FloatModel(case("checkpoint.pth"), CONFIG, RIG)
        m = vedet.Model(os.path.join(A.fixture, "tiny.vdet"))
        got = fm.run(np.load(case("features.npy")), np.load(case("prev_features.npy")),
                     vedet.load_motion(case("motion.json"), m.cam2lidar))
        self.assertEqual([(d["label"], d["query"]) for d in got], [(d["label"], d["query"]) for d in want])
        self.assertEqual([np.float32(d["score"]) for d in got], [np.float32(d["score"]) for d in want])


class FloatFromImages(unittest.TestCase):
    """features_from_images against vedet-run --images --features-out on the bundled synthetic
    model's images (generated), at the input size and at the original size (resized as the
    released pipeline does: the same C++ code path as vedet-run)."""

    def test_features_equal_vedet_run(self):
        import cv2
        syn = os.path.join(ROOT, "models", "synthetic")
        ck, cfg, rig = (os.path.join(syn, n) for n in ("checkpoint.pth", "vedet_synthetic.json", "rig.json"))
        d = os.path.join(A.work, "images")
        subprocess.run([sys.executable, os.path.join(syn, "generate.py"), "--seed", "1003", "--png", d],
                       check=True, capture_output=True)
        names = [c["name"] for c in load_json(rig)["cameras"]]
        pngs = [os.path.join(d, n + ".png") for n in names]
        want = os.path.join(A.work, "images_features.npy")
        tool("vedet-run", "--checkpoint", ck, "--config", cfg, "--rig", rig, "--images", *pngs,
             "--out", os.path.join(A.work, "images_dets.json"), "--features-out", want)
        fm = vedet.FloatModel(ck, cfg, rig, images=True)
        imgs = [cv2.imread(p) for p in pngs]
        got = fm.features_from_images(imgs)
        self.assertEqual(got.dtype, np.float32)
        self.assertTrue(np.array_equal(got, np.load(want)))
        dets = fm.run(got)
        self.assertEqual([d["query"] for d in dets],
                         [d["query"] for d in load_json(os.path.join(A.work, "images_dets.json"))["detections"]])
        # Original size (900x1600): upscaled here, so that the pipeline's resize has work to do.
        big = [cv2.resize(i, (1600, 900), interpolation=cv2.INTER_LINEAR) for i in imgs]
        bigp = []
        for n, b in zip(names, big):
            bigp.append(os.path.join(d, n + "_big.png"))
            cv2.imwrite(bigp[-1], b)
        want_big = os.path.join(A.work, "images_big_features.npy")
        tool("vedet-run", "--checkpoint", ck, "--config", cfg, "--rig", rig, "--images", *bigp,
             "--out", os.path.join(A.work, "images_big_dets.json"), "--features-out", want_big)
        self.assertTrue(np.array_equal(fm.features_from_images(big), np.load(want_big)))
        with self.assertRaises(vedet.Error):
            fm.features_from_images(imgs[:5])
        with self.assertRaises(vedet.Error):
            fm.features_from_images([i[:100] for i in imgs])
        with self.assertRaises(vedet.Error):
            vedet.FloatModel(ck, cfg, rig).features_from_images(imgs)


class Int8FromImages(unittest.TestCase):
    """Model.run_images against vedet-run --model --images on the fixture's synthetic model with
    its image network (images.vdet) and its frame (images_frame/), at the input size and at the
    original size."""

    def test_same_detections_as_vedet_run(self):
        import cv2
        m = vedet.Model(os.path.join(A.fixture, "images.vdet"), threads=1)
        self.assertTrue(m.info["images"])
        d = os.path.join(A.fixture, "images_frame")
        names = [c["name"] for c in m.info["cameras_rig"]]
        pngs = [os.path.join(d, n + ".png") for n in names]
        out = os.path.join(A.work, "int8_images_dets.json")
        tool("vedet-run", "--model", os.path.join(A.fixture, "images.vdet"), "--images", *pngs,
             "--out", out, "--threads", "1")
        want = load_json(out)["detections"]
        imgs = [cv2.imread(p) for p in pngs]
        got = m.run_images(imgs)
        self.assertEqual([(d["label"], d["query"]) for d in got], [(d["label"], d["query"]) for d in want])
        self.assertEqual([np.float32(d["score"]) for d in got], [np.float32(d["score"]) for d in want])
        big = [cv2.resize(i, (1600, 900), interpolation=cv2.INTER_LINEAR) for i in imgs]
        bigp = []
        for n, b in zip(names, big):
            bigp.append(os.path.join(A.work, n + "_int8_big.png"))
            cv2.imwrite(bigp[-1], b)
        tool("vedet-run", "--model", os.path.join(A.fixture, "images.vdet"), "--images", *bigp,
             "--out", out, "--threads", "1")
        self.assertEqual([np.float32(d["score"]) for d in m.run_images(big)],
                         [np.float32(d["score"]) for d in load_json(out)["detections"]])
        with self.assertRaises(vedet.Error):
            m.run_images(imgs[:5])
        with self.assertRaises(vedet.Error):
            m.run_images([i[:100] for i in imgs])
        with self.assertRaises(vedet.Error):
            vedet.Model(os.path.join(A.fixture, "tiny.vdet")).run_images(imgs)


class Tools(unittest.TestCase):
    def test_convert_writes_the_same_bytes_as_vedet_convert(self):
        calib = os.path.join(A.fixture, "case", "calib")
        f = [os.path.join(calib, f"features_{i}.npy") for i in range(2)]
        p = [os.path.join(calib, f"prev_features_{i}.npy") for i in range(2)]
        mo = [os.path.join(calib, f"motion_{i}.json") for i in range(2)]
        a, b = os.path.join(A.work, "cli.vdet"), os.path.join(A.work, "py.vdet")
        tool("vedet-convert", "--checkpoint", case("checkpoint.pth"), "--config", CONFIG, "--rig", RIG,
             "--calib", *f, "--calib-prev", *p, "--calib-motion", *mo, "--out", a, "--quiet")
        summary = vedet.convert(case("checkpoint.pth"), CONFIG, RIG, b, f, p, mo)
        self.assertIn("arena", summary)
        self.assertEqual(read_bytes(a), read_bytes(b))
        with self.assertRaisesRegex(vedet.Error, "same file"):
            vedet.convert(case("checkpoint.pth"), CONFIG, RIG, f[0], f, p, mo)

    def test_evaluate_equals_vedet_eval(self):
        out = os.path.join(A.work, "eval.json")
        gt, pred = os.path.join(SYN, "gt.json"), os.path.join(SYN, "dets_torch.json")
        tool("vedet-eval", "--gt", gt, "--pred", pred, "--json", out)
        self.assertEqual(vedet.evaluate(gt, pred), load_json(out))
        with self.assertRaisesRegex(vedet.Error, "^/nonexistent.json: cannot open"):
            vedet.evaluate("/nonexistent.json", pred)

    def test_drift_equals_vedet_drift(self):
        out = os.path.join(A.work, "drift.json")
        args = ["--model", os.path.join(A.fixture, "tiny.vdet"), "--checkpoint", case("checkpoint.pth"),
                "--config", CONFIG, "--rig", RIG, "--features", case("features.npy"),
                "--prev-features", case("prev_features.npy"), "--motion", case("motion.json")]
        tool("vedet-drift", *args, "--json", out, "--threads", "1")
        want = load_json(out)
        got = vedet.drift(os.path.join(A.fixture, "tiny.vdet"), case("checkpoint.pth"), CONFIG, RIG,
                          case("features.npy"), case("prev_features.npy"), case("motion.json"), threads=1)
        for k in ("float_ms", "int8_ms"):
            want.pop(k, None)
            got.pop(k, None)
        self.assertEqual(got, want)


@unittest.skipUnless(os.environ.get("VEDET_MANIFEST_CASE"), "no manifest case (run after nuscenes.end_to_end)")
class Manifest(unittest.TestCase):
    def test_run_manifest_equals_vedet_run_manifest(self):
        d = os.environ["VEDET_MANIFEST_CASE"]
        man = os.path.join(d, "manifest_small.json")
        out = os.path.join(A.work, "frames.json")
        tool("vedet-run", "--model", os.path.join(A.fixture, "tiny.vdet"), "--manifest", man, "--out", out)
        want = {f["id"]: f["detections"] for f in load_json(out)["frames"]}
        m = vedet.Model(os.path.join(A.fixture, "tiny.vdet"))
        n = 0
        for sid, dets in m.run_manifest(man):
            n += 1
            self.assertEqual([(x["label"], x["query"], np.float32(x["score"])) for x in dets],
                             [(x["label"], x["query"], np.float32(x["score"])) for x in want[sid]])
        self.assertEqual(n, len(want))


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--fixture", required=True)
    ap.add_argument("--work", required=True)
    A, rest = ap.parse_known_args()
    os.makedirs(A.work, exist_ok=True)
    unittest.main(argv=[sys.argv[0]] + rest, verbosity=2)
