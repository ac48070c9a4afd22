# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Fresh Python processes for the tests: a script run as `python -c`, with a time limit, that
ends through the scripts' exit path (the bpy 4.5 module hangs in its own shutdown and the 4.2
module crashes there, so a child that simply ends would never exit, or lose its exit code; see
compat.UNSAFE_SHUTDOWN)."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# A child past this is taken as hung: the test fails instead of stalling the suite.
TIMEOUT_SECONDS = 300

_WRAPPER = r"""
import sys, traceback
code = 0
try:
    exec(compile({script!r}, "<child>", "exec"), {{"__name__": "__main__"}})
except SystemExit as done:
    code = done.code if isinstance(done.code, int) else (0 if done.code is None else 1)
except BaseException:
    traceback.print_exc()
    code = 1
sys.path.insert(0, {scripts!r})
import _blend_files
_blend_files.exit_process(code)
"""


def python_command(script: str, python: list[str] | None = None) -> list[str]:
    """`python -c` running `script`, then exiting with its code (1 and the traceback when it
    raises) without relying on interpreter shutdown.  `python`: the interpreter's command
    (default this one)."""
    return [*(python or [sys.executable]), "-c",
            _WRAPPER.format(script=script, scripts=str(ROOT / "scripts"))]


def run_python(script: str, python: list[str] | None = None,
               **options) -> subprocess.CompletedProcess:
    """Run `script` in a fresh Python (output captured as text, `options` as for
    subprocess.run) within TIMEOUT_SECONDS."""
    options.setdefault("timeout", TIMEOUT_SECONDS)
    return subprocess.run(python_command(script, python), capture_output=True, text=True,
                          **options)
