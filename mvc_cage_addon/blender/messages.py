"""The warnings a stored binding carries, one line each: shown in the panel, reported by the bind
operator and printed in background runs."""

from ..core.tolerances import EXTRAPOLATION_RANGE


def bind_warnings(data) -> list[str]:
    """Warnings for the stored binding data (the ID property group, or a dict of its fields)."""
    warnings = []
    boundary = data.get("boundary_edges", 0)
    if boundary:
        jump, size = data.get("residual", 0.0), data.get("target_size", 0.0)
        fraction = f" ({100 * jump / size:.3g}% of its size)" if size > 0 else ""
        warnings.append(f"the cage is open ({boundary} boundary edges): at rest the mesh moves by "
                        f"up to {jump:.3g} units{fraction}")
    beyond = data.get("beyond_range", 0)
    if beyond:
        warnings.append(f"{beyond} {'vertex lies' if beyond == 1 else 'vertices lie'} beyond the "
                        "extrapolation range "
                        f"({EXTRAPOLATION_RANGE:g} cage diagonals from its centre): they follow "
                        "the cage with less precision")
    return warnings
