"""How much memory a bind needs at its peak, and the limit it is checked against.

A bind of N target vertices to a cage of V vertices and F triangles holds:
  - the float32 weights it fills, N x V x 4 bytes, for the whole bind;
  - per step of S points: their float64 weights (S x V x 8) and the evaluation's temporaries,
    at most STEP_TEMPORARIES (passed to the core as max_memory) and at most S points' worth
    (core.mvc.memory_per_point);
  - when storing: a second copy of the float32 weights, made by the ID property (Blender's own
    memory, which tracemalloc does not see) before the first is dropped;
  - per target vertex, the positions read (float32 and float64) and flags: VERTEX_BYTES.
The peak is the larger of the step and the store phases.  Measured against this estimate by
tests/test_blender_messages.py (tracemalloc, plus the ID property's copy).
"""

import bpy

from ..core.mvc import memory_per_point

MIB = 2**20
# Bind Memory Limit when the add-on has no preferences entry (registered from a checkout).
DEFAULT_LIMIT_MIB = 4096
# Bound on the evaluation's temporaries per step (the core's max_memory, for all its threads).
# The core's own cache-sized chunks stay below it on this machine's 2 threads, so the bound does
# not change the chunking; on many cores it keeps the temporaries from growing with the count.
STEP_TEMPORARIES = 64 * MIB
# Per target vertex outside the weights: float64 and float32 positions, the inside/on-surface
# flags and the per-vertex residual of a step.
VERTEX_BYTES = 3 * 8 + 3 * 4 + 2 + 8


def _addon_module() -> str:
    # "mvc_cage_addon" from a checkout, "bl_ext.<repository>.mvc_cage_addon" as an extension.
    return __package__.rsplit(".", 1)[0]


def bind_memory(points: int, cage_vertices: int, triangles: int, step_points: int) -> int:
    """Estimated peak bytes of a bind (see the module docstring); step_points : points per step."""
    step_points = min(points, step_points)
    weights = points * cage_vertices * 4
    step = step_points * cage_vertices * 8 + min(
        STEP_TEMPORARIES, memory_per_point(triangles, 0) * step_points)
    return weights + max(weights, step) + points * VERTEX_BYTES


def memory_limit(limit: int | None = None) -> tuple[int, str]:
    """(bytes, where the limit comes from): limit when given, else the add-on's preference, else
    the default."""
    if limit is not None:
        return int(limit), "passed as memory_limit"
    addon = bpy.context.preferences.addons.get(_addon_module())
    preferences = getattr(addon, "preferences", None) if addon is not None else None
    if preferences is None:
        return DEFAULT_LIMIT_MIB * MIB, "by default (the add-on has no preferences entry)"
    return (preferences.memory_limit_mib * MIB,
            "set in the add-on's preferences (Bind Memory Limit)")


def check_memory(needed: int, weights: int, limit: int | None = None) -> str | None:
    """None when needed fits the limit (see memory_limit), else the message saying why not."""
    allowed, source = memory_limit(limit)
    if needed <= allowed:
        return None
    return (f"binding needs about {_mib(needed)} (its weights {_mib(weights)}), over the "
            f"limit of {_mib(allowed)} {source}")


def _mib(size: int) -> str:
    return f"{size / MIB:,.0f} MiB" if size >= 10 * MIB else f"{size / MIB:.2g} MiB"
