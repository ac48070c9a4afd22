# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The scripts' command lines: usage errors are one line with exit code 2, every option has help."""

import argparse
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = ROOT / "scripts"


def run(script: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPTS / script), *args], capture_output=True,
                          text=True, timeout=300, cwd=ROOT)


def assert_usage_error(result: subprocess.CompletedProcess, *words: str) -> None:
    assert result.returncode == 2, (result.returncode, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    for word in words:
        assert word in lines[0], lines[0]


def test_accuracy_report_refuses_zero_points():
    assert_usage_error(run("accuracy_report.py", "--points", "0"), "--points", "at least 1")
    assert_usage_error(run("accuracy_report.py", "--points", "-3"), "--points")
    assert_usage_error(run("accuracy_report.py", "--points", "two"), "--points")


def test_accuracy_report_runs_with_one_point():
    # The smallest accepted value still produces the table (the check is not "refuse all").
    result = run("accuracy_report.py", "--points", "1")
    assert result.returncode == 0, result.stderr
    rows = [line for line in result.stdout.splitlines() if line.startswith("cube")]
    assert rows and all(len(line.split()) >= 6 for line in rows)


def test_demo_refuses_too_few_frames():
    assert_usage_error(run("demo.py", "--frames", "0"), "--frames", "at least 2")
    assert_usage_error(run("demo.py", "--frames", "1"), "--frames")


@pytest.mark.parametrize("script", ["demo.py", "build_extension.py"])
def test_unwritable_output_dir_is_one_line(script, tmp_path):
    blocker = tmp_path / "a file"
    blocker.write_text("not a folder")
    # Under a regular file: unwritable for every user, root included.
    result = run(script, "--output-dir", str(blocker / "out"))
    assert_usage_error(result, "--output-dir", str(blocker / "out"))
    result = run(script, "--output-dir", str(blocker))
    assert_usage_error(result, "--output-dir")
    assert blocker.read_text() == "not a folder"


def test_build_extension_names_a_missing_blender(tmp_path):
    result = run("build_extension.py", "--output-dir", str(tmp_path), "--blender",
                 str(tmp_path / "no-blender"))
    assert_usage_error(result, "--blender", "no-blender")


def test_unknown_option_is_one_line():
    assert_usage_error(run("benchmark.py", "--only", "everything"), "--only")


def test_benchmark_checks_its_log_before_running(tmp_path):
    blocker = tmp_path / "a file"
    blocker.write_text("not a folder")
    for log in (blocker / "bench.md", tmp_path / "missing" / "bench.md", tmp_path):
        result = run("benchmark.py", "--quick", "--only", "core", "--log", str(log))
        assert_usage_error(result, "--log", str(log))
        assert result.stdout == ""  # refused up front: not one benchmark ran
    assert blocker.read_text() == "not a folder"
    assert not (tmp_path / "missing").exists()


def test_log_check_leaves_the_file_as_it_was(tmp_path):
    sys.path.insert(0, str(SCRIPTS))
    try:
        from _arguments import Parser, writable_file
    finally:
        sys.path.remove(str(SCRIPTS))
    new, old = tmp_path / "new.md", tmp_path / "old.md"
    old.write_text("earlier runs\n")
    assert writable_file(Parser(), "--log", new) == new.resolve()
    assert not new.exists()  # a file the check created is removed
    assert writable_file(Parser(), "--log", old) == old.resolve()
    assert old.read_text() == "earlier runs\n"


def _parsers():
    """(script name, parser) for every runnable script in scripts/ that takes options (shared
    helper modules, without a __main__ block, are not scripts)."""
    found = []
    for path in sorted(SCRIPTS.glob("*.py")):
        text = path.read_text()
        if "add_argument(" not in text or '__name__ == "__main__"' not in text:
            continue
        spec = importlib.util.spec_from_file_location(f"_script_{path.stem}", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        # The scripts' convention: a parser() function builds the argument parser.
        assert callable(getattr(module, "parser", None)), f"{path.name} has no parser()"
        found.append((path.name, module.parser()))
    return found


def test_every_option_of_every_script_has_help(addon):
    parsers = _parsers()
    names = {name for name, _ in parsers}
    assert {"accuracy_report.py", "demo.py", "benchmark.py", "build_extension.py"} <= names
    for name, parser in parsers:
        for action in parser._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            assert action.help and action.help != argparse.SUPPRESS, (name, action.option_strings)
        # And usage errors from argparse itself are one line too.
        with pytest.raises(SystemExit) as exit_info:
            parser.parse_args(["--no-such-option"])
        assert exit_info.value.code == 2
