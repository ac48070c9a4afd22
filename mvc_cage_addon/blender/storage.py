"""What is saved in the .blend: the stored binding's format, its fingerprints and read helpers.

The binding lives in the target object's ID property "mvc_cage_binding": the weights as one
float32 array, cage-major ((V, N): each cage vertex's weights contiguous, so that a full update
reads them once in order and an edit of k cage vertices reads only k rows), with their shape, a
format version and fingerprints.  A saved file deforms on reopening with no recompute; the
weights are read through a zero-copy view, so the binding holds them once.
"""

import hashlib

import bpy
import numpy as np

PROPERTY = "mvc_cage_binding"
FORMAT_VERSION = 1


def fingerprint(*arrays: np.ndarray) -> str:
    """A content hash of arrays (their bytes and shapes)."""
    digest = hashlib.sha1()
    for array in arrays:
        digest.update(np.ascontiguousarray(array).tobytes())
        digest.update(str(array.shape).encode())
    return digest.hexdigest()


def stored(target: bpy.types.Object):
    """The ID property group of a bound target, or None."""
    return target.get(PROPERTY) if target.type == "MESH" else None


def weights_view(target) -> np.ndarray | None:
    """(V,N) float32 cage-major view of the stored weights (no copy), or None.

    Take a new view for each use: the ID property's memory may move (undo, file reload).
    """
    data = stored(target)
    if data is None or data.get("version") != FORMAT_VERSION:
        return None
    return view(data)


def view(data) -> np.ndarray:
    """(V,N) float32 view of the weights of a stored binding of the current format version."""
    n, v = data["shape"]
    return np.frombuffer(memoryview(data["weights"]), dtype=np.float32).reshape(v, n)
