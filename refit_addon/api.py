"""ReFit's scripting API: edit an armature's action from text instructions.

    from bl_ext.user_default.refit.refit_addon import api
    result = api.edit_action(bpy.data.objects["Armature"],
                             [(20, 60, "raise the right hand higher"), (61, 140, "walk like an old man")])
    result.action, result.fit_error_cm

An edit runs in three steps, which the UI spreads over two threads:

1. ``prepare_edit`` (main thread, bpy): validate the request, sample the armature into
   arrays, turn them into the 28 keypoints through the rig map;
2. ``EditJob.solve`` (any thread, no bpy): the editing engine changes the keypoints inside
   the edit ranges, the pose fit turns them back into the rig's rotations;
3. ``EditJob.finish`` (main thread, bpy): write a new action ``<source>.refit`` and assign it.

Nothing in the scene changes before step 3, and a failing step 3 removes what it made, so a
ValueError (bad request) or MissingDependencyError leaves the file as it was.
An empty edit list re-fits the source unchanged: a check of the rig map and the fit.
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Mapping, Sequence

import bpy
import numpy as np

from .blender import compat
from .blender.deps import MissingDependencyError, require
from .blender.read import ArmatureMotion, sample_motion
from .core.options import EditOptions, check_edits

__all__ = ["Edit", "EditJob", "EditOptions", "EditResult", "Cancelled", "MissingDependencyError",
           "edit_action", "prepare_edit", "detect_rig", "action_frame_range"]

#: The sampler an edit uses unless told otherwise (the panel's first choice too): on the bundled
#: model the 10-step DDIM is 10x faster than the paper's DDPM and closer to held-out targets
#: (refit_addon/weights/README.md). The engine API's own default stays the paper's DDPM.
DEFAULT_SAMPLER = EditOptions.sampler

#: Frames fitted on each side of an edit range, so the fit's smoothing sees context.
FIT_MARGIN = 8
#: A written frame with a keypoint further than this from the edit is named in a warning.
FIT_WARNING_CM = 15.0


@dataclass(frozen=True)
class Edit:
    """One instruction over scene frames ``first``..``last`` inclusive."""

    first: int
    last: int
    text: str


@dataclass
class EditResult:
    """The new action and how well the fit reproduced its targets."""

    action: "bpy.types.Action"
    source: "bpy.types.Action"
    fit_error_cm: float          # mean keypoint distance, fitted pose vs targets, on written frames
    max_fit_error_cm: float
    edits: tuple[Edit, ...]
    frame_range: tuple[int, int]
    timings: dict[str, float] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()   # things the user should look at (an edit ending off the path)
    notes: tuple[str, ...] = ()      # what the edit did, for the record (the parts an instruction moved)
    readings: tuple = ()             # core.understanding.Reading per instruction: how ReFit read it


class Cancelled(Exception):
    """The job was cancelled before it finished; nothing was written."""


def action_frame_range(action) -> tuple[int, int]:
    """The action's frame range (its manual range if set) as whole frames."""
    start, end = action.frame_range
    return int(np.floor(start + 1e-6)), int(np.ceil(end - 1e-6))


def _frame_pair(frame_range) -> tuple[int, int]:
    """(first, last) whole scene frames from ``frame_range``, or ValueError in words."""
    import math
    import numbers

    try:
        lo, hi = frame_range
    except (TypeError, ValueError):
        raise ValueError(f"frame_range must be (first, last) frames, got {frame_range!r}") from None
    for f in (lo, hi):
        if isinstance(f, bool) or not isinstance(f, numbers.Real) or not math.isfinite(f) or int(f) != f:
            raise ValueError(f"frame_range must be (first, last) whole frame numbers, got {frame_range!r}")
    return int(lo), int(hi)


def _normalize_edits(edits, span: tuple[int, int]) -> tuple[Edit, ...]:
    return tuple(Edit(*e) for e in check_edits(edits, span))


def _source_action(obj, action):
    if not isinstance(obj, (bpy.types.Object, type(None))):   # a name or another ID, from a script
        raise ValueError(f"ReFit edits an armature object, got {obj!r} ({type(obj).__name__})")
    if obj is None or obj.type != 'ARMATURE':
        name = "nothing" if obj is None else f"{obj.name!r} ({obj.type.lower()})"
        raise ValueError(f"ReFit edits an armature, but {name} is selected")
    anim = obj.animation_data
    if action is None:
        action = anim.action if anim else None
    if action is None:
        raise ValueError(f"armature {obj.name!r} has no action to edit: assign or record one first")
    if anim and anim.use_tweak_mode:
        raise ValueError("leave NLA tweak mode first: ReFit edits the active action")
    if anim and any(not track.mute and len(track.strips) for track in anim.nla_tracks):
        raise ValueError(f"armature {obj.name!r} has active NLA strips; mute them (or bake the NLA "
                         "into one action) so the edited action is all that moves the rig")
    return action


def detect_rig(obj, bone_map=None):
    """The rig map for ``obj``: auto-detected, or ``bone_map`` (keypoint -> bone) validated.

    Raises RigMapError (a ValueError) naming the missing bones.
    """
    require(edit=False)
    from .core.rigmaps import REQUIRED, RigMap, RigMapError, detect_rig_map, rig_map_from_dict, validate_rig_map

    names = [b.name for b in obj.pose.bones]
    if bone_map is None:
        return detect_rig_map(names)
    if isinstance(bone_map, RigMap):
        return validate_rig_map(bone_map, names)
    if not isinstance(bone_map, Mapping) or not all(isinstance(k, str) and isinstance(v, (str, type(None)))
                                                    for k, v in bone_map.items()):
        raise RigMapError(f"bone_map must map keypoint names to bone names (text), got {bone_map!r}")
    lacking = [n for n in REQUIRED if not bone_map.get(n)]
    if lacking:
        raise RigMapError("the rig map has no bone for " + ", ".join(lacking)
                          + ": pick them in the ReFit panel's Rig Map")
    return rig_map_from_dict("Custom", bone_map, names)


def _engine():
    """The editing engine module; MissingDependencyError when it or its packages are absent."""
    try:
        from .core import engine
    except ModuleNotFoundError as err:
        if err.name and err.name.endswith("core.engine"):
            raise MissingDependencyError("the editing engine is not installed/trained in this build of "
                                         "ReFit; an empty edit list still re-fits the motion") from err
        raise MissingDependencyError(f"the editing engine needs {err.name!r}: install ReFit's "
                                     "dependencies from its preferences") from err
    return engine


def _editor(engine, weights=None):
    """The engine's loaded model (loaded once per process and file; slow the first time).

    The shipped model missing is a MissingDependencyError (a build of ReFit without it); a
    weights file the user names was checked by ``prepare_edit``."""
    try:
        return engine.default_editor(weights) if weights else engine.default_editor()
    except FileNotFoundError as err:
        raise MissingDependencyError(f"the editing engine is not installed/trained: {err}") from err


def _part_notes(readings) -> tuple[str, ...]:
    """For each instruction that names only some parts: which, and that the rest was kept."""
    from .core.parts import WHOLE_BODY

    return tuple(f"'{r.text}' moved {r.parts}; the rest kept its pose (Keep Other Parts)"
                 for r in readings if r.parts != WHOLE_BODY)


def lineage(action) -> list[list[list]]:
    """The edits of every generation that made ``action``, oldest first ([] for an original):
    what ``action["refit"]["chain"]`` records, so a refined result's history shows them all."""
    try:
        record = json.loads(action.get("refit", "{}")) if action is not None else {}
    except (TypeError, ValueError):
        return []
    return record.get("chain") or ([record["edits"]] if "edits" in record else [])


def original_action(action):
    """The action at the root of ``action``'s chain of results (``refit_source``), itself if none."""
    seen = set()
    while action is not None and action.get("refit_source") is not None and action.name not in seen:
        seen.add(action.name)
        action = action["refit_source"]
    return action


def understand(texts: Sequence[str], weights=None, editor=None) -> list:
    """How ReFit reads each instruction (``core.understanding.Reading``: kind, parts, the
    nearest known instructions, whether it knows it), without editing anything. Loads the
    editing model the first time (a second or two)."""
    require(edit=True)
    if isinstance(texts, str) or not all(isinstance(t, str) for t in texts):
        raise ValueError(f"texts must be a list of instructions (text), got {texts!r}")
    editor = editor or _editor(_engine(), weights)
    return editor.understand([t.strip() for t in texts if t.strip()])


def _path_messages(source, edited, fps, spans, first_frame) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(warnings, notes) on the path: a range ending off it slides back to it (a warning), or
    with continue_path the rest of the clip continues from there (a note); a range its fades
    eat (a warning)."""
    from .core.engine import BLEND_SECONDS, PATH_GAP_M, faded_ranges, path_gaps

    shift = np.asarray(edited.shift)
    carried = [(text, float(np.linalg.norm(shift[last] - shift[first]))) for first, last, text in spans]
    notes = tuple(f"'{text}' ends {gap:.2f} m off the original path: the rest of the action continues from "
                  "there (Continue Path)" for text, gap in carried if gap >= PATH_GAP_M)
    gaps = [f"'{text}' ends {gap:.2f} m off the original path: over the {BLEND_SECONDS:g} s "
            f"before frame {last + first_frame + 1} the character slides back to it; end the range "
            "on the action's last frame, or turn on Continue Path, to keep the new path"
            for (_, last, text), gap in path_gaps(source, edited.joints, fps, spans)] if not shift.any() else []
    short = [f"'{text}' over frames {first + first_frame}-{last + first_frame} is shorter than its fades "
             f"({BLEND_SECONDS:g} s each side) and reaches only {100 * share:.0f}% of its change: lengthen the range"
             for (first, last, text), share in faded_ranges(len(source), fps, spans)]
    return tuple(gaps + short), notes


def _fit_warnings(worst_cm: np.ndarray, frames: np.ndarray) -> tuple[str, ...]:
    """A warning naming the frames where a keypoint of the written pose is more than
    FIT_WARNING_CM off the edit: where the rig cannot follow it, the user should look."""
    bad = np.flatnonzero(worst_cm > FIT_WARNING_CM)
    if not len(bad):
        return ()
    runs = np.split(frames[bad], np.flatnonzero(np.diff(frames[bad]) > 1) + 1)
    spans = ", ".join(f"{r[0]}" if len(r) == 1 else f"{r[0]}-{r[-1]}" for r in runs[:5])
    spans += f" and {len(runs) - 5} more" if len(runs) > 5 else ""
    worst = int(np.argmax(worst_cm))
    return (f"the rig follows the edit to within {FIT_WARNING_CM:g} cm except on frames {spans} (worst "
            f"{worst_cm[worst]:.1f} cm at frame {frames[worst]}): look there",)


class EditJob:
    """An edit read from Blender: arrays in, arrays out. ``solve`` never touches bpy."""

    def __init__(self, *, obj, action, motion: ArmatureMotion, rig, keypoints: np.ndarray,
                 edits: tuple[Edit, ...], fps: float, unit_scale: float, options: EditOptions, weights, editor,
                 slot_id: str | None, timings: dict):
        self.object_name = obj.name
        self.action_name = action.name
        # Found again by identity, not name: a renamed source (or another action taking its
        # name) must not be mistaken for it.
        self._uids = (obj.session_uid, action.session_uid)
        self.motion = motion
        self.rig = rig
        self.keypoints = keypoints            # (T, 28, 3) source keypoints, scene units
        self.edits = edits
        self.fps = fps
        self.unit_scale = unit_scale          # metres per scene unit
        self.options = options
        self.weights = weights                # editing model file; None = the shipped one
        self.editor = editor                  # a loaded engine.Editor to use instead of loading one
        self.slot_id = slot_id
        self.timings = timings
        self.warnings: tuple[str, ...] = ()
        self.notes: tuple[str, ...] = ()
        self.readings: tuple = ()
        self.progress = (0.0, "Ready")
        self._cancel = threading.Event()
        self._solved = None

    @property
    def frames(self) -> np.ndarray:
        return self.motion.frames

    def cancel(self) -> None:
        """Ask ``solve`` to stop at its next step (it then raises Cancelled)."""
        self._cancel.set()

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()

    def _step(self, fraction: float, text: str) -> None:
        if self._cancel.is_set():
            raise Cancelled("cancelled")
        self.progress = (fraction, text)

    def edit_mask(self) -> np.ndarray:
        """(T,) True on frames inside an edit range."""
        mask = np.zeros(len(self.frames), dtype=bool)
        for e in self.edits:
            mask |= (self.frames >= e.first) & (self.frames <= e.last)
        return mask

    def solve(self) -> None:
        """Engine (if there are edits) and pose fit. Safe to run on a worker thread."""
        from .core.engine import BLEND_SECONDS
        from .core.feet import ground_height
        from .core.posefit import fit_edit
        from .core.threads import single_threaded_torch

        written = self.edit_mask() if self.edits else np.ones(len(self.frames), dtype=bool)
        if self.edits:
            self._step(0.02, "Loading the editing model")
            editor = self.editor or _editor(_engine(), self.weights)
            self.readings = tuple(editor.understand(list(dict.fromkeys(e.text for e in self.edits))))
            self.warnings = tuple(w for w in (r.warning() for r in self.readings) if w is not None)
            self._step(0.1, "Editing the motion")
            start = time.perf_counter()
            f0 = int(self.frames[0])
            spans = [(e.first - f0, e.last - f0, e.text) for e in self.edits]
            edited = editor.edit_motion((self.keypoints * self.unit_scale).astype(np.float32), self.fps, spans,
                                        self.options,
                                        progress=lambda done: self._step(0.1 + 0.5 * done, "Editing the motion"))
            if np.shape(edited.unfaded) != self.keypoints.shape or np.shape(edited.moves) != self.keypoints.shape[:2]:
                raise RuntimeError(f"the engine returned keypoints of shape {np.shape(edited.unfaded)}, "
                                   f"expected {self.keypoints.shape}")
            path_warnings, path_notes = _path_messages(self.keypoints * self.unit_scale, edited, self.fps, spans, f0)
            self.warnings += path_warnings
            unfaded = np.asarray(edited.unfaded, np.float64) / self.unit_scale
            moves, weight = np.asarray(edited.moves), np.asarray(edited.weight)
            shift = np.asarray(edited.shift, np.float64) / self.unit_scale
            written |= np.abs(shift).max(axis=1) > 0   # continue_path: the frames after follow the edit
            self.notes = (_part_notes(self.readings) if self.options.keep_other_parts else ()) + path_notes
            styles = {r.text for r in self.readings if r.kind == "style"}
            for (first, last, text), rate in edited.retimed:
                said = f"'{text}' over frames {first + f0}-{last + f0}"
                self.notes += (f"{said} plays the original {rate:.2f} times as fast, the pace of that style's real "
                               "walks, then restyles it (Style Sets the Pace)" if text in styles else
                               f"{said} plays the original {rate:.2f} times as fast: its own poses and steps, "
                               "re-timed",)
                if (first, last, text) in edited.out_of_step:
                    self.warnings += (f"{said}: no rate within reach meets the original in step where the range "
                                      f"fades out, so it plays {rate:.2f} times as fast, the rate nearest in step, "
                                      f"and the feet may slide in its last {BLEND_SECONDS:g} s (a range that runs "
                                      "to the action's last frame does not fade out)",)
            if edited.kept_in_place:
                self.notes += ("the source stays on the spot, so the edit was kept there (Allow Travel lets "
                               "it move the character)",)
            self.timings["engine_s"] = time.perf_counter() - start
        else:   # a re-fit fits every bone to the source's own keypoints
            unfaded, moves, weight = self.keypoints, np.ones(self.keypoints.shape[:2]), np.ones(len(self.frames))
            shift = np.zeros((len(self.frames), 3))
        self._step(0.6, "Fitting the rig")
        start = time.perf_counter()
        near = np.zeros_like(written)
        for i in np.flatnonzero(written):
            near[max(0, i - FIT_MARGIN):i + FIT_MARGIN + 1] = True
        fit_frames = np.flatnonzero(near)
        # The fit starts from the source and keeps the bones of every part the edit left alone.
        index = {b: i for i, b in enumerate(self.motion.bone_names)}
        sel = [index[b] for b in self.rig.bone_names]
        world_rotations = self.motion.world_rotations()[:, sel]
        root = self.motion.world_heads()[:, sel[0]] + shift   # the source, carried where continue_path says
        source_deltas = world_rotations[fit_frames] @ np.swapaxes(self.rig.rest_rotations, -1, -2)
        with single_threaded_torch():   # the feet stay above the lowest the source's feet go
            deltas, fit_root, fit = fit_edit(self.rig, source_deltas, root[fit_frames], unfaded[fit_frames],
                                             moves[fit_frames], weight[fit_frames], floor=ground_height(self.keypoints),
                                             progress=lambda done: self._step(0.6 + 0.35 * done, "Fitting the rig"))
        self.timings["fit_s"] = time.perf_counter() - start
        self._step(0.95, "Writing keys")

        # Frames the fit did not cover keep the source pose (they are not written anyway).
        world_rotations[fit_frames] = deltas @ self.rig.rest_rotations
        root[fit_frames] = fit_root
        on_written = written[fit_frames]
        error_cm = fit.error[on_written] * self.unit_scale * 100.0
        self.warnings += _fit_warnings(error_cm.max(axis=1), self.frames[fit_frames][on_written])
        self._solved = (world_rotations, root, written, float(error_cm.mean()), float(error_cm.max()))

    def finish(self) -> EditResult:
        """Write the new action and assign it (main thread). Call after ``solve``."""
        from .blender.write import PoseTrack, write_action

        if self._solved is None:
            raise RuntimeError("EditJob.finish() called before solve()")
        obj = next((o for o in bpy.data.objects if o.session_uid == self._uids[0]), None)
        source = next((a for a in bpy.data.actions if a.session_uid == self._uids[1]), None)
        if obj is None:
            raise ValueError(f"the armature {self.object_name!r} was deleted while ReFit was working; nothing "
                             "was written")
        if source is None:
            raise ValueError(f"the action {self.action_name!r} was deleted while ReFit was working; nothing "
                             "was written")
        missing = [b for b in self.rig.bone_names if b not in obj.pose.bones]
        if missing:
            raise ValueError(f"bones were removed or renamed while ReFit was working ({', '.join(missing)}); "
                             "nothing was written: run the edit again")
        world_rotations, root, written, mean_cm, max_cm = self._solved
        start = time.perf_counter()
        anim = obj.animation_data
        had = (anim.action, compat.slot_identifier(obj)) if anim is not None else None
        action = None
        try:
            track = PoseTrack(self.rig.bone_names, world_rotations, self.rig.bone_names[0], root)
            action = write_action(obj, self.motion, source, track, ~written, slot_id=self.slot_id)
            # An ID pointer is a user: the source stays in the file as long as its result does,
            # without touching the source itself (an unassigned action with no users is not saved).
            action["refit_source"] = source
            action["refit"] = json.dumps({
                "source": source.name,
                "edits": [[e.first, e.last, e.text] for e in self.edits],
                "chain": lineage(source) + [[[e.first, e.last, e.text] for e in self.edits]],
                "options": self.options.to_dict(),
                "fit_error_cm": round(mean_cm, 3),
                "understood": [r.to_dict() for r in self.readings],
                "created": time.strftime("%Y-%m-%d %H:%M:%S"),
            })
        except BaseException:   # whatever failed, the armature ends on the action it had
            if had is not None and obj.animation_data.action != had[0]:
                compat.assign_action(obj, had[0], had[1])
            if action is not None:
                bpy.data.actions.remove(action)
            raise
        self.timings["write_s"] = time.perf_counter() - start
        span = (int(self.frames[0]), int(self.frames[-1]))
        return EditResult(action, source, mean_cm, max_cm, self.edits, span, dict(self.timings), self.warnings,
                          self.notes, self.readings)


def prepare_edit(obj, edits: Sequence = (), options: EditOptions | None = None, *,
                 bone_map: Mapping[str, str] | None = None, frame_range: tuple[int, int] | None = None,
                 action=None, scene=None, weights=None, editor=None, **overrides) -> EditJob:
    """Validate an edit request and read the armature (main thread). See ``edit_action``."""
    options = _options(options, overrides)
    action = _source_action(obj, action)
    span = action_frame_range(action)
    if frame_range is not None:
        lo, hi = _frame_pair(frame_range)
        if lo > hi or lo < span[0] or hi > span[1]:
            raise ValueError(f"frame range {lo}-{hi} is outside the action's frames {span[0]}-{span[1]}")
        span = (lo, hi)
    edits = _normalize_edits(edits, span)
    require(edit=bool(edits))
    if weights is not None:
        from pathlib import Path

        if not isinstance(weights, (str, Path)):
            raise ValueError(f"weights must be the path of an editing model file, got {weights!r}")
        if not Path(weights).is_file():
            raise ValueError(f"no editing model file at {weights}: name a file scripts/train.py wrote, or leave "
                             "weights unset for the shipped model")
    if edits and editor is None:
        _engine()
    from .blender.write import check_bones
    from .core.posefit import rig_size
    from .core.rigmaps import PLAUSIBLE_SIZE, KeypointRig

    rig_map = detect_rig(obj, bone_map)
    scene = scene or bpy.context.scene
    start = time.perf_counter()
    motion = sample_motion(obj, np.arange(span[0], span[1] + 1), scene=scene, action=action)
    read_s = time.perf_counter() - start
    check_bones(obj, motion, rig_map.bones.values())
    rest_rot, rest_pos = motion.rest_world()
    rig = KeypointRig.from_rest(rig_map, motion.bone_names, rest_rot, rest_pos)
    keypoints = rig.keypoints_from_world(motion.world_rotations(), motion.world_heads(), motion.bone_names)
    unit_scale = float(scene.unit_settings.scale_length)   # Blender keeps it >= 1e-9
    if edits:
        size = rig_size(rig) * unit_scale
        if not PLAUSIBLE_SIZE[0] <= size <= PLAUSIBLE_SIZE[1]:
            raise ValueError(f"the character is {1.7 * size:.2f} m tall in scene units; ReFit's engine "
                             "works in metres: scale the rig (a BVH in centimetres imports at scale 0.01) "
                             "or set Scene > Units > Unit Scale")
    fps = scene.render.fps / scene.render.fps_base
    anim = obj.animation_data
    slot_id = compat.slot_identifier(obj) if anim is not None and anim.action == action else None
    if compat.SLOTTED and slot_id is None:
        slot_id = next((s.identifier for s in action.slots if s.target_id_type == 'OBJECT'), None)
    return EditJob(obj=obj, action=action, motion=motion, rig=rig, keypoints=keypoints, edits=edits, fps=fps,
                   unit_scale=unit_scale, options=options, weights=weights, editor=editor, slot_id=slot_id,
                   timings={"read_s": read_s})


def _options(options: EditOptions | None, overrides: dict) -> EditOptions:
    """The request's EditOptions: ``options`` (default EditOptions()) with the fields given by
    name; a field given as None keeps its default (the panel's and batch script's "not set")."""
    unknown = set(overrides) - set(EditOptions.__dataclass_fields__)
    if unknown:
        raise TypeError(f"unknown edit options: {', '.join(sorted(unknown))}")
    return replace(options or EditOptions(), **{k: v for k, v in overrides.items() if v is not None})


def edit_action(obj, edits: Sequence = (), options: EditOptions | None = None, *,
                bone_map: Mapping[str, str] | None = None, frame_range: tuple[int, int] | None = None,
                action=None, weights=None, editor=None, **overrides) -> EditResult:
    """Edit ``obj``'s action (or ``action``) and assign the result, a new action ``<source>.refit``.

    edits: (first_frame, last_frame, text) in scene frames, inclusive, not overlapping; an
        empty list re-fits the source unchanged.
    options: an EditOptions, or its fields by name: ``seed``, ``sampler`` (DEFAULT_SAMPLER,
        "ddim", 10 steps; "ddpm": the paper's 100), ``guidance`` (3), ``foot_lock`` (hold
        planted feet, core/feet.py), ``keep_other_parts`` (the body parts an instruction does
        not name keep the source's bones: "raise the right hand" leaves the legs and the left
        arm exactly as they were).
    bone_map: keypoint name -> bone name, replacing the auto-detected rig map.
    frame_range: (first, last) scene frames to work on (default: the action's range).
    weights: an editing model file (scripts/train.py's output) instead of the shipped one.
    editor: a loaded ``engine.Editor`` (or anything with its ``edit_motion`` and
        ``understand``) to edit with, instead of loading the model.

    Raises ValueError (bad request; the message says what to fix) or MissingDependencyError;
    either way the scene is left as it was.
    """
    job = prepare_edit(obj, edits, options, bone_map=bone_map, frame_range=frame_range, action=action,
                       weights=weights, editor=editor, **overrides)
    job.solve()
    return job.finish()
