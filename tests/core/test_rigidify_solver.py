# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Rigidify and fit to shape (core): affine reproduction, rigidity, the least-squares system,
invariance under similarity transforms, Q against the core's Hessians, fit to the Ju cages, and
bad input."""

import numpy as np
import pytest

from mvc_cage_addon.core import sampling
from mvc_cage_addon.core.mvc import mean_value_coordinates
from mvc_cage_addon.core.rigidify import (
    CageSolver,
    RigidifyError,
    closest_rotations,
    fit_cage,
    sample_interior,
)

from cages import DATA, character, icosphere, jittered_sphere, ju_cage, read_obj
from points import interior_points, spread_pins


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


@pytest.fixture(scope="module")
def character_solver():
    vertices, triangles = character()
    return CageSolver(vertices, triangles, sample_count=600, seed=1)


@pytest.fixture(scope="module")
def sphere_solver():
    vertices, triangles = jittered_sphere()
    return CageSolver(vertices, triangles, sample_count=400, seed=2)


@pytest.fixture(scope="module")
def armadillo_solver():
    vertices, triangles = ju_cage("armadillo")
    return CageSolver(vertices, triangles)


# ---------------------------------------------------------------------------------------------
# Samples


def test_samples_lie_inside_beyond_the_margin(character_solver):
    solver = character_solver
    assert solver.samples.shape == (600, 3)
    assert solver.margin == pytest.approx(0.01 * solver.size)
    weights = mean_value_coordinates(solver.rest_vertices, solver.triangles, solver.samples,
                                     order=0)
    assert weights.inside.all()
    corners = solver.rest_vertices[solver.triangles]
    from mvc_cage_addon.core.geometry import closest_point_on_triangle

    x = np.repeat(solver.samples, len(corners), axis=0)
    t = np.tile(corners, (len(solver.samples), 1, 1))
    dist, _ = closest_point_on_triangle(x, t[:, 0], t[:, 1], t[:, 2])
    assert dist.min() >= solver.margin
    # Spread through the volume: every voxel of the character holds samples.
    cells = np.unique(np.floor(solver.samples).astype(int), axis=0)
    assert len(cells) == 15


def test_sampling_is_seeded():
    vertices, triangles = jittered_sphere()
    a, _ = sample_interior(vertices, triangles, 300, seed=5)
    b, _ = sample_interior(vertices, triangles, 300, seed=5)
    c, _ = sample_interior(vertices, triangles, 300, seed=6)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


# ---------------------------------------------------------------------------------------------
# Energy matrix


def test_q_is_the_direct_sum_of_the_core_hessians(sphere_solver, rng):
    solver = sphere_solver
    hessians = mean_value_coordinates(solver.rest_vertices, solver.triangles, solver.samples,
                                      order=2).hessians  # (S,V,3,3)
    n_samples = len(solver.samples)
    direct = np.zeros_like(solver.Q)
    for s in range(n_samples):
        h = hessians[s].reshape(len(solver.rest_vertices), 9)
        direct += h @ h.T
    direct *= solver.energy_scale / n_samples
    assert np.abs(solver.Q - direct).max() <= 1e-12 * np.abs(direct).max()
    pose = solver.rest_vertices + 0.1 * rng.normal(size=solver.rest_vertices.shape)
    hf = np.einsum("ic,siab->scab", pose, hessians)
    energy = solver.energy_scale * (hf**2).sum() / n_samples
    assert solver.energy(pose) == pytest.approx(energy, rel=1e-12)
    assert solver.energy(pose) == pytest.approx(np.trace(pose.T @ solver.Q @ pose), rel=1e-12)
    # Positive semi-definite with the affine functions in its null space.
    values = np.linalg.eigvalsh(solver.Q)
    assert values[0] >= -1e-12 * values[-1]
    assert values[3] <= 1e-12 * values[-1] < 1e-6 * values[-1] <= values[4]


def test_energy_is_scale_free(rng):
    vertices, triangles = jittered_sphere()
    samples, _ = sample_interior(vertices, triangles, 200, seed=3)
    pose = vertices + 0.1 * rng.normal(size=vertices.shape)
    energies = []
    for scale in (0.01, 1.0, 100.0):
        solver = CageSolver(vertices * scale, triangles, samples=samples * scale)
        energies.append(solver.energy(pose * scale))
    assert energies[0] == pytest.approx(energies[1], rel=1e-8)
    assert energies[2] == pytest.approx(energies[1], rel=1e-8)


# ---------------------------------------------------------------------------------------------
# Affine reproduction


def affine(rng, solver):
    """A random affine map x -> x @ a.T + t near the identity, (a, t), and the solver's rest cage
    under it, (V,3)."""
    a, t = np.eye(3) + 0.4 * rng.normal(size=(3, 3)), rng.normal(size=3) * solver.size
    return a, t, solver.rest_vertices @ a.T + t


def solve_affine_pins(solver, rng, count):
    """count spread pins moved by a random affine map: (the affine cage, pins, the result), the
    result already checked to be that cage."""
    _, _, expected = affine(rng, solver)
    pins = spread_pins(solver.rest_vertices, count)
    result = solver.solve(pinned=(pins, expected[pins]))
    assert np.abs(result.vertices - expected).max() <= 1e-8 * solver.size
    return expected, pins, result


@pytest.mark.parametrize("name", ["character", "sphere"])
def test_affine_pins_give_the_affine_cage(name, character_solver, sphere_solver, rng):
    solver = {"character": character_solver, "sphere": sphere_solver}[name]
    expected, pins, result = solve_affine_pins(solver, rng, 4)
    assert result.energy <= 1e-10
    assert not result.regularised and not result.conflicting
    assert np.array_equal(result.vertices[pins], expected[pins])


def test_affine_handles_give_the_affine_cage(character_solver, rng):
    solver = character_solver
    a, t, expected = affine(rng, solver)
    q = interior_points(solver.rest_vertices, solver.triangles, 5, rng)
    # Point handles only, then one point handle with a frame handle: both fix the affine map.
    for points, frames in ([(x, x @ a.T + t) for x in q], []), \
                          ([(q[0], q[0] @ a.T + t)], [(q[1], a)]):
        result = solver.solve(point_handles=points, frame_handles=frames)
        assert np.abs(result.vertices - expected).max() <= 1e-8 * solver.size
        assert result.energy <= 1e-10
        assert result.constraint_residual <= 1e-12
        assert not result.regularised, result.message


def test_affine_reproduction_on_the_armadillo_cage(armadillo_solver, rng):
    _, _, result = solve_affine_pins(armadillo_solver, rng, 5)
    assert result.energy <= 1e-8


# ---------------------------------------------------------------------------------------------
# Rigidity


def test_rigid_handle_motion_gives_a_rigid_cage(character_solver, rng):
    """Pins and handles moved by one rigid motion: with rigidity on, the cage moves rigidly
    (every local/global step keeps it)."""
    solver = character_solver
    rest = solver.rest_vertices
    rotation = random_rotation(rng)
    shift = rng.normal(size=3)
    expected = rest @ rotation.T + shift
    pins = spread_pins(rest, 4)
    q = interior_points(rest, solver.triangles, 3, rng)
    result = solver.solve(pinned=(pins, expected[pins]),
                          point_handles=[(x, rotation @ x + shift, 5.0) for x in q],
                          frame_handles=[(q[0], rotation)], rigidity=2.0, iterations=10)
    assert np.abs(result.vertices - expected).max() <= 1e-8 * solver.size
    assert np.all(result.rigidity_energies <= 1e-12)
    assert result.energy <= 1e-10


def test_rigidity_turns_an_under_determined_shear_into_a_rotation(character_solver, rng):
    """Three point handles leave one affine direction per coordinate free: smoothness alone
    keeps it from the rest pose (a shear); rigidity drives the Jacobians toward rotations.
    Local/global steps converge linearly here (a slow global mode: after 100 steps the cage is
    nearly rigid but not yet the handles' motion), so this checks the energy, not the limit."""
    solver = character_solver
    rest = solver.rest_vertices
    rotation = random_rotation(rng)
    shift = rng.normal(size=3)
    q = np.array([[0.5, 0.5, 0.5], [2.5, 0.5, 0.5], [1.5, 0.5, 4.5]])
    handles = [(x, rotation @ x + shift) for x in q]
    expected = rest @ rotation.T + shift
    smooth = solver.solve(point_handles=handles)
    assert smooth.regularised and "under-determined" in smooth.message
    rigid = solver.solve(point_handles=handles, rigidity=1.0, iterations=100)
    assert not rigid.regularised
    assert solver.rigidity_energy(smooth.vertices) > 0.1
    assert rigid.rigidity_energy < 1e-3 * solver.rigidity_energy(smooth.vertices)
    assert rigid.rigidity_energies[-1] < 0.1 * rigid.rigidity_energies[1]
    assert np.abs(smooth.vertices - expected).max() > 0.01 * solver.size
    # Local/global steps never increase the objective.
    assert np.all(np.diff(rigid.energies) <= 1e-12 * rigid.energies[0])


def test_rigidity_lowers_the_rigidity_energy_of_a_bend(character_solver):
    """Bend the character's right arm up by 90 degrees about the shoulder."""
    solver = character_solver
    rest = solver.rest_vertices
    shoulder = np.array([3.0, 0.5, 3.5])
    arm = rest[:, 0] > 4.5
    body = rest[:, 0] < 2.5
    angle = np.pi / 2
    turn = np.array([[np.cos(angle), 0, -np.sin(angle)], [0, 1, 0],
                     [np.sin(angle), 0, np.cos(angle)]])
    pins = np.flatnonzero(arm | body)
    targets = rest[pins].copy()
    targets[arm[pins]] = (rest[pins][arm[pins]] - shoulder) @ turn.T + shoulder
    plain = solver.solve(pinned=(pins, targets))
    rigid = solver.solve(pinned=(pins, targets), rigidity=1.0, iterations=30)
    assert solver.rigidity_energy(rigid.vertices) < 0.6 * solver.rigidity_energy(plain.vertices)
    assert rigid.rigidity_energy == pytest.approx(solver.rigidity_energy(rigid.vertices))
    assert len(rigid.energies) == rigid.iterations + 1 == len(rigid.rigidity_energies)
    assert np.all(np.diff(rigid.energies) <= 1e-12 * rigid.energies[0])
    assert np.array_equal(rigid.vertices[pins], targets)


def test_closest_rotations_are_proper():
    rng = np.random.default_rng(4)
    # Random (half with det < 0), near rotations (the Newton path), tiny and rank-deficient ones.
    matrices = np.concatenate([rng.normal(size=(50, 3, 3)),
                               np.eye(3) + 0.3 * rng.normal(size=(50, 3, 3)),
                               1e-9 * (np.eye(3) + 0.1 * rng.normal(size=(5, 3, 3))),
                               np.array([np.diag([1.0, 2.0, 0.0]), np.zeros((3, 3))])])
    rotations = closest_rotations(matrices)
    u, _, vt = np.linalg.svd(matrices)
    d = np.sign(np.linalg.det(u @ vt))
    u[:, :, 2] *= d[:, None]
    reference = u @ vt
    well_defined = np.linalg.svd(matrices, compute_uv=False)[:, 1] > 1e-12  # unique answer
    assert np.abs(rotations - reference)[well_defined].max() <= 1e-12
    assert np.allclose(rotations @ rotations.transpose(0, 2, 1), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(rotations), 1.0)
    # Closest: no random rotation is closer.
    for m, r in zip(matrices[:5], rotations[:5]):
        others = [random_rotation(rng) for _ in range(200)]
        assert all(np.linalg.norm(m - r) <= np.linalg.norm(m - o) + 1e-12 for o in others)


# ---------------------------------------------------------------------------------------------
# The least-squares system


def test_solution_satisfies_normal_equations_and_matches_lstsq(sphere_solver, rng):
    """Soft point and frame handles, hard pins, smoothness and a fixed-rotation rigidity term:
    the stacked least-squares system, pins eliminated, solved by np.linalg.lstsq."""
    solver = sphere_solver
    rest, size, n = solver.rest_vertices, solver.size, len(solver.rest_vertices)
    q = interior_points(rest, solver.triangles, 6, rng)
    targets = q + 0.1 * size * rng.normal(size=q.shape)
    frame = np.eye(3) + 0.2 * rng.normal(size=(3, 3))
    point_weight, frame_weight, smoothness = 50.0, 0.3, 0.7
    pins = np.array([0, 5, 9])
    pin_positions = rest[pins] + 0.05 * size * rng.normal(size=(3, 3))
    result = solver.solve(pinned=(pins, pin_positions),
                          point_handles=[(x, t, point_weight) for x, t in zip(q, targets)],
                          frame_handles=[(q[0], frame, frame_weight)], smoothness=smoothness)
    assert not result.regularised, result.message

    coords = mean_value_coordinates(rest, solver.triangles, q, order=2)
    hessians = mean_value_coordinates(rest, solver.triangles, solver.samples, order=2).hessians
    n_samples = len(solver.samples)
    smooth_rows = hessians.transpose(0, 2, 3, 1).reshape(-1, n) * np.sqrt(
        smoothness * solver.energy_scale / n_samples)
    rows = np.vstack([smooth_rows, np.sqrt(point_weight) / size * coords.weights,
                      np.sqrt(frame_weight) * coords.gradients[0].T])
    rhs = np.vstack([np.zeros((len(smooth_rows), 3)), np.sqrt(point_weight) / size * targets,
                     np.sqrt(frame_weight) * frame.T])
    free = np.setdiff1d(np.arange(n), pins)
    reduced_rhs = rhs - rows[:, pins] @ pin_positions
    expected_free = np.linalg.lstsq(rows[:, free], reduced_rhs, rcond=None)[0]
    assert np.abs(result.vertices[free] - expected_free).max() <= 1e-9 * size
    # Normal equations of the free vertices.
    normal = rows[:, free].T @ (rows[:, free] @ result.vertices[free] - reduced_rhs)
    scale = np.abs(rows[:, free].T @ reduced_rhs).max()
    assert np.abs(normal).max() <= 1e-9 * scale
    # The soft terms are in the reported objective.
    assert result.objective == pytest.approx(((rows @ result.vertices - rhs) ** 2).sum(),
                                             rel=1e-9)


def test_hard_constraints_hold_to_round_off(sphere_solver, rng):
    solver = sphere_solver
    rest, size = solver.rest_vertices, solver.size
    q = interior_points(rest, solver.triangles, 2, rng)
    targets = q + 0.2 * size * rng.normal(size=q.shape)
    frame = random_rotation(rng) * 1.3
    pins = np.array([3, 17])
    pin_positions = rest[pins] + 0.1 * size * rng.normal(size=(2, 3))
    result = solver.solve(pinned=(pins, pin_positions),
                          point_handles=list(zip(q, targets)), frame_handles=[(q[1], frame)],
                          rigidity=0.5, iterations=5)
    assert np.array_equal(result.vertices[pins], pin_positions)
    coords = mean_value_coordinates(rest, solver.triangles, q, order=1)
    assert np.abs(coords.weights @ result.vertices - targets).max() <= 1e-12 * size
    jacobian = result.vertices.T @ coords.gradients[1]
    assert np.abs(jacobian - frame).max() <= 1e-11
    assert result.constraint_residual <= 1e-12
    assert not result.conflicting and not result.regularised


def test_similarity_transforms_of_the_problem_transform_the_answer(rng):
    vertices, triangles = jittered_sphere()
    samples, _ = sample_interior(vertices, triangles, 300, seed=8)
    size = np.linalg.norm(np.ptp(vertices, axis=0))
    q = interior_points(vertices, triangles, 3, rng)
    targets = q + 0.2 * size * rng.normal(size=q.shape)
    frame = random_rotation(rng) * 0.8
    pins = np.array([1, 30])
    pin_positions = vertices[pins] + 0.1 * rng.normal(size=(2, 3))

    def solve(rest, sample_points, qs, ts, m, pin_pos):
        solver = CageSolver(rest, triangles, samples=sample_points)
        return solver.solve(pinned=(pins, pin_pos),
                            point_handles=[(a, b, 20.0) for a, b in zip(qs, ts)],
                            frame_handles=[(qs[0], m)], rigidity=0.5, iterations=4)

    base = solve(vertices, samples, q, targets, frame, pin_positions)
    rotation = random_rotation(rng)
    for scale, turn, shift in ((1.0, np.eye(3), rng.normal(size=3) * 5),
                               (1.0, rotation, np.zeros(3)), (37.0, np.eye(3), np.zeros(3)),
                               (0.01, rotation, rng.normal(size=3))):
        def move(x, scale=scale, turn=turn, shift=shift):
            return scale * x @ turn.T + shift
        moved = solve(move(vertices), move(samples), move(q), move(targets),
                      turn @ frame @ turn.T, move(pin_positions))
        assert np.abs(moved.vertices - move(base.vertices)).max() <= 1e-8 * scale * size
        assert moved.energy == pytest.approx(base.energy, rel=1e-6)
        assert moved.objective == pytest.approx(base.objective, rel=1e-6)


def test_factorisation_is_reused_for_moved_targets(sphere_solver, rng):
    solver = sphere_solver
    rest = solver.rest_vertices
    pins = spread_pins(rest, 5)
    solver._factors.clear()
    first = solver.solve(pinned=(pins, rest[pins] + 0.1))
    assert len(solver._factors) == 1
    moved = rest[pins] + 0.1 * rng.normal(size=(5, 3))
    again = solver.solve(pinned=(pins, moved))
    assert len(solver._factors) == 1
    fresh = CageSolver(rest, solver.triangles, samples=solver.samples).solve(
        pinned=(pins, moved))
    assert np.abs(again.vertices - fresh.vertices).max() <= 1e-12 * solver.size
    assert not np.allclose(first.vertices, again.vertices)
    solver.solve(pinned=(pins[:4], moved[:4]))  # another pinned set: another factorisation
    assert len(solver._factors) == 2


# ---------------------------------------------------------------------------------------------
# Under-determined, conflicting and bad input


def test_under_determined_problem_keeps_the_current_pose(character_solver, rng):
    solver = character_solver
    rest = solver.rest_vertices
    current = rest + 0.02 * rng.normal(size=rest.shape)
    pins = np.array([0, 7])
    targets = rest[pins] + 0.3
    result = solver.solve(pinned=(pins, targets), current=current)
    assert np.isfinite(result.vertices).all()
    assert result.regularised and result.free_dimensions == 2
    assert "under-determined" in result.message and "current pose" in result.message
    assert np.array_equal(result.vertices[pins], targets)
    # The free directions come from current: another current gives another pose.
    other = solver.solve(pinned=(pins, targets), current=rest)
    assert np.abs(other.vertices - result.vertices).max() > 1e-4


def test_conflicting_hard_handles_are_met_in_the_least_squares_sense(character_solver, rng):
    solver = character_solver
    rest = solver.rest_vertices
    q = interior_points(rest, solver.triangles, 4, rng)
    handles = [(x, x) for x in q] + [(q[0], q[0] + 1.0)]
    result = solver.solve(point_handles=handles)
    assert np.isfinite(result.vertices).all()
    assert result.conflicting and "conflicting" in result.message
    # Least squares: the two targets of q[0] are missed by half the gap each.
    reached = mean_value_coordinates(rest, solver.triangles, q[:1], order=0).weights @ \
        result.vertices
    assert np.allclose(reached[0], q[0] + 0.5, atol=1e-9)
    assert result.constraint_residual == pytest.approx(0.5 / solver.size, rel=1e-6)


def test_bad_input(character_solver, rng):
    solver = character_solver
    rest, n = solver.rest_vertices, len(solver.rest_vertices)
    with pytest.raises(RigidifyError, match="no pinned vertices and no handles"):
        solver.solve()
    with pytest.raises(RigidifyError, match="all .* pinned"):
        solver.solve(pinned=(np.arange(n), rest))
    bad = rest[:4].copy()
    bad[2, 1] = np.nan
    with pytest.raises(RigidifyError, match="NaN"):
        solver.solve(pinned=(np.arange(4), bad))
    with pytest.raises(RigidifyError, match="NaN"):
        solver.solve(point_handles=[(rest.mean(0), [0.0, np.nan, 0.0])])
    with pytest.raises(RigidifyError, match="NaN"):
        solver.solve(frame_handles=[([np.inf, 0, 0], np.eye(3))])
    with pytest.raises(RigidifyError, match="pinned twice"):
        solver.solve(pinned=([1, 1], rest[[1, 1]]))
    with pytest.raises(RigidifyError, match="weight"):
        solver.solve(point_handles=[(rest.mean(0), rest.mean(0), -1.0)])
    # A handle outside the cage is allowed, with a warning.
    pins = spread_pins(rest, 4)
    outside = rest.max(axis=0) + 1.0
    result = solver.solve(pinned=(pins, rest[pins]), point_handles=[(outside, outside, 10.0)])
    assert "outside the cage" in result.message
    assert np.abs(result.vertices - rest).max() <= 1e-8 * solver.size
    # A frame handle on the surface has no Jacobian.
    with pytest.raises(RigidifyError, match="surface"):
        solver.solve(pinned=(pins, rest[pins]), frame_handles=[(rest[0], np.eye(3))])


def test_cage_too_thin_for_the_margin(monkeypatch):
    vertices, triangles = icosphere(1)
    with pytest.raises(RigidifyError, match="too thin for the margin"):
        CageSolver(vertices, triangles, margin=1.0)
    # Fewer samples than asked (candidates capped): a warning, carried into every message.
    monkeypatch.setattr(sampling, "MAX_CANDIDATES", 5000)
    solver = CageSolver(vertices, triangles, sample_count=500, margin=0.7)
    assert 0 < len(solver.samples) < 500 and solver.warnings
    result = solver.solve(pinned=(spread_pins(vertices, 4), vertices[spread_pins(vertices, 4)]))
    assert "samples fit inside" in result.message


# ---------------------------------------------------------------------------------------------
# Fit to shape


def test_fit_recovers_a_random_cage(character_solver, rng):
    solver = character_solver
    rest = solver.rest_vertices
    points = interior_points(rest, solver.triangles, 400, rng)
    weights = mean_value_coordinates(rest, solver.triangles, points, order=0).weights
    cage = rest + 0.1 * rng.normal(size=rest.shape)
    assert np.abs(fit_cage(weights, weights @ cage) - cage).max() <= 1e-9 * solver.size
    fitted = solver.fit(weights, weights @ cage)
    assert np.abs(fitted.vertices - cage).max() <= 1e-9 * solver.size
    assert fitted.soft_residual <= 1e-12
    # Smoothness pulls toward an affine cage; pins hold.
    smooth = fit_cage(weights, weights @ cage, solver=solver, smoothness=10.0,
                      pinned=([0], [cage[0]]))
    assert solver.energy(smooth) < solver.energy(cage)
    assert np.array_equal(smooth[0], cage[0])
    with pytest.raises(RigidifyError, match="needs a CageSolver"):
        fit_cage(weights, weights @ cage, smoothness=1.0)


@pytest.mark.slow  # the Ju models: 15k and 48k targets
@pytest.mark.parametrize("model, rest_file, poses", [
    ("armadillo/armadilloman.obj", "armadillo/bounding_mesh.obj",
     ["armadillo/deformed_fixed_1.obj", "armadillo/deformed_fixed_7.obj",
      "armadillo/deformed_fixed_10.obj"]),
    ("horse/horse.obj", "horse/bounding_meshb.obj",
     [f"horse/deformed_bounding_mesh{k}b.obj" for k in range(1, 5)]),
])
def test_fit_gives_the_ju_deformed_cages_back(model, rest_file, poses):
    points, _ = read_obj(DATA / model)
    rest, triangles = read_obj(DATA / rest_file)
    weights = mean_value_coordinates(rest, triangles, points, order=0).weights
    size = np.linalg.norm(np.ptp(points, axis=0))
    for pose in poses:
        cage, cage_triangles = read_obj(DATA / pose)
        assert np.array_equal(cage_triangles, triangles)
        fitted = fit_cage(weights, weights @ cage)
        assert np.abs(fitted - cage).max() <= 1e-6 * size, pose


def test_solver_precompute_reports_progress_and_can_be_cancelled(character_solver):
    vertices, triangles = character()
    calls = []
    solver = CageSolver(vertices, triangles, samples=character_solver.samples,
                        progress=lambda done, total: calls.append((done, total)))
    count = len(character_solver.samples)
    assert calls and calls[-1] == (count, count)
    assert all(a[0] <= b[0] for a, b in zip(calls, calls[1:]))
    assert np.allclose(solver.Q, character_solver.Q, rtol=1e-12, atol=1e-14)
    with pytest.raises(RigidifyError, match="precompute was cancelled"):
        CageSolver(vertices, triangles, samples=character_solver.samples,
                   progress=lambda done, total: False)
