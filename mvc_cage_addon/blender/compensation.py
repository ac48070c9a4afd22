# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Stacked cages and the target object's own motion: it is compensated once, not per cage.

A binding's offsets lambda @ (cage_now - cage_rest) are taken in the target's object space, so
they carry both the cage's motion and the target object's motion since the bind (seen from a
target moved by +1, a still cage moved by -1): one cage keeps the mesh on its cage in world when
the target object moves.  Two stacked bindings would each add that compensation, and a target
moved by +1 would put the mesh at -1 in world.

So a binding's cage displacement is split into the cage's own motion, in world, and the part the
target's motion makes (cage_rest mapped by A = target_now^-1 @ target_at_bind, minus cage_rest).
The first enabled binding of the stack carries all of the second part; each further binding k
carries, per vertex, only what the bindings above have not: the fraction
min(1, (1 - covered) / s_k), where s = Strength x mask (the modifier's factor) and covered =
min(1, sum of s over the enabled bindings above).  One binding, and masks that partition the
mesh, give what they gave before; unmasked stacked cages compensate once.
"""

from __future__ import annotations

import numpy as np

from . import compat, nodes

# The target's object matrix at bind (4x4 float64, row-major), stored with each binding.
TARGET_MATRIX = "target_matrix"


def target_matrix(target, depsgraph=None) -> np.ndarray:
    """(4,4) float64: the target's object-to-world matrix (evaluated in `depsgraph` if given)."""
    obj = target if depsgraph is None else target.evaluated_get(depsgraph)
    return np.array(obj.matrix_world, dtype=np.float64)


def target_motion(target, data, depsgraph) -> np.ndarray | None:
    """(4,4) A = target_now^-1 @ target_at_bind (identity: the target has not moved), or None
    for a binding stored without its target matrix."""
    stored = data.get(TARGET_MATRIX)
    if stored is None:
        return None
    at_bind = np.array(list(stored), dtype=np.float64).reshape(4, 4)
    return np.linalg.inv(target_matrix(target, depsgraph)) @ at_bind


def _enabled(modifier, depsgraph) -> bool:
    return modifier.show_render if depsgraph.mode == "RENDER" else modifier.show_viewport


def _group_weights(target, name: str, count: int) -> np.ndarray:
    """(count,) float64 weights of the vertex group `name` on the target's mesh (0 where not
    assigned, as Geometry Nodes reads them)."""
    group = target.vertex_groups.get(name)
    weights = np.zeros(count)
    if group is None:
        return weights
    index = group.index
    for vertex in target.data.vertices:
        for element in vertex.groups:
            if element.group == index:
                weights[vertex.index] = element.weight
    return weights


def factor(target, layer, count: int) -> np.ndarray | None:
    """(count,) float64: the modifier's factor Strength x mask (after Invert Mask) per vertex,
    as its node group applies it; None when it cannot be read on the target's own mesh."""
    modifier = layer.modifier
    if count != len(target.data.vertices):
        return None  # a modifier above changes the vertex count: the groups are not the mesh's
    strength = float(nodes.get_input(modifier, "Strength") or 0.0)
    name = compat.modifier_input_attribute(
        modifier, nodes.socket_identifier("Mask", modifier.node_group))
    if name:
        mask = _group_weights(target, name, count)
    else:
        value = nodes.get_input(modifier, "Mask")
        mask = np.full(count, 1.0 if value is None else float(value))
    if nodes.get_input(modifier, "Invert Mask"):
        mask = 1.0 - mask
    return np.clip(strength * mask, 0.0, 1.0)


def shares(target, bound: list, depsgraph) -> dict:
    """layer.key -> (N,) float64 share of the target-motion compensation that layer carries
    (bindings missing from the result carry all of it, as a single binding does).

    bound: the target's bound layers in stack order.  Only worked out when a binding below the
    first has seen its target move (reading vertex groups costs a pass over the mesh)."""
    enabled = [layer for layer in bound if layer.modifier is not None
               and _enabled(layer.modifier, depsgraph)]
    if len(enabled) < 2:
        return {}
    later = enabled[1:]
    if not any(_moved(target, layer.data, depsgraph) for layer in later):
        return {}
    count = int(enabled[0].data["shape"][0])
    if any(int(layer.data["shape"][0]) != count for layer in enabled):
        return {}  # a modifier between them changes the vertex count
    covered = None
    result = {}
    for layer in enabled:
        strength = factor(target, layer, count)
        if strength is None:
            return {}
        if covered is None:
            covered = strength.copy()
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            share = np.where(strength > 0.0, (1.0 - covered) / strength, 1.0)
        result[layer.key] = np.clip(share, 0.0, 1.0)
        covered = np.minimum(1.0, covered + strength)
    return result


def _moved(target, data, depsgraph) -> bool:
    motion = target_motion(target, data, depsgraph)
    return motion is not None and not np.allclose(motion, np.eye(4), rtol=0.0, atol=1e-12)

