# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""What the scripts that work on a .blend share: opening it, the add-on, its objects, work per
frame, outputs written whole or not at all, and the exit path.

Exit codes: 0 done, 2 usage or input error (bad arguments, missing file or object), 1 failure,
each error one line on stderr ("X.py: error: ...").  The command line itself is in _arguments.
Importing this module imports neither bpy nor numpy (they are imported where they are used).
"""

import contextlib
import os
import signal
import sys
import tempfile
import traceback
import uuid
from pathlib import Path

from _arguments import USAGE_ERROR, blender_file_argument, run_by_blender, script_argv

ROOT = Path(__file__).resolve().parents[1]

FAILURE = 1


class InputError(Exception):
    """Bad input (a missing file or object, a wrong argument): exit code 2."""


class Failure(Exception):
    """The work could not be done: exit code 1."""


def addon_api():
    """The add-on's api module, the add-on registered: the enabled extension's when Blender has
    it enabled (so that its handlers and the api share one state), else the checkout's."""
    import importlib

    import bpy

    if hasattr(bpy.types.Object, "mvc_cage"):
        for addon in bpy.context.preferences.addons:
            if addon.module.endswith("mvc_cage_addon") and addon.module != "mvc_cage_addon":
                return importlib.import_module(addon.module + ".api")
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    import mvc_cage_addon

    if not hasattr(bpy.types.Object, "mvc_cage"):
        mvc_cage_addon.register()
    return importlib.import_module("mvc_cage_addon.api")


def open_blend(file: Path | None) -> Path:
    """Open FILE (unless it is the file already open) and return the open file's path.

    With no FILE: the file Blender was started with, or the one already open."""
    import bpy

    if file is None:
        given = blender_file_argument()
        file = Path(given) if given else None
    current = Path(bpy.data.filepath).resolve() if bpy.data.filepath else None
    if file is None:
        if current is None:
            raise InputError("no .blend file given")
        return current
    file = file.resolve()
    if not file.is_file():
        raise InputError(f"no such file: {file}")
    if file != current:
        print(f"opening {file}", flush=True)
        try:
            bpy.ops.wm.open_mainfile(filepath=str(file), load_ui=False)
        except RuntimeError as error:
            raise InputError(f"cannot open {file}: {_one_line(error)}") from None
    return file


def open_for_saving(args) -> tuple[Path, object]:
    """Check --output, open FILE.blend and register the add-on: (the .blend to save to, the
    add-on's api module).  For scripts with add_blend_argument() and add_output_argument()."""
    check_output(args.output, ".blend", "--output")
    file = open_blend(args.file)
    return args.output or file, addon_api()


def mesh_objects(names: list[str], role: str) -> list:
    """The mesh objects of these names (each once, in order), or InputError naming the first
    missing or wrong one."""
    import bpy

    found = []
    for name in dict.fromkeys(names):
        obj = bpy.data.objects.get(name)
        if obj is None:
            raise InputError(f"no object named '{name}' ({role}) in {bpy.data.filepath}")
        if obj.type != "MESH":
            kind = obj.type.lower().replace("_", " ")
            article = "an" if kind[0] in "aeiou" else "a"
            raise InputError(f"the {role} '{name}' is {article} {kind}, not a mesh")
        found.append(obj)
    return found


def evaluated_vertices(obj, depsgraph):
    """(n,3) float32 vertex positions of obj's evaluated mesh, in its object space."""
    import numpy as np

    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        buffer = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", buffer)
    finally:
        evaluated.to_mesh_clear()
    return buffer.reshape(-1, 3)


def check_output(path: Path | None, suffix: str, option: str) -> None:
    """InputError unless path (when given) ends in suffix and its folder exists and takes a new
    file (checked before any work: the output is written beside it, then moved over it)."""
    if path is None:
        return
    if path.suffix != suffix:
        raise InputError(f"{option} must end in {suffix}: {path}")
    folder = path.resolve().parent
    if not folder.is_dir():
        raise InputError(f"no such folder: {folder}")
    try:
        # os.access says yes to root on read-only mounts: write for real.
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-test-"):
            pass
    except OSError as error:
        raise InputError(f"{option}: cannot write to the folder {folder}: "
                         f"{error.strerror or error}") from None


def frame_range(pair: list[int] | None) -> list[int] | None:
    """[START, ..., END] from --frames START END (None when not given)."""
    if pair is None:
        return None
    start, end = pair
    if end < start:
        raise InputError(f"--frames: END ({end}) is before START ({start})")
    return list(range(start, end + 1))


def progress_line(number: int, frames: list[int], text: str = "") -> None:
    """"frame F (k/n)[: text]" for the first and last frames and about every 5% between."""
    if number % max(1, len(frames) // 20) == 0 or number == len(frames) - 1:
        print(f"frame {frames[number]} ({number + 1}/{len(frames)})"
              + (f": {text}" if text else ""), flush=True)


def solve_per_frame(frames: list[int], solve) -> list:
    """[result of each frame]: the scene set to each frame in turn (SIGTERM checked first),
    solve(frame) -> (result, text) called there and a progress line printed with its text; the
    scene's frame is restored afterwards, also on errors."""
    import bpy

    scene = bpy.context.scene
    current = scene.frame_current
    results = []
    try:
        for number, frame in enumerate(frames):
            check_terminated()
            scene.frame_set(frame)
            result, text = solve(frame)
            results.append(result)
            progress_line(number, frames, text)
    finally:
        scene.frame_set(current)
    return results


def keyed_shape_keys(obj, prefix: str, frames: list[int], positions) -> None:
    """One shape key per frame, "PREFIX FRAME", holding positions[k] ((V,3), obj local) and
    keyed 1 on its frame and 0 on the frames either side (constant interpolation, so 0 on every
    other frame).  Keys of an earlier run with this prefix are replaced; the object's other keys
    are muted (the positions already include them) and the Basis is left active."""
    import numpy as np

    if obj.data.shape_keys is None:
        obj.shape_key_add(name="Basis", from_mix=False)
    key = obj.data.shape_keys
    for block in list(key.key_blocks):
        if block.name.startswith(prefix):
            _remove_fcurve(key, f'key_blocks["{block.name}"].value')
            obj.shape_key_remove(block)
    for block in key.key_blocks[1:]:
        block.mute = True
    names = []
    for frame, frame_positions in zip(frames, positions):
        block = obj.shape_key_add(name=f"{prefix}{frame}", from_mix=False)
        block.data.foreach_set("co", np.asarray(frame_positions, np.float32).ravel())
        for at, value in ((frame - 1, 0.0), (frame, 1.0), (frame + 1, 0.0)):
            block.value = value
            block.keyframe_insert("value", frame=at)
        names.append(block.name)
    fcurves = {fcurve.data_path: fcurve for fcurve in _fcurves(key)}
    for name in names:
        for point in fcurves[f'key_blocks["{name}"].value'].keyframe_points:
            point.interpolation = "CONSTANT"
    obj.active_shape_key_index = 0
    obj.data.update()


def _fcurves(key):
    """The F-curves of a shape-key datablock's assigned action (None without animation)."""
    return blender_compat().animation_fcurves(key.animation_data)


def _remove_fcurve(key, data_path: str) -> None:
    fcurves = _fcurves(key)
    fcurve = fcurves.find(data_path) if fcurves is not None else None
    if fcurve is not None:
        fcurves.remove(fcurve)


@contextlib.contextmanager
def atomic_output(path: Path, suffix: str):
    """Yield a temporary path in path's folder (ending in suffix); on success it replaces path,
    on any error it is removed, so path is either the whole new output or what it was before."""
    path = Path(path).resolve()
    if not path.parent.is_dir():
        raise InputError(f"no such folder: {path.parent}")
    # A name no one else uses, not created yet: Blender keeps a ".blend1" of files it overwrites.
    temporary = path.parent / f".{path.stem}.{os.getpid()}-{uuid.uuid4().hex[:8]}.partial{suffix}"
    try:
        yield temporary
        check_terminated()
        if not temporary.is_file() or temporary.stat().st_size == 0:
            raise Failure(f"nothing was written to {path.name}")
        os.replace(temporary, path)
    finally:
        if temporary.exists():
            temporary.unlink()


def save_blend(path: Path) -> None:
    """Save the open file's data to path, whole or not at all (the open file keeps its path)."""
    import bpy

    with atomic_output(path, ".blend") as temporary:
        bpy.ops.wm.save_as_mainfile(filepath=str(temporary), copy=True, check_existing=False)
    print(f"wrote {Path(path).resolve()}", flush=True)


def _one_line(error: BaseException) -> str:
    text = " ".join(str(error).split())
    return text or type(error).__name__


class Terminated(Exception):
    """SIGTERM (a job queue stopping the task), raised by check_terminated()."""


_terminated = False


def _terminate(signum, frame):
    # Only a flag: an exception raised here could land in one of Blender's handlers (the
    # add-on's frame change handler), which prints it and carries on.
    global _terminated
    _terminated = True


def check_terminated() -> None:
    """Raise Terminated if SIGTERM arrived: call it between steps of long work."""
    if _terminated:
        raise Terminated("terminated (SIGTERM)")


def run(main, script: str) -> None:
    """Run main(argv) and exit: 0, 2 for input errors, 1 for failures, each failure with one
    "X.py: error: reason" line on stderr (the traceback too when MVC_DEBUG is set).  SIGTERM
    and Ctrl+C are failures too, after the partial outputs are removed."""
    name = Path(script).name
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        main(script_argv())
    except SystemExit as done:  # argparse: --help (0) and usage errors (2)
        code = done.code if isinstance(done.code, int) else (0 if done.code is None else 2)
    except InputError as error:
        print(f"{name}: error: {_one_line(error)}", file=sys.stderr, flush=True)
        code = USAGE_ERROR
    except KeyboardInterrupt:
        print(f"{name}: error: interrupted", file=sys.stderr, flush=True)
        code = FAILURE
    except Exception as error:  # noqa: BLE001 - every failure becomes one line and exit code 1
        if os.environ.get("MVC_DEBUG"):
            traceback.print_exc()
        print(f"{name}: error: {_one_line(error)}", file=sys.stderr, flush=True)
        code = FAILURE
    else:
        code = 0
    finally:
        if previous is not None:  # None: a handler not set from Python, left as it is
            signal.signal(signal.SIGTERM, previous)
    if not run_by_blender():
        exit_process(code)  # `python scripts/X.py`: this process is the script's
    sys.stdout.flush()
    sys.exit(code)  # `blender --python X.py`: Blender ends the process its own way


def exit_process(code: int) -> None:
    """End the process with `code` after flushing.  Once bpy is loaded, the add-on's compat module
    decides how: some bpy module versions hang or crash in their own shutdown, so those leave with
    os._exit (see compat.UNSAFE_SHUTDOWN)."""
    sys.stdout.flush()
    sys.stderr.flush()
    if "bpy" in sys.modules:
        blender_compat().exit_process(code)
    sys.exit(code)


def blender_compat():
    """The add-on's compat module (every check of the Blender version or build), loaded from its
    file: it needs only bpy, whichever copy of the add-on (checkout or extension) is registered."""
    import importlib.util

    path = ROOT / "mvc_cage_addon" / "blender" / "compat.py"
    spec = importlib.util.spec_from_file_location("_mvc_cage_compat", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
