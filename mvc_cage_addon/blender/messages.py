# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The warnings a stored binding carries, one line each: shown in the panel, reported by the bind
operator and printed in background runs."""

import numpy as np

from ..core.tolerances import EXTRAPOLATION_RANGE

# The core's hint for an open cage names its Python argument; the panel has a checkbox.
API_ALLOW_OPEN = "pass allow_open=True to accept it"
PANEL_ALLOW_OPEN = "turn on Allow Open Cage to accept it"


def topology_modifiers(obj) -> list[str]:
    """Names of obj's modifiers shown in the viewport that may change its topology (a cage with
    one is bound as its own mesh: mesh_data.read_cage)."""
    from .render_traps import COUNT_KEEPING

    return [m.name for m in obj.modifiers if m.show_viewport and m.type not in COUNT_KEEPING]


def own_mesh_refusal(cage, message: str) -> str:
    """The core's refusal of a cage checked as its own mesh, said so: the viewport shows the
    cage with its modifiers (a half cage and its Mirror), and the fix is to apply them, not to
    allow an open cage."""
    names = ", ".join(f"'{name}'" for name in topology_modifiers(cage)) or "its modifiers"
    for hint in (API_ALLOW_OPEN, PANEL_ALLOW_OPEN):
        message = message.replace(f" ({hint})", "")
    return (f"its own mesh was checked, without {names} (they change its topology, so Bind "
            f"uses the cage's own mesh): {message}; apply {names} to bind the cage as you see it")


# Vertices closer than this fraction of the cage's diagonal count as one place (split vertices).
COINCIDENT = 1e-6


def coincident_vertices(vertices: np.ndarray) -> int:
    """(V,3) -> how many vertices lie where another one already does (split vertices, as OBJ
    and FBX imports with split normals give: each face with vertices of its own)."""
    if len(vertices) < 2:
        return 0
    scale = COINCIDENT * max(float(np.linalg.norm(np.ptp(vertices, axis=0))), 1e-300)
    return len(vertices) - len(np.unique(np.round(vertices / scale), axis=0))


def split_vertices_refusal(message: str, count: int) -> str:
    """An open cage whose boundary is split vertices: the fix is to merge them, not to allow an
    open cage."""
    for hint in (API_ALLOW_OPEN, PANEL_ALLOW_OPEN):
        message = message.replace(f" ({hint})", "")
    return (f"{message}; {count} of its vertices lie on others (split vertices, as imports with "
            "split normals give): merge them (Mesh > Clean Up > Merge by Distance) to close it")


def in_panel_words(message: str) -> str:
    """A bind message as the panel's user reads it (settings named as the panel shows them)."""
    return message.replace(API_ALLOW_OPEN, PANEL_ALLOW_OPEN)


def count(number: int, singular: str, plural: str) -> str:
    """"1 vertex", "2 vertices": the number with the noun that goes with it."""
    return f"{number} {singular if number == 1 else plural}"


def bind_warnings(data) -> list[str]:
    """Warnings for the stored binding data (the ID property group, or a dict of its fields)."""
    warnings = []
    boundary = data.get("boundary_edges", 0)
    if boundary:
        # An open cage's weights do not reproduce the mesh: sum_i lambda_i p_i = x + r.  The
        # mesh moves by lambda (cage_now - cage_rest), so it stays put at rest and follows a
        # translation exactly, but a cage scaled by s misplaces it by (s - 1) r.
        miss, size = data.get("residual", 0.0), data.get("target_size", 0.0)
        fraction = f" ({100 * miss / size:.3g}% of its size)" if size > 0 else ""
        warnings.append(f"the cage is open ({boundary} boundary edges): its weights miss the mesh "
                        f"by up to {miss:.3g} units{fraction}; scaling the cage by s misplaces "
                        "the mesh by up to (s - 1) times that")
    beyond = data.get("beyond_range", 0)
    if beyond:
        warnings.append(f"{beyond} {'vertex lies' if beyond == 1 else 'vertices lie'} beyond the "
                        "extrapolation range "
                        f"({EXTRAPOLATION_RANGE:g} cage diagonals from its centre): they follow "
                        "the cage with less precision")
    outside, inside = data.get("outside", 0), data.get("inside")
    if outside and inside == 0:  # (no "inside" count: an older binding, nothing to say)
        # Vertices outside a cage follow it by extrapolation, which is fine for a few; a mesh
        # with none inside is more likely bound to the wrong cage, or one moved away from it.
        total = data["shape"][0] if "shape" in data else outside
        warnings.append(f"no vertex lies inside the cage ({outside} of {total} outside): is it "
                        "the cage meant for this mesh? They follow it by extrapolation")
    return warnings
