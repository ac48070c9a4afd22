# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Accuracy of the core against 60-digit finite differences, by cage and kind of point.

    python scripts/accuracy_report.py [--points N]
    blender -b --python scripts/accuracy_report.py -- [--points N]

Prints, for each cage and kind of point, the largest error relative to max |reference| at the
point, for lambda (order 0 and order 2 results), gradients (order 1 and order 2 results: the
scalar and the vector paths) and Hessians.  Uses the test suite's
cages, point generators and mpmath reference (tests/).
"""

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "scripts"))

from _arguments import Parser, at_least, script_argv  # noqa: E402

from mvc_cage_addon.core.mvc import mean_value_coordinates  # noqa: E402

import points as point_sets  # noqa: E402
from cages import character, cube, jittered_sphere, l_shape  # noqa: E402
from reference import distance_to_cage, reference  # noqa: E402

# Points closer than this (of the cage diagonal) to the cage are left out of the table.
NEAREST = 1e-8


def errors(vertices, triangles, points):
    full = mean_value_coordinates(vertices, triangles, points, order=2)
    weights = mean_value_coordinates(vertices, triangles, points, order=0).weights
    first = mean_value_coordinates(vertices, triangles, points, order=1).gradients
    worst = np.zeros(5)
    for n, point in enumerate(points):
        lam, grad, hess = reference(vertices, triangles, point)
        for k, (value, exact) in enumerate(((weights[n], lam), (full.weights[n], lam),
                                            (first[n], grad), (full.gradients[n], grad),
                                            (full.hessians[n], hess))):
            worst[k] = max(worst[k], np.abs(value - exact).max() / np.abs(exact).max())
    return worst


def parser() -> argparse.ArgumentParser:
    parser = Parser(__file__, description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=at_least(1), default=2,
                        help="points per kind and cage (at least 1; default 2)")
    return parser


def main(argv):
    args = parser().parse_args(argv)
    rng = np.random.default_rng(1)
    offsets = [0.0, 1e-12, 1e-9, 1e-6]
    print(f"{'cage':16s} {'points':28s} {'lambda o0':>10s} {'lambda o2':>10s} {'grad o1':>10s}"
          f" {'grad o2':>10s} {'Hessian':>10s}")
    for name, make in (("cube", cube), ("L-shape", l_shape), ("jittered sphere", jittered_sphere),
                       ("character", character)):
        v, f = make()
        size = float(np.linalg.norm(np.ptp(v, axis=0)))
        kinds = [("interior", point_sets.interior_points(v, f, args.points, rng))]
        plane = point_sets.support_plane_points
        for d in (1e-4, 1e-7):
            kinds += [(f"{d:g} from a face", point_sets.near_face(v, f, d, rng, args.points)),
                      (f"{d:g} from an edge", point_sets.near_edge(v, f, d, rng, args.points)),
                      (f"{d:g} from a vertex", point_sets.near_vertex(v, f, d, rng, args.points))]
        if name in ("L-shape", "character"):
            kinds.append(("support plane, inside", plane(v, f, offsets, rng, True)))
        kinds.append(("support plane, outside", plane(v, f, offsets, rng, False)))
        kinds.append(("far outside (3x size)",
                      point_sets.far_outside(v, args.points, rng, factor=3.0)))
        for kind, points in kinds:
            # The generators can land a support-plane point on (or within 1e-12 of) a neighbouring
            # triangle: no kind here goes closer than 1e-7 of the size on purpose, and the
            # reference's step is 0 on the cage.
            off = np.array([distance_to_cage(v, f, x) > NEAREST * size for x in points])
            if not off.all():
                kind = f"{kind}, {(~off).sum()} on the cage skipped"
            e = errors(v, f, points[off]) if off.any() else np.full(5, np.nan)
            print(f"{name:16s} {kind:28s} " + " ".join(f"{x:10.1e}" for x in e), flush=True)


if __name__ == "__main__":
    main(script_argv())
