# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Bake the cage-driven deformation of bound targets over a frame range.

    python scripts/bake.py FILE.blend --targets NAME [NAME...] --frames START END
        (--npz OUT.npz | --alembic OUT.abc | --shape-keys [--output OUT.blend])
    blender -b FILE.blend --python scripts/bake.py -- --targets NAME [...] --frames START END ...

--npz        one float32 array per target, named by the object's name, of shape
             (frames, vertices, 3) in the target's object space, and an int array "frames".
             The positions are the target's mesh as the "MVC Cage" modifier leaves it (modifiers
             after it are left out for the bake, so the vertex count is the mesh's).
--alembic    the targets, with all their modifiers, through Blender's Alembic exporter.
--shape-keys one shape key per frame ("MVC bake FRAME"), keyed 1 on its frame and 0 elsewhere
             (constant interpolation); the live deformation is turned off (the target's MVC Cage
             "Viewport" and "Render" toggles) and its other shape keys muted, so that the file
             plays the bake; saved to FILE.blend itself unless --output is given.

Every frame is checked first: a frame whose binding reports a problem (a frozen or edited
binding) stops the bake with exit code 1, naming the frame. Outputs are written whole or not at
all. Exit codes: 0 baked, 2 usage or input error, 1 failure.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _cli  # noqa: E402

BAKE_PREFIX = "MVC bake "
# The modifier the add-on adds to a bound target (its name in the modifier stack).
MODIFIER_NAME = "MVC Cage"


def parser() -> _cli.Parser:
    p = _cli.Parser(__file__, description="Bake the cage deformation of bound targets per frame "
                                          "to an .npz point cache, an Alembic file or shape keys.")
    p.add_blend_argument()
    p.add_argument("--targets", required=True, nargs="+", metavar="NAME",
                   help="bound mesh objects to bake")
    p.add_frames_argument("first and last frame (both baked)", required=True)
    out = p.add_mutually_exclusive_group(required=True)
    out.add_argument("--npz", type=Path, metavar="OUT.npz", help="write an .npz point cache")
    out.add_argument("--alembic", type=Path, metavar="OUT.abc", help="write an Alembic file")
    out.add_argument("--shape-keys", action="store_true",
                     help="add one shape key per frame to each target and save the .blend")
    p.add_argument("--output", type=Path, metavar="OUT.blend",
                   help="with --shape-keys: save here instead of over FILE.blend")
    return p


def check_arguments(args) -> None:
    if args.output is not None and not args.shape_keys:
        raise _cli.InputError("--output goes with --shape-keys")
    for option, suffix in (("npz", ".npz"), ("alembic", ".abc"), ("output", ".blend")):
        _cli.check_output(getattr(args, option), suffix, f"--{option}")


def bound_targets(api, names: list[str]) -> list:
    targets = _cli.mesh_objects(names, "target")
    for target in targets:
        if api.binding_info(target) is None:
            raise _cli.InputError(f"'{target.name}' is not bound to a cage (bind it first, "
                                  "e.g. with scripts/bind.py)")
    if any(t.name == "frames" for t in targets):
        raise _cli.InputError("a target named 'frames' clashes with the .npz's array of frame "
                              "numbers: rename it")
    return targets


class BakeSetup:
    """While baking: each target's live deformation on (its MVC Cage toggles), earlier bakes'
    shape keys muted and, with later_off, the modifiers after MVC Cage off in the viewport (so
    that the mesh keeps its vertex count); everything is restored on exit."""

    def __init__(self, targets, later_off: bool):
        self.targets, self.later_off = targets, later_off
        self.saved = []  # (object, attribute, value)

    def _set(self, owner, attribute, value):
        if getattr(owner, attribute) != value:
            self.saved.append((owner, attribute, getattr(owner, attribute)))
            setattr(owner, attribute, value)

    def __enter__(self):
        for target in self.targets:
            self._set(target.mvc_cage, "show_viewport", True)
            self._set(target.mvc_cage, "show_render", True)
            keys = target.data.shape_keys
            for block in keys.key_blocks if keys is not None else ():
                if block.name.startswith(BAKE_PREFIX):
                    self._set(block, "mute", True)
            if self.later_off:
                names = [m.name for m in target.modifiers]
                after = names.index(MODIFIER_NAME) + 1 if MODIFIER_NAME in names else len(names)
                for modifier in list(target.modifiers)[after:]:
                    self._set(modifier, "show_viewport", False)
        return self

    def __exit__(self, *_):
        for owner, attribute, value in reversed(self.saved):
            setattr(owner, attribute, value)


def step_frames(api, targets, frames, out: dict | None = None) -> None:
    """Set each frame in turn, check every target's binding, and (with out) write the evaluated
    positions into out[name] : (frames, vertices, 3) float32."""
    import bpy

    scene = bpy.context.scene
    read = out is not None
    for number, frame in enumerate(frames):
        _cli.check_terminated()
        scene.frame_set(frame)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        for target in targets:
            status = (api.binding_info(target) or {}).get("status")
            if status:
                raise _cli.Failure(f"frame {frame}: '{target.name}': {status}")
            if read:
                positions = _cli.evaluated_vertices(target, depsgraph)
                if positions.shape != out[target.name].shape[1:]:
                    raise _cli.Failure(
                        f"frame {frame}: '{target.name}' evaluates to {len(positions)} "
                        f"vertices, its mesh has {out[target.name].shape[1]}: a modifier "
                        f"before {MODIFIER_NAME} changes the vertex count")
                out[target.name][number] = positions
        _cli.progress_line(number, frames)


def bake_npz(api, targets, frames, path: Path) -> None:
    """The point cache, through .npy files mapped on disk beside the output (a long shot of a
    heavy mesh need not fit in memory), stored uncompressed into the .npz as np.savez does."""
    import tempfile
    import zipfile

    import numpy as np

    path = Path(path).resolve()
    with _cli.atomic_output(path, ".npz") as temporary, tempfile.TemporaryDirectory(
            prefix=f".{path.stem}.partial-", dir=path.parent) as scratch:
        files = {t.name: Path(scratch) / f"{number}.npy" for number, t in enumerate(targets)}
        arrays = {t.name: np.lib.format.open_memmap(
            files[t.name], mode="w+", dtype=np.float32, shape=(len(frames), len(t.data.vertices),
                                                               3)) for t in targets}
        with BakeSetup(targets, later_off=True):
            step_frames(api, targets, frames, arrays)
        for array in arrays.values():
            array.flush()
        del arrays
        np.save(Path(scratch) / "frames.npy", np.asarray(frames, dtype=np.int32))
        with zipfile.ZipFile(temporary, "w", zipfile.ZIP_STORED, allowZip64=True) as archive:
            archive.write(Path(scratch) / "frames.npy", "frames.npy")
            for name, file in files.items():
                archive.write(file, f"{name}.npy")
    print(f"wrote {path}", flush=True)


def write_alembic(path: Path, targets, frames) -> None:
    import bpy

    for obj in bpy.context.view_layer.objects:
        obj.select_set(obj in targets)
    bpy.context.view_layer.objects.active = targets[0]
    with _cli.atomic_output(path, ".abc") as temporary:
        result = bpy.ops.wm.alembic_export(filepath=str(temporary), start=frames[0],
                                           end=frames[-1], selected=True,
                                           as_background_job=False)
        if "FINISHED" not in result:
            raise _cli.Failure(f"the Alembic exporter returned {sorted(result)}")
    print(f"wrote {Path(path).resolve()}", flush=True)


def main(argv: list[str]) -> None:
    args = parser().parse_args(argv)
    check_arguments(args)
    frames = _cli.frame_range(args.frames)
    file = _cli.open_blend(args.file)
    api = _cli.addon_api()
    if args.alembic and not _cli.blender_compat().has_alembic_exporter():
        raise _cli.InputError("this Blender has no Alembic exporter (its build leaves it out): "
                              "bake with --npz or --shape-keys")
    targets = bound_targets(api, args.targets)

    import bpy

    scene = bpy.context.scene
    current = scene.frame_current
    print(f"baking {len(targets)} target(s) over frames {frames[0]}-{frames[-1]}", flush=True)
    try:
        if args.npz:
            bake_npz(api, targets, frames, args.npz)
        elif args.alembic:
            with BakeSetup(targets, later_off=False):
                step_frames(api, targets, frames)
                write_alembic(args.alembic, targets, frames)
        else:
            import numpy as np

            positions = {t.name: np.empty((len(frames), len(t.data.vertices), 3), np.float32)
                         for t in targets}
            with BakeSetup(targets, later_off=True):
                step_frames(api, targets, frames, positions)
    finally:
        scene.frame_set(current)
    if args.shape_keys:
        for target in targets:
            _cli.keyed_shape_keys(target, BAKE_PREFIX, frames, positions[target.name])
            settings = target.mvc_cage
            settings.show_viewport = settings.show_render = False
            print(f"'{target.name}': {len(frames)} shape keys; live deformation turned off",
                  flush=True)
        _cli.save_blend(args.output or file)


if __name__ == "__main__":
    _cli.run(main, __file__)
