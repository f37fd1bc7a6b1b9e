"""The ReFit tab of the 3D Viewport sidebar. Panels only draw: they copy scene settings into
operator properties and call operators; every decision lives in the operators and the API."""

from __future__ import annotations

from bpy.types import Panel, UIList


def _armature(context):
    obj = context.active_object
    return obj if obj is not None and obj.type == 'ARMATURE' else None


def draw_missing_dependencies(layout, missing: list[str]) -> None:
    """The box that says which engine packages are missing and how to get them: Install
    Dependencies for the plain zip, a reinstall for a platform zip (it carries them)."""
    from ..blender import deps

    box = layout.box()
    box.alert = True
    box.label(text="ReFit needs packages that are not installed:", icon='ERROR')
    box.alert = False
    box.label(text=", ".join(missing))
    if deps.bundled():
        box.label(text="They come with ReFit's zip for this platform: remove ReFit and install it again")
    else:
        box.operator("refit.install_dependencies", icon='IMPORT')


def draw_readings(layout, edits, active: int) -> None:
    """Under the list: a warning for each enabled instruction ReFit does not know, and how it
    read the selected one."""
    for i, edit in enumerate(edits):
        if edit.enabled and edit.text.strip() and not edit.known:
            box = layout.box()
            box.alert = True
            box.label(text=f"ReFit does not know '{edit.text.strip()}' (frames {edit.first}-{edit.last})",
                      icon='ERROR')
            box.alert = False
            box.label(text=f"Closest: {edit.closest}. Rephrase it; Edit Motion still runs it")
        elif edit.enabled and edit.caution:
            box = layout.box()
            _info_lines(box, edit.caution)
    if 0 <= active < len(edits) and edits[active].understood and edits[active].known:
        _info_lines(layout, edits[active].understood)     # "read as ..." makes it long


class REFIT_UL_edits(UIList):
    """Edits: enabled, instruction, frame range."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        row = layout.row(align=True)
        row.prop(item, "enabled", text="")
        row.prop(item, "text", text="", icon='NONE' if item.known else 'ERROR')
        sub = row.row(align=True)
        sub.scale_x = 0.45
        sub.prop(item, "first", text="")
        sub.prop(item, "last", text="")


class REFIT_UL_history(UIList):
    """Results: action, instructions, time, fit error."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        obj = data.id_data
        shown = obj.animation_data is not None and item.action is not None and obj.animation_data.action == item.action
        row = layout.row(align=True)
        row.label(text=item.action.name if item.action else "(deleted)", icon='HIDE_OFF' if shown else 'ACTION')
        row.label(text=item.summary)
        row.label(text=f"{item.created[-5:]}  {item.fit_error_cm:.1f} cm")


class REFIT_PT_main(Panel):
    bl_idname = "REFIT_PT_main"
    bl_label = "ReFit"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "ReFit"

    def draw(self, context):
        from ..blender import deps

        layout = self.layout
        missing = deps.missing(edit=True)
        if missing:
            draw_missing_dependencies(layout, missing)
        obj = _armature(context)
        if obj is None:
            layout.label(text="Select an armature with an action", icon='ARMATURE_DATA')
            return
        settings, scene_settings = obj.refit, context.scene.refit
        col = layout.column(align=True)
        col.label(text=obj.name, icon='ARMATURE_DATA')
        if obj.animation_data:
            col.prop(obj.animation_data, "action", text="Showing")
        col.prop(settings, "source_action", text="Source")

        layout.label(text="Edits")
        row = layout.row()
        row.template_list("REFIT_UL_edits", "", settings, "edits", settings, "edit_index", rows=3)
        side = row.column(align=True)
        side.operator("refit.edit_add", icon='ADD', text="")
        side.operator("refit.edit_remove", icon='REMOVE', text="")
        draw_readings(layout, settings.edits, settings.edit_index)

        col = layout.column(align=True)
        col.prop(scene_settings, "guidance")
        col.prop(scene_settings, "seed")
        col.prop(scene_settings, "foot_lock")
        col.prop(scene_settings, "keep_other_parts")
        col.prop(scene_settings, "continue_path")
        col.prop(scene_settings, "allow_travel")
        col.prop(scene_settings, "style_pace")
        layout.row().prop(scene_settings, "sampler", expand=True)
        layout.prop(scene_settings, "replace_last")

        job = context.window_manager.refit_job
        if job.running:
            layout.progress(factor=job.progress, type='BAR', text=f"{job.status} (Esc to cancel)")
            return
        row = layout.row(align=True)
        row.scale_y = 1.4
        for text, refit_only in (("Edit Motion", False), ("Re-fit Only", True)):
            op = row.operator("refit.edit_motion", text=text, icon='ARMATURE_DATA' if refit_only else 'PLAY')
            op.seed, op.guidance, op.sampler = scene_settings.seed, scene_settings.guidance, scene_settings.sampler
            op.foot_lock, op.keep_other_parts = scene_settings.foot_lock, scene_settings.keep_other_parts
            op.continue_path, op.allow_travel = scene_settings.continue_path, scene_settings.allow_travel
            op.style_pace = scene_settings.style_pace
            op.replace_last = scene_settings.replace_last and not refit_only
            op.refit_only = refit_only


class REFIT_PT_results(Panel):
    bl_idname = "REFIT_PT_results"
    bl_label = "Results"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "ReFit"
    bl_parent_id = "REFIT_PT_main"

    @classmethod
    def poll(cls, context):
        return _armature(context) is not None

    def draw(self, context):
        layout = self.layout
        settings = _armature(context).refit
        layout.template_list("REFIT_UL_history", "", settings, "history", settings, "history_index", rows=3)
        row = layout.row(align=True)
        row.operator("refit.show_action", text="Show", icon='HIDE_OFF').index = -1
        row.operator("refit.compare", icon='ARROW_LEFTRIGHT')
        row = layout.row(align=True)
        row.operator("refit.show_action", text="Show Source", icon='LOOP_BACK').source = True
        row.operator("refit.refine", icon='MODIFIER')
        row.operator("refit.delete_result", text="", icon='TRASH').index = -1
        layout.operator("refit.clear_results", icon='X')


class REFIT_PT_rig_map(Panel):
    bl_idname = "REFIT_PT_rig_map"
    bl_label = "Rig Map"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "ReFit"
    bl_parent_id = "REFIT_PT_main"
    bl_options = {'DEFAULT_CLOSED'}

    @classmethod
    def poll(cls, context):
        return _armature(context) is not None

    def draw(self, context):
        layout = self.layout
        obj = _armature(context)
        settings = obj.refit
        row = layout.row(align=True)
        row.label(text=f"Scheme: {settings.rig_scheme or 'auto-detected at each edit'}")
        row.operator("refit.detect_rig_map", text="Detect", icon='VIEWZOOM')
        if settings.rig_error:
            box = layout.box()
            box.alert = True
            for line in _wrap(settings.rig_error, 60):
                box.label(text=line)
        if settings.rig_synthesized:
            layout.label(text=f"Synthesized: {settings.rig_synthesized}")
        if not settings.rig_bones:
            return
        col = layout.column(align=True)
        for slot in settings.rig_bones:
            row = col.row(align=True)
            row.alert = slot.required and not slot.bone        # what Detect could not match
            row.prop_search(slot, "bone", obj.data, "bones", text=slot.name)
        row = layout.row(align=True)
        row.operator("refit.use_custom_rig_map", icon='CHECKMARK')
        row.operator("refit.clear_rig_map", icon='FILE_REFRESH')


def _info_lines(layout, text: str, width: int = 70) -> None:
    """``text`` wrapped to the panel, the info icon on its first line."""
    for i, line in enumerate(_wrap(text, width)):
        layout.label(text=line, icon='INFO' if i == 0 else 'BLANK1')


def _wrap(text: str, width: int) -> list[str]:
    import textwrap

    return textwrap.wrap(text, width) or [""]


CLASSES = [REFIT_UL_edits, REFIT_UL_history, REFIT_PT_main, REFIT_PT_results, REFIT_PT_rig_map]



