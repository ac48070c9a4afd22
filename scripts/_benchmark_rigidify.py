# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The rigidify benchmarks of scripts/benchmark.py (--only rigidify): precompute, re-solve,
rigidity iteration and fit to shape beside the bind time of the same cage."""

import time

import numpy as np

from mvc_cage_addon.core import cage as cage_module
from mvc_cage_addon.core.mvc import mean_value_coordinates

from cages import DATA, icosphere, read_obj


def rigidify_benchmarks(quick: bool) -> None:
    """Rigidify (core.rigidify): precompute (samples, Hessians, factorisation) and one solve, a
    re-solve with moved pins (smoothness only), one rigidity iteration, and fit to shape, each
    beside the bind (order-0 weights) of a target in the same cage, measured in this run."""
    from mvc_cage_addon.core.rigidify import CageSolver, fit_cage

    samples = 500 if quick else 2000
    rng = np.random.default_rng(0)
    cases = []
    armadillo = DATA / "armadillo"
    cage_v, cage_f = read_obj(armadillo / "bounding_mesh.obj")
    model, _ = read_obj(armadillo / "armadilloman.obj")
    cases.append(("Ju armadillo cage", cage_v, cage_f, model, armadillo))
    cage_v, cage_f = icosphere(3)
    cases.append(("642-vertex icosphere cage", cage_v, cage_f,
                  rng.uniform(-0.55, 0.55, (20_000, 3)), None))
    for name, cage_v, cage_f, target, folder in cases:
        print(f"\nrigidify, {name}: {len(cage_v)} vertices / {len(cage_f)} triangles, "
              f"S = {samples}")
        cage_module.clear_prepared_cages()
        start = time.perf_counter()
        weights = mean_value_coordinates(cage_v, cage_f, target, order=0).weights
        bind = time.perf_counter() - start
        print(f"  bind of a {len(target)}-vertex target (order-0 weights): {bind:7.3f} s")
        cage_module.clear_prepared_cages()
        start = time.perf_counter()
        solver = CageSolver(cage_v, cage_f, sample_count=samples)
        setup = time.perf_counter() - start
        size = solver.size
        order = np.argsort(cage_v[:, 2])
        pins = np.concatenate([order[:4], order[-4:]])  # lowest and highest vertices
        moved = cage_v[pins] + 0.05 * size * rng.normal(size=(len(pins), 3))
        start = time.perf_counter()
        result = solver.solve(pinned=(pins, moved))
        first = time.perf_counter() - start
        print(f"  precompute {setup + first:7.3f} s (samples + Hessians + Q {setup:.3f} s, "
              f"factorisation + solve {first:.3f} s) = {(setup + first) / bind:5.1f}x bind")
        times = []
        for _ in range(20):
            moved = cage_v[pins] + 0.05 * size * rng.normal(size=(len(pins), 3))
            start = time.perf_counter()
            solver.solve(pinned=(pins, moved))
            times.append(time.perf_counter() - start)
        resolve = float(np.median(times))
        print(f"  re-solve with moved pins (smoothness only): {resolve * 1e3:7.2f} ms "
              f"(median of 20) = {resolve / bind:.4f}x bind")
        solver.solve(pinned=(pins, moved), rigidity=1.0, iterations=1)  # factorises
        iterations = 10
        times = []
        for _ in range(3):
            start = time.perf_counter()
            result = solver.solve(pinned=(pins, moved), rigidity=1.0, iterations=iterations)
            times.append((time.perf_counter() - start - resolve) / max(result.iterations, 1))
        per_iteration = min(times)
        print(f"  rigidity: {per_iteration * 1e3:7.2f} ms per local/global iteration (best of "
              f"3 solves of {iterations}) = {per_iteration / bind:.4f}x bind")
        if folder is not None:
            deformed, _ = read_obj(folder / "deformed_fixed_1.obj")
            targets = weights @ deformed
            start = time.perf_counter()
            fitted = fit_cage(weights, targets)
            fit = time.perf_counter() - start
            error = np.abs(fitted - deformed).max() / np.linalg.norm(np.ptp(target, axis=0))
            start = time.perf_counter()
            fitted = solver.fit(weights, targets)
            fit_cached = time.perf_counter() - start
            start = time.perf_counter()
            solver.fit(weights, targets + 0.01)
            fit_again = time.perf_counter() - start
            print(f"  fit to shape (deformed_fixed_1, {len(target)} targets): {fit:7.3f} s "
                  f"= {fit / bind:5.2f}x bind, error {error:.1e} of the model size; with the "
                  f"solver {fit_cached:.3f} s, again (cached Lambda^t Lambda) {fit_again:.3f} s")
