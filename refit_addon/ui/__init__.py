"""The add-on's UI: properties, operators, panels and preferences, registered in one place.

Each module ends in a ``CLASSES`` list; registration order is properties first (operators and
panels refer to them), unregistration the reverse.
"""

import bpy

from . import ops, panel, prefs, props

CLASSES = [*props.CLASSES, *ops.CLASSES, *panel.CLASSES, *prefs.CLASSES]


def register() -> None:
    """Register every class once: a second call (a script re-enabling the add-on) does nothing."""
    for cls in CLASSES:
        if not getattr(cls, "is_registered", False):
            bpy.utils.register_class(cls)
    props.register_pointers()


def unregister() -> None:
    """Unregister what is registered; a second call does nothing."""
    props.unregister_pointers()
    for cls in reversed(CLASSES):
        if getattr(cls, "is_registered", False):
            bpy.utils.unregister_class(cls)
