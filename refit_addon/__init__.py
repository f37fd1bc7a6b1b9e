"""ReFit for Blender: edit character animation from text instructions (MotionReFit).

``register()`` is cheap and never needs torch: it registers the UI and puts the engine's
installed packages (the extension's user folder, an external Python) on ``sys.path``.
Missing packages are shown in the panel and the preferences, with an Install button.
Scripting API: ``refit_addon.api.edit_action``.
"""

from __future__ import annotations

from .addon import ADDON_PACKAGE


def _activate_dependencies() -> None:
    """Put installed engine packages on sys.path: the user folder, then an external Python's."""
    import bpy

    from .blender import deps

    deps.add_to_path(deps.deps_dir(ADDON_PACKAGE, create=False))
    addon = bpy.context.preferences.addons.get(ADDON_PACKAGE)
    prefs = addon.preferences if addon else None
    if prefs is not None and prefs.external_python:
        try:
            prefs.external_status = deps.use_external_python(bpy.path.abspath(prefs.external_python)).describe()
        except ValueError as err:
            prefs.external_status = str(err)


def register() -> None:
    from . import ui

    ui.register()
    _activate_dependencies()


def unregister() -> None:
    from . import ui

    ui.unregister()
