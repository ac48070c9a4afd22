# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Generate a cage around named mesh objects in a .blend, optionally bind them, and save it.

    python scripts/generate_cage.py FILE.blend --targets NAME [NAME...] [--vertices N]
        [--margin M] [--symmetry X|Y|Z] [--bind] [--output OUT.blend]
    blender -b FILE.blend --python scripts/generate_cage.py -- --targets NAME [NAME...] [...]

The cage is a new object "<first target's name>_cage".  Saves to FILE.blend itself unless
--output is given; the file is written whole or not at all.  Exit codes: 0 generated and saved,
2 usage or input error, 1 the cage could not be made or bound (nothing is saved then).
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _arguments  # noqa: E402
import _blend_files  # noqa: E402


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def parser() -> _arguments.Parser:
    p = _arguments.Parser(__file__, description="Generate a closed cage around mesh objects "
                          "(every vertex inside at the margin) and save the .blend.")
    p.add_blend_argument()
    p.add_targets_argument("the mesh objects to enclose (the first names and places the cage)")
    p.add_argument("--vertices", type=_arguments.at_least(4), default=150, metavar="N",
                   help="about this many cage vertices (default 150)")
    p.add_argument("--margin", type=positive_float, metavar="M",
                   help="least distance from every vertex to the cage, in world units "
                        "(default half a percent of the targets' size)")
    p.add_argument("--symmetry", choices=["X", "Y", "Z"],
                   help="mirror-symmetric across this plane of the first target")
    p.add_argument("--bind", action="store_true", help="bind the targets to the new cage")
    p.add_output_argument()
    return p


def main(argv: list[str]) -> None:
    args = parser().parse_args(argv)
    output, api = _blend_files.open_for_saving(args)
    targets = _blend_files.mesh_objects(args.targets, "target")
    count = sum(len(t.data.vertices) for t in targets)
    print(f"generating a cage of about {args.vertices} vertices around "
          f"{', '.join(repr(t.name) for t in targets)} ({count} vertices)", flush=True)
    last = [-1]

    def progress(fraction, stage):
        _blend_files.check_terminated()
        tenth = int(10 * fraction)
        if tenth != last[0]:
            last[0] = tenth
            print(f"  {int(100 * fraction)}% ({stage})", flush=True)
        return True

    try:
        report = api.generate_cage(targets, vertex_count=args.vertices, margin=args.margin,
                                   symmetry=args.symmetry, bind=args.bind, progress=progress)
    except api.CageGenerationError as error:
        raise _blend_files.Failure(f"cannot generate the cage: {error}") from None
    print(f"  {report['message']}", flush=True)
    if args.bind:
        for target, info in zip(targets, report["binds"]):
            print(f"  bound '{target.name}': {info['inside']} of {info['target_vertices']} "
                  "vertices inside", flush=True)
    _blend_files.save_blend(output)


if __name__ == "__main__":
    _blend_files.run(main, __file__)
