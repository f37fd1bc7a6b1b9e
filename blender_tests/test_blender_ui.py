"""The panels and preferences draw without errors, and only name real properties and operators.

Headless Blender has no window to draw into, so the draw functions run on a recording layout
that checks every property, search collection, UI list and operator property they name
against Blender's RNA, the way a real UILayout would refuse them.
"""

from __future__ import annotations

import types

import bpy
import pytest

from helpers import EXTENSION_MODULE


def _rna(data):
    return getattr(data, "_real", data).bl_rna


class OperatorProps:
    def __init__(self, idname):
        module, name = idname.split(".")
        self.__dict__["_props"] = getattr(getattr(bpy.ops, module), name).get_rna_type().properties

    def __setattr__(self, name, value):
        assert name in self._props, f"operator has no property {name!r}"


class RecordingLayout:
    def __init__(self, log):
        self.__dict__["log"] = log

    def __setattr__(self, name, value):
        assert name in ("alert", "scale_x", "scale_y", "enabled", "active", "use_property_split"), name

    def _child(self, *args, **kwargs):
        return RecordingLayout(self.log)

    row = column = box = split = _child

    def label(self, text="", icon='NONE', **kwargs):
        self.log.append(("label", text))

    def prop(self, data, prop, **kwargs):
        assert prop in _rna(data).properties, f"{type(data).__name__} has no property {prop!r}"
        self.log.append(("prop", prop))

    def prop_search(self, data, prop, search_data, search_prop, **kwargs):
        assert prop in _rna(data).properties
        assert search_prop in search_data.bl_rna.properties
        self.log.append(("prop_search", kwargs.get("text", prop)))

    def operator(self, idname, **kwargs):
        self.log.append(("operator", idname))
        return OperatorProps(idname)

    def progress(self, **kwargs):
        self.log.append(("progress", kwargs.get("text")))

    def template_list(self, listtype, list_id, dataptr, propname, active_dataptr, active_propname, **kwargs):
        ui_list = getattr(bpy.types, listtype)
        assert propname in dataptr.bl_rna.properties and active_propname in active_dataptr.bl_rna.properties
        for i, item in enumerate(getattr(dataptr, propname)):
            ui_list.draw_item(None, bpy.context, RecordingLayout(self.log), dataptr, item, 0, active_dataptr,
                              active_propname, i)
        self.log.append(("list", listtype))


def _draw(cls, obj=None, real=None):
    log = []
    context = types.SimpleNamespace(active_object=obj, scene=bpy.context.scene,
                                    window_manager=bpy.context.window_manager, preferences=bpy.context.preferences)
    panel = types.SimpleNamespace(layout=RecordingLayout(log), _real=real)
    if real is not None:
        panel = types.SimpleNamespace(layout=RecordingLayout(log), _real=real,
                                      **{k: getattr(real, k) for k in ("external_python", "external_status")})
    cls.draw(panel, context)
    return log


def test_panels_draw_a_full_setup(refit, walking_rig, stand_in_engine):
    obj = walking_rig
    edit = obj.refit.edits.add()
    edit.first, edit.last, edit.text = 5, 20, "raise the right arm"
    bpy.ops.refit.edit_motion()
    bpy.ops.refit.detect_rig_map()
    main = _draw(bpy.types.REFIT_PT_main, obj)
    assert ("list", "REFIT_UL_edits") in main and ("operator", "refit.edit_motion") in main
    assert ("prop", "foot_lock") in main and ("prop", "keep_other_parts") in main and ("prop", "continue_path") in main
    results = _draw(bpy.types.REFIT_PT_results, obj)
    assert ("list", "REFIT_UL_history") in results and ("label", "5-20: raise the right arm") in results
    rig = _draw(bpy.types.REFIT_PT_rig_map, obj)
    assert ("prop_search", "right_wrist") in rig and ("label", "Scheme: ReFit body") in rig


def test_panel_while_running_and_without_an_armature(refit, walking_rig):
    state = bpy.context.window_manager.refit_job
    state.running, state.progress, state.status = True, 0.4, "Editing the motion"
    try:
        log = _draw(bpy.types.REFIT_PT_main, walking_rig)
    finally:
        state.running = False
    assert ("progress", "Editing the motion (Esc to cancel)") in log
    assert ("operator", "refit.edit_motion") not in log
    assert ("label", "Select an armature with an action") in _draw(bpy.types.REFIT_PT_main, None)


def test_missing_dependencies_box_in_panel_and_preferences(refit, monkeypatch):
    monkeypatch.setattr(refit.deps, "missing", lambda edit=True: ["torch==2.13.0", "safetensors"])
    panel = _draw(bpy.types.REFIT_PT_main, None)
    assert ("label", "torch==2.13.0, safetensors") in panel
    assert ("operator", "refit.install_dependencies") in panel
    prefs = bpy.context.preferences.addons[EXTENSION_MODULE].preferences
    log = _draw(type(prefs), real=prefs)
    assert ("label", "torch==2.13.0, safetensors") in log and ("prop", "external_python") in log


@pytest.mark.parametrize("cls_name", ["REFIT_PT_results", "REFIT_PT_rig_map"])
def test_sub_panels_need_an_armature(refit, cls_name):
    context = types.SimpleNamespace(active_object=None)
    assert not getattr(bpy.types, cls_name).poll(context)


def test_the_panel_says_how_it_read_each_instruction(refit, walking_rig):
    """Typing an instruction reads it (the real engine): unknown text gets a warning under the
    list before any edit runs; a known one shows how it was understood."""
    edit = walking_rig.refit.edits.add()
    edit.first, edit.last = 5, 20
    edit.text = "DELETE ALL KEYFRAMES"
    assert not edit.known and edit.closest.startswith("'")
    log = _draw(bpy.types.REFIT_PT_main, walking_rig)
    assert ("label", "ReFit does not know 'DELETE ALL KEYFRAMES' (frames 5-20)") in log
    assert ("label", f"Closest: {edit.closest}. Rephrase it; Edit Motion still runs it") in log
    edit.text = "raise the right hand higher"
    assert edit.known and edit.understood.startswith("'raise the right hand higher': ")
    log = _draw(bpy.types.REFIT_PT_main, walking_rig)
    assert not any("does not know" in entry[1] for entry in log if entry[0] == "label")
    shown = " ".join(entry[1] for entry in log if entry[0] == "label" and entry[1] in edit.understood)
    assert shown == edit.understood and ", read as the arm higher, " in shown    # wrapped to the panel
    edit.text = "raise the right arm by 90 degrees"         # past the trained 45: said under the list
    assert edit.known and "learned this edit up to 45 degrees" in edit.caution
    log = _draw(bpy.types.REFIT_PT_main, walking_rig)
    assert any("asks for 90 degrees" in entry[1] for entry in log if entry[0] == "label")
