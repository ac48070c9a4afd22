# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Per-thread scratch arrays that the chunk kernels reuse from one chunk to the next.

Example:

    >>> from mvc_cage_addon.core.workspace import workspace
    >>> a = workspace.get("example", (2, 3))
    >>> a is workspace.get("example", (2, 3)), a.shape, a.dtype
    (True, (2, 3), dtype('float64'))
    >>> workspace.arrays.clear()
"""

import threading

import numpy as np


class Workspace(threading.local):
    """Per-thread scratch arrays reused across chunks.

    Fresh temporaries of a chunk's size (~1 MB) come from mmap and page-fault on first touch:
    reusing them makes the scalar path much faster (scripts/benchmark.py; docs/benchmarks.md).
    """

    def __init__(self):
        self.arrays: dict = {}

    def get(self, name: str, shape: tuple, dtype=np.float64) -> np.ndarray:
        """This thread's array under name; a new (uninitialised) one of shape and dtype when
        there is none or it has another shape."""
        array = self.arrays.get(name)
        if array is None or array.shape != shape:
            array = self.arrays[name] = np.empty(shape, dtype)
        return array


workspace = Workspace()
