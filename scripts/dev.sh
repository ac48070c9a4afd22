#!/usr/bin/env bash
# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
# SPDX-License-Identifier: GPL-3.0-or-later
# Set-up and entry points: `bash scripts/dev.sh test` (lint + whole test suite),
# `bash scripts/dev.sh demo` (the demo), `bash scripts/dev.sh test-matrix` (the suite on every
# supported Blender, see scripts/test_matrix.py) and `bash scripts/dev.sh blender-binary-root [DIR]`
# (a Debian root with a real Blender binary; prints the command running it).
# Creates .venv from requirements.txt when missing or stale.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ] || ! cmp -s requirements.txt .venv/requirements.installed; then
  python3.11 -m venv .venv
  .venv/bin/python -m pip install --quiet --disable-pip-version-check -r requirements.txt
  cp requirements.txt .venv/requirements.installed
fi
command=${1:-test}
shift || true
case "$command" in
  test)
    .venv/bin/ruff check .
    .venv/bin/python -m pytest -q tests "$@"
    ;;
  demo)
    .venv/bin/python scripts/demo.py "$@"
    ;;
  test-matrix)
    .venv/bin/python scripts/test_matrix.py "$@"
    ;;
  blender-binary-root)
    .venv/bin/python scripts/test_matrix.py --make-root ${1:+--root "$1"}
    ;;
  *)
    echo "usage: bash scripts/dev.sh test|demo|test-matrix|blender-binary-root [args]" >&2
    exit 2
    ;;
esac
