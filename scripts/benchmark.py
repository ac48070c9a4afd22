# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Benchmarks, each against a baseline measured in the same run.

    python scripts/benchmark.py [--quick] [--only core|blender|idle|rigidify|generate]
                                 [--log [FILE]]
    blender -b --python scripts/benchmark.py -- [same options]

core:    ns per (point, triangle) pair for orders 0, 1, 2 and the peak memory of temporaries,
         against a straightforward single-threaded eq. 10: first calls on a cage (its
         prepared-cage cache emptied), best of rounds that run the orders in turn; then order 1
         again on the cached cage.  The first line gives numpy's speed on this machine; the
         order-0 kernel alone on chunks kept in cache shows what the formulation costs at best.
blender: bind time against Blender's Mesh Deform at precision 5 (median of interleaved rounds)
         and 6 on the Ju armadillo and horse; live update (cage change to evaluated target mesh)
         against Mesh Deform's evaluation, 130k-vertex target in a 642-vertex cage; memory the
         binding holds.
idle:    the add-on's handlers on a depsgraph update that moves nothing they follow (an
         unrelated object moved), with 3,000 unrelated objects beside one bound target, and with
         20 bound targets (each its own cage); then one of those cages moved.  Median of rounds,
         with the cage reads and fingerprints the update did.
rigidify: precompute and one solve, re-solve, one rigidity iteration and fit to shape for the
         Ju armadillo cage and a 642-vertex icosphere, beside the bind time of the same cage.
generate: Generate Cage on the Ju armadillo and horse at their hand-made cages' vertex counts:
         time, cage-to-mesh volume ratio against the hand-made cage's, vertices inside.
--log:   append the run's output to docs/benchmarks.md (or FILE) with the date, the CPU model,
         the core count and the command.

Each part lives in its own module beside this script, scripts/_benchmark_<part>.py; this one
parses the options, runs the parts and keeps the log.
"""

import argparse
import contextlib
import io
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "scripts"))

import _blend_files  # noqa: E402
from _arguments import Parser, writable_file  # noqa: E402
from _benchmark_blender import blender_benchmarks  # noqa: E402
from _benchmark_core import core_benchmarks  # noqa: E402
from _benchmark_generate import generation_benchmarks  # noqa: E402
from _benchmark_idle import idle_benchmarks  # noqa: E402
from _benchmark_rigidify import rigidify_benchmarks  # noqa: E402

LOG = ROOT / "docs" / "benchmarks.md"


def machine() -> str:
    """'CPU model, N cores' of this machine, for the log."""
    model = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return f"{model}, {os.cpu_count()} cores"


class _Tee(io.StringIO):
    """Keeps what is printed and passes it on to the terminal."""

    def __init__(self, terminal):
        super().__init__()
        self.terminal = terminal

    def write(self, text: str) -> int:
        self.terminal.write(text)
        self.terminal.flush()
        return super().write(text)


def _without_log(argv: list[str]) -> list[str]:
    """argv without --log and its file: the command that reproduces the figures."""
    kept, after_log = [], False
    for arg in argv:
        if after_log and not arg.startswith("-"):
            after_log = False
            continue
        after_log = arg == "--log"
        if not after_log and not arg.startswith("--log="):
            kept.append(arg)
    return kept


def append_log(path: Path, argv: list[str], output: str) -> None:
    """Append one run to the log: date, machine, the command, then the output as printed."""
    command = " ".join(["python scripts/benchmark.py"] + argv)
    date = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    with open(path, "a") as log:
        log.write(f"\n## {date}: {machine()}\n\n`{command}`\n\n```text\n{output.strip()}\n```\n")
    print(f"appended to {path}")


def parser() -> argparse.ArgumentParser:
    parser = Parser(__file__, description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller problems (a smoke run)")
    parser.add_argument("--only", choices=["core", "blender", "idle", "rigidify", "generate"],
                        help="run one part only (default: all)")
    parser.add_argument("--log", nargs="?", const=LOG, type=Path, metavar="FILE",
                        help=f"append the output to FILE (default {LOG.relative_to(ROOT)})")
    return parser


def main(argv):
    arguments = parser()
    args = arguments.parse_args(argv)
    if args.log:  # before the run, not after it: a bad path must not cost the results
        args.log = writable_file(arguments, "--log", args.log)
    tee = _Tee(sys.stdout)
    with contextlib.redirect_stdout(tee if args.log else sys.stdout):
        if args.only in (None, "core"):
            core_benchmarks(args.quick)
        if args.only in (None, "blender"):
            blender_benchmarks(args.quick)
        if args.only in (None, "idle"):
            idle_benchmarks(args.quick)
        if args.only in (None, "rigidify"):
            rigidify_benchmarks(args.quick)
        if args.only in (None, "generate"):
            generation_benchmarks(args.quick)
    if args.log:
        append_log(args.log, _without_log(argv), tee.getvalue())


if __name__ == "__main__":
    _blend_files.run(main, __file__)
