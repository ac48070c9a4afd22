# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The add-on's settings: property groups of a bound mesh, a cage and a handle, and preferences.

Each setting sits in the group of the object it describes: Object.mvc_cage on a mesh to bind
(binding, Cache Jacobians, distortion maps, the Fit Frames sequence), Object.mvc_rigidify on a
cage (the solver), Object.mvc_handle on a handle Empty.  Files saved before the bound mesh's
settings moved out of mvc_rigidify are brought up to date by versioning.py.
"""

import bpy

from . import distortion, memory, nodes

# Library overrides of a bound character may change these (a local carrier, a posed cage).
OVERRIDABLE = {"LIBRARY_OVERRIDABLE"}


def _is_cage_candidate(settings, obj) -> bool:
    return obj.type == "MESH" and obj != getattr(settings, "id_data", None)


def _update_modifier(settings, context) -> None:
    target = settings.id_data
    modifier = nodes.find_modifier(target)
    if modifier is None:
        return
    nodes.set_strength(modifier, settings.strength)
    nodes.set_mask(modifier, settings.vertex_group, settings.invert_mask)
    modifier.show_viewport = settings.show_viewport
    modifier.show_render = settings.show_render
    target.update_tag()


def _cage_changed(settings, context) -> None:
    # The live update compares the field with the bound cage: let it run.
    settings.id_data.update_tag()


def _distortion_switched(settings, context) -> None:
    # Switched on (or another colour map): the next update writes the maps at once.
    obj = settings.id_data
    distortion.forget(obj)
    if settings.distortion_color == "NONE" and obj.type == "MESH":
        distortion.remove_colors(obj.data)  # no colours left over from an earlier pose
    obj.update_tag()


def _is_mesh(_settings, obj) -> bool:
    return obj.type == "MESH"


DISTORTION_COLORS = (
    ("NONE", "None", "No colour attribute"),
    ("STRETCH", "Stretch", "mvc_stretch: white at 1 (a similarity), red at 3"),
    ("VOLUME", "Volume", "mvc_volume: blue at half the volume, white at 1, red at double, "
                         "black where inverted"),
    ("HESSIAN", "Hessian", "mvc_hessian times the cage size: white at 0 (affine), red at 4"),
)


class MVCCageSettings(bpy.types.PropertyGroup):
    """Object.mvc_cage, on a mesh to bind: its cage, the binding's options and its maps."""

    cage: bpy.props.PointerProperty(name="Cage", type=bpy.types.Object, poll=_is_cage_candidate,
                                    update=_cage_changed, override=OVERRIDABLE,
                                    description="Closed mesh that deforms this one")
    carrier: bpy.props.PointerProperty(
        name="Positions", type=bpy.types.Object, override=OVERRIDABLE,
        description="Faces-free mesh holding the deformed positions (managed by the add-on)")
    allow_open: bpy.props.BoolProperty(name="Allow Open Cage", default=False, override=OVERRIDABLE,
                                       description="Bind to a cage with holes (with a warning "
                                                   "saying how far its weights miss the mesh)")
    strength: bpy.props.FloatProperty(name="Strength", default=1.0, min=0.0, max=1.0,
                                      update=_update_modifier, override=OVERRIDABLE,
                                      description="How much of the cage's motion the mesh "
                                                  "follows")
    vertex_group: bpy.props.StringProperty(name="Vertex Group", update=_update_modifier,
                                           override=OVERRIDABLE,
                                           description="Only deform these vertices")
    invert_mask: bpy.props.BoolProperty(name="Invert", update=_update_modifier,
                                        override=OVERRIDABLE,
                                        description="Deform the vertices outside the group")
    show_viewport: bpy.props.BoolProperty(name="Viewport", default=True, update=_update_modifier,
                                          override=OVERRIDABLE,
                                          description="Deform in the viewport")
    show_render: bpy.props.BoolProperty(name="Render", default=True, update=_update_modifier,
                                        override=OVERRIDABLE, description="Deform in renders")
    cache_jacobians: bpy.props.BoolProperty(
        name="Cache Jacobians", default=False,
        description="Store the coordinates' gradients at this mesh's vertices with the binding "
                    "(N x V x 3 float32, for N vertices and a cage of V), so that distortion "
                    "maps follow the cage without re-evaluating them. Hessians are not cached "
                    "(three times as large): mvc_hessian is computed on request")
    distortion_maps: bpy.props.BoolProperty(
        name="Distortion Maps", default=False, update=_distortion_switched,
        description="Rewrite this mesh's attributes mvc_stretch, mvc_volume and mvc_hessian "
                    "whenever its cage changes (edits, frames, Rigidify, Fit)")
    distortion_color: bpy.props.EnumProperty(
        name="Colour Map", default="NONE", update=_distortion_switched, items=DISTORTION_COLORS,
        description="Write the colour attribute mvc_distortion_color from this map with the "
                    "distortion maps, for the viewport (Solid shading, Attribute colour)")
    fit_source: bpy.props.PointerProperty(
        name="Sequence", type=bpy.types.Object, poll=_is_mesh,
        description="The mesh sequence (or animated mesh with the same vertex count) that Fit "
                    "Frames fits the cage to, frame by frame")


class MovedSettings:
    """Where files saved before the settings moved keep the bound mesh's settings: hidden, read
    and cleared on loading by versioning.update_settings (same names, types and items)."""

    cache_jacobians: bpy.props.BoolProperty(options={"HIDDEN"})
    distortion_maps: bpy.props.BoolProperty(options={"HIDDEN"})
    distortion_color: bpy.props.EnumProperty(items=DISTORTION_COLORS, default="NONE",
                                             options={"HIDDEN"})
    fit_source: bpy.props.PointerProperty(type=bpy.types.Object, options={"HIDDEN"})


class MVCRigidifySettings(MovedSettings, bpy.types.PropertyGroup):
    """Object.mvc_rigidify, on a cage: solver options and the last solve's outcome."""

    sample_count: bpy.props.IntProperty(
        name="Samples", default=2000, min=50, max=50_000,
        description="Points inside the rest cage where smoothness and rigidity are measured")
    margin: bpy.props.FloatProperty(
        name="Margin", default=0.01, min=1e-4, max=0.45, precision=3,
        description="Samples keep at least this distance from the cage surface, in cage sizes")
    seed: bpy.props.IntProperty(name="Seed", default=0, min=0,
                                description="Random seed of the sample placement")
    smoothness: bpy.props.FloatProperty(
        name="Smoothness", default=1.0, min=0.0, soft_max=10.0,
        description="Weight of the Hessian energy: how affine the deformation stays")
    rigidity: bpy.props.FloatProperty(
        name="Rigidity", default=0.0, min=0.0, soft_max=10.0,
        description="Weight of the as-rigid-as-possible term: rotate parts instead of shearing")
    iterations: bpy.props.IntProperty(name="Iterations", default=10, min=1, max=500,
                                      description="Local/global steps of the rigidity term")
    use_selection: bpy.props.BoolProperty(
        name="Pin Selection", default=False,
        description="Pin the selected vertices instead of the vertex group 'mvc_pin'")
    keyframe: bpy.props.BoolProperty(
        name="Key Result", default=False,
        description="Keyframe the solved cage at the current frame, for animation")
    live: bpy.props.BoolProperty(
        name="Live", default=False,
        description="Re-solve whenever a handle or a pinned vertex moves, and on every frame "
                    "change (animated handles)")
    energy_before: bpy.props.FloatProperty(name="Energy Before")
    energy_after: bpy.props.FloatProperty(name="Energy After")
    message: bpy.props.StringProperty(name="Message")


class MVCHandleSettings(bpy.types.PropertyGroup):
    """Object.mvc_handle, on a handle Empty: its cage, rest frame and constraint kind."""

    cage: bpy.props.PointerProperty(name="Cage", type=bpy.types.Object,
                                    description="The cage this handle drives")
    use_point: bpy.props.BoolProperty(name="Position", default=True,
                                      description="The deformation takes the handle's rest "
                                                  "point to the handle's location")
    use_frame: bpy.props.BoolProperty(name="Rotation/Scale", default=False,
                                      description="The deformation's Jacobian at the handle "
                                                  "follows the handle's rotation and scale")
    weight: bpy.props.FloatProperty(name="Weight", default=0.0, min=0.0,
                                    description="0: a hard constraint; otherwise a soft one "
                                                "with this weight")
    # What was captured when the handle was added (or re-based): its point in the rest space,
    # the Jacobian there, and its frame (rest_frame: in the cage's local space then; handles of
    # earlier versions hold only rest_matrix, in world space).
    rest_location: bpy.props.FloatVectorProperty(name="Rest Location", size=3,
                                                 subtype="XYZ")
    rest_jacobian: bpy.props.FloatVectorProperty(size=9)
    rest_matrix: bpy.props.FloatVectorProperty(size=16)
    rest_frame: bpy.props.FloatVectorProperty(size=16)
    # binding.rest_key of the rest pose it was captured against ("" for earlier versions), and
    # the handle's name then (a copy has another name and the same rest point).
    rest_key: bpy.props.StringProperty()
    rest_owner: bpy.props.StringProperty()


class MVCCagePreferences(bpy.types.AddonPreferences):
    bl_idname = __package__.rsplit(".", 1)[0]

    memory_limit_mib: bpy.props.IntProperty(
        name="Bind Memory Limit (MiB)", default=memory.DEFAULT_LIMIT_MIB, min=16,
        description="Refuse binds whose estimated peak memory (the weights, their copy while "
                    "being stored, and the temporaries) is above this")

    def draw(self, context):
        self.layout.prop(self, "memory_limit_mib")


SYMMETRY_ITEMS = (
    ("NONE", "None", "No symmetry"),
    ("X", "X", "Mirror-symmetric across the active object's YZ plane"),
    ("Y", "Y", "Mirror-symmetric across the active object's XZ plane"),
    ("Z", "Z", "Mirror-symmetric across the active object's XY plane"),
)


class MVCGenerateSettings(bpy.types.PropertyGroup):
    """The Generate Cage box's settings (Scene.mvc_generate), passed to the operator."""

    vertex_count: bpy.props.IntProperty(
        name="Vertices", default=150, min=4, soft_max=1000,
        description="About this many cage vertices (100-300 suit posing by hand)")
    margin: bpy.props.FloatProperty(
        name="Margin", default=0.0, min=0.0, subtype="DISTANCE", precision=4,
        description="Least distance from every vertex to the cage surface (0: half a percent "
                    "of the meshes' size)")
    symmetry: bpy.props.EnumProperty(name="Symmetry", items=SYMMETRY_ITEMS, default="NONE")
    bind: bpy.props.BoolProperty(name="Bind after Generating", default=True,
                                 description="Bind the selected meshes to the new cage")


# (owner type, attribute, group): the pointers registered once the groups are.
POINTERS = (
    (bpy.types.Object, "mvc_cage", MVCCageSettings, OVERRIDABLE),
    (bpy.types.Object, "mvc_rigidify", MVCRigidifySettings, set()),
    (bpy.types.Object, "mvc_handle", MVCHandleSettings, set()),
    (bpy.types.Scene, "mvc_generate", MVCGenerateSettings, set()),
)
