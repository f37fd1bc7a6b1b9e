"""The add-on's own name, a leaf module everything else may import.

Blender renames an extension's package to ``bl_ext.<repo>.<id>``; preferences and the user
folder are keyed by that root, which holds this package (``refit_addon``) one level down.
"""

_parent = __package__.rpartition(".")[0]
#: ``bl_ext.user_default.refit`` when installed as an extension, else this package's own name.
ADDON_PACKAGE = _parent if _parent.startswith("bl_ext.") else __package__
