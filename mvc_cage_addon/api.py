# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Python API for scripts: bind, unbind and inspect bindings (needs bpy and the add-on registered).

    from mvc_cage_addon import api
    info = api.bind(target, cage)       # dict, raises api.BindError with a message
    api.unbind(target)
    api.binding_info(target)            # dict or None (modifier=...: that modifier's binding)
    api.cage_modifiers(target)          # the MVC Cage modifiers, in stack order
    api.bind(target, head_cage, modifier=None)  # a second cage: stacked, a modifier of its own
    api.rigidify(cage, rigidity=1.0)    # dict, raises api.RigidifyError with a message
    api.handles(cage), api.live_cages()  # a cage's handle Empties; the cages with Live on
    api.render_flags(clear=True)        # render frames a live cage could not be re-solved in
    api.fit_cage(target, shape_key="Smile")  # dict
    report = api.generate_cage([body], vertex_count=150)  # dict, report["cage"] the new object
"""

from .blender import cage_pose as _cage_pose
from .blender import compat as _compat
from .blender import distortion as _distortion
from .blender import fit as _fit
from .blender import generate_cage as _generate_cage
from .blender import handles as _handles
from .blender import layers as _layers
from .blender import live_rigidify as _live_rigidify
from .blender import nodes as _nodes
from .blender import rigidify as _rigidify
from .blender import state as _state
from .blender.bind_job import BindError
from .blender.bind_job import bind as _bind
from .blender.bind_job import unbind as _unbind
from .blender.binding_status import binding_info as _binding_info
from .core.cage_generation import CageGenerationError
from .core.errors import DistortionError, RigidifyError

__all__ = ["bind", "unbind", "binding_info", "cage_modifiers", "set_cage_settings", "BindError",
           "rigidify", "fit_cage", "add_handle", "distortion_maps", "fit_cage_frames",
           "check_writable", "handles", "live_cages", "render_flags", "RigidifyError",
           "DistortionError", "generate_cage", "CageGenerationError"]


def bind(target, cage, *, allow_open: bool = False, memory_limit: int | None = None,
         progress=None, cache_jacobians: bool | None = None, modifier=None) -> dict:
    """Bind mesh object target to mesh object cage; returns binding_info(target, modifier).

    modifier : the MVC Cage modifier of target to bind (each has a binding of its own: stacked
    cages, bound to the mesh as it reaches them).  By default: the one already bound to this
    cage, else (target not bound yet) its first one, else one without a binding, else a new one
    at the end of the stack; a second cage is stacked over the first, never put in its place.

    memory_limit : bytes; by default the add-on preference "Bind Memory Limit" (4096 MiB when
    the add-on has no preferences entry).  progress(done, total) is called after every step
    (at least once, when all are done) and may return False to cancel.
    cache_jacobians : also store grad lambda at the target's vertices (N x V x 3 float32, for
    distortion maps without re-evaluation); default: target.mvc_cage.cache_jacobians.
    Raises BindError with a one-line message (also when cancelled); the target and its
    settings are unchanged then.
    """
    info = _bind(target, cage, allow_open=allow_open, memory_limit=memory_limit,
                 progress=progress, cache_jacobians=cache_jacobians, modifier=modifier)
    # Only once bound: a refused bind must not change what the panel shows.
    target.mvc_cage.allow_open = allow_open
    if cache_jacobians is not None:  # a rebind from the panel keeps it
        target.mvc_cage.cache_jacobians = cache_jacobians
    return info


def unbind(target, modifier=None) -> bool:
    """Remove target's bindings (with modifier: that MVC Cage modifier's only) and their
    modifiers; True when there was one."""
    return _unbind(target, modifier)


def binding_info(target, modifier=None) -> dict | None:
    """What the panel shows about a binding (a dict), or None when it is not bound: the binding
    of one of target's MVC Cage modifiers, or by default its first binding."""
    return _binding_info(target, modifier)


def cage_modifiers(target) -> list:
    """target's MVC Cage modifiers in stack order, found by their node group whatever their
    names ([] for an object that has none)."""
    return _nodes.find_modifiers(target) if target.type == "MESH" else []


def set_cage_settings(target, modifier=None, *, strength: float | None = None,
                      vertex_group: str | None = None, invert_mask: bool | None = None,
                      show_viewport: bool | None = None, show_render: bool | None = None) -> None:
    """Set a binding's Strength, mask (a vertex group name, "" for none) and Viewport/Render
    toggles: those of one of target's MVC Cage modifiers, by default its first binding's.  The
    first binding's are the panel's (target.mvc_cage); a stacked cage's are its modifier's."""
    modifiers = _nodes.find_modifiers(target)
    if modifier is None or modifier == _layers.primary_owner(target, modifiers):
        settings = target.mvc_cage
        for name, value in (("strength", strength), ("vertex_group", vertex_group),
                            ("invert_mask", invert_mask), ("show_viewport", show_viewport),
                            ("show_render", show_render)):
            if value is not None:
                setattr(settings, name, value)
        return
    if modifier not in modifiers:
        raise BindError(f"'{modifier.name}' is not an MVC Cage modifier of '{target.name}'")
    if strength is not None:
        _nodes.set_strength(modifier, strength)
    if vertex_group is not None or invert_mask is not None:
        identifier = _nodes.socket_identifier("Mask", modifier.node_group)
        group = (vertex_group if vertex_group is not None else
                 _mask_attribute(modifier, identifier))
        invert = (invert_mask if invert_mask is not None else
                  bool(_nodes.get_input(modifier, "Invert Mask")))
        _nodes.set_mask(modifier, group, invert)
    if show_viewport is not None:
        modifier.show_viewport = show_viewport
    if show_render is not None:
        modifier.show_render = show_render
    target.update_tag()


def _mask_attribute(modifier, identifier: str) -> str:
    return _compat.modifier_input_attribute(modifier, identifier)


def rigidify(cage, **options) -> dict:
    """Solve the free vertices of a bound cage from its pins and handles and write them.

    cage : the mesh object a target is bound to.  Pins: the cage's vertex group "mvc_pin" (or,
    with use_selection=True, its selected vertices) where the targets follow them (the
    evaluated cage: shape keys applied).  Handles: the Empties made by add_handle (or
    bpy.ops.mvc_cage.add_handle) for this cage.  The solved pose is written so that the cage
    the targets follow becomes it: its displacement is added to the mesh and to every shape
    key (check_writable says when that is impossible: RigidifyError, nothing written).
    options (default: the cage's panel settings, cage.mvc_rigidify): smoothness, rigidity,
    iterations, use_selection, sample_count, margin (in cage sizes), seed, keyframe (key the
    written pose at the current frame), write (False: solve only).  Returns a dict: vertices
    ((V,3) float64, cage local, the followed cage's positions), energy_before, energy,
    rigidity_energy (None without rigidity), energies and rigidity_energies (per iteration),
    iterations, constraint_residual and soft_residual (in cage sizes), message, warnings,
    regularised, conflicting, pins, point_handles, frame_handles, samples, margin (absolute).
    Raises RigidifyError (a ValueError) with a message; the cage is unchanged then.
    """
    if options.pop("write", True):
        return _rigidify.rigidify(cage, **options)
    options.pop("keyframe", None)  # nothing is written, so nothing is keyed
    return _rigidify.solve(cage, **options)


def fit_cage(target, *, shape_key: str | None = None, positions=None, source=None,
             smoothness: float = 0.0, write: bool = True, keyframe: bool = False) -> dict:
    """Pose the cage of a bound target so that the deformed target matches a shape.

    One of shape_key (a shape key of the target), positions ((N,3) in the target's object
    space, N its bound vertex count) or source (a mesh object with N vertices: its evaluated
    mesh, modifiers and shape keys included, in its object space).  The fit makes the mesh
    *show* that shape: what the shape keys and modifiers above MVC Cage add now is accounted
    for, so is what stacked cages below add (said in the message), and a fitted shape key that
    is showing is set to 0 (said in the message).
    smoothness : weight of the Hessian energy (0: the least-squares fit).  Returns a dict:
    vertices ((V,3) cage local), misfit (largest distance between the shape and the mesh as
    the modifier then shows it, in cage sizes), energy (None when smoothness is 0), message,
    warnings, regularised, cage (its name).  Written like rigidify's pose (the followed cage
    becomes it), keyed at the current frame with keyframe; write=False: the pose and its misfit
    as the mesh would show it, nothing written.  Raises RigidifyError.

    It dispatches: the shape to fit.FromShapeKey, FromPositions or FromSource, then
    fit.write_fit or fit.predict_fit (one function per input and per write or prediction).
    """
    if sum(x is not None for x in (shape_key, positions, source)) != 1:
        raise RigidifyError("give one of shape_key, positions or source")
    if shape_key is not None:
        shape = _fit.FromShapeKey(shape_key)
    elif source is not None:
        shape = _fit.FromSource(source)
    else:
        shape = _fit.FromPositions(positions)
    if write:
        return _fit.write_fit(target, shape, smoothness, keyframe)
    return _fit.predict_fit(target, shape, smoothness)


def fit_cage_frames(target, source, frame_start: int, frame_end: int,
                    smoothness: float = 0.0, progress=None) -> dict:
    """fit_cage on every frame of a range, from source's evaluated mesh (a mesh sequence or an
    animated mesh with the target's vertex count), keying the cage on each frame once every
    frame is fitted.  progress(done, total) may return False to cancel.  Returns {"frames",
    "misfits", "message"}; the scene returns to its current frame.  Raises RigidifyError; the
    cage and its animation are unchanged then."""
    return _fit.fit_frames(target, source, frame_start, frame_end, smoothness, progress)


def check_writable(cage) -> None:
    """Raise RigidifyError (one line) when a pose cannot be written into the cage so that its
    targets follow it exactly: its mesh or shape keys are linked from a library file, or a
    modifier moves its vertices (Armature, Lattice...).  rigidify, fit_cage and
    fit_cage_frames check this before writing; call it before writing their write=False
    poses yourself."""
    _cage_pose.check_writable(cage)


def add_handle(cage, location) -> object:
    """A handle Empty for a bound cage at a world location (3,): the Empty appears there and
    stands for the point of the volume that the followed (evaluated, possibly posed) cage
    shows there; returns the Empty, linked into the cage's first collection this file may
    change (else the scene's).  Its settings (empty.mvc_handle: use_point, use_frame, weight
    with 0 = hard, at most core.rigidify.MAX_SOFT_WEIGHT) choose the constraint; its world
    matrix is the target, compared with its frame in the cage's space when it was added.
    Raises RigidifyError."""
    return _handles.add_handle(cage, location)


def handles(cage) -> list:
    """The handle Empties of a cage, by name."""
    return _handles.handles(cage)


def live_cages() -> list:
    """The cages of this file with Live on (not those linked from a library)."""
    return _live_rigidify.live_cages()


def render_flags(clear: bool = False) -> list:
    """[(frame, cage name, console line)] for each frame that a render (Render Animation, the
    Alembic exporter) rendered a live cage without re-solving it, because a handle of it was
    not in the render's depsgraph; clear=True empties the list after reading it."""
    flags = list(_state.render_flags)
    if clear:
        _state.render_flags.clear()
    return flags


def distortion_maps(target, progress=None) -> dict:
    """Write the point attributes "mvc_stretch" (largest / smallest singular value of J f),
    "mvc_volume" (det J f) and "mvc_hessian" (||H f||) on a bound target's mesh for its cage's
    current pose, in bounded-memory chunks.  Returns {"vertices", "on_surface", "stretch_max",
    "volume_min", "hessian_max", "seconds"}.  Raises DistortionError (also when progress returns
    False).  With target.mvc_cage.distortion_maps on, rigidify and fit_cage rewrite them."""
    return _distortion.write_distortion_maps(target, progress=progress)


def generate_cage(objects, *, vertex_count: int = 150, margin: float | None = None,
                  symmetry: str | None = None, bind: bool = False, progress=None) -> dict:
    """Generate a closed, outward, self-intersection-free cage around mesh objects, every vertex
    of their evaluated meshes inside it at least margin (world units; default half a percent of
    their bounding-box diagonal) from its surface, with about vertex_count vertices, optionally
    mirror-symmetric across the first object's "X", "Y" or "Z" plane.

    The cage is a new object "<first object's name>_cage" drawn as wire, at the first object's
    location and rotation.  bind=True binds every object to it.  progress(fraction, stage) may
    return False to cancel.  Returns a dict: cage, vertices, triangles, margin, min_distance,
    max_distance (mesh vertices to the cage surface), volume_ratio (cage / meshes), seconds,
    stages, message (and binds with bind=True).  Raises CageGenerationError with one line
    (ComputationCancelled when cancelled); nothing is added to the file then.
    """
    return _generate_cage.generate(objects, vertex_count=vertex_count, margin=margin,
                                   symmetry=symmetry, bind=bind, progress=progress)
