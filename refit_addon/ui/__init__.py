"""The add-on's UI: properties, operators, panels and preferences, registered in one place.

Each module ends in a ``CLASSES`` list; registration order is properties first (operators and
panels refer to them), unregistration the reverse.
"""

import bpy

from . import ops, panel, prefs, props

CLASSES = [*props.CLASSES, *ops.CLASSES, *panel.CLASSES, *prefs.CLASSES]


def register() -> None:
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    props.register_pointers()


def unregister() -> None:
    props.unregister_pointers()
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
