# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The session's rigidify solvers (core CageSolver), kept by the rest cage's content and the
sampling settings (state.solvers), and built with progress on first use."""

from __future__ import annotations

import bpy
import numpy as np

from ..core.cage import cached_cage
from ..core.errors import CageError
from ..core.rigidify import (
    CageSolver,
    RigidifyError,
    cage_size,
)
from . import state, storage

# Solvers kept for the session (state.solvers): V^2 matrices, 24 V S bytes of sample
# gradients each.
SOLVERS_KEPT = 4


def get_solver(rest: np.ndarray, triangles: np.ndarray, sample_count: int, margin: float,
               seed: int, name: str = "the cage") -> CageSolver:
    """The session's CageSolver for this rest pose; margin in cage sizes.  Building one (the
    first use in a session) shows progress: the window manager's bar and, headless, console
    lines naming the cage (name)."""
    if isinstance(sample_count, bool) or not isinstance(sample_count, (int, np.integer)) \
            or sample_count < 1:
        raise RigidifyError(f"sample_count must be a whole number of at least 1, got "
                            f"{sample_count!r}")
    if not (isinstance(margin, (int, float, np.floating)) and np.isfinite(margin)
            and margin > 0):
        raise RigidifyError(f"margin must be a positive number (in cage sizes), got {margin!r}")
    key = (storage.fingerprint(rest, triangles), int(sample_count), float(margin), int(seed))
    solver = state.solvers.get(key)
    if solver is None:
        try:
            size = cage_size(cached_cage(rest, triangles))
        except CageError as error:
            raise RigidifyError(f"the rest cage: {error}") from None
        window_manager = bpy.context.window_manager
        printed = [-1]

        def progress(done, total):
            percent = int(100 * done / max(total, 1))
            if window_manager is not None:
                window_manager.progress_update(percent)
            if bpy.app.background and percent // 25 != printed[0]:
                printed[0] = percent // 25
                print(f"MVC rigidify: building the solver of {name} ({total} samples): "
                      f"{percent}%", flush=True)

        if window_manager is not None:
            window_manager.progress_begin(0, 100)
        try:
            solver = CageSolver(rest, triangles, sample_count=int(sample_count),
                                margin=float(margin) * size, seed=int(seed), progress=progress)
        finally:
            if window_manager is not None:
                window_manager.progress_end()
        state.solvers[key] = solver
        while len(state.solvers) > SOLVERS_KEPT:
            state.solvers.popitem(last=False)
    state.solvers.move_to_end(key)
    return solver
