"""ReFit's operators: thin wrappers over ``refit_addon.api`` and the dependency installer.

Every operator is scriptable with explicit arguments (the panel copies scene settings into
them) and reports failures with ``self.report({'ERROR'}, ...)`` + CANCELLED, which makes
``bpy.ops.refit.*`` raise RuntimeError in scripts.

Edit Motion runs off the UI thread when Blender has a UI: the armature is read on the main
thread, a worker thread runs only the bpy-free engine and fit on those arrays, and a modal
timer polls it and writes the result on the main thread. Esc cancels (nothing is written).
Headless (``bpy.app.background``) every operator runs synchronously in ``execute``.
"""

from __future__ import annotations

import threading
import time
import traceback

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy.types import Operator

from ..core.options import MAX_GUIDANCE
from .props import DEFAULTS, SAMPLERS


def _user_errors():
    """Errors a user can act on (reported); anything else is a bug and keeps its traceback."""
    from ..blender.deps import MissingDependencyError

    return (ValueError, MissingDependencyError)


def _armature(context, name: str = ""):
    """The named object, else the active object; ValueError when that is not an armature."""
    obj = bpy.data.objects.get(name) if name else context.active_object
    if obj is None:
        raise ValueError(f"there is no object named {name!r}" if name else "select an armature")
    if obj.type != 'ARMATURE':
        raise ValueError(f"ReFit edits an armature, but {obj.name!r} is a {obj.type.lower()}")
    return obj


def _current_action(obj):
    return obj.animation_data.action if obj and obj.animation_data else None


def _redraw(context, kinds=('VIEW_3D', 'PREFERENCES')) -> None:
    for window in context.window_manager.windows:
        for area in window.screen.areas:
            if area.type in kinds:
                area.tag_redraw()


def bone_map_of(settings) -> dict[str, str] | None:
    """The stored rig map (keypoint -> bone) when the user set one, else None (auto-detect)."""
    if settings.rig_scheme != "Custom":
        return None
    return {slot.name: slot.bone for slot in settings.rig_bones if slot.bone}


def chain_summary(chain: list) -> str:
    """Every generation's edits, oldest first: "10-20: raise the right arm -> 30-60: walk like an old man"."""
    return " -> ".join("; ".join(f"{a}-{b}: {t}" for a, b, t in edits) or "Re-fit (no edits)"
                       for edits in chain) or "Re-fit (no edits)"


def record_result(obj, result) -> None:
    """Add an edit result to the armature's history and select it."""
    settings = obj.refit
    if settings.source_action is None:
        settings.source_action = result.source
    item = settings.history.add()
    item.action = result.action
    item.source = result.source
    from ..api import lineage

    item.summary = chain_summary(lineage(result.action))
    item.created = time.strftime("%Y-%m-%d %H:%M")
    item.fit_error_cm = result.fit_error_cm
    settings.history_index = len(settings.history) - 1


class _ArmatureOperator:
    """An operator on one armature: ``run(context, obj)``; user errors become reports."""

    armature: StringProperty(name="Armature", description="Armature object name; empty: the active object",
                             options={'SKIP_SAVE'})

    def execute(self, context):
        try:
            return self.run(context, _armature(context, self.armature))
        except _user_errors() as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}


class REFIT_OT_edit_motion(_ArmatureOperator, Operator):
    """Edit the source motion with every enabled instruction, as one time-variant edit"""

    bl_idname = "refit.edit_motion"
    bl_label = "Edit Motion"
    bl_options = {'REGISTER', 'UNDO'}

    seed: IntProperty(name="Seed", default=DEFAULTS.seed, min=0)
    guidance: FloatProperty(name="Guidance", default=DEFAULTS.guidance, min=0.0, max=MAX_GUIDANCE)
    sampler: EnumProperty(name="Sampler", items=SAMPLERS, default=SAMPLERS[0][0])
    foot_lock: BoolProperty(name="Foot Lock", default=DEFAULTS.foot_lock)
    keep_other_parts: BoolProperty(name="Keep Other Parts", default=DEFAULTS.keep_other_parts)
    continue_path: BoolProperty(name="Continue Path", default=DEFAULTS.continue_path)
    allow_travel: BoolProperty(name="Allow Travel", default=DEFAULTS.allow_travel)
    style_pace: BoolProperty(name="Style Sets the Pace", default=DEFAULTS.style_pace)
    replace_last: BoolProperty(name="Replace Last Result", default=False,
                               description="The new result takes the place (and the name) of the last result made "
                                           "from the same source, instead of adding another action")
    refit_only: BoolProperty(name="Re-fit Only", default=False,
                             description="Ignore the edits: re-fit the source to check the rig map and the fit")

    @classmethod
    def poll(cls, context):
        if context.window_manager.refit_job.running:
            cls.poll_message_set("ReFit is already editing a motion")
            return False
        return True

    def _prepare(self, obj):
        from .. import api

        settings = obj.refit
        edits = [] if self.refit_only else [(e.first, e.last, e.text) for e in settings.edits if e.enabled]
        if not self.refit_only and not edits and (settings.source_action or _current_action(obj)) is not None:
            raise ValueError("no edit is enabled: tick one in the list (or add one with +), or press "
                             "Re-fit Only to re-fit the source unchanged" if len(settings.edits) else
                             "there is no edit yet: add one with + and type an instruction, or press "
                             "Re-fit Only to re-fit the source unchanged")
        options = api.EditOptions(seed=self.seed, sampler=self.sampler, guidance=self.guidance,
                                  foot_lock=self.foot_lock, keep_other_parts=self.keep_other_parts,
                                  continue_path=self.continue_path, allow_travel=self.allow_travel,
                                  style_pace=self.style_pace)
        return api.prepare_edit(obj, edits, options,
                                bone_map=bone_map_of(settings),
                                action=settings.source_action or _current_action(obj))

    def _done(self, context, job):
        result = job.finish()
        obj = bpy.data.objects[job.object_name]
        replaced = replace_last_result(obj, result) if self.replace_last else None
        record_result(obj, result)
        self.report({'INFO'}, f"ReFit: {result.action.name} (fit error {result.fit_error_cm:.2f} cm)"
                    + (", replacing the last result" if replaced else ""))
        others = sorted(o.name for o in getattr(context, "selected_objects", ()) or ()
                        if o.type == 'ARMATURE' and o.name != job.object_name)
        if others:
            self.report({'WARNING'}, f"ReFit edited only the active armature {job.object_name!r}; also selected "
                                     f"and not edited: {', '.join(others)}")
        for note in result.notes:
            self.report({'INFO'}, f"ReFit: {note}")
        for warning in result.warnings:
            self.report({'WARNING'}, f"ReFit: {warning}")
        return {'FINISHED'}

    def run(self, context, obj):
        job = self._prepare(obj)
        job.solve()
        return self._done(context, job)

    def invoke(self, context, event):
        if bpy.app.background:
            return self.execute(context)
        try:
            self._job = self._prepare(_armature(context, self.armature))
        except _user_errors() as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        self._error = None
        self._thread = threading.Thread(target=self._solve, name="ReFit edit", daemon=True)
        self._thread.start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.modal_handler_add(self)
        state = wm.refit_job
        state.running, state.progress, state.status = True, 0.0, "Starting"
        context.workspace.status_text_set("ReFit is editing the motion... Esc to cancel")
        return {'RUNNING_MODAL'}

    def _solve(self):
        """Worker thread: arrays only, never bpy."""
        from ..api import Cancelled

        try:
            self._job.solve()
        except Cancelled:
            pass
        except BaseException as err:  # handed to the main thread, which reports it
            self._error = err

    def _end(self, context):
        context.window_manager.event_timer_remove(self._timer)
        state = context.window_manager.refit_job
        state.running, state.progress, state.status = False, 0.0, ""
        context.workspace.status_text_set(None)
        _redraw(context)

    def cancel(self, context):
        """Blender ends the operator (a file is loaded, the window closes): stop and change nothing."""
        self._job.cancel()
        self._end(context)

    def modal(self, context, event):
        state = context.window_manager.refit_job
        if event.type == 'ESC' and event.value == 'PRESS':
            # The worker stops at its next step (an engine window, a fit step); "cancelled" is
            # said once it has, and nothing it made is written.
            self._job.cancel()
            state.status = "Cancelling"
            _redraw(context, ('VIEW_3D',))
            return {'RUNNING_MODAL'}
        if event.type != 'TIMER':  # any timer: polling more often is harmless
            return {'PASS_THROUGH'}
        if not self._job.cancelled:
            state.progress, state.status = self._job.progress
        _redraw(context, ('VIEW_3D',))
        if self._thread.is_alive():
            return {'PASS_THROUGH'}
        self._end(context)
        if self._job.cancelled:
            self.report({'WARNING'}, "ReFit edit cancelled: nothing was changed")
            return {'CANCELLED'}
        try:
            if self._error is not None:
                raise self._error
            return self._done(context, self._job)
        except _user_errors() as err:
            self.report({'ERROR'}, str(err))
        except Exception as err:  # a bug: show it and keep the traceback in the console
            traceback.print_exception(err)
            self.report({'ERROR'}, f"ReFit failed ({type(err).__name__}): {err}")
        return {'CANCELLED'}


class REFIT_OT_edit_add(_ArmatureOperator, Operator):
    """Add an edit over the preview range (or the scene range), within the source action"""

    bl_idname = "refit.edit_add"
    bl_label = "Add Edit"
    bl_options = {'REGISTER', 'UNDO'}

    text: StringProperty(name="Instruction", default="")

    def run(self, context, obj):
        from ..api import action_frame_range

        first, last = new_edit_range(context.scene, obj.refit.edits, obj.refit.source_action or _current_action(obj),
                                     action_frame_range)
        edit = obj.refit.edits.add()
        edit.first, edit.last, edit.text = first, last, self.text
        obj.refit.edit_index = len(obj.refit.edits) - 1
        return {'FINISHED'}


def new_edit_range(scene, edits, source, frame_range_of) -> tuple[int, int]:
    """The frames a new row gets, never frames another row has: the preview range (or the
    scene's) within the source action (the action's own range where it misses it); if a row
    has some of those, the frames after the last row; else the first frames no row has.
    ValueError when every frame has a row."""
    if scene.use_preview_range:
        first, last = scene.frame_preview_start, scene.frame_preview_end
    else:
        first, last = scene.frame_start, scene.frame_end
    lo, hi = frame_range_of(source) if source is not None else (min(first, last), max(first, last))
    first, last = max(first, lo), min(last, hi)
    if first > last:                      # the range misses the action: use the action's
        first, last = lo, hi
    rows = sorted((e.first, e.last) for e in edits)
    if not any(a <= last and first <= b for a, b in rows):
        return first, last
    after = max(b for _, b in rows)
    if after < hi:
        return after + 1, last if last > after else hi
    start = lo
    for a, b in rows:                     # the first gap between rows
        if a > start:
            return start, a - 1
        start = max(start, b + 1)
    raise ValueError("every frame of the action already has an edit row: shorten or remove one first")


class REFIT_OT_edit_remove(_ArmatureOperator, Operator):
    """Remove the selected edit"""

    bl_idname = "refit.edit_remove"
    bl_label = "Remove Edit"
    bl_options = {'REGISTER', 'UNDO'}

    index: IntProperty(name="Index", default=-1, description="Edit to remove; -1: the selected one")

    def run(self, context, obj):
        settings = obj.refit
        index = settings.edit_index if self.index < 0 else self.index
        if not 0 <= index < len(settings.edits):
            self.report({'ERROR'}, "no edit to remove")
            return {'CANCELLED'}
        settings.edits.remove(index)
        settings.edit_index = min(index, len(settings.edits) - 1)
        return {'FINISHED'}


def _result_index(settings, index: int) -> int:
    return settings.history_index if index < 0 else index


class REFIT_OT_show_action(_ArmatureOperator, Operator):
    """Assign a result from the history (or the source) to the armature"""

    bl_idname = "refit.show_action"
    bl_label = "Show"
    bl_options = {'REGISTER', 'UNDO'}

    index: IntProperty(name="Index", default=-1, description="History entry; -1: the selected one")
    source: BoolProperty(name="Source", default=False,
                         description="Show the original action instead (the first source of the chain)")

    def run(self, context, obj):
        from ..api import original_action
        from ..blender import compat

        settings = obj.refit
        if self.source:   # the original: the root of the chain, however often it was refined
            action = original_action(settings.source_action)
            if action is None:   # nothing edited yet: what is shown is the source
                self.report({'INFO'}, "ReFit: nothing has been edited yet; the action shown is the source")
                return {'CANCELLED'}
        else:
            index = _result_index(settings, self.index)
            action = settings.history[index].action if 0 <= index < len(settings.history) else None
        if action is None:
            self.report({'ERROR'}, "nothing to show: the action was deleted or there is no result yet")
            return {'CANCELLED'}
        compat.assign_action(obj, action, compat.slot_identifier(obj))
        return {'FINISHED'}


class REFIT_OT_compare(_ArmatureOperator, Operator):
    """Switch between the selected result and its source"""

    bl_idname = "refit.compare"
    bl_label = "Compare with Source"
    bl_options = {'REGISTER', 'UNDO'}

    def run(self, context, obj):
        from ..blender import compat

        settings = obj.refit
        index = settings.history_index
        if not 0 <= index < len(settings.history) or settings.history[index].action is None:
            self.report({'ERROR'}, "select a result in the history first")
            return {'CANCELLED'}
        item = settings.history[index]
        target = item.source if _current_action(obj) == item.action else item.action
        if target is None:
            self.report({'ERROR'}, "the source of this result was deleted")
            return {'CANCELLED'}
        compat.assign_action(obj, target, compat.slot_identifier(obj))
        return {'FINISHED'}


class REFIT_OT_refine(_ArmatureOperator, Operator):
    """Make the assigned action (a result) the new source, to edit it further"""

    bl_idname = "refit.refine"
    bl_label = "Refine"
    bl_options = {'REGISTER', 'UNDO'}

    def run(self, context, obj):
        action = _current_action(obj)
        if action is None:
            self.report({'ERROR'}, f"armature {obj.name!r} has no action")
            return {'CANCELLED'}
        obj.refit.source_action = action
        self.report({'INFO'}, f"ReFit: {action.name} is the new source")
        return {'FINISHED'}


def _children(action) -> list:
    """Actions made from ``action`` (their ``refit_source``)."""
    return [a for a in bpy.data.actions if a is not action and a.get("refit_source") == action]


def _in_use(settings, action) -> bool:
    """The current source, or a result others were made from: not deleted in passing."""
    return action is not None and (action == settings.source_action or bool(_children(action)))


def replace_last_result(obj, result) -> str | None:
    """Delete the newest history entry made from ``result``'s source (unless it is a source
    itself, or a parent of others) and give ``result``'s action its name; -> that name."""
    settings = obj.refit
    if not len(settings.history):
        return None
    index = len(settings.history) - 1
    last = settings.history[index]
    action = last.action
    if action is None or last.source != result.source or action == result.action or _in_use(settings, action):
        return None
    name = action.name
    delete_result(obj, index)
    result.action.name = name
    return name


def delete_result(obj, index: int) -> str:
    """Remove history entry ``index`` and its action; results made from it are re-pointed at its
    source, so their lineage survives. -> the deleted action's name. ValueError when it is the
    current source."""
    from ..blender import compat

    settings = obj.refit
    item = settings.history[index]
    action, source = item.action, item.source
    if action is not None and action == settings.source_action:
        raise ValueError(f"{action.name} is the current source; make another action the source first")
    name = action.name if action is not None else "(deleted)"
    if action is not None:
        if _current_action(obj) == action:
            compat.assign_action(obj, source or settings.source_action, compat.slot_identifier(obj))
        for child in _children(action):
            child["refit_source"] = source
        for entry in settings.history:
            if entry.source == action:
                entry.source = source
    settings.history.remove(index)
    settings.history_index = min(index, len(settings.history) - 1)
    if action is not None:
        bpy.data.actions.remove(action)
    return name


class REFIT_OT_delete_result(_ArmatureOperator, Operator):
    """Delete a result: its history entry and its action (results made from it keep their lineage)"""

    bl_idname = "refit.delete_result"
    bl_label = "Delete Result"
    bl_options = {'REGISTER', 'UNDO'}

    index: IntProperty(name="Index", default=-1, description="History entry; -1: the selected one")
    force: BoolProperty(name="Delete a Parent", default=False, options={'SKIP_SAVE'},
                        description="Delete it even though other results were made from it")

    def invoke(self, context, event):
        try:
            obj = _armature(context, self.armature)
        except ValueError as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        index = _result_index(obj.refit, self.index)
        action = obj.refit.history[index].action if 0 <= index < len(obj.refit.history) else None
        children = _children(action) if action is not None else []
        if children and not self.force:
            self.force = True
            names = ", ".join(a.name for a in children)
            return context.window_manager.invoke_confirm(
                self, event, title=f"Delete {action.name}?", message=f"Results were made from it: {names}",
                confirm_text="Delete")
        return self.execute(context)

    def run(self, context, obj):
        settings = obj.refit
        index = _result_index(settings, self.index)
        if not 0 <= index < len(settings.history):
            self.report({'ERROR'}, "no result to delete")
            return {'CANCELLED'}
        action = settings.history[index].action
        children = _children(action) if action is not None else []
        if children and not self.force:
            self.report({'ERROR'}, f"{action.name} is the source of {', '.join(a.name for a in children)}: "
                                   "confirm to delete it (force=True in a script); they then point at its source")
            return {'CANCELLED'}
        name = delete_result(obj, index)
        self.report({'INFO'}, f"ReFit: deleted {name}")
        return {'FINISHED'}


class REFIT_OT_clear_results(_ArmatureOperator, Operator):
    """Delete every result of this armature that is neither the current source nor one other results were made from"""

    bl_idname = "refit.clear_results"
    bl_label = "Clear Results"
    bl_options = {'REGISTER', 'UNDO'}

    def run(self, context, obj):
        settings = obj.refit
        kept, deleted = [], []
        for index in reversed(range(len(settings.history))):
            action = settings.history[index].action
            if _in_use(settings, action):
                kept.append(action.name)
                continue
            deleted.append(delete_result(obj, index))
        self.report({'INFO'}, f"ReFit: deleted {len(deleted)} result(s)"
                    + (f"; kept {', '.join(sorted(kept))} (a source)" if kept else ""))
        return {'FINISHED'}


class REFIT_OT_detect_rig_map(_ArmatureOperator, Operator):
    """Detect which bone stands for each of ReFit's 28 keypoints"""

    bl_idname = "refit.detect_rig_map"
    bl_label = "Detect Rig Map"
    bl_options = {'REGISTER', 'UNDO'}

    def run(self, context, obj):
        from .. import api
        from ..core.keypoints import KEYPOINT_NAMES
        from ..core.rigmaps import REQUIRED

        settings = obj.refit
        try:
            rig_map = api.detect_rig(obj)
        except _user_errors() as err:   # keep what matched: only the missing slots are left to set
            partial = getattr(err, "partial", None)
            scheme, synthesized, error = "Custom", "", str(err)
            bones = dict(partial.bones) if partial is not None else {}
        else:
            scheme, synthesized, error, bones = rig_map.scheme, ", ".join(rig_map.missing), "", rig_map.bones
        settings.rig_bones.clear()
        for name in KEYPOINT_NAMES:
            slot = settings.rig_bones.add()
            slot.name, slot.bone, slot.required = name, bones.get(name, ""), name in REQUIRED
        # After the slots: setting a bone marks the map as hand-made.
        settings.rig_scheme, settings.rig_synthesized, settings.rig_error = scheme, synthesized, error
        if error:
            self.report({'WARNING'}, error)
        return {'FINISHED'}


class REFIT_OT_use_custom_rig_map(_ArmatureOperator, Operator):
    """Use the bones set below as the rig map (instead of auto-detection) and check them"""

    bl_idname = "refit.use_custom_rig_map"
    bl_label = "Check Rig Map"
    bl_options = {'REGISTER', 'UNDO'}

    def run(self, context, obj):
        from .. import api

        settings = obj.refit
        settings.rig_scheme = "Custom"
        try:
            rig_map = api.detect_rig(obj, bone_map_of(settings))
        except _user_errors() as err:
            settings.rig_error = str(err)
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        settings.rig_error = ""
        settings.rig_synthesized = ", ".join(rig_map.missing)
        return {'FINISHED'}


class REFIT_OT_clear_rig_map(_ArmatureOperator, Operator):
    """Forget the stored rig map: edits detect the bones from their names again"""

    bl_idname = "refit.clear_rig_map"
    bl_label = "Auto-Detect"
    bl_options = {'REGISTER', 'UNDO'}

    def run(self, context, obj):
        settings = obj.refit
        settings.rig_bones.clear()
        settings.rig_scheme = settings.rig_synthesized = settings.rig_error = ""
        return {'FINISHED'}


class REFIT_OT_install_dependencies(Operator):
    """Install torch and the engine's other packages into ReFit's own user folder (no admin rights)"""

    bl_idname = "refit.install_dependencies"
    bl_label = "Install Dependencies"

    @classmethod
    def poll(cls, context):
        from ..blender import deps

        return not context.window_manager.refit_job.installing and not deps.bundled()

    def _installer(self):
        from ..addon import ADDON_PACKAGE
        from ..blender import deps

        return deps.Installer(deps.deps_dir(ADDON_PACKAGE))

    def _finish(self, context, installer):
        from ..blender import deps

        state = context.window_manager.refit_job
        state.installing, state.install_status = False, installer.status
        if installer.returncode != 0:
            self.report({'ERROR'}, installer.status)
            return {'CANCELLED'}
        deps.add_to_path(installer.target)
        self.report({'INFO'}, f"ReFit: dependencies installed into {installer.target}")
        return {'FINISHED'}

    def execute(self, context):
        if not bpy.app.online_access:
            self.report({'ERROR'}, "Blender is offline: enable Preferences > System > Network > "
                                   "Allow Online Access to download ReFit's dependencies")
            return {'CANCELLED'}
        try:
            installer = self._installer()
        except _user_errors() as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        installer.start().wait()
        return self._finish(context, installer)

    def invoke(self, context, event):
        if bpy.app.background or not bpy.app.online_access:
            return self.execute(context)
        try:
            self._install = self._installer().start()
        except _user_errors() as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        wm = context.window_manager
        wm.refit_job.installing, wm.refit_job.install_status = True, "Starting pip..."
        self._timer = wm.event_timer_add(0.5, window=context.window)
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def cancel(self, context):
        self._install.cancel()
        context.window_manager.event_timer_remove(self._timer)
        context.window_manager.refit_job.installing = False

    def modal(self, context, event):
        if event.type != 'TIMER':  # any timer: polling more often is harmless
            return {'PASS_THROUGH'}
        context.window_manager.refit_job.install_status = self._install.status
        _redraw(context)
        if not self._install.done:
            return {'PASS_THROUGH'}
        context.window_manager.event_timer_remove(self._timer)
        return self._finish(context, self._install)


class REFIT_OT_use_external_python(Operator):
    """Borrow the site-packages of another Python (same version as Blender's) that has torch"""

    bl_idname = "refit.use_external_python"
    bl_label = "Use External Python"

    executable: StringProperty(name="Python", subtype='FILE_PATH',
                               description="Interpreter path; empty: the one set in ReFit's preferences")

    def execute(self, context):
        from ..addon import ADDON_PACKAGE
        from ..blender import deps

        prefs = context.preferences.addons[ADDON_PACKAGE].preferences
        executable = bpy.path.abspath(self.executable or prefs.external_python)
        try:
            python = deps.use_external_python(executable)
        except ValueError as err:
            prefs.external_status = str(err)
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        prefs.external_python = python.executable
        prefs.external_status = python.describe()
        self.report({'INFO'}, "ReFit: " + prefs.external_status)
        return {'FINISHED'}


CLASSES = [
    REFIT_OT_edit_motion, REFIT_OT_edit_add, REFIT_OT_edit_remove, REFIT_OT_show_action,
    REFIT_OT_compare, REFIT_OT_refine, REFIT_OT_delete_result, REFIT_OT_clear_results, REFIT_OT_detect_rig_map,
    REFIT_OT_use_custom_rig_map, REFIT_OT_clear_rig_map, REFIT_OT_install_dependencies,
    REFIT_OT_use_external_python,
]
