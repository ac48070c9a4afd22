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


def main(argv: list[str]) -> None:
    parser = argparse.ArgumentParser(description="Build and validate the extension zip.")
    parser.add_argument("--output-dir", type=Path, default=ROOT / "build")
    parser.add_argument("--blender", help="a Blender binary to build with instead of bpy's tool")
    args = parser.parse_args(argv)
    print(build(args.output_dir.resolve(), args.blender))


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:])
