# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Sums of per-corner contributions into the cage vertices, written into the output rows.

Corner values (3F rows, or 3F rows per component) are summed per vertex by gathers over
CageTopology.corner_slots (one gather and one add per corner slot), giving the used vertices in
slot order, then written back to vertex order in the (N,V,...) outputs.

Example (a tetrahedron's 12 corners, each holding its vertex index + 1, summed per vertex):

    >>> import numpy as np
    >>> from mvc_cage_addon.core.cage import prepare_cage
    >>> from mvc_cage_addon.core.corner_sums import reduce_corners
    >>> cage = prepare_cage(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]),
    ...                     [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> corners = (cage.triangles.reshape(-1, 1) + 1.0)  # (3F, P=1), layout 3 f + j
    >>> sums = reduce_corners(corners, cage.corner_slots)  # (U, 1), slot order
    >>> sums[cage.slot_inverse, 0].tolist()  # vertex order: valence 3 times (index + 1)
    [3.0, 6.0, 9.0, 12.0]
"""

from __future__ import annotations

import math

import numpy as np

from .cage import CageTopology
from .outputs import MeanValueCoordinates
from .vector_path import SYM_INDEX
from .workspace import workspace


def reduce_corners(flat: np.ndarray, slots: tuple, name: str = "reduce") -> np.ndarray:
    """Sum corner contributions flat : (...,3F,P) float64 into the used vertices: returns
    (...,U,P) float64, the vertices in CageTopology.slot_vertices order; slots :
    CageTopology.corner_slots for that corner layout.  The result is a scratch array of this
    thread's workspace (under name), valid until the next call with that name."""
    lead, n = flat.shape[:-2], flat.shape[-1]
    # mode="clip": with the default "raise", take buffers its output (slower).
    total = np.take(flat, slots[0], axis=-2, mode="clip",
                    out=workspace.get(name, lead + (len(slots[0]), n)))
    rows = math.prod(lead) * n
    scratch = workspace.get(name + "_part", (rows * len(slots[0]),))
    for index in slots[1:]:
        part = scratch[:rows * len(index)].reshape(lead + (len(index), n))
        np.take(flat, index, axis=-2, mode="clip", out=part)
        total[..., :len(index), :] += part
    return total


def write_vertex_rows(topology: CageTopology, target: np.ndarray, piece: slice, blocks: list,
                      scratch: np.ndarray | None = None) -> None:
    """Write target[piece] ((P,V,...) float64) from blocks: (index, block) pairs, block (U,P)
    float64 the values of target[:, :, *index] for the used vertices in slot order
    (CageTopology.slot_vertices).

    One 2-D transposed copy per component: faster than one 3-D transpose of the stacked
    components.  scratch : optional (V,P) array for the reordering gather.
    """
    slot_vertices = topology.slot_vertices
    all_used = len(slot_vertices) == target.shape[1]
    if not all_used:
        target[piece] = 0.0
    for index, block in blocks:
        if all_used:  # back to vertex order: one gather of rows, then the transposed write
            ordered = np.take(block, topology.slot_inverse, axis=0, mode="clip", out=scratch)
            target[(piece, slice(None)) + index] = ordered.T
        else:
            target[(piece, slot_vertices) + index] = block.T


def write_raw_rows(topology: CageTopology, order: int, corners: tuple, slots: tuple,
                   piece: slice, outputs: MeanValueCoordinates) -> np.ndarray:
    """Sum corners into vertices and write the raw rows `piece` of outputs up to order; returns
    their weight totals W : (P,) float64.

    corners : (w (3F,P), grad (3,3F,P) or None, hess (6,3F,P) or None), float64, in the corner
    layout of slots (see reduce_corners).
    """
    w, grad, hess = corners
    weights_out, gradients_out, hessians_out = outputs.sums
    w_v = reduce_corners(w, slots)  # (U,P)
    write_vertex_rows(topology, weights_out, piece, [((), w_v)])
    if order >= 1:
        grad_v = reduce_corners(grad, slots, "reduce_grad")  # (3,U,P)
        write_vertex_rows(topology, gradients_out, piece, [((k,), grad_v[k]) for k in range(3)])
    if order >= 2:
        hess_v = reduce_corners(hess, slots, "reduce_hess")  # (6,U,P) in SYM order
        write_vertex_rows(topology, hessians_out, piece,
                          [((a, b), hess_v[SYM_INDEX[a, b]]) for a in range(3) for b in range(3)])
    return w_v.sum(axis=0)

