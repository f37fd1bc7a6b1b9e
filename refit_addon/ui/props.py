"""ReFit's stored settings: per armature (``Object.refit``), per scene (``Scene.refit``), and
the running job's progress (``WindowManager.refit_job``, not saved)."""

from __future__ import annotations

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty,
                       PointerProperty, StringProperty)
from bpy.types import PropertyGroup

from ..core.options import ADDON_DEFAULTS as DEFAULTS, MAX_GUIDANCE, SAMPLERS as OPTION_SAMPLERS

#: The panel's names for core.options.SAMPLERS, in its order (the first is EditOptions' default).
_SAMPLER_LABELS = {
    'ddim': ("Fast", "10 denoising steps per window (DDIM): about 10x faster than Full and, on the bundled "
                     "model, closer to held-out targets, with smoother motion and less foot sliding"),
    'ddpm': ("Full", "All 100 diffusion steps per window (DDPM) with the body-part coordinator, as in the "
                     "paper: about 10x slower, and each seed varies more"),
}
SAMPLERS = tuple((name, *_SAMPLER_LABELS[name]) for name in OPTION_SAMPLERS)


def read_instruction(edit) -> None:
    """Fill ``edit``'s reading of its text (the panel shows it under the list before the edit
    runs); left empty while the engine's packages are missing. Loads the model once (1-2 s)."""
    from .. import api
    from ..blender import deps

    edit.understood, edit.closest, edit.known, edit.caution = "", "", True, ""
    text = edit.text.strip()
    if not text or deps.missing(edit=True):
        return
    try:
        (reading,) = api.understand([text])
    except Exception as err:   # the panel must draw whatever happens: say it instead
        edit.understood = f"not read: {err}"
        return
    edit.understood, edit.known = reading.summary(), reading.known
    edit.caution = reading.beyond_training or ""
    edit.closest = f"'{reading.nearest[0][0]}' ({reading.similarity:.2f})"


def _text_changed(self, context):
    read_instruction(self)


class RefitEdit(PropertyGroup):
    """One instruction over a frame range, and how ReFit read it."""

    text: StringProperty(name="Instruction", description="What to change, e.g. 'raise the right hand higher'",
                         update=_text_changed)
    understood: StringProperty(name="Understood As", description="How ReFit read the instruction")
    closest: StringProperty(name="Closest", description="The known instruction nearest to it, and its similarity")
    known: BoolProperty(name="Known", default=True, description="ReFit knows an instruction like it")
    caution: StringProperty(name="Caution", description="An amount past what ReFit learned, in words")
    first: IntProperty(name="First", description="First frame of the edit (inclusive)")
    last: IntProperty(name="Last", description="Last frame of the edit (inclusive)")
    enabled: BoolProperty(name="Enabled", default=True, description="Include this edit in Edit Motion")


def _bone_changed(self, context):
    """A bone picked by hand makes the stored map the one edits use."""
    self.id_data.refit.rig_scheme = "Custom"


class RefitBoneSlot(PropertyGroup):
    """One keypoint of the rig map (``name`` is the keypoint) and the bone standing for it."""

    bone: StringProperty(name="Bone", description="Bone for this keypoint; empty: synthesized or unmapped",
                         update=_bone_changed)
    required: BoolProperty(name="Required", default=False,
                           description="ReFit needs a bone here: an empty slot is marked in the panel")


class RefitResult(PropertyGroup):
    """One edit result kept in the history."""

    action: PointerProperty(name="Action", type=bpy.types.Action)
    source: PointerProperty(name="Source", type=bpy.types.Action, description="The action this result edited")
    summary: StringProperty(name="Instructions")
    created: StringProperty(name="Created")
    fit_error_cm: FloatProperty(name="Fit Error (cm)", precision=2,
                                description="Mean keypoint distance of the fitted pose to its targets (cm)")


class RefitObjectSettings(PropertyGroup):
    """Per armature: its source action, edits, results and rig map."""

    source_action: PointerProperty(
        name="Source", type=bpy.types.Action,
        description="The action edits start from (empty: the assigned action)")
    edits: CollectionProperty(type=RefitEdit)
    edit_index: IntProperty(name="Edit", default=0)
    history: CollectionProperty(type=RefitResult)
    history_index: IntProperty(name="Result", default=0)
    rig_scheme: StringProperty(name="Scheme", description="Naming scheme of the rig map ('Custom' once edited)")
    rig_bones: CollectionProperty(type=RefitBoneSlot)
    rig_synthesized: StringProperty(name="Synthesized", description="Keypoints the rig has no bone for")
    rig_error: StringProperty(name="Rig Map Problem")


class RefitSceneSettings(PropertyGroup):
    """Engine settings shared by every edit in the scene."""

    guidance: FloatProperty(name="Guidance", default=DEFAULTS.guidance, min=0.0, max=MAX_GUIDANCE, soft_max=6.0,
                            description="How strongly the motion follows the instruction "
                                        "(classifier-free guidance scale; a speed, like 'do it slower', "
                                        "gets a third of it, and a style, like 'walk like an old man', "
                                        "a third on the hips and legs)")
    seed: IntProperty(name="Seed", default=DEFAULTS.seed, min=0, description="Random seed: another seed, another take")
    sampler: EnumProperty(name="Sampler", items=SAMPLERS, default=SAMPLERS[0][0])
    foot_lock: BoolProperty(name="Foot Lock", default=DEFAULTS.foot_lock,
                            description="Keep planted feet where they are put down, and above the floor: no sliding "
                                        "from the edit")
    keep_other_parts: BoolProperty(name="Keep Other Parts", default=DEFAULTS.keep_other_parts,
                                   description="Body parts an instruction does not name keep their original "
                                               "pose (\"raise the right hand\" leaves the legs as they were)")
    allow_travel: BoolProperty(name="Allow Travel", default=DEFAULTS.allow_travel,
                               description="Let an edit move a motion that stays on the spot (a walk cycle) "
                                           "across the floor. Off: \"walk faster\" on a cycle walks faster "
                                           "on the spot")
    style_pace: BoolProperty(name="Style Sets the Pace", default=DEFAULTS.style_pace,
                             description="A style whose real walks go at another pace plays the original at "
                                         "that pace before restyling it (\"walk like an old man\": about 0.65 "
                                         "times as fast, every bone re-timed). Off: the style keeps the "
                                         "original's timing")
    replace_last: BoolProperty(name="Replace Last Result", default=False,
                               description="Each Edit Motion replaces the last result of the same source "
                                           "(its action and name) instead of adding another")
    continue_path: BoolProperty(name="Continue Path", default=DEFAULTS.continue_path,
                                description="An edit that ends before the action does and leaves the character "
                                            "elsewhere (a slower walk ends behind): the rest of the action "
                                            "continues from there, its pose and planted feet as they were. Off: "
                                            "it slides back to the original path at the range's end")


class RefitJobState(PropertyGroup):
    """Progress of the edit or install running in the background (window manager: never saved)."""

    running: BoolProperty(default=False)
    progress: FloatProperty(default=0.0, min=0.0, max=1.0, subtype='FACTOR')
    status: StringProperty(default="")
    installing: BoolProperty(default=False)
    install_status: StringProperty(default="")


#: (owner type, attribute, property) registered after the classes.
POINTERS = [
    (bpy.types.Object, "refit", lambda: PointerProperty(type=RefitObjectSettings)),
    (bpy.types.Scene, "refit", lambda: PointerProperty(type=RefitSceneSettings)),
    (bpy.types.WindowManager, "refit_job", lambda: PointerProperty(type=RefitJobState)),
]


def register_pointers() -> None:
    for owner, attr, prop in POINTERS:
        if attr not in owner.bl_rna.properties:
            setattr(owner, attr, prop())


def unregister_pointers() -> None:
    for owner, attr, _ in POINTERS:
        if attr in owner.bl_rna.properties:
            delattr(owner, attr)


CLASSES = [RefitEdit, RefitBoneSlot, RefitResult, RefitObjectSettings, RefitSceneSettings, RefitJobState]
