# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""scripts/render_readme_pictures.py: its colour ramp, and a picture it renders."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))

import render_readme_pictures as pictures  # noqa: E402

from cages import DATA  # noqa: E402


def test_ramp_runs_from_blue_to_red_and_clips():
    colours = pictures.ramp(np.array([-1.0, 0.0, 0.5, 1.0, 7.0]))
    np.testing.assert_array_equal(colours[0], pictures.RAMP[0])
    np.testing.assert_array_equal(colours[1], pictures.RAMP[0])
    np.testing.assert_array_equal(colours[3], pictures.RAMP[-1])
    np.testing.assert_array_equal(colours[4], pictures.RAMP[-1])
    np.testing.assert_allclose(colours[2], (pictures.RAMP[1] + pictures.RAMP[2]) / 2)


def test_the_horse_picture_shows_three_horses_and_their_cages(tmp_path):
    pytest.importorskip("bpy")
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "render_readme_pictures.py"),
                           "--output-dir", str(tmp_path), "--data", str(DATA), "--size", "400",
                           "300", "--only", "horse"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    import bpy

    image = bpy.data.images.load(str(tmp_path / "horse.png"))
    width, height = image.size
    pixels = np.array(image.pixels[:], np.float32).reshape(height, width, 4)[::-1, :, :3]
    bpy.data.images.remove(image)
    assert width == 400 and height < 300  # as high as the row needs
    white = (pixels > 0.97).all(axis=2)
    blue = (pixels[..., 2] > pixels[..., 0] + 0.25)
    warm = (pixels[..., 0] > pixels[..., 2] + 0.15)
    assert 0.5 < white.mean() < 0.95
    # One horse (warm) inside a cage (blue) in each third of the picture.
    spans = []
    for third in np.array_split(np.arange(width), 3):
        assert warm[:, third].mean() > 0.02 and blue[:, third].mean() > 0.002
        rows = np.flatnonzero(warm[:, third].any(axis=1))
        spans.append(rows[-1] - rows[0])
    assert spans[2] > 1.3 * spans[0], spans  # the third horse rears: the binding deformed it
