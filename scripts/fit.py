# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Fit the cage of a bound mesh to a shape: a shape key, another mesh, or a mesh sequence.

    python scripts/fit.py FILE.blend --target NAME (--shape-key KEY | --source NAME)
        [--smoothness S] [--frames START END] [--output OUT.blend]
    blender -b FILE.blend --python scripts/fit.py -- --target NAME [...]

Poses the target's cage so that the deformed target best matches the shape (least squares;
--smoothness > 0 adds the cage's smoothness energy).  --shape-key: one of the target's shape
keys.  --source: a mesh object with the target's vertex count, its positions in its own object
space taken as the target's.

Without --frames the fitted pose is written into the cage.  With --frames (and --source: a mesh
sequence, e.g. an Alembic cache or any animated mesh, read evaluated at each frame) the pose is
fitted per frame and stored as one cage shape key per frame, "MVC fit FRAME", keyed 1 on its
frame and 0 elsewhere.  Saved to FILE.blend itself unless --output is given; written whole or
not at all.  Exit codes: 0 done, 2 usage or input error, 1 failure.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _arguments  # noqa: E402
import _blend_files  # noqa: E402

PREFIX = "MVC fit "


def parser() -> _arguments.Parser:
    p = _arguments.Parser(__file__, description="Fit the cage of a bound mesh to a shape and save.")
    p.add_blend_argument()
    p.add_argument("--target", required=True, metavar="NAME", help="the bound mesh object")
    shape = p.add_mutually_exclusive_group(required=True)
    shape.add_argument("--shape-key", metavar="KEY", help="a shape key of the target")
    shape.add_argument("--source", metavar="NAME", help="a mesh object with as many vertices")
    p.add_argument("--smoothness", type=_arguments.non_negative, default=0.0,
                   help="weight of the cage's smoothness energy (default 0: least squares)")
    p.add_frames_argument("with --source: fit at each of these frames, one shape key per frame")
    p.add_output_argument()
    return p


def main(argv: list[str]) -> None:
    args = parser().parse_args(argv)
    frames = _blend_files.frame_range(args.frames)
    if frames is not None and args.source is None:
        raise _blend_files.InputError("--frames goes with --source (a shape key does not change "
                                      "with the frame)")
    output, api = _blend_files.open_for_saving(args)
    (target,) = _blend_files.mesh_objects([args.target], "target")
    if api.binding_info(target) is None:
        raise _blend_files.InputError(f"'{target.name}' is not bound to a cage (bind it first, "
                                      "e.g. with scripts/bind.py)")
    source = _blend_files.mesh_objects([args.source], "source")[0] if args.source else None
    keys = target.data.shape_keys
    if args.shape_key is not None and (keys is None or args.shape_key not in keys.key_blocks):
        raise _blend_files.InputError(f"'{target.name}' has no shape key '{args.shape_key}'")

    def fit(write: bool, **shape) -> dict:
        try:
            return api.fit_cage(target, smoothness=args.smoothness, write=write, **shape)
        except api.RigidifyError as error:
            raise _blend_files.Failure(f"cannot fit the cage of '{target.name}': {error}") from None

    if frames is None:
        shape = {"shape_key": args.shape_key} if args.shape_key else {"source": source}
        result = fit(write=True, **shape)
        print(f"'{result['cage']}': {result['message']}", flush=True)
    else:
        import bpy

        def fit_frame(frame: int) -> tuple[dict, str]:
            depsgraph = bpy.context.evaluated_depsgraph_get()
            positions = _blend_files.evaluated_vertices(source, depsgraph)
            result = fit(write=False, positions=positions.astype(float))
            return result, f"misfit {result['misfit']:.2e} cage sizes"

        cage = target.mvc_cage.cage
        if cage is not None:  # refused before any frame is solved (an unbound target: by fit)
            try:
                api.check_writable(cage)
            except api.RigidifyError as error:
                raise _blend_files.Failure(f"cannot fit the cage of '{target.name}': "
                                           f"{error}") from None
        results = _blend_files.solve_per_frame(frames, fit_frame)
        cage = bpy.data.objects[results[-1]["cage"]]
        _blend_files.keyed_shape_keys(cage, PREFIX, frames,
                                      [result["vertices"] for result in results])
        print(f"'{cage.name}': {len(frames)} shape keys", flush=True)
    _blend_files.save_blend(output)


if __name__ == "__main__":
    _blend_files.run(main, __file__)
