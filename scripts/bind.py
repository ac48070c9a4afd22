# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Bind named mesh objects to a named cage in a .blend and save it.

    python scripts/bind.py FILE.blend --cage NAME --targets NAME [NAME...] [--output OUT.blend]
    blender -b FILE.blend --python scripts/bind.py -- --cage NAME --targets NAME [NAME...] [...]

Saves to FILE.blend itself unless --output is given; the file is written whole or not at all.
Exit codes: 0 bound and saved, 2 usage or input error, 1 a bind failed (nothing is saved then).
"""

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _arguments  # noqa: E402
import _blend_files  # noqa: E402


def parser() -> _arguments.Parser:
    p = _arguments.Parser(__file__, description="Bind mesh objects to a cage with mean value "
                          "coordinates and save the .blend.")
    p.add_blend_argument()
    p.add_argument("--cage", required=True, metavar="NAME", help="the cage object")
    p.add_targets_argument("the mesh objects to bind (rebinds those already bound)")
    p.add_output_argument()
    p.add_argument("--allow-open", action="store_true",
                   help="bind to a cage with holes (the deformation may be uneven)")
    return p


def main(argv: list[str]) -> None:
    args = parser().parse_args(argv)
    output, api = _blend_files.open_for_saving(args)
    (cage,) = _blend_files.mesh_objects([args.cage], "cage")
    targets = _blend_files.mesh_objects(args.targets, "target")
    if cage in targets:
        raise _blend_files.InputError(f"'{cage.name}' is both the cage and a target")

    for number, target in enumerate(targets, 1):
        print(f"binding {number}/{len(targets)}: '{target.name}' "
              f"({len(target.data.vertices)} vertices) to '{cage.name}'", flush=True)
        start = time.perf_counter()
        last = [-1]

        def progress(done, total, last=last):
            _blend_files.check_terminated()
            tenth = 10 * done // max(total, 1)
            if tenth != last[0]:
                last[0] = tenth
                print(f"  {100 * done // max(total, 1)}% ({done}/{total} vertices)", flush=True)

        try:
            info = api.bind(target, cage, allow_open=args.allow_open, progress=progress)
        except api.BindError as error:
            # The core names its Python argument; here it is an option of this script.
            message = str(error).replace("pass allow_open=True", "pass --allow-open")
            raise _blend_files.Failure(f"cannot bind '{target.name}': {message}") from None
        line = (f"  bound '{target.name}': {info['target_vertices']} vertices to "
                f"{info['cage_vertices']} cage vertices in {time.perf_counter() - start:.2f} s")
        outside = info.get("outside")
        if outside:
            line += (f"; {outside} {'vertex' if outside == 1 else 'vertices'} outside the cage "
                     "(they extrapolate)")
        print(line, flush=True)
        # What the panel shows: the binding's status, the bind's warnings, then the modifiers
        # that make renders pass the mesh through (the Subdivision trap).
        for note in info.get("notes", []):
            print(f"  note: '{target.name}': {note}", flush=True)
        for warning in (([info["status"]] if info.get("status") else []) + info["warnings"]
                        + info.get("render_warnings", [])):
            print(f"  warning: '{target.name}': {warning}", flush=True)
    _blend_files.save_blend(output)


if __name__ == "__main__":
    _blend_files.run(main, __file__)
