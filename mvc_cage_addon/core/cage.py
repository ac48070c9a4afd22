# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Cage validation and the topology tables the MVC evaluation shares between points.

Example:

    >>> import numpy as np
    >>> from mvc_cage_addon.core.cage import diagnose_cage, prepare_cage
    >>> vertices = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> triangles = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> cage = prepare_cage(vertices, triangles)
    >>> cage.edges.shape, cage.triangle_edges.shape, cage.diagnostics.outward
    ((6, 2), (4, 3), True)
    >>> flipped = np.vstack([triangles[:3], triangles[3:, ::-1]])  # one face turned over
    >>> diagnose_cage(vertices, flipped).misoriented_edges.tolist()
    [[1, 2], [1, 3], [2, 3]]
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .errors import CageError
from .tolerances import DEGENERATE_AREA


@dataclass(frozen=True)
class CageDiagnostics:
    """What is wrong or notable about a cage (counts, and the first offending indices)."""

    vertex_count: int
    triangle_count: int
    boundary_edges: np.ndarray  # (B,2) int, edges used by one triangle
    nonmanifold_edges: np.ndarray  # (M,2) int, edges used by three or more triangles
    misoriented_edges: np.ndarray  # (K,2) int, edges used twice in the same direction
    degenerate_triangles: np.ndarray  # (D,) int, zero-area triangles
    unused_vertices: np.ndarray  # (U,) int, vertices no triangle uses
    signed_volume: float

    @property
    def closed(self) -> bool:
        return len(self.boundary_edges) == 0 and len(self.nonmanifold_edges) == 0

    @property
    def consistently_oriented(self) -> bool:
        return len(self.misoriented_edges) == 0

    @property
    def outward(self) -> bool:
        return self.signed_volume > 0


@dataclass(frozen=True)
class CageTopology:
    """A validated cage and the index tables of its edges and corners.

    vertices : (V,3) float64; triangles : (F,3) int64.
    edges : (E,2) int64, each undirected edge once, edges[:, 0] < edges[:, 1].
    triangle_edges : (F,3) int64, index into the doubled edge list [edges, reversed edges] of the
        directed edge (t[j+1], t[j+2]) opposite corner j.
    slot_vertices : (U,) int64, the used vertices by decreasing valence (stable).
    corner_slots : tuple of (U_k,) int64, U_0 = U >= U_1 >= ...: corner_slots[k][r] is the k-th
        corner (3 f + j) of slot_vertices[r], so summing corners into vertices is one gather and
        one add per slot over a prefix of the vertices.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    edges: np.ndarray
    triangle_edges: np.ndarray
    slot_vertices: np.ndarray
    slot_inverse: np.ndarray  # (V,) int64, position of each used vertex in slot_vertices
    corner_slots: tuple
    areas: np.ndarray  # (F,)
    normals: np.ndarray  # (F,3) unit, in the triangles' own orientation
    diagonal: float  # of the bounding box of the used vertices
    centre: np.ndarray  # (3,) mean of the used vertices
    radius: float  # max distance of a used vertex from centre
    diagnostics: CageDiagnostics
    # Tables the evaluation derives from this cage, built on first use by the modules that use
    # them (derived_table: scalar_weights.scalar_tables, scalar_gradients.gradient_tables).
    # The arrays above never change after prepare_cage, so these never go stale.
    derived: dict = field(default_factory=dict, compare=False, repr=False)

    def derived_table(self, name: str, build: Callable[[CageTopology], object]):
        """build(self), kept in self.derived under name and made read-only: the topology is
        read-only, so the tables built from it stay valid for its lifetime (repeated
        evaluations of one cage skip building them)."""
        value = self.derived.get(name)
        if value is None:
            value = build(self)
            read_only(value)
            self.derived[name] = value
        return value

    def smallest_triangle_ratio(self) -> float:
        """Diagonal over the longest edge of the smallest triangle (see
        tolerances.SCALAR_WEIGHT_SIZE_RATIO), computed once."""
        return self.derived_table("smallest_triangle_ratio", _smallest_triangle_ratio)


def _smallest_triangle_ratio(topology: CageTopology) -> float:
    corners = topology.vertices[topology.triangles]
    longest = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max(axis=1)
    return float(topology.diagonal / longest.min())


def _format_items(items: np.ndarray, limit: int = 8) -> str:
    shown = ", ".join(str(tuple(int(v) for v in np.atleast_1d(x))) if np.ndim(x) else str(int(x))
                      for x in items[:limit])
    more = f" and {len(items) - limit} more" if len(items) > limit else ""
    return shown + more


def as_points(points, name: str = "points") -> np.ndarray:
    """Check and convert points : (N,3) array-like of finite real coordinates; returns (N,3)
    float64, C-contiguous (the input itself when it already is).  Raises CageError naming
    `name` and the offending rows."""
    try:
        array = np.asarray(points)
    except ValueError as error:  # ragged nested sequences
        raise CageError(f"{name} must be an (n, 3) array of numbers: {error}") from None
    if array.dtype.kind not in "fiu" or array.dtype == np.float16:
        raise CageError(f"{name} must be a real float array, got dtype {array.dtype}")
    if array.ndim != 2 or array.shape[1] != 3:
        raise CageError(f"{name} must have shape (n, 3), got {array.shape}")
    array = np.ascontiguousarray(array, dtype=np.float64)
    bad = np.flatnonzero(~np.isfinite(array).all(axis=1))
    if len(bad):
        raise CageError(f"{name} has NaN or infinite coordinates at rows {_format_items(bad)}")
    return array


@dataclass(frozen=True)
class _Checked:
    """Validated arrays and the tables both diagnose_cage and prepare_cage need."""

    vertices: np.ndarray  # (V,3) float64
    triangles: np.ndarray  # (F,3) int64
    cross: np.ndarray  # (F,3) (p1 - p0) x (p2 - p0)
    edges: np.ndarray  # (E,2) undirected, low < high
    corner_edge: np.ndarray  # (F,3) edge index of the edge opposite each corner
    reversed_edge: np.ndarray  # (F,3) bool, the triangle runs that edge high -> low
    diagnostics: CageDiagnostics


def _check(vertices, triangles) -> _Checked:
    vertices = as_points(vertices, "cage_vertices")
    try:
        triangles = np.asarray(triangles)
    except ValueError as error:  # ragged nested sequences
        raise CageError(f"cage_triangles must be an (F, 3) integer array: {error}") from None
    if triangles.dtype.kind not in "iu":
        raise CageError(f"cage_triangles must be an integer array, got dtype {triangles.dtype}")
    if triangles.ndim != 2 or triangles.shape[1] != 3:
        raise CageError(f"cage_triangles must have shape (F, 3), got {triangles.shape}")
    triangles = triangles.astype(np.int64)
    n_vertices = len(vertices)
    if n_vertices < 4:
        raise CageError(f"a cage needs at least 4 vertices, got {n_vertices}")
    if len(triangles) < 4:
        raise CageError(f"a cage needs at least 4 triangles, got {len(triangles)}")
    out_of_range = np.flatnonzero(((triangles < 0) | (triangles >= n_vertices)).any(axis=1))
    if len(out_of_range):
        raise CageError(
            f"cage triangles {_format_items(out_of_range)} have vertex indices outside "
            f"0..{n_vertices - 1}"
        )

    p0, p1, p2 = (vertices[triangles[:, k]] for k in range(3))
    cross = np.cross(p1 - p0, p2 - p0)
    areas = 0.5 * np.linalg.norm(cross, axis=1)
    diagonal = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    repeated = (triangles[:, 0] == triangles[:, 1]) | (triangles[:, 1] == triangles[:, 2]) | (
        triangles[:, 2] == triangles[:, 0]
    )
    degenerate = np.flatnonzero(repeated | (areas <= DEGENERATE_AREA * diagonal**2))

    # The edge opposite corner j runs from t[j+1] to t[j+2].
    starts = triangles[:, [1, 2, 0]]
    ends = triangles[:, [2, 0, 1]]
    low = np.minimum(starts, ends)
    high = np.maximum(starts, ends)
    keys, inverse, counts = np.unique((low * n_vertices + high).ravel(), return_inverse=True,
                                      return_counts=True)
    reversed_edge = starts != low
    direction = np.where(reversed_edge.ravel(), -1.0, 1.0)
    direction_sum = np.bincount(inverse.ravel(), weights=direction, minlength=len(keys))
    edge_pairs = np.stack([keys // n_vertices, keys % n_vertices], axis=1)
    diagnostics = CageDiagnostics(
        vertex_count=n_vertices,
        triangle_count=len(triangles),
        boundary_edges=edge_pairs[counts == 1],
        nonmanifold_edges=edge_pairs[counts > 2],
        misoriented_edges=edge_pairs[(counts == 2) & (direction_sum != 0)],
        degenerate_triangles=degenerate,
        unused_vertices=np.setdiff1d(np.arange(n_vertices), triangles.ravel()),
        signed_volume=float(np.einsum("ij,ij->", p0, np.cross(p1, p2)) / 6.0),
    )
    return _Checked(vertices, triangles, cross, edge_pairs, inverse.reshape(-1, 3),
                    reversed_edge, diagnostics)


def _inverse(order: np.ndarray, size: int) -> np.ndarray:
    """(size,) positions of 0..size-1 in order (0 where absent)."""
    inverse = np.zeros(size, dtype=np.int64)
    inverse[order] = np.arange(len(order))
    return inverse


def diagnose_cage(vertices, triangles) -> CageDiagnostics:
    """Check shapes and indices (raising CageError) and report the cage's topological defects.

    vertices : (V,3) float; triangles : (F,3) int.  The CageDiagnostics arrays are (K,2) int64
    edges or (K,) int64 indices.
    """
    return _check(vertices, triangles).diagnostics


def prepare_cage(vertices, triangles, allow_open: bool = False) -> CageTopology:
    """Validate a cage (raising CageError naming the problem) and build its topology tables.

    vertices : (V,3) float; triangles : (F,3) int, consistently oriented (outward or inward).
    allow_open : accept boundary and non-manifold edges.  Returns a read-only CageTopology
    (vertices (V,3) float64, triangles (F,3) int64 copies, see its fields).
    """
    checked = _check(vertices, triangles)
    diagnostics = checked.diagnostics
    if len(diagnostics.degenerate_triangles):
        raise CageError(
            f"{len(diagnostics.degenerate_triangles)} cage triangles have zero area: "
            f"{_format_items(diagnostics.degenerate_triangles)}"
        )
    if not allow_open:
        if len(diagnostics.boundary_edges):
            raise CageError(
                f"the cage is open: {len(diagnostics.boundary_edges)} boundary edges, e.g. "
                f"{_format_items(diagnostics.boundary_edges)} (pass allow_open=True to accept it)"
            )
        if len(diagnostics.nonmanifold_edges):
            raise CageError(
                f"the cage is non-manifold: {len(diagnostics.nonmanifold_edges)} edges are used "
                f"by more than two triangles, e.g. {_format_items(diagnostics.nonmanifold_edges)}"
            )
    if len(diagnostics.misoriented_edges):
        raise CageError(
            f"the cage's triangles are inconsistently oriented: "
            f"{len(diagnostics.misoriented_edges)} edges are used twice in the same direction, "
            f"e.g. {_format_items(diagnostics.misoriented_edges)}"
        )

    # Copies (as_points may return the caller's own array): the topology is read-only below.
    vertices, triangles, edges = checked.vertices.copy(), checked.triangles.copy(), checked.edges
    triangle_edges = checked.corner_edge + len(edges) * checked.reversed_edge
    corner_vertex = triangles.ravel()
    corner_order = np.argsort(corner_vertex, kind="stable")
    valence = np.bincount(corner_vertex, minlength=len(vertices))
    starts = np.concatenate([[0], np.cumsum(valence)[:-1]])
    used = np.flatnonzero(valence)
    slot_vertices = used[np.argsort(-valence[used], kind="stable")]
    slot_valence = valence[slot_vertices]
    corner_slots = tuple(
        corner_order[starts[slot_vertices[slot_valence > k]] + k]
        for k in range(int(slot_valence[0]) if len(slot_valence) else 0)
    )
    norms = np.linalg.norm(checked.cross, axis=1)
    centre = vertices[used].mean(axis=0)
    topology = CageTopology(
        vertices=vertices,
        triangles=triangles,
        edges=edges,
        triangle_edges=triangle_edges,
        slot_vertices=slot_vertices,
        slot_inverse=_inverse(slot_vertices, len(vertices)),
        corner_slots=corner_slots,
        areas=0.5 * norms,
        normals=checked.cross / norms[:, None],
        # Of the used vertices: a loose vertex must not scale the tolerances.
        diagonal=float(np.linalg.norm(np.ptp(vertices[used], axis=0))),
        centre=centre,
        radius=float(np.sqrt(((vertices[used] - centre) ** 2).sum(axis=1).max())),
        diagnostics=diagnostics,
    )
    # Read-only, so that the tables derived from them (CageTopology.derived) cannot go stale.
    read_only(topology)
    return topology


def read_only(value) -> None:
    """Make the arrays in value (an array, a dataclass or nested tuples of them) read-only, so
    that an in-place write into a shared table raises instead of corrupting it."""
    if isinstance(value, np.ndarray):
        value.flags.writeable = False
    elif isinstance(value, tuple):
        for item in value:
            read_only(item)
    elif hasattr(value, "__dataclass_fields__"):
        for name in value.__dataclass_fields__:
            read_only(getattr(value, name))


PREPARED_CAGES = 4  # cages kept by cached_cage: a script alternating a few cages hits
# By content (_content_key), read-only: an entry names no Blender data, so it stays true across
# undo and file loads.
_prepared_cages: OrderedDict = OrderedDict()
_prepared_lock = threading.Lock()


def _content_key(vertices, triangles, allow_open: bool) -> tuple | None:
    """Key of the cage's content: shapes, dtypes and a hash of the bytes; None for input that
    is not a numeric array (prepare_cage says what is wrong with it)."""
    digest = hashlib.blake2b(digest_size=16)
    key = [bool(allow_open)]
    for value in (vertices, triangles):
        try:
            array = np.ascontiguousarray(value)
        except ValueError:  # ragged nested lists
            return None
        if array.dtype.kind not in "biuf":
            return None
        key += [array.dtype.str, array.shape]
        digest.update(array.reshape(-1).view(np.uint8))
    return (*key, digest.hexdigest())


def clear_prepared_cages() -> None:
    """Forget the cages cached_cage keeps (the next call on any cage prepares it again)."""
    with _prepared_lock:
        _prepared_cages.clear()


def cached_cage(vertices, triangles, allow_open: bool = False) -> CageTopology:
    """prepare_cage, remembering the last few cages by a hash of their content: calling again
    with equal arrays returns the same CageTopology (and the tables the evaluation derived from
    it); any change to the arrays gives a new one.

    vertices : (V,3) float; triangles : (F,3) int (shapes and dtypes are part of the key).
    """
    key = _content_key(vertices, triangles, allow_open)
    if key is None:
        return prepare_cage(vertices, triangles, allow_open=allow_open)
    with _prepared_lock:
        topology = _prepared_cages.get(key)
        if topology is not None:
            _prepared_cages.move_to_end(key)
            return topology
    topology = prepare_cage(vertices, triangles, allow_open=allow_open)
    with _prepared_lock:
        _prepared_cages[key] = topology
        while len(_prepared_cages) > PREPARED_CAGES:
            _prepared_cages.popitem(last=False)
    return topology
