# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The test suite on every supported Blender, each in its own environment, and a table of results.

    bash scripts/dev.sh test-matrix [--only LABEL ...] [--no-binary] [-- PYTEST ARGS]
    bash scripts/dev.sh blender-binary-root [DIR]      (test_matrix.py --make-root --root DIR)

Rows: the bpy module 4.2 LTS, 4.5 LTS and 5.0.1 on Python 3.11, 5.2 LTS on Python 3.13 (numpy
2.x), and a real Blender binary (Debian trixie's 4.3.2) running the batch scripts as
`blender -b FILE --python scripts/X.py -- ARGS` (tests/blender/test_blender_binary.py).

Environments are made on demand under build/matrix/ (outside .venv) and reused while their
requirements are unchanged: envs/bpy-VERSION/ (a venv of bpy, pytest and mpmath), and, for the
binary row (and for Python 3.13 when this machine has none), trixie/, a Debian 13 root built with
debootstrap (root and network needed, a few minutes).  Each row runs pytest in a fresh process
with a time limit, so a hang fails its row instead of stalling the matrix.  Every row gets
MVC_CAGE_OTHER_PYTHONS, the other rows' interpreters, for the test that opens a file saved by
one version in the others.  Exit code 0 when every row passed.
"""

import argparse
import os
import shlex
import shutil
import subprocess
import sys
import time
import xml.etree.ElementTree as ElementTree
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MATRIX = ROOT / "build" / "matrix"
TEST_TOOLS = ("pytest==9.2.0", "mpmath==1.4.1")
# bpy's own dependency pins give each row its numpy (1.26 up to 5.0, 2.x from 5.1).
VERSIONS = (("4.2.23", "3.11"), ("4.5.18", "3.11"), ("5.0.1", "3.11"), ("5.2.3", "3.13"))
ROW_TIMEOUT_SECONDS = 3600
ROOT_PACKAGES = ("python3", "python3-venv", "blender", "python3-numpy", "libegl1", "libgl1",
                 "libgl1-mesa-dri", "libsm6", "libxext6", "libxi6", "libxrender1",
                 "libxkbcommon0", "libxxf86vm1", "libxfixes3")
BINARY_LABEL = "blender (trixie)"


@dataclass
class Row:
    label: str
    python: str = ""
    numpy: str = ""
    passed: int = 0
    failed: int = 0
    skipped: int = 0
    seconds: float = 0.0
    note: str = ""


def log(message: str) -> None:
    print(f"test-matrix: {message}", flush=True)


# --- Interpreters and environments -------------------------------------------------------------

def find_python(version: str) -> str | None:
    """An interpreter of this version (e.g. "3.13") on this machine, or None."""
    candidates = [shutil.which(f"python{version}"), f"/usr/bin/python{version}",
                  f"/usr/local/bin/python{version}"]
    pyenv = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv")) / "versions"
    candidates += sorted(str(p) for p in pyenv.glob(f"{version}*/bin/python{version}"))
    for candidate in candidates:
        if not candidate or not os.access(candidate, os.X_OK):
            continue
        probe = subprocess.run([candidate, "-c", "import sys, venv; print(sys.version_info[:2])"],
                               capture_output=True, text=True)
        if probe.returncode == 0 and probe.stdout.strip() == str(tuple(map(int,
                                                                          version.split(".")))):
            return candidate
    return None


def requirements(version: str) -> list[str]:
    """What a row's environment installs (bpy brings its own numpy)."""
    return [f"bpy=={version}", *TEST_TOOLS]


def host_environment(version: str, python: str) -> Path:
    """build/matrix/envs/bpy-VERSION, made with `python` when missing or stale; its python."""
    folder = MATRIX / "envs" / f"bpy-{version}"
    marker = folder / "requirements.installed"
    wanted = "\n".join(requirements(version)) + "\n"
    if not (marker.is_file() and marker.read_text() == wanted):
        log(f"creating {folder.relative_to(ROOT)} ({python})")
        shutil.rmtree(folder, ignore_errors=True)
        subprocess.run([python, "-m", "venv", str(folder)], check=True)
        subprocess.run([str(folder / "bin" / "python"), "-m", "pip", "install", "--quiet",
                        "--disable-pip-version-check", *requirements(version)], check=True)
        marker.write_text(wanted)
    return folder / "bin" / "python"


def root_command(root: Path, command: list[str], cwd: str | None = None) -> list[str]:
    """`command` run inside the Debian root, with this checkout and /tmp visible at their own
    paths and /proc mounted, in a private mount namespace (nothing stays mounted afterwards)."""
    inner = ('mkdir -p "$0$1" "$0/tmp" && mount --bind "$1" "$0$1" && '
             'mount --bind /tmp "$0/tmp" && mount -t proc proc "$0/proc" && '
             'cd "$0" && shift 1 && exec chroot . /usr/bin/env -i HOME=/root '
             'PATH=/usr/local/bin:/usr/bin:/bin LANG=C.UTF-8 /bin/sh -c \'cd "$0" && exec "$@"\' '
             '"$@"')
    return ["unshare", "--mount", "--propagation", "private", "sh", "-c", inner, str(root),
            str(ROOT), cwd or str(Path.cwd()), *command]


def ensure_root(root: Path) -> None:
    """A Debian trixie root with Blender and Python 3.13 at `root`, built when missing."""
    marker = root / "mvc-root.installed"
    wanted = " ".join(ROOT_PACKAGES) + "\n"
    if marker.is_file() and marker.read_text() == wanted:
        return
    if os.geteuid() != 0:
        raise SystemExit("test-matrix: building the Debian root needs root (debootstrap, chroot)")
    if shutil.which("debootstrap") is None:
        log("installing debootstrap")
        subprocess.run(["apt-get", "update", "-qq"], check=True)
        subprocess.run(["apt-get", "install", "-y", "-qq", "debootstrap"], check=True)
    if not (root / "usr" / "bin" / "apt-get").is_file():
        log(f"debootstrap trixie {root} (a few minutes)")
        root.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run(["debootstrap", "--variant=minbase", "trixie", str(root),
                        "http://deb.debian.org/debian"], check=True, stdout=subprocess.DEVNULL)
    shutil.copy("/etc/resolv.conf", root / "etc" / "resolv.conf")
    log(f"installing {len(ROOT_PACKAGES)} packages in {root}")
    install = ("export DEBIAN_FRONTEND=noninteractive; apt-get update -qq && "
               "apt-get install -y -qq --no-install-recommends " + " ".join(ROOT_PACKAGES))
    subprocess.run(root_command(root, ["/bin/sh", "-c", install]), check=True,
                   stdout=subprocess.DEVNULL)
    marker.write_text(wanted)


def root_environment(root: Path, version: str) -> list[str]:
    """A venv of bpy VERSION inside the root (its Python 3.13), from wheels downloaded here (the
    root has no pip configuration of its own); the command running its python."""
    ensure_root(root)
    folder = root / "opt" / "mvc-matrix" / f"bpy-{version}"
    marker = folder / "requirements.installed"
    wanted = "\n".join(requirements(version)) + "\n"
    inside = "/" + str(folder.relative_to(root))
    if not (marker.is_file() and marker.read_text() == wanted):
        wheels = MATRIX / "wheels-cp313"
        log(f"downloading wheels for bpy {version} (Python 3.13) into {wheels}")
        # Every manylinux tag the root's glibc (2.41) runs: pip takes --platform literally.
        platforms = [f"--platform=manylinux_2_{minor}_x86_64" for minor in range(28, 16, -1)]
        platforms += ["--platform=manylinux2014_x86_64", "--platform=linux_x86_64"]
        subprocess.run([sys.executable, "-m", "pip", "download", "--quiet", "--only-binary=:all:",
                        "--python-version", "3.13", *platforms, "-d", str(wheels),
                        *requirements(version)], check=True)
        shutil.rmtree(folder, ignore_errors=True)
        script = (f"python3 -m venv {inside} && {inside}/bin/python -m pip install --quiet "
                  f"--no-index --find-links {wheels} " + " ".join(requirements(version)))
        subprocess.run(root_command(root, ["/bin/sh", "-c", script]), check=True)
        marker.write_text(wanted)
    return root_command(root, [f"{inside}/bin/python"])


def blender_wrapper(root: Path) -> Path:
    """build/matrix/blender: a script running the root's Blender binary with this checkout and
    /tmp visible (what MVC_CAGE_BLENDER names for tests/blender/test_blender_binary.py)."""
    ensure_root(root)
    MATRIX.mkdir(parents=True, exist_ok=True)  # a root given elsewhere (--root) made no folder here
    wrapper = MATRIX / "blender"
    command = " ".join(shlex.quote(part) for part in root_command(root, ["blender"], cwd="@PWD@"))
    command = command.replace("@PWD@", '"$PWD"')
    wrapper.write_text(f'#!/bin/sh\n# Blender of the Debian root {root}\nexec {command} "$@"\n')
    wrapper.chmod(0o755)
    return wrapper


# --- Running and reporting ---------------------------------------------------------------------

def numpy_of(python: list[str]) -> str:
    """The numpy version of the interpreter run by the command `python`."""
    probe = subprocess.run([*python, "-c", "import numpy, sys; print(numpy.__version__, "
                                           "'%d.%d' % sys.version_info[:2])"],
                           capture_output=True, text=True, timeout=120)
    return probe.stdout.split()[0] if probe.returncode == 0 and probe.stdout.split() else "?"


def run_pytest(row: Row, python: list[str], tests: list[str], environment: dict,
               pytest_args: list[str]) -> None:
    """Run pytest on `tests` with the interpreter command `python`, within ROW_TIMEOUT_SECONDS,
    and fill the row's counts from its JUnit report (a timeout or a crash counts as a failure)."""
    folder = MATRIX / "results"
    folder.mkdir(parents=True, exist_ok=True)
    safe = row.label.replace(" ", "_").replace("(", "").replace(")", "")
    junit, output = folder / f"{safe}.xml", folder / f"{safe}.log"
    junit.unlink(missing_ok=True)
    command = [*python, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--junitxml={junit}",
               *tests, *pytest_args]
    log(f"{row.label}: pytest ({output.relative_to(ROOT)})")
    start = time.perf_counter()
    with open(output, "w") as stream:
        try:
            done = subprocess.run(command, cwd=ROOT, env=environment, stdout=stream,
                                  stderr=subprocess.STDOUT, timeout=ROW_TIMEOUT_SECONDS)
            code = done.returncode
        except subprocess.TimeoutExpired:
            code = None
    row.seconds = time.perf_counter() - start
    if junit.is_file():
        suites = ElementTree.parse(junit).getroot()
        for suite in suites.iter("testsuite"):
            tests_run = int(suite.get("tests", 0))
            failed = int(suite.get("failures", 0)) + int(suite.get("errors", 0))
            skipped = int(suite.get("skipped", 0))
            row.failed += failed
            row.skipped += skipped
            row.passed += tests_run - failed - skipped
    if code is None:
        row.note = f"timed out after {ROW_TIMEOUT_SECONDS} s"
        row.failed += 1
    elif code not in (0, 1) or not junit.is_file():
        row.note = f"pytest exit code {code}"
        row.failed += 1


def table(rows: list[Row]) -> str:
    """The rows as a Markdown table."""
    lines = ["| Blender | Python | numpy | passed | failed | skipped | time |",
             "|---|---|---|---:|---:|---:|---:|"]
    for row in rows:
        lines.append(f"| {row.label} | {row.python} | {row.numpy} | {row.passed} | {row.failed} "
                     f"| {row.skipped} | {row.seconds / 60:.1f} min |"
                     + (f" {row.note}" if row.note else ""))
    return "\n".join(lines)


def parser() -> argparse.ArgumentParser:
    """The command line (the scripts' one-line usage errors, exit code 2)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import _arguments

    p = _arguments.Parser(__file__, description="The test suite on every supported Blender, each "
                          "in its own environment, and a table of the results.")
    p.add_argument("--only", nargs="+", metavar="LABEL",
                   help="rows to run: bpy versions (e.g. 5.2.3) and/or 'binary'")
    p.add_argument("--no-binary", action="store_true", help="leave out the Blender binary row")
    p.add_argument("--root", type=Path, default=MATRIX / "trixie",
                   help="the Debian root (default build/matrix/trixie)")
    p.add_argument("--in-root", action="store_true",
                   help="run the Python 3.13 rows inside the Debian root even when this machine "
                        "has a Python 3.13 (what a machine without one does)")
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="rows run at once (default 1: each row's time is then its own)")
    p.add_argument("--make-root", action="store_true",
                   help="only build the Debian root and print the command running its Blender")
    p.add_argument("pytest_args", nargs="*", metavar="PYTEST_ARG",
                   help="after --: passed to every pytest run (e.g. -- -k binding)")
    return p


def main(argv: list[str]) -> int:
    """Make the environments, run every row, print the table; 0 when every row passed."""
    args = parser().parse_args(argv)
    if args.make_root:
        print(blender_wrapper(args.root.resolve()))
        return 0
    wanted = set(args.only or [v for v, _ in VERSIONS] + ([] if args.no_binary else ["binary"]))
    root = args.root.resolve()

    # Every environment first, so that each row can open the files of the others.
    pythons: dict[str, list[str]] = {}
    for version, python_version in VERSIONS:
        if version not in wanted:
            continue
        python = find_python(python_version)
        if args.in_root and python_version == "3.13":
            python = None
        if python is not None:
            pythons[version] = [str(host_environment(version, python))]
        elif python_version == "3.13":
            log(f"no Python {python_version} here: bpy {version} runs in the Debian root")
            pythons[version] = root_environment(root, version)
        else:
            raise SystemExit(f"test-matrix: Python {python_version} is needed for bpy {version}")

    def bpy_row(version: str) -> Row:
        command = pythons[version]
        row = Row(f"bpy {version}", python=dict(VERSIONS)[version], numpy=numpy_of(command))
        environment = dict(os.environ)
        environment["MVC_CAGE_OTHER_PYTHONS"] = os.pathsep.join(
            shlex.join(other) for label, other in pythons.items() if label != version)
        environment.pop("MVC_CAGE_BLENDER", None)
        # The binary checks have their own row.
        run_pytest(row, command, ["tests", "--ignore=tests/blender/test_blender_binary.py"],
                   environment, args.pytest_args)
        log(table([row]).splitlines()[-1])
        return row

    def binary_row() -> Row:
        wrapper = blender_wrapper(root)
        version = subprocess.run([str(wrapper), "--version"], capture_output=True, text=True,
                                 timeout=120).stdout.split()
        row = Row(f"blender {version[1] if len(version) > 1 else '?'} binary (trixie)",
                  python="3.13", numpy=numpy_of(root_command(root, ["python3"])))
        environment = dict(os.environ, MVC_CAGE_BLENDER=str(wrapper))
        run_pytest(row, [sys.executable], ["tests/blender/test_blender_binary.py"], environment,
                   args.pytest_args)
        log(table([row]).splitlines()[-1])
        return row

    tasks = [lambda version=version: bpy_row(version) for version in pythons]
    if "binary" in wanted:
        tasks.append(binary_row)
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        rows = list(pool.map(lambda task: task(), tasks))
    print(table(rows), flush=True)
    return 0 if rows and all(row.failed == 0 and row.passed > 0 for row in rows) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
