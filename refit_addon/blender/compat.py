"""The one place that knows how actions differ between Blender versions.

- 4.2 / 4.3: legacy actions, ``action.fcurves`` and ``action.groups``.
- 4.4+: slotted actions, F-curves live in ``action.layers[0].strips[0].channelbag(slot)``;
  one layer and one strip per action. 5.0 removed ``Action.fcurves``.

Callers name a slot by its identifier ("OBArmature"; None on legacy versions), which stays
the same in a copy of the action, and never branch on the Blender version themselves.
"""

from __future__ import annotations

import bpy

SLOTTED = bpy.app.version >= (4, 4, 0)


def slot_identifier(obj) -> str | None:
    """The identifier of the slot ``obj`` is animated through; None on legacy actions."""
    if not SLOTTED or obj.animation_data is None or obj.animation_data.action_slot is None:
        return None
    return obj.animation_data.action_slot.identifier


def fcurves(action, slot_id: str | None):
    """The F-curves of ``action`` that animate the slot ``slot_id`` (all of them on legacy actions)."""
    if not SLOTTED:
        return action.fcurves
    bag = _channelbag(action, slot_id, ensure=False)
    return () if bag is None else bag.fcurves


def new_fcurve(action, slot_id: str | None, data_path: str, index: int, group: str):
    """A new F-curve in ``action`` for ``slot_id``, placed in the named channel group."""
    if not SLOTTED:
        return action.fcurves.new(data_path, index=index, action_group=group)
    bag = _channelbag(action, slot_id, ensure=True)
    fcurve = bag.fcurves.new(data_path, index=index)
    fcurve.group = bag.groups.get(group) or bag.groups.new(group)
    return fcurve


def copy_action(action, name: str):
    """A full copy of ``action`` (every F-curve, group, slot and marker), renamed."""
    copy = action.copy()
    copy.name = name
    return copy


def assign_action(obj, action, slot_id: str | None = None) -> None:
    """Make ``action`` the object's active action, animating it through slot ``slot_id`` if given."""
    if obj.animation_data is None:
        obj.animation_data_create()
    obj.animation_data.action = action
    if not SLOTTED or action is None:
        return
    slot = _slot(action, slot_id) if slot_id else None
    if slot is None and obj.animation_data.action_slot is None:
        slot = next((s for s in action.slots if s.target_id_type == 'OBJECT'), None)
    if slot is not None:
        obj.animation_data.action_slot = slot


def new_object_action(obj, name: str):
    """A new empty action assigned to ``obj`` (with a slot for it on 4.4+), for scripts and tests."""
    action = bpy.data.actions.new(name)
    if SLOTTED:
        slot = action.slots.new(id_type='OBJECT', name=obj.name)
        assign_action(obj, action, slot.identifier)
    else:
        assign_action(obj, action)
    return action


def _slot(action, slot_id: str | None):
    return next((s for s in action.slots if s.identifier == slot_id), None)


def _channelbag(action, slot_id: str | None, *, ensure: bool):
    slot = _slot(action, slot_id)
    if slot is None:
        if not ensure:
            return None
        raise ValueError(f"action {action.name!r} has no slot {slot_id!r}")
    if not action.layers:
        if not ensure:
            return None
        action.layers.new("Layer")
    layer = action.layers[0]
    if not layer.strips:
        if not ensure:
            return None
        layer.strips.new(type='KEYFRAME')
    return layer.strips[0].channelbag(slot, ensure=ensure)
