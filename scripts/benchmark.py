"""Benchmark the MVC core against a straightforward single-threaded eq. 10 in the same run.

Runs as `python scripts/benchmark.py [--quick]` or `blender -b --python scripts/benchmark.py --`.
Prints ns per (point, triangle) pair for orders 0, 1, 2, the peak memory of temporaries, and the
speed-up over the baseline.
"""

import argparse
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from mvc_cage_addon.core.mvc import mean_value_coordinates  # noqa: E402

from cages import DATA, icosphere, read_obj  # noqa: E402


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


def timed(function, *args, **kwargs):
    """(value, seconds, peak traced bytes); timed and traced in separate calls, since tracing
    allocations slows numpy down."""
    start = time.perf_counter()
    value = function(*args, **kwargs)
    seconds = time.perf_counter() - start
    tracemalloc.start()
    function(*args, **kwargs)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return value, seconds, peak


def case(name, vertices, triangles, points, orders_points):
    print(f"\n{name}: cage {len(vertices)} vertices / {len(triangles)} triangles")
    n_base = min(len(points), 5000)
    base, base_seconds, _ = timed(baseline_weights, vertices, triangles, points[:n_base])
    base_ns = base_seconds / (n_base * len(triangles)) * 1e9
    print(f"  baseline eq. 10 (1 thread, {n_base} points): {base_ns:8.1f} ns/pair")
    order0_ns = None
    for order, count in orders_points:
        x = points[:count]
        result, seconds, peak = timed(mean_value_coordinates, vertices, triangles, x, order=order)
        outputs = sum(a.nbytes for a in (result.weights, result.gradients, result.hessians)
                      if a is not None)
        ns = seconds / (count * len(triangles)) * 1e9
        order0_ns = ns if order == 0 else order0_ns
        if order == 0:
            agreement = np.abs(result.weights[:n_base] - base).max()
            extra = f"x{base_ns / ns:5.1f} faster than baseline, max |diff| {agreement:.1e}"
        else:
            extra = f"{ns / order0_ns:4.1f}x order 0"
        print(f"  order {order}: {count:7d} points {ns:8.1f} ns/pair  "
              f"temporaries peak {(peak - outputs) / 2**20:7.1f} MiB  {extra}")


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer points (a smoke run)")
    args = parser.parse_args(argv)
    scale = 10 if args.quick else 1
    horse = DATA / "horse"
    if horse.is_dir():
        cage_v, cage_f = read_obj(horse / "bounding_meshb.obj")
        points, _ = read_obj(horse / "horse.obj")
        n = len(points) // scale
        case("Ju horse", cage_v, cage_f, points, [(0, n), (1, 5000 // scale), (2, 5000 // scale)])
    else:
        print(f"(Ju horse skipped: {horse} not found)")
    cage_v, cage_f = icosphere(3)
    points = np.random.default_rng(0).uniform(-0.55, 0.55, (100_000 // scale, 3))
    case("100k points in a 1280-triangle icosphere", cage_v, cage_f, points,
         [(0, len(points)), (1, 5000 // scale), (2, 5000 // scale)])


if __name__ == "__main__":
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    main(argv)
