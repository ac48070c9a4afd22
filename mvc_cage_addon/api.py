"""Python API for scripts: bind, unbind and inspect bindings (needs bpy and the add-on registered).

    from mvc_cage_addon import api
    info = api.bind(target, cage)       # dict, raises api.BindError with a message
    api.unbind(target)
    api.binding_info(target)            # dict or None
"""

from .blender.bind_job import BindError
from .blender.bind_job import bind as _bind
from .blender.bind_job import unbind as _unbind
from .blender.live_update import binding_info

__all__ = ["bind", "unbind", "binding_info", "BindError"]


def bind(target, cage, *, allow_open: bool = False, memory_limit: int | None = None,
         progress=None) -> dict:
    """Bind mesh object target to mesh object cage; returns binding_info(target)."""
    target.mvc_cage.allow_open = allow_open
    return _bind(target, cage, allow_open=allow_open, memory_limit=memory_limit,
                 progress=progress)


def unbind(target) -> bool:
    """Remove target's binding; True when there was one."""
    return _unbind(target)
