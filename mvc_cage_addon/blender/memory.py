# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""How much memory a bind needs at its peak, and the limit it is checked against.

A bind of N target vertices to a cage of V vertices and F triangles holds:
  - the float32 weights it fills, N x V x 4 bytes, for the whole bind;
  - per step of S points: their float64 weights (S x V x 8) and the evaluation's temporaries,
    BYTES_PER_PAIR for each (point, triangle) pair in flight: each thread evaluates chunks of
    PAIRS_PER_THREAD pairs (the bind sets the core's max_memory so);
  - when storing: a second copy of the float32 weights, made by the ID property (Blender's own
    memory, which tracemalloc does not see) before the first is dropped;
  - per target vertex, the positions read (float32 and float64), flags and residuals:
    VERTEX_BYTES.
The peak is the larger of the step and the store phases.  tests/test_blender_messages.py
measures it (tracemalloc, plus the ID property's copy) against this estimate.
"""

import os

import bpy

from ..core.mvc import memory_per_point

MIB = 2**20
# Bind Memory Limit when the add-on has no preferences entry (registered from a checkout).
DEFAULT_LIMIT_MIB = 4096
# Pairs per evaluation chunk and thread in the bind: inside the range where the core's order-0
# speed is flat (see core.chunks.PAIRS_PER_CHUNK), and known here, so the estimate is not a bound.
PAIRS_PER_THREAD = 32_000
# Bytes of the order-0 evaluation's temporaries per pair in flight: tracemalloc peaks of 245
# (icosphere cage, 1280 triangles) to 272 (Ju horse cage, 98 triangles) per pair, plus 10%.
BYTES_PER_PAIR = 300
# Per target vertex outside the weights: the incoming and the mesh's own positions, float32 as
# read and float64 (the latter for the stored fingerprint), the inside/on-surface flags and the
# per-vertex residual of a step.
VERTEX_BYTES = 2 * (3 * 8 + 3 * 4) + 2 + 8


def evaluation_threads() -> int:
    """The core's thread count for the bind's evaluation (its default: every core)."""
    return os.cpu_count() or 1


def _points_per_chunk(triangles: int) -> int:
    return max(1, PAIRS_PER_THREAD // max(triangles, 1))


def step_max_memory(triangles: int, order: int = 0) -> int:
    """The max_memory the bind passes to core.mvc.evaluate: the core then evaluates chunks of
    PAIRS_PER_THREAD pairs (its by-memory bound, per thread, is _points_per_chunk points).
    order 1: a bind caching Jacobians."""
    return (evaluation_threads() * _points_per_chunk(triangles)
            * memory_per_point(triangles, order))


def step_temporaries(triangles: int, step_points: int, order: int = 0) -> int:
    """Estimated peak bytes of the evaluation's temporaries for one step of step_points (order
    1: BYTES_PER_PAIR scaled by the core's order-1 to order-0 ratio, not measured)."""
    in_flight = min(step_points, evaluation_threads() * _points_per_chunk(triangles))
    scale = memory_per_point(triangles, order) / memory_per_point(triangles, 0)
    return int(in_flight * triangles * BYTES_PER_PAIR * scale)


def jacobian_bytes(points: int, cage_vertices: int) -> int:
    """Bytes of the cached Jacobians ("Cache Jacobians"): N x V x 3 float32."""
    return points * cage_vertices * 12


def _addon_module() -> str:
    # "mvc_cage_addon" from a checkout, "bl_ext.<repository>.mvc_cage_addon" as an extension.
    return __package__.rsplit(".", 1)[0]


def bind_memory(points: int, cage_vertices: int, triangles: int, step_points: int,
                jacobians: bool = False) -> int:
    """Estimated peak bytes of a bind (see the module docstring); step_points : points per step;
    jacobians: the bind also caches the gradients (4 float64 values a pair per step, and the
    float32 cache held and copied like the weights)."""
    step_points = min(points, step_points)
    held = points * cage_vertices * 4 + (jacobian_bytes(points, cage_vertices) if jacobians
                                         else 0)
    order = 1 if jacobians else 0
    step = (step_points * cage_vertices * 8 * (4 if jacobians else 1)
            + step_temporaries(triangles, step_points, order))
    return held + max(held, step) + points * VERTEX_BYTES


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
