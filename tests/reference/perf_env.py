"""Process settings for speed; import this module BEFORE torch.

- OPENBLAS_CORETYPE / OPENBLAS_L2_SIZE are removed from the environment: set as they are on
  this machine, they make OpenBLAS pick a slow kernel (about half the GEMM speed). OpenBLAS
  reads them when torch loads it, so this has to happen before `import torch`.
- glibc malloc is told never to use mmap and never to trim the heap: the attention of the
  released model allocates and frees >1 GB score tensors, and on this VM every fresh page costs
  a slow page fault, so returning freed memory to the kernel makes every op pay for it again.
Neither changes any result beyond the usual float rounding of a different GEMM kernel.
"""

import ctypes
import os

os.environ.pop("OPENBLAS_CORETYPE", None)
os.environ.pop("OPENBLAS_L2_SIZE", None)

_M_TRIM_THRESHOLD, _M_MMAP_MAX = -1, -4
try:
    _libc = ctypes.CDLL("libc.so.6")
    _libc.mallopt(_M_MMAP_MAX, 0)
    _libc.mallopt(_M_TRIM_THRESHOLD, -1)
except (OSError, AttributeError):   # not glibc: nothing to tune
    pass
