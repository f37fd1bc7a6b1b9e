"""ReFit's preferences: the engine's packages (install, status, folder) and an optional external Python."""

from __future__ import annotations

from bpy.props import StringProperty
from bpy.types import AddonPreferences

from ..addon import ADDON_PACKAGE
from .panel import draw_missing_dependencies


class RefitPreferences(AddonPreferences):
    bl_idname = ADDON_PACKAGE

    external_python: StringProperty(
        name="External Python", subtype='FILE_PATH',
        description="A Python interpreter (same version as Blender's) whose packages ReFit may use, "
                    "e.g. a virtual environment that already has torch")
    external_status: StringProperty(name="External Python Status")

    def draw(self, context):
        from ..blender import deps

        layout = self.layout
        missing = deps.missing(edit=True)
        if missing:
            draw_missing_dependencies(layout, missing)
        elif deps.bundled():
            layout.label(text="The engine's packages came with this zip", icon='CHECKMARK')
            return
        else:
            layout.label(text="All engine packages are available", icon='CHECKMARK')
            layout.operator("refit.install_dependencies", text="Reinstall Dependencies", icon='IMPORT')
        if deps.bundled():
            return
        state = context.window_manager.refit_job
        if state.install_status:
            layout.label(text=state.install_status, icon='SORTTIME' if state.installing else 'INFO')
        col = layout.column(align=True)
        col.label(text=f"Installed into: {deps.deps_dir(ADDON_PACKAGE, create=False)}")
        col.label(text="Packages: " + ", ".join(deps.ENGINE_REQUIREMENTS))

        box = layout.box()
        box.label(text="External Python (optional)")
        row = box.row(align=True)
        row.prop(self, "external_python", text="")
        row.operator("refit.use_external_python", text="Use", icon='CHECKMARK')
        if self.external_status:
            box.label(text=self.external_status)


CLASSES = [RefitPreferences]
