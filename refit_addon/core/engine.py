"""The editing engine: keypoints + instructions in, edited keypoints out (the stable API).

    edit_keypoints(joints, fps, [(20, 60, "raise the right hand higher")]) -> joints'

How an edit runs (appendix B.1-B.6, E.1):

1. Blender world -> model space (Y up), resampled to the model's 10 fps.
2. Edit ranges that touch (one ends where the next begins) form one auto-regressive run,
   so a time-variant edit switches instruction at the exact frame (fading in over the
   last few frames before it, generated with both instructions). Each window is 16
   frames: 2 clean context frames (the last frames already produced, or the source just
   before the range) + 14 new; a window that would run past the clip's last frame stops
   there (fewer new frames) rather than see a source standing still. The source window is
   canonicalized by its own first frame, the context by its own (first context frame); the
   network predicts the edited window as
   a residual over the source in normalized canonical space, divided by a per-axis scale
   measured in training (so the edit is at the noise's scale), and "no change" is exactly 0.
3. Sampling: DDPM over the 100 training steps ("ddpm") or DDIM with few steps ("ddim"),
   classifier-free guidance (w = 3 on the pose, at most 1 on where the body travels:
   ``model.GuidedDenoiser``; for an instruction that restyles the whole motion, as the part
   predictor reads it, a third of w, 1 at the default, on a style's pelvis and legs and on
   all of a speed: ``RESTYLE_SHARE``), noise without a travel part (``model.pose_noise``),
   and in the final 20 steps the body-part coordinator's gradient pushes the sample away
   from "spatially composed" (lambda = 1).
4. The change (edited - source, 10 fps) is smoothed in time (Savitzky-Golay, 7 frames,
   quadratic; a joint's sharp motion, such as a kick's peak, is kept: ``smooth_change``),
   then back to the input's frame rate; frames outside every range are the source, exactly;
   inside, the edit fades in and out over a few frames where a range meets unedited frames
   (not at the clip's first or last frame).
5. The body parts an instruction does not name are put back on the source's pose
   (``keep_other_parts``, core/parts.py: a small network reads which keypoints the
   instruction moves), before the change is taken.
6. An instruction that reads as a speed plays the source at the rate of the known speed
   instruction it reads as (``Reading.amount``: "walk slower" follows "move in slow motion",
   0.5x), or the rate the network chose where it reads as none (core/retime.py): the
   source's own poses, re-timed, so its feet step as they did. A
   style whose real walks go at another pace (an old walk at about 0.65 of a normal one,
   ``Reading.pace``) has the source played at that pace first, then restyled
   (``style_pace``): the network edits frame by frame and cannot change the pace itself.
7. Planted feet are held where they were put down (``foot_lock``, core/feet.py), after the
   path is carried (``continue_path``); a foot still down where a range fades into the
   source is held where the source has it, and one the edit plants while it fades, where
   the source has that foot down too, so that the faded foot stands still.

The engine works relative to the clip's own floor: it lifts the clip so its feet stand
where the training clips' do (``feet.standing_lift``) and lowers the result again, so the
same motion on a stage, a staircase or a rig whose floor is not Z = 0 gets the same edit.
Besides the keypoints it says how much of the edit each keypoint took on each frame
(``EditedMotion.moves``): the pose fit keeps the bones of the parts at 0 as they were.
"""

from __future__ import annotations

import numbers
import threading
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch

from . import WEIGHTS_DIR
from . import keypoints as kp
from .canonical import NormalizationStats, blender_to_model, canonicalize_segment, model_to_blender, resample
from .feet import FEET, ground_height, lock_feet, standing_lift
from .diffusion import DDIMScheduler, DDPMScheduler, SchedulerConfig
from .threads import single_threaded_torch
from .options import ENGINE_DEFAULTS, EditOptions, check_edits
from .model import (MAX_PROGRESS, BodyPartCoordinator, DenoiserConfig, GuidedDenoiser, MotionDenoiser, load_checkpoint,
                    pack_for_inference, pose_noise, save_checkpoint)
from .parts import PARTS_PATH, hold_parts, load_part_predictor, read_instructions, with_source_bone_lengths
from .reader import load_reader
from .retime import played_at, speed_edit
from .rigmaps import PLAUSIBLE_SIZE, body_size
from .skeleton import refit_rest_keypoints
from .text import TextEncoder
from .understanding import KnownInstructions, Reading, understand

EDITOR_PATH = WEIGHTS_DIR / "refit_editor.safetensors"
MODEL_FPS = 10.0
COORDINATOR_STEPS = 20                   # guidance in the final 20 steps (appendix B.6, Fig. A1)
COORDINATOR_SCALE = 1.0
BLEND_SECONDS = 0.2                      # fade in / out at each range boundary
PATH_GAP_M = 0.1                         # a range ending further off the source's path is reported
#: A source whose root stays this close to its mean position (horizontally) is in place: an
#: edit keeps it there unless allow_travel (its drift averaged over IN_PLACE_SECONDS is taken off).
IN_PLACE_M, IN_PLACE_SECONDS = 0.25, 1.0
IN_PLACE_STEP_M = 0.2   # ... and whose feet step: a ball swinging this far under the pelvis
SHORT_RANGE_SHARE = 0.9                  # a range whose fades leave it less of its change is reported
#: A speed gets this share of the guidance (1 at w = 3), and a style gets it on the pelvis and
#: legs: three times the difference of two styles glides the feet. A style's upper body gets
#: the whole guidance, which the style needs to show; a speed's would only hurry the arms and
#: misread its rate (model card, "Design choices, measured").
RESTYLE_SHARE = 1.0 / 3.0
STYLE_SHARES = np.where(kp.part_mask("upper_body") > 0, 1.0, RESTYLE_SHARE)   # (28,) per keypoint
#: The checkpoint metadata key naming, per style, the known instruction its edits follow
#: (``scripts/choose_style_instructions.py``: the wording this network renders most often).
STYLE_INSTRUCTIONS = "style_instructions"
SWITCH_OVERLAP = 4                       # 10 fps frames the next instruction fades in over
#: Savitzky-Golay weights (7 frames, quadratic) for the change at 10 fps: they take off the
#: sampling noise and the step where windows meet (model card, "Design choices, measured").
CHANGE_SMOOTHING = np.array([-2.0, 3.0, 6.0, 7.0, 6.0, 3.0, -2.0]) / 21.0
#: What the filter takes off a joint beyond this many times its median is put back: a kick's
#: peak passes, dense noise does not (model card, "Design choices, measured").
SHARP_FACTOR = 8.0

_REFIT_REST = refit_rest_keypoints()

Edit = tuple[int, int, str]
Progress = Callable[[float], None]


@dataclass(frozen=True)
class EditedMotion:
    """An edit's keypoints and, per frame and keypoint, how much of the edit it took."""

    joints: np.ndarray      # (T, 28, 3) float32, Blender world, faded in and out at the range ends
    moves: np.ndarray       # (T, 28) in [0, 1]: 0 = the source's own pose (held or unedited)
    weight: np.ndarray      # (T,) the fade: how much of the edit each frame gets
    unfaded: np.ndarray     # (T, 28, 3) the whole edit on every frame of a range (weight > 0)
    shift: np.ndarray       # (T, 3) how far the source is carried on each frame (continue_path; else 0)
    kept_in_place: bool = False   # the source stays on the spot, and so was the edit (allow_travel off)
    retimed: tuple = ()           # ((first, last, text), rate) of each range played at a rate (a speed, a paced style)
    out_of_step: tuple = ()       # (first, last, text) of each whose fade-out no rate in reach brings in step



class EditCancelled(Exception):
    """Raised inside edit() when the caller's progress callback asks to stop."""


def validate_edits(n_frames: int, edits: Sequence) -> list[Edit]:
    """Check (first, last, text) triples against a clip of n_frames; sorted, or ValueError."""
    return check_edits(edits, (0, n_frames - 1), "the motion")


def validate_joints(joints, fps) -> np.ndarray:
    joints = np.asarray(joints)
    if joints.ndim != 3 or joints.shape[1:] != (kp.NUM_KEYPOINTS, 3):
        raise ValueError(f"joints must have shape (frames, 28, 3), got {joints.shape}")
    if len(joints) < 2:
        raise ValueError("the motion needs at least 2 frames")
    if not np.isfinite(joints).all():
        raise ValueError("joints contain NaN or infinite values")
    if isinstance(fps, bool) or not isinstance(fps, numbers.Real) or not np.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    return joints.astype(np.float64)


@dataclass(frozen=True)
class PlannedWindow:
    """One window of an auto-regressive run, in 10 fps frames."""

    start: int                  # its first frame (the context's first)
    last: int                   # the last frame it writes (its first new one is start + context)
    text: str
    progress: float             # the progress indicator p in [0, 0.9) (appendix B.4)
    blend: tuple[int, int]      # frames [lo, hi) where it fades in over the previous instruction


def switch_fade(frames: np.ndarray, blend: tuple[int, int]) -> np.ndarray:
    """What each frame takes of a window (N,): a ramp over ``blend`` = [lo, hi), from
    1/(hi - lo + 1) at lo to 1 at hi, so the next instruction fades in before its switch
    frame instead of cutting in; 0 before lo (the previous instruction's frames)."""
    lo, hi = blend
    weight = np.clip((frames - lo + 1) / (hi - lo + 1), 0.0, 1.0)
    weight[frames >= hi] = 1.0
    return weight


def plan_windows(edits: list[Edit], fps: float, n10: int, window: int, context: int) -> list[PlannedWindow]:
    """The windows an edit samples, in order: each range at 10 fps, touching ranges as one run
    whose instruction changes at the exact frame (the next one starting SWITCH_OVERLAP frames
    early and fading in), each window writing up to ``window - context`` new frames and never
    past its range's end."""
    plan: list[PlannedWindow] = []
    for run in _runs(edits, fps, n10):
        a = max(run[0][0] - context, 0)
        blend = (0, 0)
        for first, last, text in run:
            while True:
                first_new = a + context
                keep_to = min(a + window - 1, last)
                p = min(max(first_new - first, 0) / max(last - first + 1, 1), MAX_PROGRESS)
                plan.append(PlannedWindow(a, keep_to, text, p, blend))
                if keep_to == last:
                    break
                a = keep_to + 1 - context
            # The next instruction starts a little early and fades in over the overlap, so a
            # time-variant edit changes course without a pop at the switch.
            start = max(last + 1 - SWITCH_OVERLAP, first + 1)
            blend = (start, last + 1)
            a = start - context
    return plan


def _runs(edits: list[Edit], fps: float, n10: int) -> list[list[Edit]]:
    """Touching edits as one run: (first, last, text) per instruction in 10 fps frames."""
    runs: list[list[Edit]] = []
    prev_last = None
    for first, last, text in edits:
        f10 = int(np.floor(first * MODEL_FPS / fps))
        l10 = min(int(np.ceil(last * MODEL_FPS / fps)), n10 - 1)
        touching = prev_last is not None and first == prev_last + 1
        prev_last = last
        if touching:
            f10 = runs[-1][-1][1] + 1  # the next instruction takes over right after the previous one
            if f10 <= l10:
                runs[-1].append((f10, l10, text))
        else:
            runs.append([(f10, l10, text)])
    return runs


def save_editor(path: str | Path, denoiser: MotionDenoiser, coordinator: BodyPartCoordinator | None,
                stats: NormalizationStats, scheduler_config: SchedulerConfig, *, window: int, context: int,
                residual_scale: Sequence[float] = (1.0, 1.0, 1.0), fp16: bool = True,
                extra: dict | None = None) -> None:
    """Write what `Editor` loads: weights, configs, normalization and the text encoder's id.

    ``residual_scale`` (3,): per axis, what the network's residual is divided by in training."""
    modules = {"denoiser": denoiser}
    if coordinator is not None:
        modules["coordinator"] = coordinator
    config = {"denoiser": asdict(denoiser.config), "scheduler": asdict(scheduler_config),
              "coordinator": asdict(coordinator.config) if coordinator is not None else None,
              "window": window, "context": context, "residual_scale": [float(x) for x in residual_scale],
              "target": "residual over the source, canonical, normalized, divided by residual_scale"}
    save_checkpoint(path, modules, config, {"normalization": stats.to_dict(),
                                            "text_encoder": TextEncoder.ENCODER_ID, **(extra or {})}, fp16=fp16)


class Editor:
    """A loaded editing model (denoiser, coordinator, part predictor, text encoder); thread-safe to call."""

    def __init__(self, path: str | Path = EDITOR_PATH, parts_path: str | Path = PARTS_PATH):
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"editing model not found at {path}; train it with scripts/train.py")
        try:
            states, meta = load_checkpoint(path)
            cfg = meta["config"]
            self.config = DenoiserConfig(**cfg["denoiser"])
            self.scheduler_config = SchedulerConfig(**cfg["scheduler"])
            self.window = int(cfg["window"])
            self.context = int(cfg["context"])
            if not 0 < self.context < self.window <= self.config.max_frames:
                raise ValueError(f"window {self.window} with {self.context} context frames does not fit the network")
            self.residual_scale = torch.tensor(cfg["residual_scale"]).repeat(kp.NUM_KEYPOINTS)
            self.stats = NormalizationStats.from_dict(meta["normalization"])
            if "denoiser" not in states:
                raise ValueError("it holds no denoiser")
        except Exception as err:   # a file of another kind, truncated, or with a config this version cannot run
            raise ValueError(f"{path} is not a ReFit editing model this version can load "
                             f"({type(err).__name__}: {err})") from None
        bad = [k for module in states.values() for k, v in module.items()
               if v.is_floating_point() and not torch.isfinite(v).all()]
        if bad:
            raise ValueError(f"{path} holds weights that are not finite numbers (NaN or infinite), e.g. {bad[0]}: "
                             "use the shipped model or train again")
        self.denoiser = MotionDenoiser(self.config)
        self.coordinator = BodyPartCoordinator(DenoiserConfig(**cfg["coordinator"])) if "coordinator" in states else None
        for module, name, state in ((self.denoiser, "denoiser", states["denoiser"]),
                                    (self.coordinator, "coordinator", states.get("coordinator"))):
            if module is not None:
                _check_fits(module, state, f"{path}'s {name}")
                module.load_state_dict(state)
                module.eval().requires_grad_(False)
        # a sampling step runs both guidance branches' 1 + W tokens; the coordinator runs
        # under autograd, where the packed path does not apply
        self.packed = pack_for_inference(self.denoiser, 2 * (self.window + 1))
        self.parts, parts_meta = load_part_predictor(parts_path)
        for file, info in ((path, meta), (parts_path, parts_meta)):
            if info.get("text_encoder") != TextEncoder.ENCODER_ID:
                raise ValueError(f"{file} was trained with text encoder {info.get('text_encoder')!r}")
        self.text = TextEncoder()
        self.metadata = meta
        self._known: KnownInstructions | None = None   # loaded on the first ``understand``, with the reader
        self._reader = None
        #: what a style asks for -> the known instruction it is edited as (``understand`` checks it)
        self._styles = {asks: chosen["text"] for asks, chosen in meta.get(STYLE_INSTRUCTIONS, {}).items()}
        self._readings: dict[str, Reading] = {}
        self._lock = threading.Lock()

    # -- the API --------------------------------------------------------------------------------

    def understand(self, texts: Sequence[str]) -> list[Reading]:
        """How each instruction reads: its kind, the parts it moves, the nearest known
        instructions, and whether ReFit knows it (``core/understanding.py``)."""
        with self._lock, torch.no_grad():
            return self._understood(list(texts))

    def _understood(self, texts: list[str]) -> list[Reading]:
        """``understand`` without the lock, each text read once per editor (the API reads an
        edit's instructions before it, the engine again inside it)."""
        if self._known is None:
            self._known, self._reader = KnownInstructions.load(), load_reader(self.text.load())
        new = [t for t in dict.fromkeys(texts) if t not in self._readings]
        self._readings.update(zip(new, understand(self.parts, self.text, self._known, self._reader, new,
                                                  self._styles)))
        return [self._readings[t] for t in texts]

    def edit(self, joints, fps: float, edits: Sequence, options: EditOptions | None = None, **overrides) -> np.ndarray:
        """See `edit_keypoints`; the keypoints of ``edit_motion``."""
        return self.edit_motion(joints, fps, edits, options, **overrides).joints

    def edit_motion(self, joints, fps: float, edits: Sequence, options: EditOptions | None = None, *,
                    progress: Progress | None = None, **overrides) -> EditedMotion:
        """The edited keypoints and what each keypoint took of the edit. ``options`` (default
        ``ENGINE_DEFAULTS``), with any field given by name instead (``sampler="ddim"``).
        ``progress(fraction)`` may raise EditCancelled to stop."""
        options = replace(options or ENGINE_DEFAULTS, **overrides)
        joints = validate_joints(joints, fps)
        edits = validate_edits(len(joints), edits)
        if edits:
            self._check_motion(joints, fps)
        if not edits:
            still = joints.astype(np.float32)
            return EditedMotion(still, np.zeros(joints.shape[:2]), np.zeros(len(joints)), still,
                                np.zeros((len(joints), 3)))
        lift = np.array([0.0, 0.0, standing_lift(joints)])
        with self._lock, torch.no_grad(), single_threaded_torch():
            unfaded, moves, weight, rates = self._edit(joints + lift, float(fps), edits, options, progress)
        unfaded = unfaded - lift
        stay = not options.allow_travel and in_place(joints)
        if stay:
            unfaded = kept_in_place(joints, unfaded, fps)
        shift_edit = shift = np.zeros((len(joints), 3))
        if options.continue_path:
            shift_edit, shift = path_shifts(joints, unfaded, fps, edits)
        unfaded = np.where((weight > 0)[:, None, None], unfaded + shift_edit[:, None], joints + shift[:, None])
        if options.foot_lock:   # a held foot is the source's own: only feet that moved are locked
            unfaded = lock_feet(unfaded, ground_height(joints), fps, moves[:, [ball for ball, _ in FEET]], weight,
                                joints + shift[:, None])
        faded = joints + shift[:, None] + weight[:, None, None] * (unfaded - joints - shift[:, None])
        return EditedMotion(faded.astype(np.float32), moves, weight, unfaded.astype(np.float32), shift, stay,
                            tuple((span, rate) for span, rate, _ in rates),
                            tuple(span for span, _, in_step in rates if not in_step))

    def _check_motion(self, joints: np.ndarray, fps: float) -> None:
        """ValueError for a motion the model cannot edit: too short for one window's context
        plus a frame at 10 fps, or a body whose size (posture-free: spine and legs) says it is
        not in metres."""
        seconds = (len(joints) - 1) / fps
        if resample(joints[:, :1], fps, MODEL_FPS).shape[0] < self.context + 1:
            raise ValueError(f"the motion is {seconds:.2f} s long; ReFit edits at {MODEL_FPS:g} fps and needs at "
                             f"least {self.context / MODEL_FPS:.1f} s ({self.context + 1} frames at {MODEL_FPS:g} fps)")
        middle = joints[len(joints) // 2]
        size = body_size(dict(zip(kp.KEYPOINT_NAMES, middle))) / body_size(dict(zip(kp.KEYPOINT_NAMES, _REFIT_REST)))
        if not PLAUSIBLE_SIZE[0] <= size <= PLAUSIBLE_SIZE[1]:
            raise ValueError(f"the body is {size:.2f} times the ReFit body's size (about 1.7 m tall): the engine "
                             "works in metres; convert centimetres (x 0.01) or other units first")

    # -- the passes of an edit ------------------------------------------------------------------

    def _edit(self, joints, fps, edits, options: EditOptions, progress):
        """Plan the windows, read the instructions, sample the windows, finish."""
        source10 = resample(blender_to_model(joints), fps, MODEL_FPS)     # (T10, 28, 3)
        plan = plan_windows(edits, fps, len(source10), self.window, self.context)
        texts = sorted({w.text for w in plan})
        readings = self._understood(texts)
        speeds = {r.text: r.amount for r in readings if r.adjustment == "speed" and r.known}   # text -> rate or None
        paces = {r.text: r.pace for r in readings if options.style_pace and r.known and r.pace != 1.0}
        joints, paced = self._paced(joints, fps, edits, paces)
        if paced:
            source10 = resample(blender_to_model(joints), fps, MODEL_FPS)
        reading = self._read(texts, options, speeds, {r.text: r.follows[0] for r in readings if r.follows})
        out10, moves10 = self._sample(plan, source10, reading, options, progress)
        out, moves, weight, rates = self._finish(joints, fps, edits, source10, out10, moves10, options, speeds)
        for (first, last, _), _, _ in paced:   # every keypoint of a re-timed range moved
            moves[first:last + 1] = np.where(weight[first:last + 1, None] > 0, 1.0, moves[first:last + 1])
        return out, moves, weight, tuple(sorted([*paced, *rates]))

    @staticmethod
    def _paced(joints, fps, edits, paces: dict[str, float]):
        """The source with each range whose instruction has a pace (``paces``: text -> pace)
        played at it (core/retime.py, as a speed is), and (range, rate, in step) of each."""
        if not paces:
            return joints, []
        joints = np.array(joints, np.float64)
        played = played_ranges(joints, fps, edits, edit_weight(len(joints), fps, edits), paces,
                               lambda text, first, ramp, fading: played_at(joints, fps, first, paces[text], ramp, fading))
        return joints, [(span, rate, in_step) for span, rate, in_step, _ in played]

    def _read(self, texts: list[str], options: EditOptions, speeds=frozenset(),
              follows: dict[str, str] | None = None) -> dict[str, tuple[torch.Tensor, np.ndarray, np.ndarray]]:
        """text -> (its embedding, what it moves (28,), its guidance scale per keypoint (28,));
        ``speeds``: the texts read as a speed; ``follows``: text -> the known instruction its
        edit follows in its place (``Reading.follows``)."""
        followed = [(follows or {}).get(t, t) for t in texts]
        embeddings = torch.from_numpy(self.text.encode(followed)).float()
        moves, restyles = read_instructions(self.parts, self.text, followed)
        if not options.keep_other_parts:
            moves = np.ones_like(moves)
        shares = {t: RESTYLE_SHARE if t in speeds else STYLE_SHARES for t in texts}
        return {t: (e, m, options.guidance * ((1.0 - r) + r * shares[t]))
                for t, e, m, r in zip(texts, embeddings, moves, restyles)}

    def _sample(self, plan: list[PlannedWindow], source10, reading, options: EditOptions, progress):
        """Sample the planned windows in order, each on the frames written before it: the
        edited motion (T10, 28, 3) model space and what each frame's instruction moves (T10, 28)."""
        out10 = source10.copy()
        moves10 = np.zeros((len(source10), kp.NUM_KEYPOINTS))
        generator = torch.Generator().manual_seed(options.seed)
        sched = (DDPMScheduler if options.sampler == "ddpm" else DDIMScheduler)(**asdict(self.scheduler_config))
        sched.set_timesteps(options.steps)
        for done, w in enumerate(plan, start=1):
            embedding, moves, guidance = reading[w.text]
            window = self._sample_window(out10, source10, w.start, embedding, w.progress, sched, guidance, generator)
            frames = np.arange(w.start + self.context, w.last + 1)
            weight = switch_fade(frames, w.blend)[:, None, None]
            out10[frames] = (1 - weight) * out10[frames] + weight * window[frames - w.start]
            moves10[frames] = (1 - weight[:, :, 0]) * moves10[frames] + weight[:, :, 0] * moves
            if progress is not None:
                progress(min(done / len(plan), 0.99))
        if progress is not None:
            progress(1.0)
        return out10, moves10

    def _finish(self, joints, fps, edits, source10, out10, moves10, options: EditOptions, speeds: dict):
        """Hold the parts not named, smooth the change, bring it to the input's frames, play
        the source at a speed's rate (``speeds``: text -> the rate of the known instruction it
        reads as, None for the network's): -> the unfaded edit, what each keypoint took of it,
        the fade, and (range, rate, in step) of each re-timed speed."""
        if options.keep_other_parts:
            out10 = hold_parts(source10, out10, moves10)
        change10 = smooth_change(model_to_blender(out10) - model_to_blender(source10))
        weight = edit_weight(len(joints), fps, edits)
        out = with_source_bone_lengths(joints, joints + self._upsampled(change10, len(joints), fps))
        out[weight == 0] = joints[weight == 0]
        moves = self._upsampled(_moved_keypoints(moves10, len(CHANGE_SMOOTHING) // 2), len(joints), fps)
        moves = moves * (weight > 0)[:, None]
        rates = []
        for (first, last, text), rate, in_step, handover in played_ranges(
                out, fps, edits, weight, speeds,
                lambda text, first, ramp, fading: speed_edit(joints, out, fps, first, ramp, fading)
                if speeds[text] is None else played_at(joints, fps, first, speeds[text], ramp, fading)):
            moves[first:last + 1] = np.maximum(moves[first:last + 1], handover[:, None])
            rates.append(((first, last, text), rate, in_step))
        return out, moves, weight, tuple(rates)

    def _window_inputs(self, out10, source10, a):
        """The window at frame a: the source (model space, W frames), its normalized canonical
        form (1, W, 84), the context's residual in the network's units (1, C, 84), and the
        context's canonical transform, which places the generated window."""
        w, c = self.window, self.context
        w = min(w, max(len(source10) - a, c + 1))   # the clip's last window stops at its last frame
        src = _padded(source10, a, w)
        src_canon, _ = canonicalize_segment(src)
        ctx_canon, ctx_tf = canonicalize_segment(out10[a:a + c])
        src_n = self._normalized(src_canon)
        ctx_res = (self._normalized(ctx_canon) - src_n[:, :c]) / self.residual_scale
        return src, src_n, ctx_res, ctx_tf

    def _normalized(self, joints: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(self.stats.normalize(joints)).float().reshape(1, len(joints), -1)

    def _window_motion(self, x, src_n, ctx_tf) -> np.ndarray:
        """The network's residual x (1, W, 84) back to model-space keypoints (W, 28, 3)."""
        motion = self.stats.denormalize((x * self.residual_scale + src_n).reshape(-1, kp.NUM_KEYPOINTS, 3)
                                        .double().numpy())
        return ctx_tf.inverse(motion)

    def _sample_window(self, out10, source10, a, text_emb, progress, sched, guidance, generator):
        """Generate frames a .. a+W-1 (model space) given clean context out10[a:a+context]."""
        c, scale = self.context, self.residual_scale
        _, src_n, ctx_res, ctx_tf = self._window_inputs(out10, source10, a)
        x = pose_noise(src_n.shape, generator)   # no travel drawn: see pose_noise
        x[:, :c] = ctx_res
        text = text_emb[None]
        denoiser = GuidedDenoiser(self.denoiser, src_n, progress, text, torch.zeros_like(text), guidance)
        for t in sched.timesteps:
            out = denoiser(x, t)
            x = sched.step(out, t, x, noise=pose_noise(x.shape, generator) if sched.stochastic else None)
            if self.coordinator is not None and 0 < int(t) < COORDINATOR_STEPS and sched.variance(int(t)) > 0:
                gradient = self._composed_gradient(x * scale + src_n, int(t)) * scale   # chain rule to x
                x = x - COORDINATOR_SCALE * sched.variance(int(t)) * gradient
            x[:, :c] = ctx_res
        return self._window_motion(x, src_n, ctx_tf)

    def _composed_gradient(self, motion: torch.Tensor, t: int) -> torch.Tensor:
        """d log P(composed | motion) / d motion: the direction the coordinator pushes against."""
        with torch.enable_grad():
            m = motion.detach().requires_grad_(True)
            logit = self.coordinator(m, torch.full((m.shape[0],), t, dtype=torch.long))
            torch.nn.functional.logsigmoid(logit).sum().backward()
        return m.grad

    @staticmethod
    def _upsampled(x10: np.ndarray, n: int, fps: float) -> np.ndarray:
        """(n, ...) the 10 fps ``x10`` linearly interpolated at the input's ``n`` frames.

        The edit's change (edited - source) is carried over this way and added to the input,
        so frames between the model's keep the source's own detail at any frame rate."""
        t = np.arange(n) * MODEL_FPS / fps
        k0 = np.minimum(np.floor(t).astype(int), len(x10) - 1)
        k1 = np.minimum(k0 + 1, len(x10) - 1)
        frac = (t - k0).reshape((n,) + (1,) * (x10.ndim - 1))
        return (1 - frac) * x10[k0] + frac * x10[k1]


def _check_fits(module: torch.nn.Module, state: dict, what: str) -> None:
    """ValueError, in words, when ``state`` is not ``module``'s (names or shapes of another
    network, such as an earlier ReFit's layers), instead of PyTorch's dump of every key."""
    expected = module.state_dict()
    problems = [(f"{len(keys)} {kind}, e.g. {keys[0]}") for kind, keys in (
        ("missing", [k for k in expected if k not in state]),
        ("unknown", [k for k in state if k not in expected]),
        ("of another shape", [k for k in expected if k in state and state[k].shape != expected[k].shape])) if keys]
    if problems:
        raise ValueError(f"{what} holds weights of another network than this version of ReFit runs "
                         f"(tensors {'; '.join(problems)}); use the weights that came with it, or train "
                         "with this version's scripts/train.py")


def played_ranges(motion: np.ndarray, fps: float, edits: list[Edit], weight: np.ndarray, texts,
                  play: Callable) -> list[tuple[Edit, float, bool, np.ndarray]]:
    """Put each range whose text is in ``texts`` played at a rate into ``motion`` (T, 28, 3),
    in place: ``play(text, first, ramp, fading frames)`` gives (the range played, its rate,
    whether in step; core/retime.py) or None to leave it. Where a range hands over to the next
    (``weight``, the edits' fade, under its own ramp) the next takes over as the fade does.
    -> (range, rate, in step, handover (n,)) of each range played."""
    played_ranges = []
    for first, last, text in edits:
        if text not in texts:
            continue
        span, frames = slice(first, last + 1), np.arange(first, last + 1)
        ramp = edit_weight(len(motion), fps, [(first, last, text)])[span]
        played = play(text, first, ramp, frames[(weight[span] < 1) & (frames > (first + last) / 2)])
        if played is None:
            continue
        handover = ramp / weight[span]   # 1 except where the range hands over to the next
        motion[span] += handover[:, None, None] * (played[0] - motion[span])
        played_ranges.append(((first, last, text), played[1], played[2], handover))
    return played_ranges


def edit_weight(n_frames: int, fps: float, edits: list[Edit]) -> np.ndarray:
    """(n_frames,) how much of the edit each frame gets: 0 outside every range, a smoothstep
    over BLEND_SECONDS at each range's ends, 1 inside.

    A range that reaches the clip's first or last frame does not fade there: there is no
    source frame beyond it to blend into, and fading would pull an edit that changed the
    path (a slower walk ends metres behind) back onto the source in a fraction of a second."""
    weight = np.zeros(n_frames)
    blend = max(int(round(BLEND_SECONDS * fps)), 1)
    for first, last, _ in _merged(edits):
        idx = np.arange(first, last + 1)
        fade_in = idx - first + 1 if first > 0 else np.full(len(idx), blend + 1)
        fade_out = last - idx + 1 if last < n_frames - 1 else np.full(len(idx), blend + 1)
        ramp = np.minimum(np.minimum(fade_in, fade_out) / (blend + 1), 1.0)
        weight[idx] = ramp * ramp * (3 - 2 * ramp)                     # smoothstep
    return weight


def in_place(source: np.ndarray) -> bool:
    """True for locomotion on the spot (a walk cycle without root travel): the feet step
    (a ball swings more than IN_PLACE_STEP_M back and forth under the pelvis) while the root
    never goes further than IN_PLACE_M horizontally from where it is on average. A body
    standing still is not: "walk forward" should take it somewhere."""
    joints = np.asarray(source)
    xy = joints[:, 0, :2]
    balls = joints[:, [ball for ball, _ in FEET], :2] - xy[:, None]
    stepping = (balls.max(axis=0) - balls.min(axis=0)).max() > IN_PLACE_STEP_M
    return bool(stepping and np.linalg.norm(xy - xy.mean(axis=0), axis=1).max() <= IN_PLACE_M)


def kept_in_place(source: np.ndarray, edited: np.ndarray, fps: float) -> np.ndarray:
    """``edited`` without the travel the edit added to an in-place source: the root's drift
    from the source, averaged over IN_PLACE_SECONDS (so the body's own sway stays), taken off
    every keypoint horizontally. "walk faster" on a cycle walks faster on the spot."""
    drift = np.asarray(edited)[:, 0, :2] - np.asarray(source)[:, 0, :2]
    width = 2 * max(int(round(IN_PLACE_SECONDS * fps / 2)), 1) + 1
    travel = smooth_in_time(drift, np.full(width, 1.0 / width))
    out = np.array(edited, dtype=np.float64)
    out[..., :2] -= travel[:, None]
    return out


def path_shifts(source: np.ndarray, unfaded: np.ndarray, fps: float,
                edits: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3) horizontal offsets for ``continue_path``: what each frame's edit is carried by
    (the offsets of the ranges before it), and what the source under it is carried by.

    Where a range starts fading out (BLEND_SECONDS before its end), the source is carried by
    the horizontal root distance the edit has put between them, from there to the clip's end
    (adding up over ranges): the fade blends the edit into the source as it continues from
    where the edited body is, so a slower walk does not slide back to the old path, and the
    frames after keep their own pose and planted feet. An offset under PATH_GAP_M (an arm
    raise) is not carried: the fade rejoins it, and the frames after stay the source's."""
    edits = validate_edits(len(source), edits)
    blend = max(int(round(BLEND_SECONDS * fps)), 1)
    shift_edit, shift = np.zeros((len(source), 3)), np.zeros((len(source), 3))
    for first, last, _ in _merged(edits):
        shift_edit[first:] = shift[first]
        if last >= len(source) - 1:
            continue
        at = max(last - blend, first)
        offset = np.zeros(3)
        offset[:2] = unfaded[at, 0, :2] - source[at, 0, :2]
        if np.linalg.norm(offset) >= PATH_GAP_M:   # nearer, the fade rejoins without a slide worth seeing
            shift[at:] = shift[at] + offset
    return shift_edit, shift


def path_gaps(source: np.ndarray, edited: np.ndarray, fps: float, edits: Sequence) -> list[tuple[Edit, float]]:
    """(edit, metres) for each range that ends before the clip does and whose edit moved the
    body off the source's path: the horizontal root distance where the range starts fading
    out. The character covers that gap in BLEND_SECONDS to meet the unedited frames (a slower
    walk ends behind), which an animator should hear about; a range that runs to the clip's
    last frame keeps its path and has no gap."""
    edits = validate_edits(len(source), edits)
    blend = max(int(round(BLEND_SECONDS * fps)), 1)
    gaps = []
    starts = {first for first, _, _ in edits}
    for first, last, text in edits:
        if last >= len(source) - 1 or last + 1 in starts:   # the clip's end, or handed over
            continue
        at = max(last - blend, first)
        gap = float(np.linalg.norm(np.asarray(edited)[at, 0, :2] - np.asarray(source)[at, 0, :2]))
        if gap >= PATH_GAP_M:
            gaps.append(((first, last, text), gap))
    return gaps


def faded_ranges(n_frames: int, fps: float, edits: Sequence) -> list[tuple[Edit, float]]:
    """(edit, share) for each range so short that its fades (BLEND_SECONDS each side) leave it
    less than SHORT_RANGE_SHARE of its change anywhere: the result is nearly the source."""
    edits = validate_edits(n_frames, edits)
    weight = edit_weight(n_frames, fps, edits)
    return [((first, last, text), float(weight[first:last + 1].max())) for first, last, text in edits
            if weight[first:last + 1].max() < SHORT_RANGE_SHARE]


def smooth_change(change: np.ndarray) -> np.ndarray:
    """(T, 28, 3) the edit's change at 10 fps, filtered in time (CHANGE_SMOOTHING), with what
    the filter took off kept where it is sharp for that joint (SHARP_FACTOR)."""
    smoothed = smooth_in_time(change, CHANGE_SMOOTHING)
    changed = np.abs(change).reshape(len(change), -1).max(1) > 0
    if not changed.any():
        return smoothed
    removed = change - smoothed
    size = np.linalg.norm(removed, axis=-1, keepdims=True)                        # (T, 28, 1)
    threshold = SHARP_FACTOR * np.median(size[changed], axis=0, keepdims=True)   # (1, 28, 1)
    return smoothed + removed * np.clip(size - threshold, 0, None) / np.maximum(size, 1e-12)


def smooth_in_time(x: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(T, ...) filtered along time with an odd-length kernel, the end frames repeated."""
    r = len(weights) // 2
    padded = np.concatenate([np.repeat(x[:1], r, 0), x, np.repeat(x[-1:], r, 0)])
    return sum(w * padded[i:i + len(x)] for i, w in enumerate(weights))


def _moved_keypoints(moves10: np.ndarray, radius: int) -> np.ndarray:
    """(T10, 28) what each keypoint took of the edit, spread over ``radius`` frames either
    side (as far as smoothing carries a change in time), the legs moving where the pelvis
    does (they hang off it, so their bones must follow the edit to keep planted feet)."""
    padded = np.concatenate([np.repeat(moves10[:1], radius, 0), moves10, np.repeat(moves10[-1:], radius, 0)])
    out = np.max([padded[i:i + len(moves10)] for i in range(2 * radius + 1)], axis=0)
    legs = np.flatnonzero(kp.part_mask("left_leg") + kp.part_mask("right_leg"))
    out[:, legs] = np.maximum(out[:, legs], out[:, :1])
    return out


def _merged(edits: list[Edit]) -> list[Edit]:
    """Touching edits as one range: no fade where one instruction hands over to the next."""
    out: list[Edit] = []
    for first, last, text in edits:
        if out and first == out[-1][1] + 1:
            out[-1] = (out[-1][0], last, out[-1][2])
        else:
            out.append((first, last, text))
    return out


def _padded(x: np.ndarray, start: int, length: int) -> np.ndarray:
    """x[start:start+length], the last frame repeated past the end."""
    idx = np.minimum(np.arange(start, start + length), len(x) - 1)
    return x[idx]


_LOADED: dict[Path, Editor] = {}
_LOADED_LOCK = threading.Lock()


def default_editor(path: str | Path = EDITOR_PATH) -> Editor:
    """The model in ``path`` (the shipped one by default), loaded once per process."""
    path = Path(path).resolve()
    with _LOADED_LOCK:
        if path not in _LOADED:
            _LOADED[path] = Editor(path)
        return _LOADED[path]


def edit_keypoints(joints, fps, edits, options: EditOptions | None = None, **overrides) -> np.ndarray:
    """Edit (T, 28, 3) float32 keypoints (Blender world, Z up, metres) at ``fps``.

    ``edits``: (first_frame, last_frame, text) with 0-based inclusive frame indices into
    ``joints``. ``options``: an EditOptions (default ``ENGINE_DEFAULTS``: the paper's DDPM),
    or its fields by name (``seed=1, sampler="ddim"``). Returns (T, 28, 3) at the same fps;
    frames outside every edit are the source exactly (with ``continue_path``, moved along with
    the edit). Same seed, same result.
    Bad input raises ValueError with a message to act on.
    """
    return default_editor().edit(joints, fps, edits, options, **overrides)
