# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Rigidify a cage from its pins and handles, once or per frame, and save.

    python scripts/rigidify.py FILE.blend --cage NAME [--rigidity R] [--smoothness S]
        [--iterations N] [--use-selection] [--frames START END] [--output OUT.blend]
    blender -b FILE.blend --python scripts/rigidify.py -- --cage NAME [...]

The cage is one a mesh is bound to; its pins are its vertex group "mvc_pin" (or, with
--use-selection, its selected vertices) at their current positions, its handles the Empties made
by Add Handle.  Options not given are the cage's own (its Rigidify panel settings).

Without --frames the solved pose is written into the cage (where Rigidify writes it).  With
--frames, the pose is solved at each frame (animated handles) and stored as one cage shape key
per frame, "MVC rigidify FRAME", keyed 1 on its frame and 0 elsewhere; the cage's live mode is
turned off so that the file plays the stored poses.  Saved to FILE.blend itself unless --output
is given; written whole or not at all.  Exit codes: 0 done, 2 usage or input error, 1 failure.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _arguments  # noqa: E402
import _blend_files  # noqa: E402

PREFIX = "MVC rigidify "


def parser() -> _arguments.Parser:
    p = _arguments.Parser(__file__,
                          description="Rigidify a cage from its pins and handles and save.")
    p.add_blend_argument()
    p.add_argument("--cage", required=True, metavar="NAME", help="the cage object")
    p.add_argument("--rigidity", type=_arguments.non_negative,
                   help="as-rigid-as-possible weight (>= 0)")
    p.add_argument("--smoothness", type=_arguments.non_negative, help="smoothness weight (>= 0)")
    p.add_argument("--iterations", type=_arguments.at_least(1), help="rigidity iterations (>= 1)")
    p.add_argument("--use-selection", action="store_true", default=None,
                   help="pin the selected vertices instead of the group 'mvc_pin'")
    p.add_frames_argument("solve at each of these frames and key one shape key per frame")
    p.add_output_argument()
    return p


def main(argv: list[str]) -> None:
    args = parser().parse_args(argv)
    frames = _blend_files.frame_range(args.frames)
    output, api = _blend_files.open_for_saving(args)
    (cage,) = _blend_files.mesh_objects([args.cage], "cage")
    options = {key: value for key, value in (
        ("rigidity", args.rigidity), ("smoothness", args.smoothness),
        ("iterations", args.iterations), ("use_selection", args.use_selection))
        if value is not None}

    def solve(write: bool) -> dict:
        try:
            return api.rigidify(cage, write=write, **options)
        except api.RigidifyError as error:
            raise _blend_files.Failure(f"cannot rigidify '{cage.name}': {error}") from None

    if frames is None:
        result = solve(write=True)
        print(f"'{cage.name}': {result['message']}", flush=True)
        for warning in result.get("warnings", ()):
            print(f"  warning: {warning}", flush=True)
    else:
        def solve_frame(frame: int) -> tuple[dict, str]:
            result = solve(write=False)
            return result, result["message"]

        try:  # the poses are written below, into shape keys of the cage
            api.check_writable(cage)
        except api.RigidifyError as error:
            raise _blend_files.Failure(f"cannot rigidify '{cage.name}': {error}") from None
        settings = cage.mvc_rigidify
        live, settings.live = settings.live, False  # solved here, not by the frame handler
        try:
            results = _blend_files.solve_per_frame(frames, solve_frame)
        finally:
            settings.live = live
        _blend_files.keyed_shape_keys(cage, PREFIX, frames,
                                      [result["vertices"] for result in results])
        settings.live = False
        print(f"'{cage.name}': {len(frames)} shape keys; live mode off", flush=True)
    _blend_files.save_blend(output)


if __name__ == "__main__":
    _blend_files.run(main, __file__)
