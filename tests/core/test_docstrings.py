# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The examples in the core modules' docstrings run and print what they show."""

import doctest
import importlib
import pkgutil

import pytest

import mvc_cage_addon.core as core

MODULES = sorted(info.name for info in pkgutil.iter_modules(core.__path__))


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(f"mvc_cage_addon.core.{name}")
    failed, _ = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert failed == 0


@pytest.mark.parametrize("name", ["mvc", "cage", "geometry", "series", "chunks", "vector_path",
                                  "scalar_weights", "scalar_gradients", "support_plane",
                                  "corner_sums", "outputs", "workspace", "inside", "sampling",
                                  "rotations", "least_squares", "fit"])
def test_public_modules_show_an_example(name):
    module = importlib.import_module(f"mvc_cage_addon.core.{name}")
    assert ">>> " in module.__doc__
