# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Bake the cage-driven deformation of bound targets over a frame range.

    python scripts/bake.py FILE.blend --targets NAME [NAME...] --frames START END
        (--npz OUT.npz | --alembic OUT.abc | --shape-keys [--output OUT.blend])
    blender -b FILE.blend --python scripts/bake.py -- --targets NAME [...] --frames START END ...

--npz        one float32 array per target, named by the object's name, of shape
             (frames, vertices, 3) in the target's object space, and an int array "frames".
             The positions are the target's mesh as its (last) MVC Cage modifier leaves it
             (modifiers after it are left out for the bake, so the vertex count is the mesh's).
--alembic    the targets as the render shows them, with all their modifiers (a Subdivision at
             the end of the stack is applied, not exported as a subdivision scheme), through
             Blender's Alembic exporter.
--shape-keys one shape key per frame ("MVC bake FRAME"), keyed 1 on its frame and 0 elsewhere
             (constant interpolation), holding the mesh as the (last) MVC Cage modifier leaves
             it.  For playback without the add-on, what the keys hold is turned off: the
             target's other shape keys are muted and its modifiers down to the last MVC Cage
             one switched off (Viewport and Render); those below it stay on.  The target keeps a
             record of what was changed, so a later bake (to shape keys again, npz or Alembic)
             evaluates the target as it was before the first shape-key bake.  Saved to
             FILE.blend itself unless --output is given.

MVC Cage modifiers are found by their node group, whatever their names.
Live rigidify cages are re-solved on every frame (npz and shape keys set each frame as
scene.frame_set does; the Alembic exporter's frame changes solve from its render evaluation, the
live cages' handles and their collections enabled in renders meanwhile); an Alembic frame whose
live cage could not be solved (a handle in a collection excluded from the view layer) stops the
bake with exit code 1, naming it.
Every frame is checked first: a frame whose binding reports a problem (a frozen or edited
binding, a cage vertex NaN or infinite) or whose positions are not finite stops the bake with
exit code 1, naming the frame. Outputs are written whole or not at
all; their folders are checked writable before any work. Exit codes: 0 baked, 2 usage or input
error, 1 failure.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _arguments  # noqa: E402
import _blend_files  # noqa: E402

BAKE_PREFIX = "MVC bake "
# On a target baked to shape keys: {"KIND:ATTRIBUTE:NAME": [user value, playback value]} for
# each toggle the bake changed for playback (KIND "key": a shape key's mute; "modifier": a
# modifier's show_viewport or show_render; "settings": the MVC Cage settings' toggles).
PLAYBACK = "mvc_bake_playback"


def parser() -> _arguments.Parser:
    p = _arguments.Parser(__file__, description="Bake the cage deformation of bound targets per "
                          "frame to an .npz point cache, an Alembic file or shape keys.")
    p.add_blend_argument()
    p.add_targets_argument("bound mesh objects to bake")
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
        raise _blend_files.InputError("--output goes with --shape-keys")
    for option, suffix in (("npz", ".npz"), ("alembic", ".abc"), ("output", ".blend")):
        _blend_files.check_output(getattr(args, option), suffix, f"--{option}")


def bound_targets(api, names: list[str]) -> list:
    targets = _blend_files.mesh_objects(names, "target")
    for target in targets:
        if api.binding_info(target) is None:
            raise _blend_files.InputError(f"'{target.name}' is not bound to a cage (bind it first, "
                                          "e.g. with scripts/bind.py)")
    if any(t.name == "frames" for t in targets):
        raise _blend_files.InputError("a target named 'frames' clashes with the .npz's array of "
                                      "frame numbers: rename it")
    return targets


def _owner(target, kind: str, name: str):
    if kind == "key":
        keys = target.data.shape_keys
        return keys.key_blocks.get(name) if keys is not None else None
    if kind == "modifier":
        return target.modifiers.get(name)
    return target.mvc_cage


def user_state(target) -> list:
    """[(owner, attribute, the user's value)] for what an earlier --shape-keys bake changed on
    target for playback and that is still as that bake left it (the user's later changes win)."""
    record = target.get(PLAYBACK)
    changes = []
    for key, (user, playback) in (record.to_dict() if record is not None else {}).items():
        kind, attribute, name = key.split(":", 2)
        owner = _owner(target, kind, name)
        if owner is not None and getattr(owner, attribute) == bool(playback):
            changes.append((owner, attribute, bool(user)))
    return changes


def baked_modifiers(api, target) -> list:
    """The modifiers whose result a bake holds: those down to the last MVC Cage modifier."""
    modifiers = list(target.modifiers)
    cages = api.cage_modifiers(target)
    return modifiers[:modifiers.index(cages[-1]) + 1] if cages else []


def collections_holding(obj) -> list:
    """The scene's collections that hold obj, directly or through a child collection (each on
    the way to it can keep it out of a render), those this file may change."""
    import bpy

    return [c for c in bpy.context.scene.collection.children_recursive
            if c.all_objects.get(obj.name) == obj
            and c.library is None and c.override_library is None]


class BakeSetup:
    """While baking: the target as the user had it before any shape-key bake (user_state), its
    MVC Cage modifiers on, earlier bakes' shape keys muted and, with later_off, the modifiers
    after the last MVC Cage off in the viewport (so that the mesh keeps its vertex count); with
    live_handles, the handles of the live cages and the collections holding them enabled in
    renders (a render's depsgraph holds only what renders: a live cage re-solves there from
    its handles; an Empty renders nothing and the exporter writes the targets only); everything
    is restored on exit."""

    def __init__(self, api, targets, later_off: bool, live_handles: bool = False):
        self.api, self.targets, self.later_off = api, targets, later_off
        self.live_handles = live_handles
        self.saved = []  # (object, attribute, value)

    def _set(self, owner, attribute, value):
        if getattr(owner, attribute) != value:
            self.saved.append((owner, attribute, getattr(owner, attribute)))
            setattr(owner, attribute, value)

    def __enter__(self):
        for target in self.targets:
            for owner, attribute, value in user_state(target):
                self._set(owner, attribute, value)
            self._set(target.mvc_cage, "show_viewport", True)
            self._set(target.mvc_cage, "show_render", True)
            for modifier in self.api.cage_modifiers(target):
                self._set(modifier, "show_viewport", True)
                self._set(modifier, "show_render", True)
            keys = target.data.shape_keys
            for block in keys.key_blocks if keys is not None else ():
                if block.name.startswith(BAKE_PREFIX):
                    self._set(block, "mute", True)
            if self.later_off:
                after = len(baked_modifiers(self.api, target))
                for modifier in list(target.modifiers)[after:]:
                    self._set(modifier, "show_viewport", False)
        for cage in self.api.live_cages() if self.live_handles else ():
            for handle in self.api.handles(cage):
                self._set(handle, "hide_render", False)
                for collection in collections_holding(handle):
                    self._set(collection, "hide_render", False)
        return self

    def __exit__(self, *_):
        for owner, attribute, value in reversed(self.saved):
            setattr(owner, attribute, value)


def write_shape_keys(api, target, frames, positions) -> list[str]:
    """The bake's shape keys on target, and what they hold turned off for playback (recorded in
    PLAYBACK); returns the names of the modifiers turned off."""
    for owner, attribute, value in user_state(target):
        setattr(owner, attribute, value)  # back to the user's state, recorded afresh below
    record = {}

    def turn_off(kind, owner, name, attribute):
        if getattr(owner, attribute):
            record[f"{kind}:{attribute}:{name}"] = [1, 0]
            setattr(owner, attribute, False)

    keys = target.data.shape_keys
    active = target.active_shape_key.name if target.active_shape_key is not None else None
    for block in keys.key_blocks[1:] if keys is not None else ():
        if not block.name.startswith(BAKE_PREFIX) and not block.mute:
            record[f"key:mute:{block.name}"] = [0, 1]
    _blend_files.keyed_shape_keys(target, BAKE_PREFIX, frames, positions)  # mutes the other keys
    if active is not None and active in target.data.shape_keys.key_blocks:
        target.active_shape_key_index = target.data.shape_keys.key_blocks.find(active)
    turned_off = []
    for modifier in baked_modifiers(api, target):
        if modifier.show_viewport or modifier.show_render:
            turned_off.append(modifier.name)
        for attribute in ("show_viewport", "show_render"):
            turn_off("modifier", modifier, modifier.name, attribute)
    for attribute in ("show_viewport", "show_render"):  # the panel's toggles, kept in step
        turn_off("settings", target.mvc_cage, "", attribute)
    target[PLAYBACK] = record
    return turned_off


def step_frames(api, targets, frames, out: dict | None = None) -> None:
    """Set each frame in turn, check every target's binding, and (with out) write the evaluated
    positions into out[name] : (frames, vertices, 3) float32."""
    import bpy
    import numpy as np

    scene = bpy.context.scene
    read = out is not None
    for number, frame in enumerate(frames):
        _blend_files.check_terminated()
        scene.frame_set(frame)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        for target in targets:
            for modifier in api.cage_modifiers(target):  # every stacked cage's binding
                status = (api.binding_info(target, modifier) or {}).get("status")
                if status:
                    raise _blend_files.Failure(f"frame {frame}: '{target.name}': {status}")
            positions = _blend_files.evaluated_vertices(target, depsgraph)
            # Whatever made them (a modifier above, a frozen binding's carrier), non-finite
            # positions are never written.
            bad = np.flatnonzero(~np.isfinite(positions).all(axis=1))
            if len(bad):
                raise _blend_files.Failure(
                    f"frame {frame}: '{target.name}': {len(bad)} of its {len(positions)} "
                    f"vertices are NaN or infinite (first {int(bad[0])}): nothing was written")
            if read:
                if positions.shape != out[target.name].shape[1:]:
                    raise _blend_files.Failure(
                        f"frame {frame}: '{target.name}' evaluates to {len(positions)} "
                        f"vertices, its mesh has {out[target.name].shape[1]}: a modifier "
                        "before its MVC Cage modifier changes the vertex count")
                out[target.name][number] = positions
        _blend_files.progress_line(number, frames)


def bake_npz(api, targets, frames, path: Path) -> None:
    """The point cache, through .npy files mapped on disk beside the output (a long shot of a
    heavy mesh need not fit in memory), stored uncompressed into the .npz as np.savez does."""
    import tempfile
    import zipfile

    import numpy as np

    path = Path(path).resolve()
    with _blend_files.atomic_output(path, ".npz") as temporary, tempfile.TemporaryDirectory(
            prefix=f".{path.stem}.partial-", dir=path.parent) as scratch:
        files = {t.name: Path(scratch) / f"{number}.npy" for number, t in enumerate(targets)}
        arrays = {t.name: np.lib.format.open_memmap(
            files[t.name], mode="w+", dtype=np.float32, shape=(len(frames), len(t.data.vertices),
                                                               3)) for t in targets}
        with BakeSetup(api, targets, later_off=True):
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


def _frame_list(frames) -> str:
    """'frame 3' or 'frames 2, 4' (whole frames without a decimal point)."""
    shown = [f"{frame:g}" for frame in frames]
    return ("frame " if len(shown) == 1 else "frames ") + ", ".join(shown)


def check_render_flags(api) -> None:
    """Stop (exit 1) when the Alembic exporter's frames left a live cage unsolved: the frames
    and the cages named, with what to do."""
    flags = api.render_flags(clear=True)
    if flags:
        cages = ", ".join(dict.fromkeys(f"'{name}'" for _, name, _ in flags))
        frames = sorted({frame for frame, _, _ in flags})
        raise _blend_files.Failure(
            f"{_frame_list(frames)} would hold a stale pose of the live cage(s) {cages}: a handle "
            "is not in the render's evaluation (in a collection excluded from the view layer, "
            "or not in the scene); nothing was written. Include it, or key the cage's poses "
            "first (Key Result, or scripts/rigidify.py --frames) and bake again")


def write_alembic(api, path: Path, targets, frames) -> None:
    import bpy

    for obj in bpy.context.view_layer.objects:
        obj.select_set(obj in targets)
    bpy.context.view_layer.objects.active = targets[0]
    with _blend_files.atomic_output(path, ".abc") as temporary:
        # What the render shows: its evaluation (the exporter's default), and a Subdivision at
        # the end of the stack applied rather than left to the reader (the default).
        # Live cages re-solve in the exporter's frame changes (its depsgraph's handles); a frame
        # that could not is named by the add-on (api.render_flags) and stops the bake.
        api.render_flags(clear=True)
        result = bpy.ops.wm.alembic_export(filepath=str(temporary), start=frames[0],
                                           end=frames[-1], selected=True, apply_subdiv=True,
                                           evaluation_mode="RENDER", as_background_job=False)
        if "FINISHED" not in result:
            raise _blend_files.Failure(f"the Alembic exporter returned {sorted(result)}")
        check_render_flags(api)
    print(f"wrote {Path(path).resolve()}", flush=True)


def main(argv: list[str]) -> None:
    args = parser().parse_args(argv)
    check_arguments(args)
    frames = _blend_files.frame_range(args.frames)
    file = _blend_files.open_blend(args.file)
    if args.shape_keys and args.output is None:
        _blend_files.check_output(file, ".blend", "FILE.blend")
    api = _blend_files.addon_api()
    if args.alembic and not _blend_files.blender_compat().has_alembic_exporter():
        raise _blend_files.InputError("this Blender has no Alembic exporter (its build leaves it "
                                      "out): bake with --npz or --shape-keys")
    targets = bound_targets(api, args.targets)

    import bpy

    scene = bpy.context.scene
    current = scene.frame_current
    print(f"baking {len(targets)} target(s) over frames {frames[0]} to {frames[-1]}", flush=True)
    try:
        if args.npz:
            bake_npz(api, targets, frames, args.npz)
        elif args.alembic:
            with BakeSetup(api, targets, later_off=False, live_handles=True):
                step_frames(api, targets, frames)
                write_alembic(api, args.alembic, targets, frames)
        else:
            import numpy as np

            positions = {t.name: np.empty((len(frames), len(t.data.vertices), 3), np.float32)
                         for t in targets}
            with BakeSetup(api, targets, later_off=True):
                step_frames(api, targets, frames, positions)
    finally:
        scene.frame_set(current)
    if args.shape_keys:
        for target in targets:
            turned_off = write_shape_keys(api, target, frames, positions[target.name])
            print(f"'{target.name}': {len(frames)} shape keys; turned off for playback (the "
                  f"keys hold them): {', '.join(turned_off) or 'nothing'}", flush=True)
        _blend_files.save_blend(args.output or file)


if __name__ == "__main__":
    _blend_files.run(main, __file__)
