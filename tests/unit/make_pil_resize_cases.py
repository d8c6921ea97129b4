#!/usr/bin/python3
"""Writes tests/unit/data/pil_resize_cases.bin: the released test pipeline's image preparation
computed by Pillow (Image.resize with its default filter for RGB images, then crop), the
reference of vedet-rt's CameraImageResizer (test ImageResize.EqualsPillow, every target).

Per case: int32 little-endian src_h, src_w, input_h, input_w, then the prepared image,
input_h x input_w x 3 bytes. The source image is not stored: pixel i of the row-major
src_h x src_w x 3 bytes is (x >> 16) & 255 of the LCG x <- (1103515245 x + 12345) mod 2^31
from x = case index + 1, which the test regenerates.
Run with Debian's /usr/bin/python3 (python3-pil)."""
import math
import os
import struct

import numpy as np
from PIL import Image

CASES = [(90, 160, 35, 64), (45, 80, 30, 53), (40, 64, 48, 80), (45, 80, 23, 68), (100, 37, 10, 20)]


def source(index, h, w):
    x = index + 1
    out = np.empty(h * w * 3, np.uint8)
    for i in range(out.size):
        x = (1103515245 * x + 12345) % (1 << 31)
        out[i] = (x >> 16) & 255
    return out.reshape(h, w, 3)


def prepare(img, in_h, in_w):
    h, w = img.shape[:2]
    s = max(in_h / h, in_w / w)
    rw, rh = int(w * s), int(h * s)
    top, left = rh - in_h, int((rw - in_w) / 2)
    return np.asarray(Image.fromarray(img).resize((rw, rh)).crop((left, top, left + in_w, top + in_h)))


def main():
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "pil_resize_cases.bin")
    with open(path, "wb") as f:
        for i, (h, w, ih, iw) in enumerate(CASES):
            out = prepare(source(i, h, w), ih, iw)
            assert out.shape == (ih, iw, 3)
            f.write(struct.pack("<4i", h, w, ih, iw))
            f.write(np.ascontiguousarray(out).tobytes())
    print(path)


if __name__ == "__main__":
    main()
