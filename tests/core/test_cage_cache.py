# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Prepared cages cached by content, and the evaluation tables cached on a prepared cage."""

import numpy as np
import pytest

from mvc_cage_addon.core import cage as cage_module
from mvc_cage_addon.core.cage import cached_cage, prepare_cage
from mvc_cage_addon.core.mvc import evaluate, mean_value_coordinates

from cages import character, cube, icosphere, l_shape


def test_equal_content_gives_the_same_prepared_cage_and_any_change_a_new_one():
    vertices, triangles = character()
    first = cached_cage(vertices, triangles)
    assert cached_cage(vertices.copy(), triangles.copy()) is first
    moved = vertices.copy()
    moved[3, 1] += 1e-9
    assert cached_cage(moved, triangles) is not first
    renumbered = np.roll(triangles, 1, axis=1)  # the same triangles, other first corners
    assert cached_cage(vertices, renumbered) is not first
    assert cached_cage(vertices, triangles, allow_open=True) is not first
    assert cached_cage(vertices.astype(np.float32), triangles) is not first


def test_the_cache_keeps_the_last_few_cages_only(monkeypatch):
    prepared = []
    original = cage_module.prepare_cage

    def counting_prepare(vertices, triangles, allow_open=False):
        prepared.append(np.asarray(vertices)[0, 0])
        return original(vertices, triangles, allow_open=allow_open)

    monkeypatch.setattr(cage_module, "prepare_cage", counting_prepare)
    kept = cage_module.PREPARED_CAGES
    triangles = icosphere(1)[1]
    cages = [icosphere(1)[0] * (1.0 + 0.1 * k) for k in range(kept + 1)]
    first = cached_cage(cages[0], triangles)
    evaluate(first, np.zeros((1, 3)), order=0)  # tables derived on the first cage
    assert "scalar_tables" in first.derived
    for vertices in cages[1:]:
        cached_cage(vertices, triangles)
    assert len(prepared) == kept + 1
    # The last `kept` cages are still cached: asking again prepares nothing.
    for vertices in cages[1:]:
        cached_cage(vertices, triangles)
    assert len(prepared) == kept + 1
    # The first was evicted: it is prepared again, as a new topology without derived tables.
    again = cached_cage(cages[0], triangles)
    assert len(prepared) == kept + 2 and prepared[-1] == cages[0][0, 0]
    assert again is not first and again.derived == {}
    np.testing.assert_array_equal(again.vertices, first.vertices)
    assert cached_cage(cages[0], triangles) is again
    assert len(prepared) == kept + 2


def test_an_input_array_changed_in_place_is_prepared_again(rng):
    vertices, triangles = l_shape()
    vertices = vertices.copy()
    points = rng.uniform(0.1, 0.4, (20, 3))
    before = mean_value_coordinates(vertices, triangles, points, order=1)
    vertices[vertices[:, 0] > 0.9] += [0.3, 0.0, 0.0]  # the caller edits its own array
    after = mean_value_coordinates(vertices, triangles, points, order=1)
    fresh = evaluate(prepare_cage(vertices, triangles), points, order=1)
    assert np.abs(after.weights - before.weights).max() > 1e-3
    np.testing.assert_array_equal(after.weights, fresh.weights)
    np.testing.assert_array_equal(after.gradients, fresh.gradients)


def test_prepared_cages_are_read_only_copies():
    vertices, triangles = cube()
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    triangles = np.ascontiguousarray(triangles, dtype=np.int64)
    topology = prepare_cage(vertices, triangles)
    assert vertices.flags.writeable and triangles.flags.writeable
    assert not np.shares_memory(vertices, topology.vertices)
    assert not np.shares_memory(triangles, topology.triangles)
    with pytest.raises(ValueError):
        topology.vertices[0, 0] = 5.0
    with pytest.raises(ValueError):
        topology.corner_slots[0][0] = 0


@pytest.mark.parametrize("order", [0, 1])
def test_tables_built_once_per_cage_give_the_same_results(order, rng):
    vertices, triangles = icosphere(2)
    topology = prepare_cage(vertices, triangles)
    points = rng.uniform(-0.5, 0.5, (300, 3))
    first = evaluate(topology, points, order=order)
    names = {0: {"smallest_triangle_ratio", "scalar_tables"},
             1: {"smallest_triangle_ratio", "scalar_tables", "gradient_tables"}}[order]
    assert names <= set(topology.derived)
    tables = dict(topology.derived)
    second = evaluate(topology, points, order=order)
    assert all(topology.derived[name] is tables[name] for name in names)
    np.testing.assert_array_equal(first.weights, second.weights)
    if order:
        np.testing.assert_array_equal(first.gradients, second.gradients)
    with pytest.raises(ValueError):  # a shared table cannot be written by accident
        topology.derived["scalar_tables"].linear[0, 0] = 1.0
