"""Command-line helpers shared by the scripts: one-line errors, checked numbers, folders, files.

Every usage error ends the script with one line on stderr ("<script>: error: ...") and exit
code 2, before any long work starts.
"""

import argparse
import sys
import tempfile
from pathlib import Path

USAGE_ERROR = 2


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (no usage block) ending in exit code 2."""

    def error(self, message: str):
        self.exit(USAGE_ERROR, f"{self.prog}: error: {message} (see --help)\n")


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
        reason = error.strerror or str(error)
        parser.error(f"argument {option}: cannot write to {path}: {reason}")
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
        reason = error.strerror or str(error)
        parser.error(f"argument {option}: cannot write to {path}: {reason}")
    if not existed:
        path.unlink()
    return path


def script_argv() -> list[str]:
    """The script's own arguments: those after "--" under blender --python, else argv[1:]."""
    return sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]


__all__ = ["Parser", "at_least", "writable_folder", "writable_file", "script_argv",
           "USAGE_ERROR"]
