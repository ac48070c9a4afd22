# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Build and validate the extension zip with Blender's own extension tool.

    python scripts/build_extension.py [--output-dir build]
    blender -b --python scripts/build_extension.py -- [--output-dir build]

The manifest stays at the repository's top level; Blender wants it beside the add-on's
__init__.py, so the package and the manifest are staged together first.  Uses
`blender --command extension build` where a Blender binary is given (--blender), else the
blender_ext.py that the bpy wheel ships.  Prints the path of the zip.
"""

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "mvc_cage_addon"
MANIFEST = ROOT / "blender_manifest.toml"
sys.path.insert(0, str(ROOT / "scripts"))

from _arguments import Parser, script_argv, writable_folder  # noqa: E402


def extension_tool() -> list[str]:
    """The command that runs blender_ext.py from the bpy module found by this Python."""
    import importlib.util

    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        raise SystemExit("bpy is not installed here: pass --blender PATH")
    base = Path(spec.origin).parent
    tools = sorted(base.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not tools:
        raise SystemExit(f"blender_ext.py not found under {base}")
    return [sys.executable, str(tools[-1])]


def stage(directory: Path) -> Path:
    """Copy the package (without caches) and the manifest into directory/mvc_cage_addon."""
    staged = directory / "mvc_cage_addon"
    shutil.copytree(PACKAGE, staged, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copy2(MANIFEST, staged / "blender_manifest.toml")
    return staged


def build(output_dir: Path, blender: str | None = None) -> Path:
    output_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as temporary:
        staged = stage(Path(temporary))
        if blender:
            command = [blender, "--command", "extension"]
        else:
            command = extension_tool()
        subprocess.run(command + ["build", "--source-dir", str(staged),
                                  "--output-dir", str(output_dir)], check=True)
        zips = sorted(output_dir.glob("mvc_cage_addon-*.zip"), key=lambda p: p.stat().st_mtime)
        if not zips:
            raise SystemExit("the extension tool made no zip")
        subprocess.run(command + ["validate", str(zips[-1])], check=True)
    return zips[-1]


def parser() -> argparse.ArgumentParser:
    parser = Parser(__file__, description="Build and validate the extension zip.")
    parser.add_argument("--output-dir", type=Path, default=ROOT / "build",
                        help="folder for the zip, created when missing (default: build)")
    parser.add_argument("--blender", metavar="PATH",
                        help="a Blender binary to build with instead of bpy's tool")
    return parser


def main(argv: list[str]) -> None:
    command_line = parser()
    args = command_line.parse_args(argv)
    output = writable_folder(command_line, "--output-dir", args.output_dir)
    if args.blender and shutil.which(args.blender) is None:
        command_line.error(f"argument --blender: no executable at {args.blender}")
    print(build(output, args.blender))


if __name__ == "__main__":
    main(script_argv())
