# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The core benchmarks of scripts/benchmark.py (--only core): ns per (point, triangle) pair
of orders 0, 1, 2 and the peak memory of their temporaries, against a straightforward
single-threaded eq. 10, on the Ju horse and a 1280-triangle icosphere."""

import threading
import time
import tracemalloc

import numpy as np

from mvc_cage_addon.core import cage as cage_module
from mvc_cage_addon.core.mvc import mean_value_coordinates

from cages import DATA, icosphere, read_obj


def baseline_weights(vertices, triangles, points, chunk=200):
    """Straightforward eq. 10: every corner on its own, np.add.at scatter, one thread."""
    result = np.zeros((len(points), len(vertices)))
    for start in range(0, len(points), chunk):
        x = points[start:start + chunk]
        u = vertices[triangles][None] - x[:, None, None, :]  # (P,F,3,3)
        w = np.zeros(u.shape[:3])
        m = np.zeros(u.shape[:2] + (3,))
        normals = []
        for j in range(3):
            a, b = u[:, :, (j + 1) % 3], u[:, :, (j + 2) % 3]
            n = np.cross(a, b)
            size = np.linalg.norm(n, axis=-1)
            theta = np.arctan2(size, np.einsum("pfi,pfi->pf", a, b))
            m += 0.5 * (theta / size)[..., None] * n
            normals.append(n)
        det = np.einsum("pfi,pfi->pf", u[:, :, 0], normals[0])
        for j in range(3):
            w[:, :, j] = np.einsum("pfi,pfi->pf", normals[j], m) / det
        rows = np.repeat(np.arange(len(x)), triangles.size)
        np.add.at(result[start:start + chunk], (rows - 0, np.tile(triangles.ravel(), len(x))),
                  w.reshape(-1))
    return result / result.sum(axis=1, keepdims=True)


REPEATS = 3  # timings are the best of this many runs, against the machine's varying load


def best_time(function, *args, **kwargs):
    """(value, best seconds over REPEATS runs)."""
    best = float("inf")
    for _ in range(REPEATS):
        start = time.perf_counter()
        value = function(*args, **kwargs)
        best = min(best, time.perf_counter() - start)
    return value, best


def numpy_calibration() -> str:
    """This machine's numpy speed, one thread: ns per element of a multiply and an arctan2 on
    cache-resident arrays of 16k float64 (machines differ: the per-pair figures scale with it)."""
    a, b, out = (np.random.default_rng(1).uniform(0.5, 1.5, 16_000) for _ in range(3))
    result = []
    for ufunc in (np.multiply, np.arctan2):
        _, seconds = best_time(lambda ufunc=ufunc: [ufunc(a, b, out=out) for _ in range(200)])
        result.append(seconds / (200 * len(a)) * 1e9)
    return f"numpy here (1 thread, in cache): multiply {result[0]:.2f} ns, arctan2 " \
           f"{result[1]:.2f} ns per element"


def kernel_floor(name, vertices, triangles, points, threads=2) -> None:
    """The order-0 scalar kernel alone (no outputs written, no band fix, no normalisation), each
    thread repeating one chunk so that its arrays stay in cache: what this formulation costs on
    this machine at best, per chunk size."""
    from mvc_cage_addon.core import scalar_weights

    topology = cage_module.cached_cage(vertices, triangles)
    tables = scalar_weights.build_scalar_tables(topology)
    line = []
    for pairs in (8_000, 16_000, 32_000, 48_000):
        size = max(1, pairs // len(triangles))
        seconds = [float("inf")] * threads

        def run(k, size=size, seconds=seconds):
            chunk = points[k * size:(k + 1) * size]
            with np.errstate(all="ignore"):
                for _ in range(3):
                    scalar_weights.corner_weights(topology, tables, chunk, 0)
                for _ in range(REPEATS + 2):
                    start = time.perf_counter()
                    for _ in range(10):
                        scalar_weights.corner_weights(topology, tables, chunk, 0)
                    seconds[k] = min(seconds[k], (time.perf_counter() - start) / 10)

        workers = [threading.Thread(target=run, args=(k,)) for k in range(threads)]
        for worker in workers:
            worker.start()
        for worker in workers:
            worker.join()
        # Both threads run at once: the machine does threads * size * F pairs in max(seconds).
        ns = max(seconds) / (threads * size * len(triangles)) * 1e9
        line.append(f"{pairs // 1000}k {ns:5.1f}")
    print(f"  order-0 kernel alone, hot chunks, {threads} threads ({name}), ns/pair by chunk "
          f"size: " + ", ".join(line))


def one_shot(vertices, triangles, x, order):
    """A first call on this cage: the prepared-cage cache is emptied before it."""
    cage_module.clear_prepared_cages()
    return mean_value_coordinates(vertices, triangles, x, order=order)


def case(name, vertices, triangles, points, orders_points):
    print(f"\n{name}: cage {len(vertices)} vertices / {len(triangles)} triangles")
    n_base = min(len(points), 5000)
    base, base_seconds = best_time(baseline_weights, vertices, triangles, points[:n_base])
    base_ns = base_seconds / (n_base * len(triangles)) * 1e9
    print(f"  baseline eq. 10 (1 thread, {n_base} points): {base_ns:8.1f} ns/pair")
    # Rounds of all orders in turn, best of REPEATS each: a slow spell of this machine then
    # touches every order alike instead of one order's ratio.
    best = {order: float("inf") for order, _ in orders_points}
    results = {}
    for _ in range(REPEATS):
        for order, count in orders_points:
            start = time.perf_counter()
            results[order] = one_shot(vertices, triangles, points[:count], order)
            best[order] = min(best[order], time.perf_counter() - start)
    order0_ns = None
    for order, count in orders_points:
        result = results[order]
        tracemalloc.start()
        one_shot(vertices, triangles, points[:count], order)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        outputs = sum(a.nbytes for a in (result.weights, result.gradients, result.hessians)
                      if a is not None)
        ns = best[order] / (count * len(triangles)) * 1e9
        order0_ns = ns if order == 0 else order0_ns
        if order == 0:
            compared = min(n_base, count)
            agreement = np.abs(result.weights[:compared] - base[:compared]).max()
            extra = f"x{base_ns / ns:5.1f} faster than baseline, max |diff| {agreement:.1e}"
        else:
            extra = f"{ns / order0_ns:4.1f}x order 0"
        print(f"  order {order}: {count:7d} points {ns:8.1f} ns/pair  "
              f"temporaries peak {(peak - outputs) / 2**20:7.1f} MiB  {extra}")
    order, count = orders_points[1]
    _, seconds = best_time(mean_value_coordinates, vertices, triangles, points[:count],
                           order=order)
    print(f"  order {order} again on the same cage (prepared cage and tables cached): "
          f"{seconds / (count * len(triangles)) * 1e9:8.1f} ns/pair")


def core_benchmarks(quick: bool) -> None:
    scale = 10 if quick else 1
    print(numpy_calibration())
    horse = DATA / "horse"
    cage_v, cage_f = read_obj(horse / "bounding_meshb.obj")
    points, _ = read_obj(horse / "horse.obj")
    n = len(points) // scale
    case("Ju horse", cage_v, cage_f, points, [(0, n), (1, 5000 // scale), (2, 5000 // scale)])
    kernel_floor("Ju horse", cage_v, cage_f, points)
    cage_v, cage_f = icosphere(3)
    points = np.random.default_rng(0).uniform(-0.55, 0.55, (100_000 // scale, 3))
    case("100k points in a 1280-triangle icosphere", cage_v, cage_f, points,
         [(0, len(points)), (1, 5000 // scale), (2, 5000 // scale)])
    kernel_floor("icosphere", cage_v, cage_f, points)
