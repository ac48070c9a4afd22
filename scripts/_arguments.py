# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The scripts' command lines: their own arguments (after "--" under Blender), the argument
parser with one-line usage errors, the argument types and the checks of output paths.

A script runs either way:
    blender -b FILE.blend --python scripts/X.py -- ARGS     (Blender opened FILE already)
    python scripts/X.py FILE.blend ARGS                      (with the bpy module)
Every usage error is one line on stderr ("X.py: error: ... (see --help)"), exit code 2, and
comes before any long work.  Importing this module imports neither bpy nor numpy: the core-only
scripts use it too.
"""

import argparse
import sys
import tempfile
from pathlib import Path

USAGE_ERROR = 2


def script_argv(argv: list[str] | None = None) -> list[str]:
    """The script's own arguments: those after "--" when run by Blender, else all but argv[0]."""
    argv = sys.argv if argv is None else argv
    return argv[argv.index("--") + 1:] if "--" in argv else argv[1:]


def blender_file_argument(argv: list[str] | None = None) -> str | None:
    """The .blend Blender was started with (`blender -b FILE.blend --python ...`), if any."""
    argv = sys.argv if argv is None else argv
    if "--" not in argv:
        return None
    for argument in argv[1:argv.index("--")]:
        if argument.endswith(".blend"):
            return argument
    return None


def run_by_blender(argv: list[str] | None = None) -> bool:
    """Whether the script runs as `blender ... --python X.py -- ARGS`."""
    argv = sys.argv if argv is None else argv
    return "--" in argv and "--python" in argv[:argv.index("--")]


class Parser(argparse.ArgumentParser):
    """argparse with the script's file name as prog (Blender's argv[0] is "blender") and usage
    errors as one line, "X.py: error: message (see --help)", exit code 2."""

    def __init__(self, script: str | None = None, **kwargs):
        if script is not None:
            kwargs.setdefault("prog", Path(script).name)
        super().__init__(**kwargs)

    def error(self, message: str):
        self.exit(USAGE_ERROR, f"{self.prog}: error: {message} (see --help)\n")

    def add_blend_argument(self) -> None:
        self.add_argument("file", nargs="?", type=Path, metavar="FILE.blend",
                          help="the .blend to open (optional under `blender -b FILE.blend`)")

    def add_targets_argument(self, help: str) -> None:
        self.add_argument("--targets", required=True, nargs="+", metavar="NAME", help=help)

    def add_frames_argument(self, help: str, required: bool = False) -> None:
        self.add_argument("--frames", nargs=2, type=int, metavar=("START", "END"), help=help,
                          required=required)

    def add_output_argument(self) -> None:
        self.add_argument("--output", type=Path, metavar="OUT.blend",
                          help="save here instead of over FILE.blend")


def at_least(minimum: int):
    """An argparse type: an integer of at least minimum."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
        return value

    parse.__name__ = f"integer >= {minimum}"
    return parse


def non_negative(text: str) -> float:
    """An argparse type: a finite number of at least 0 (the panel's minimum for the weights)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value >= 0 or value == float("inf"):  # NaN compares false
        raise argparse.ArgumentTypeError(f"must be a finite number of at least 0, got {text}")
    return value


non_negative.__name__ = "number >= 0"


def writable_folder(parser: argparse.ArgumentParser, option: str, path: Path) -> Path:
    """path resolved, created when missing and checked writable (a test file is written and
    removed); a usage error naming option otherwise."""
    path = Path(path).expanduser().resolve()
    try:
        path.mkdir(parents=True, exist_ok=True)
        # os.access says yes to root on read-only mounts: write for real.
        with tempfile.NamedTemporaryFile(dir=path, prefix=".write-test-"):
            pass
    except OSError as error:
        parser.error(f"argument {option}: cannot write to {path}: {error.strerror or error}")
    return path


def writable_file(parser: argparse.ArgumentParser, option: str, path: Path) -> Path:
    """path resolved and checked appendable (its folder must exist; a file created by the check
    is removed again); a usage error naming option otherwise."""
    path = Path(path).expanduser().resolve()
    existed = path.exists()
    try:
        with open(path, "a"):
            pass
    except OSError as error:
        parser.error(f"argument {option}: cannot write to {path}: {error.strerror or error}")
    if not existed:
        path.unlink()
    return path
