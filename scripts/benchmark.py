# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Benchmarks, each against a baseline measured in the same run.

    python scripts/benchmark.py [--quick] [--only core|blender|rigidify|generate] [--log [FILE]]
    blender -b --python scripts/benchmark.py -- [same options]

core:    ns per (point, triangle) pair for orders 0, 1, 2 and the peak memory of temporaries,
         against a straightforward single-threaded eq. 10: first calls on a cage (its
         prepared-cage cache emptied), best of rounds that run the orders in turn; then order 1
         again on the cached cage.  The first line gives numpy's speed on this machine; the
         order-0 kernel alone on chunks kept in cache shows what the formulation costs at best.
blender: bind time against Blender's Mesh Deform at precision 5 (median of interleaved rounds)
         and 6 on the Ju armadillo and horse; live update (cage change to evaluated target mesh)
         against Mesh Deform's evaluation, 130k-vertex target in a 642-vertex cage; memory the
         binding holds.
rigidify: precompute and one solve, re-solve, one rigidity iteration and fit to shape for the
         Ju armadillo cage and a 642-vertex icosphere, beside the bind time of the same cage.
generate: Generate Cage on the Ju armadillo and horse at their hand-made cages' vertex counts:
         time, cage-to-mesh volume ratio against the hand-made cage's, vertices inside.
--log:   append the run's output to docs/benchmarks.md (or FILE) with the date, the CPU model,
         the core count and the command.
"""

import argparse
import contextlib
import io
import os
import platform
import sys
import threading
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "scripts"))

import _cli  # noqa: E402
from _cli import Parser, writable_file  # noqa: E402

from mvc_cage_addon.core import cage as cage_module  # noqa: E402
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


REPEATS = 3  # timings are the best of this many runs, against the machine's varying load
BIND_ROUNDS = 7  # interleaved MVC / Mesh Deform bind rounds (median and spread reported)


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
    cage_module._prepared.clear()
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


def blender_benchmarks(quick: bool) -> None:
    import bpy

    import mvc_cage_addon

    if not hasattr(bpy.types.Object, "mvc_cage"):
        mvc_cage_addon.register()
    from blender_helpers import evaluated_positions, mesh_object, reset_scene, set_vertices

    from mvc_cage_addon import api
    from mvc_cage_addon.blender import state, storage

    def mesh_deform_bind(target, cage, precision):
        modifier = target.modifiers.new("MeshDeform", "MESH_DEFORM")
        modifier.object, modifier.precision = cage, precision
        start = time.perf_counter()
        with bpy.context.temp_override(object=target, active_object=target):
            bpy.ops.object.meshdeform_bind(modifier=modifier.name)
        return time.perf_counter() - start, modifier

    print(f"\nBind time (Ju models): MVC (exact) against Mesh Deform (MD). After a warm-up "
          f"bind of each, {BIND_ROUNDS} rounds of one MVC and one MD p5 bind (interleaved, so "
          "that both see the same machine load)" + ("" if quick else "; MD p6 once"))
    models = [("armadillo", "armadillo/armadilloman.obj", "armadillo/bounding_mesh.obj"),
              ("horse", "horse/horse.obj", "horse/bounding_meshb.obj")]
    for name, mesh_file, cage_file in models:
        reset_scene()
        points, faces = read_obj(DATA / mesh_file)
        cage_v, cage_f = read_obj(DATA / cage_file)
        cage = mesh_object(name + "_cage", cage_v, cage_f)
        target = mesh_object(name, points, faces)

        def mvc_bind(target=target, cage=cage):
            start = time.perf_counter()
            api.bind(target, cage)
            seconds = time.perf_counter() - start
            api.unbind(target)
            return seconds

        def md_bind(precision, target=target, cage=cage):
            seconds, modifier = mesh_deform_bind(target, cage, precision)
            target.modifiers.remove(modifier)
            return seconds

        mvc_bind(), md_bind(5)  # warm-up: thread pools, first allocations
        mvc_times, md5_times = [], []
        for _ in range(BIND_ROUNDS):
            mvc_times.append(mvc_bind())
            md5_times.append(md_bind(5))
        ratios = np.array(md5_times) / np.array(mvc_times)
        mvc_median, md5_median = np.median(mvc_times), np.median(md5_times)
        line = (f"  {name:10s} {len(points):6d} x {len(cage_f):3d} triangles: MVC median "
                f"{mvc_median:5.2f} s (best {min(mvc_times):5.2f}) | MD p5 median "
                f"{md5_median:5.2f} s (best {min(md5_times):5.2f}): "
                f"MVC x{md5_median / mvc_median:4.2f} faster "
                f"(per round x{ratios.min():4.2f} to x{ratios.max():4.2f})")
        if not quick:
            md6 = md_bind(6)
            line += f" | MD p6 {md6:5.2f} s (MVC x{md6 / mvc_median:5.1f} faster)"
        print(line)

    print("\nLive update: cage change -> evaluated target mesh (best of 5)")
    reset_scene()
    rings = 64 if quick else 256
    bpy.ops.mesh.primitive_uv_sphere_add(segments=2 * rings, ring_count=rings, radius=0.8)
    target = bpy.context.active_object
    cage_v, cage_f = icosphere(3)
    cage = mesh_object("Cage", cage_v, cage_f)
    md_target = target.copy()
    md_target.data = target.data.copy()
    bpy.context.scene.collection.objects.link(md_target)
    md_seconds, _ = mesh_deform_bind(md_target, cage, 5)
    start = time.perf_counter()
    info = api.bind(target, cage)
    mvc_bind = time.perf_counter() - start
    rng = np.random.default_rng(0)

    def live(obj, moved_vertices=None):
        times = []
        for _ in range(5):
            posed = cage_v.copy()
            rows = slice(None) if moved_vertices is None else rng.choice(len(cage_v),
                                                                         moved_vertices)
            posed[rows] *= 1 + 0.05 * rng.standard_normal((len(posed[rows]), 1))
            set_vertices(cage, posed)
            start = time.perf_counter()
            bpy.context.view_layer.update()
            evaluated_positions(obj)
            times.append(time.perf_counter() - start)
        return min(times)

    md_target.hide_viewport = True
    mvc_all, mvc_one = live(target), live(target, 1)
    md_target.hide_viewport, target.hide_viewport = False, True
    md_all = live(md_target)
    n, v = info["target_vertices"], info["cage_vertices"]
    print(f"  {n} vertices in a {v}-vertex cage (bind: MVC {mvc_bind:.1f} s, "
          f"MD p5 {md_seconds:.1f} s)")
    print(f"  all cage vertices moved: MVC {mvc_all * 1e3:6.1f} ms | MD {md_all * 1e3:6.1f} ms "
          f"(MVC x{md_all / mvc_all:4.1f} faster)")
    print(f"  one cage vertex moved:   MVC {mvc_one * 1e3:6.1f} ms (incremental update)")

    held = storage.arrays(target[storage.PROPERTY])["weights"]
    weights_bytes = len(held) * 4
    entry = state.targets[target.session_uid]
    cache_bytes = entry.cage_moved.nbytes + entry.offsets.nbytes
    carrier_bytes = len(target.mvc_cage.carrier.data.vertices) * 12
    total = weights_bytes + cache_bytes + carrier_bytes
    print(f"  memory held: weights {weights_bytes / 2**20:.1f} MiB + cache "
          f"{cache_bytes / 2**20:.1f} MiB + carrier {carrier_bytes / 2**20:.1f} MiB = "
          f"{total / (n * v * 4):.3f} x (N x V x 4 bytes)")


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
        cage_module._prepared.clear()
        start = time.perf_counter()
        weights = mean_value_coordinates(cage_v, cage_f, target, order=0).weights
        bind = time.perf_counter() - start
        print(f"  bind of a {len(target)}-vertex target (order-0 weights): {bind:7.3f} s")
        cage_module._prepared.clear()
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


def generation_benchmarks(quick: bool) -> None:
    """Generate Cage (core.cage_generation) on the Ju models at their hand-made cages' vertex
    counts: time (wall and this process's CPU: on a loaded machine the CPU time is what an idle
    one would take, the generator being single-threaded), cage-to-mesh volume ratio against the
    hand-made cage's, vertices inside (the bind's inside test), the smallest distance to the
    cage against the margin."""
    from mvc_cage_addon.core.cage_generation import generate_cage
    from mvc_cage_addon.core.inside import points_inside
    from mvc_cage_addon.core.triangle_tests import enclosed_volume, surface_distances

    print("\nGenerate Cage (default margin: 0.5% of the bounding-box diagonal)")
    print(f"{'model':10} {'vertices':>8} {'cage V':>6} {'seconds':>8} {'CPU s':>6} {'ratio':>6} "
          f"{'hand':>5} {'vs hand':>7} {'inside':>13} {'min dist/margin':>15}")
    models = [("armadillo", "armadilloman.obj", "bounding_mesh.obj"),
              ("horse", "horse.obj", "bounding_meshb.obj")]
    for name, mesh_file, cage_file in models:
        points, triangles = read_obj(DATA / name / mesh_file)
        hand_v, hand_f = read_obj(DATA / name / cage_file)
        if quick:
            points, triangles = points, triangles[:0]  # vertices only: a smoke run
        start, cpu = time.perf_counter(), time.process_time()
        result = generate_cage(points, triangles, vertex_count=len(hand_v))
        seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
        mesh_volume = abs(enclosed_volume(*read_obj(DATA / name / mesh_file)))
        ratio = enclosed_volume(result.vertices, result.triangles) / mesh_volume
        hand = abs(enclosed_volume(hand_v, hand_f)) / mesh_volume
        inside = points_inside(result.vertices, result.triangles, points)
        nearest = surface_distances(result.vertices, result.triangles, points).min()
        print(f"{name:10} {len(points):8d} {len(result.vertices):6d} {seconds:8.2f} {cpu:6.2f} "
              f"{ratio:6.2f} {hand:5.2f} {ratio / hand:7.2f} "
              f"{f'{inside.sum()}/{len(points)}':>13} {nearest / result.margin:15.2f}")
        stages = ", ".join(f"{stage} {value:.2f}" for stage, value in result.stages.items())
        print(f"{'':10} stages (s): {stages}")


LOG = ROOT / "docs" / "benchmarks.md"


def machine() -> str:
    """'CPU model, N cores' of this machine, for the log."""
    model = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return f"{model}, {os.cpu_count()} cores"


class _Tee(io.StringIO):
    """Keeps what is printed and passes it on to the terminal."""

    def __init__(self, terminal):
        super().__init__()
        self.terminal = terminal

    def write(self, text: str) -> int:
        self.terminal.write(text)
        self.terminal.flush()
        return super().write(text)


def _without_log(argv: list[str]) -> list[str]:
    """argv without --log and its file: the command that reproduces the figures."""
    kept, after_log = [], False
    for arg in argv:
        if after_log and not arg.startswith("-"):
            after_log = False
            continue
        after_log = arg == "--log"
        if not after_log and not arg.startswith("--log="):
            kept.append(arg)
    return kept


def append_log(path: Path, argv: list[str], output: str) -> None:
    """Append one run to the log: date, machine, the command, then the output as printed."""
    command = " ".join(["python scripts/benchmark.py"] + argv)
    date = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    with open(path, "a") as log:
        log.write(f"\n## {date}: {machine()}\n\n`{command}`\n\n```text\n{output.strip()}\n```\n")
    print(f"appended to {path}")


def parser() -> argparse.ArgumentParser:
    parser = Parser(__file__, description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller problems (a smoke run)")
    parser.add_argument("--only", choices=["core", "blender", "rigidify", "generate"],
                        help="run one part only (default: all)")
    parser.add_argument("--log", nargs="?", const=LOG, type=Path, metavar="FILE",
                        help=f"append the output to FILE (default {LOG.relative_to(ROOT)})")
    return parser


def main(argv):
    arguments = parser()
    args = arguments.parse_args(argv)
    if args.log:  # before the run, not after it: a bad path must not cost the results
        args.log = writable_file(arguments, "--log", args.log)
    tee = _Tee(sys.stdout)
    with contextlib.redirect_stdout(tee if args.log else sys.stdout):
        if args.only in (None, "core"):
            core_benchmarks(args.quick)
        if args.only in (None, "blender"):
            blender_benchmarks(args.quick)
        if args.only in (None, "rigidify"):
            rigidify_benchmarks(args.quick)
        if args.only in (None, "generate"):
            generation_benchmarks(args.quick)
    if args.log:
        append_log(args.log, _without_log(argv), tee.getvalue())


if __name__ == "__main__":
    _cli.run(main, __file__)
