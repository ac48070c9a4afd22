"""Per-thread scratch arrays that the chunk kernels reuse from one chunk to the next."""

import threading

import numpy as np


class Workspace(threading.local):
    """Per-thread scratch arrays reused across chunks.

    Fresh temporaries of a chunk's size (~1 MB) come from mmap here and page-fault on first
    touch: reusing them made the scalar path 2.5x faster on one thread (scripts/benchmark.py).
    """

    def __init__(self):
        self.arrays: dict = {}

    def get(self, name: str, shape: tuple, dtype=np.float64) -> np.ndarray:
        array = self.arrays.get(name)
        if array is None or array.shape != shape:
            array = self.arrays[name] = np.empty(shape, dtype)
        return array


workspace = Workspace()
