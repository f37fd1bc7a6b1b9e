"""The editing engine's contract: shapes, determinism, untouched frames, bad input.

These tests run the real sampling code on a tiny randomly initialised model written in the
shipped checkpoint format, so they check the machinery, not the trained model's quality
(scripts/evaluate.py measures that).
"""

import re
from pathlib import Path

import numpy as np
import pytest
import torch

from refit_addon.core import keypoints as kp
from refit_addon.core import understanding
from refit_addon.core.canonical import NormalizationStats
from refit_addon.core.diffusion import SchedulerConfig
from refit_addon.core.feet import CONTACT_MARGIN, FEET, ground_height, lock_feet
from refit_addon.core.engine import (CHANGE_SMOOTHING, Editor, path_gaps, save_editor, smooth_change, smooth_in_time,
                                     validate_edits)
from refit_addon.core.model import BodyPartCoordinator, MotionDenoiser
from refit_addon.core.procedural import walk_keypoints


@pytest.fixture(scope="module")
def editor(tiny_editor):
    return tiny_editor


@pytest.fixture(scope="module")
def walk():
    return walk_keypoints(90, fps=30.0).astype(np.float32)


def test_weights_of_another_network_are_refused_clearly(tmp_path, tiny_config):
    """A file whose tensors do not fit the network its config describes (say, an earlier
    ReFit's layer names) is a ValueError that says so, not PyTorch's state-dict dump."""
    from refit_addon.core.model import load_checkpoint, save_checkpoint

    cfg = tiny_config
    stats = NormalizationStats(np.array([-1.0, 0.0, -1.0]), np.array([1.0, 1.8, 1.0]))
    good = tmp_path / "good.safetensors"
    save_editor(good, MotionDenoiser(cfg), None, stats, SchedulerConfig(), window=16, context=2, fp16=False)
    states, meta = load_checkpoint(good)
    renamed = {k.replace("backbone.blocks.", "backbone.encoder.layers."): v for k, v in states["denoiser"].items()}
    bad = tmp_path / "bad.safetensors"
    save_checkpoint(bad, {"denoiser": _StateOnly(renamed)}, meta["config"],
                    {k: v for k, v in meta.items() if k not in ("format", "modules", "config", "dtype")})
    with pytest.raises(ValueError, match=r"^\S+'s denoiser holds weights of another network .*\d+ missing, e\.g\. backbone\.blocks\..*; "
                                         r"\d+ unknown, e\.g\. backbone\.encoder\.layers\."):
        Editor(bad)
    key = next(iter(states["denoiser"]))
    reshaped = {**states["denoiser"], key: torch.zeros(1)}
    save_checkpoint(bad, {"denoiser": _StateOnly(reshaped)}, meta["config"],
                    {k: v for k, v in meta.items() if k not in ("format", "modules", "config", "dtype")})
    with pytest.raises(ValueError, match=rf"\(tensors 1 of another shape, e\.g\. {re.escape(key)}\)"):
        Editor(bad)
    # The coordinator is checked the same way, and named.
    with_coordinator = tmp_path / "coordinated.safetensors"
    save_editor(with_coordinator, MotionDenoiser(cfg), BodyPartCoordinator(cfg), stats, SchedulerConfig(), window=16,
                context=2, fp16=False)
    states, meta = load_checkpoint(with_coordinator)
    extra = {**states["coordinator"], "head.extra": torch.zeros(2)}
    save_checkpoint(bad, {"denoiser": _StateOnly(states["denoiser"]), "coordinator": _StateOnly(extra)}, meta["config"],
                    {k: v for k, v in meta.items() if k not in ("format", "modules", "config", "dtype")})
    with pytest.raises(ValueError) as err:
        Editor(bad)
    assert str(err.value) == (f"{bad}'s coordinator holds weights of another network than this version of ReFit runs "
                              "(tensors 1 unknown, e.g. head.extra); use the weights that came with it, or train with "
                              "this version's scripts/train.py")


class _StateOnly(torch.nn.Module):
    """A module whose state dict is the given one (to write a checkpoint of arbitrary names)."""

    def __init__(self, state):
        super().__init__()
        self._state = state

    def state_dict(self, *args, **kwargs):
        return dict(self._state)


def test_frames_outside_the_ranges_are_the_source(editor, walk):
    out = editor.edit(walk, 30.0, [(20, 50, "raise the right hand"), (51, 70, "walk like an old man")],
                      sampler="ddim")
    assert out.shape == walk.shape and out.dtype == np.float32
    np.testing.assert_array_equal(out[:20], walk[:20])
    np.testing.assert_array_equal(out[71:], walk[71:])
    assert np.abs(out[30:60] - walk[30:60]).max() > 1e-4  # the (random) model changed something


def test_the_parts_an_instruction_does_not_name_keep_the_source(editor, walk):
    """The (random) network moves every joint; with keep_other_parts only the named arm moves."""
    right_arm = kp.part_mask("right_arm") > 0
    edits = [(0, 89, "raise the right arm")]      # a training instruction: certain what it names
    held = editor.edit(walk, 30.0, edits, sampler="ddim", foot_lock=False)
    free = editor.edit(walk, 30.0, edits, sampler="ddim", foot_lock=False, keep_other_parts=False)
    assert np.abs(free[:, ~right_arm] - walk[:, ~right_arm]).max() > 1e-3
    np.testing.assert_allclose(held[:, ~right_arm], walk[:, ~right_arm], atol=1e-5)
    assert np.abs(held[:, right_arm] - walk[:, right_arm]).max() > 1e-3


def test_the_editor_says_how_it_reads_an_instruction(editor):
    """Kind, parts, nearest known instructions and whether it knows the text (core/understanding.py)."""
    arm, style, noise, other = editor.understand(["raise the right arm", "walk like an old man", "asdfgh",
                                                  "lève la main droite plus haut"])
    assert arm.parts == "the right arm" and arm.kind in ("adjustment", "body part") and arm.known
    assert style.parts == "the whole body" and style.kind == "style" and style.known
    assert "old" in style.nearest[0][0] and style.similarity > 0.9
    for reading in (noise, other):
        assert not reading.known and reading.similarity < understanding.KNOWN_SIMILARITY
        assert reading.warning().startswith(f"ReFit does not know '{reading.text}'; closest: '")
    assert arm.warning() is None and len(arm.nearest) == understanding.REPORTED
    assert [s for _, s in arm.nearest] == sorted((s for _, s in arm.nearest), reverse=True)


def test_known_instructions_are_the_training_ones_and_held_out_phrasings_are_not():
    """The shipped table holds training instructions with their kinds; no held-out phrasing or
    unknown text is one of them (they measure wording training never saw)."""
    from refit_addon.training import heldout_phrasings as hp
    from refit_addon.training.instructions import instructions_for

    known = understanding.KnownInstructions.load()
    assert len(known.texts) == len(set(known.texts)) > 10_000
    assert set(known.kinds) == {"style", "body part", "adjustment", "keep"}
    assert known.kinds[known.texts.index("walk like an old person")] == "style"
    assert known.adjustments[known.texts.index("raise the right arm by 30 degrees")] == "arm_raise"
    assert known.amounts["arm_raise"] == {"unit": "deg", "largest": 45.0}
    assert known.amounts["crouch"] == {"unit": "m", "largest": 0.2}
    held = [t for texts in hp.heldout().values() for t in texts] + [t for ts in hp.UNKNOWN.values() for t in ts]
    assert len(held) == len(set(held))
    assert not set(held) & set(known.texts)
    assert not {t.lower() for t in held} & set(instructions_for(("keep",)))
    norms = np.linalg.norm(known.vectors, axis=1)
    np.testing.assert_allclose(norms, 1.0, atol=2e-3)


def test_the_known_threshold_separates_held_out_phrasings_from_unknown_text(editor):
    """At KNOWN_SIMILARITY most held-out phrasings read as known and no unknown text does
    (the model card's calibration table)."""
    from refit_addon.training import heldout_phrasings as hp

    held = [t for texts in hp.heldout().values() for t in texts]
    unknown = [t for texts in hp.UNKNOWN.values() for t in texts]
    assert np.mean([r.known for r in editor.understand(held)]) >= 0.9
    assert not any(r.known for r in editor.understand(unknown))


def test_an_instruction_that_restyles_gets_a_third_of_the_guidance_on_the_legs(editor, walk, monkeypatch):
    """Guidance scales a change linearly, which suits a raised arm but glides the feet of a
    style or a speed (as the part predictor reads them): a style is sampled at w / 3 on the
    pelvis and legs and at w on the upper body, a speed at w / 3 everywhere (w on its arms
    hurries them and misreads its rate), the rest at w everywhere."""
    import refit_addon.core.engine as engine

    used = []

    class Recording(engine.GuidedDenoiser):
        def __init__(self, *args):
            super().__init__(*args)
            used.append((self.guidance.expand(84).reshape(-1, 3).numpy(), float(self.travel_guidance)))

    monkeypatch.setattr(engine, "GuidedDenoiser", Recording)
    upper = kp.part_mask("upper_body") > 0
    for text, w, arms, legs in (("do it slower", 3.0, 1.0, 1.0), ("walk like an old man", 6.0, 6.0, 2.0),
                                ("raise the right arm", 3.0, 3.0, 3.0)):
        used.clear()
        editor.edit(walk, 30.0, [(0, 89, text)], sampler="ddim", guidance=w)
        assert used, text
        for guidance, travel in used:
            np.testing.assert_allclose(guidance[upper], arms, rtol=1e-4, err_msg=text)
            np.testing.assert_allclose(guidance[~upper], legs, rtol=1e-4, err_msg=text)
            assert np.ptp(guidance, axis=1).max() == 0 and travel == pytest.approx(min(legs, 1.0), rel=1e-4)


@pytest.mark.parametrize("sampler", ["ddim", "ddpm"])
def test_same_seed_same_result_and_another_seed_another_take(editor, walk, sampler):
    """With either sampler: the seed alone decides the take (DDPM's step noise too)."""
    edits = [(10, 60, "kick higher")]
    a = editor.edit(walk, 30.0, edits, seed=7, sampler=sampler)
    torch.manual_seed(123)                        # a global generator must not matter
    b = editor.edit(walk, 30.0, edits, seed=7, sampler=sampler)
    c = editor.edit(walk, 30.0, edits, seed=8, sampler=sampler)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-5


def test_ranges_that_share_one_frame_are_refused():
    with pytest.raises(ValueError, match="overlap"):
        validate_edits(90, [(10, 40, "raise the arm"), (40, 60, "bow")])
    assert len(validate_edits(90, [(10, 40, "raise the arm"), (41, 60, "bow")])) == 2


def test_touching_ranges_are_one_run_whose_next_instruction_fades_in_before_the_switch():
    from refit_addon.core.engine import SWITCH_OVERLAP, plan_windows

    plan = plan_windows([(30, 120, "raise the arm"), (121, 240, "bow")], 30.0, 100, window=16, context=2)
    first_bow = next(i for i, w in enumerate(plan) if w.text == "bow")
    switch = plan[first_bow - 1].last + 1                     # the first 10 fps frame of "bow"
    bow = plan[first_bow]
    assert bow.start + 2 < switch and bow.blend == (switch - SWITCH_OVERLAP, switch)
    assert bow.start == switch - SWITCH_OVERLAP - 2            # its context: the arm edit's own frames
    assert all(w.progress == 0.0 for w in (plan[0], bow))      # each instruction's progress starts at 0
    apart = plan_windows([(30, 120, "raise the arm"), (150, 240, "bow")], 30.0, 100, window=16, context=2)
    assert next(w for w in apart if w.text == "bow").blend == (0, 0)   # a range of its own: no crossfade


def test_the_fast_sampler_runs_every_step_down_to_the_clean_motion(editor, walk, monkeypatch):
    """DDIM's 10 steps per window, the last one to t = -1 (x0 itself)."""
    from refit_addon.core import diffusion
    from refit_addon.core.options import SAMPLERS

    seen = []
    original = diffusion.DDIMScheduler.step

    def step(self, model_output, t, sample, noise=None):
        seen.append((int(t), self._prev_timestep(int(t))))
        return original(self, model_output, t, sample, noise)

    monkeypatch.setattr(diffusion.DDIMScheduler, "step", step)
    editor.edit(walk, 30.0, [(10, 30, "raise the right hand")], sampler="ddim")
    windows = len(seen) // SAMPLERS["ddim"]
    assert windows >= 1 and len(seen) == windows * SAMPLERS["ddim"]
    assert [prev for _, prev in seen[:SAMPLERS["ddim"]]][-1] == -1
    assert [t for t, _ in seen[:SAMPLERS["ddim"]]] == list(range(99, -1, -10))


def test_the_papers_sampler_is_ddpm_with_every_one_of_its_steps(editor, walk, monkeypatch):
    from refit_addon.core import diffusion
    from refit_addon.core.options import SAMPLERS

    seen = []
    original = diffusion.DDPMScheduler.step
    monkeypatch.setattr(diffusion.DDPMScheduler, "step",
                        lambda self, out, t, sample, noise=None: seen.append(int(t)) or original(self, out, t, sample, noise))
    editor.edit(walk, 30.0, [(10, 30, "raise the right hand")], sampler="ddpm")
    assert SAMPLERS["ddpm"] == 100 and seen[:100] == list(range(99, -1, -1)) and len(seen) % 100 == 0


@pytest.mark.parametrize("text", ["walk like an old man", "walk sadly"])
def test_foot_lock_holds_the_planted_feet_of_an_edit(walk, text):
    """With the shipped model, a foot on the ground travels less with foot lock than without,
    and the sliding measure (core/rigspace.py) reads it: the source's, within 2 points."""
    from refit_addon.core import rigspace
    from refit_addon.core.engine import default_editor

    editor = default_editor()
    edits = [(0, 89, text)]
    free = editor.edit(walk, 30.0, edits, sampler="ddim", foot_lock=False)
    held = editor.edit(walk, 30.0, edits, sampler="ddim")
    ground = ground_height(walk)
    balls = [ball for ball, _ in FEET]
    for ball in balls:
        low = free[:, ball, 2] < ground + CONTACT_MARGIN
        steps = low[1:] & low[:-1]

        def travel(x):
            return np.linalg.norm(np.diff(x[:, ball, :2], axis=0), axis=-1)[steps].sum()

        assert travel(held) < 0.8 * travel(free)
    source = rigspace.foot_sliding(walk[:, balls], 30.0, ground)
    assert rigspace.foot_sliding(free[:, balls], 30.0, ground) > source + 0.05   # there is sliding to hold
    assert rigspace.foot_sliding(held[:, balls], 30.0, ground) <= source + 0.02
    assert held[:, balls, 2].min() >= ground - 1e-6        # and no foot goes through the floor


def test_boundaries_fade_without_a_pop(editor, walk):
    out = editor.edit(walk, 30.0, [(15, 75, "lean forward")], sampler="ddim")
    # At the first and last edited frame the edit has barely started / almost ended.
    step_in = np.abs(out[15] - walk[15]).max()
    middle = np.abs(out[45] - walk[45]).max()
    assert step_in < 0.25 * middle + 1e-6


def test_no_fade_at_the_clips_own_ends(editor, walk):
    """An edit that runs to the last frame keeps its full weight there (nothing to blend into)."""
    out = editor.edit(walk, 30.0, [(45, 89, "lean forward")], sampler="ddim")
    inside = editor.edit(walk, 30.0, [(45, 88, "lean forward")], sampler="ddim")
    assert np.abs(out[89] - walk[89]).max() > 0.5 * np.abs(out[80] - walk[80]).max() > 1e-4
    np.testing.assert_array_equal(inside[89], walk[89])
    assert np.abs(inside[88] - walk[88]).max() < 0.25 * np.abs(inside[75] - walk[75]).max() + 1e-6


def test_path_gaps_name_ranges_that_end_off_the_source_path(walk):
    """A range that leaves the body behind its source path where it fades out is reported,
    with the gap; one that runs to the clip's end, hands over to the next, or stays on the
    path is not."""
    behind = walk.copy()
    lag = np.clip((np.arange(90) - 20) / 40, 0, None)[:, None] * np.array([0.0, 0.5, 0.0])  # 0.5 m per 40 frames
    behind[:, :, :] += lag[:, None, :]
    edits = [(20, 50, "walk like an old man"), (60, 89, "slower")]
    gaps = path_gaps(walk, behind, 30.0, edits)
    assert [e for e, _ in gaps] == [edits[0]]
    assert gaps[0][1] == pytest.approx(0.5 * (50 - 6 - 20) / 40, abs=1e-6)   # where the fade starts
    assert path_gaps(walk, behind, 30.0, [(20, 40, "slower"), (41, 60, "old")])[0][0] == (41, 60, "old")
    assert path_gaps(walk, walk + 0.05, 30.0, edits) == []                      # under 10 cm
    assert [e for e, _ in path_gaps(walk, behind, 30.0, [(20, 88, "slower")])] == [(20, 88, "slower")]  # one frame left


def test_empty_edit_list_returns_the_source(editor, walk):
    np.testing.assert_array_equal(editor.edit(walk, 30.0, []), walk)


def test_progress_callback_reports_each_window_and_ends_at_one(editor, walk):
    from refit_addon.core.engine import plan_windows

    seen = []
    editor.edit(walk, 30.0, [(0, 89, "walk faster")], sampler="ddim", progress=seen.append)
    n = len(plan_windows([(0, 89, "walk faster")], 30.0, 30, editor.window, editor.context))
    assert n > 1 and seen == pytest.approx([min(k / n, 0.99) for k in range(1, n + 1)] + [1.0])


def test_the_coordinator_pushes_only_in_the_last_steps_of_the_stochastic_sampler(editor, walk, monkeypatch):
    """Appendix B.6: the body-part coordinator's gradient acts in the final COORDINATOR_STEPS
    steps of DDPM; DDIM (no variance) and a run with no such steps are as without it."""
    from refit_addon.core import engine

    edits = [(10, 60, "raise the right arm")]
    run = lambda sampler: editor.edit(walk, 30.0, edits, sampler=sampler, seed=2)  # noqa: E731
    pushed, fast = run("ddpm"), run("ddim")
    monkeypatch.setattr(engine, "COORDINATOR_STEPS", 0)
    no_steps = run("ddpm")
    monkeypatch.setattr(editor, "coordinator", None)
    without = run("ddpm")
    assert not np.array_equal(pushed, without)       # small with the tiny random coordinator, never 0
    np.testing.assert_array_equal(no_steps, without)
    np.testing.assert_array_equal(run("ddim"), fast)


def test_an_edit_fades_in_and_out_with_a_smoothstep_except_at_the_clips_ends():
    from refit_addon.core.engine import edit_weight

    up, down = 1 / 3, 2 / 3                                            # 0.2 s at 10 fps: 2 frames of fade
    smooth = [r * r * (3 - 2 * r) for r in (up, down)]
    np.testing.assert_allclose(edit_weight(20, 10.0, [(5, 14, "x")]),
                               [0] * 5 + smooth + [1] * 6 + smooth[::-1] + [0] * 5)
    np.testing.assert_allclose(edit_weight(20, 10.0, [(0, 9, "x"), (10, 19, "y")]), np.ones(20))
    np.testing.assert_allclose(edit_weight(20, 10.0, [(1, 19, "x")])[:4], [0] + smooth + [1])   # not the clip's first


def test_an_edit_of_nothing_is_the_source_with_no_weight(editor, walk):
    m = editor.edit_motion(walk, 30.0, [])
    np.testing.assert_array_equal(m.joints, walk)
    assert m.weight.shape == (90,) and not m.weight.any() and m.moves.shape == (90, 28) and not m.moves.any()
    assert m.shift.shape == (90, 3) and not m.shift.any() and not m.kept_in_place


def test_the_editor_of_a_file_is_loaded_from_that_file_once(tmp_path, tiny_config):
    from refit_addon.core.engine import default_editor

    path = tmp_path / "mine.safetensors"
    stats = NormalizationStats(np.array([-1.0, 0.0, -1.0]), np.array([1.0, 1.8, 1.0]))
    save_editor(path, MotionDenoiser(tiny_config), None, stats, SchedulerConfig(), window=12, context=3, fp16=False)
    loaded = default_editor(path)
    assert default_editor(str(path)) is loaded
    assert (loaded.config, loaded.window, loaded.context) == (tiny_config, 12, 3)


def test_what_a_keypoint_took_of_the_edit_spreads_as_far_as_smoothing_carries():
    from refit_addon.core.engine import _moved_keypoints

    moves = np.zeros((12, 28))
    moves[5, kp.KEYPOINT_INDEX["right_wrist"]] = 1.0
    moves[11, kp.KEYPOINT_INDEX["left_wrist"]] = 0.5
    moves[0, 0] = 0.25                                              # the pelvis: the legs follow it
    moves[1, kp.KEYPOINT_INDEX["head"]] = 1.0
    out = _moved_keypoints(moves, 2)
    np.testing.assert_array_equal(out[:, kp.KEYPOINT_INDEX["head"]], [1, 1, 1, 1] + [0] * 8)
    np.testing.assert_array_equal(out[:, kp.KEYPOINT_INDEX["right_wrist"]], [0, 0, 0, 1, 1, 1, 1, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(out[:, kp.KEYPOINT_INDEX["left_wrist"]], [0] * 9 + [0.5] * 3)
    legs = np.flatnonzero(kp.part_mask("left_leg") + kp.part_mask("right_leg"))
    np.testing.assert_array_equal(out[:, legs], np.repeat([[0.25]] * 3 + [[0.0]] * 9, len(legs), 1))


def test_an_fp16_editor_file_holds_half_precision(tmp_path, tiny_config):
    from safetensors import safe_open

    stats = NormalizationStats(np.array([-1.0, 0.0, -1.0]), np.array([1.0, 1.8, 1.0]))
    sizes = {}
    for fp16 in (True, False):
        path = tmp_path / f"{fp16}.safetensors"
        save_editor(path, MotionDenoiser(tiny_config), None, stats, SchedulerConfig(), window=16, context=2, fp16=fp16)
        with safe_open(str(path), "pt") as f:
            dtypes = {f.get_tensor(k).dtype for k in f.keys() if f.get_tensor(k).is_floating_point()}
        assert dtypes == ({torch.float16} if fp16 else {torch.float32})
        sizes[fp16] = path.stat().st_size
    assert sizes[True] < 0.6 * sizes[False]


def test_the_switch_fades_the_next_instruction_in_before_its_frame():
    from refit_addon.core.engine import switch_fade

    frames = np.arange(3, 11)
    np.testing.assert_allclose(switch_fade(frames, (5, 8)), [0, 0, 1 / 4, 2 / 4, 3 / 4, 1, 1, 1])
    np.testing.assert_array_equal(switch_fade(frames, (0, 0)), np.ones(8))   # a run's first instruction


@pytest.mark.parametrize("edits, message", [
    ([(10, 20, "  ")], "has no instruction"),
    ([(10, 200, "raise the arm")], "outside the motion's frames 0-89"),
    ([(10, 40, "raise the arm"), (30, 60, "bow")], "overlap"),
    ([(40, 10, "raise the arm")], "is after last frame"),
    ([(10, 20)], "must be"),
    (None, "edits must be a list"),
    ([(10, 20, 7)], "the instruction must be text, got 7"),
    ([(float("nan"), 20, "wave")], "frames must be whole numbers"),
    ([(None, 20, "wave")], "frames must be whole numbers"),
    ([(10.5, 20, "wave")], "frames must be whole numbers"),
])
def test_bad_edits_raise_clear_errors(edits, message):
    with pytest.raises(ValueError, match=message):
        validate_edits(90, edits)


def test_public_api_is_reachable_from_the_core_package():
    import refit_addon.core

    from refit_addon.core.engine import edit_keypoints
    assert refit_addon.core.edit_keypoints is edit_keypoints


def test_bad_motion_raises(editor, walk):
    with pytest.raises(ValueError, match="shape"):
        editor.edit(walk[:, :22], 30.0, [(0, 10, "bow")])
    bad = walk.copy()
    bad[5, 3, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        editor.edit(bad, 30.0, [(0, 10, "bow")])
    with pytest.raises(ValueError, match="sampler"):
        editor.edit(walk, 30.0, [(0, 10, "bow")], sampler="euler")
    for fps in ("30", float("nan"), 0.0, True):
        with pytest.raises(ValueError, match="fps must be a positive number"):
            editor.edit(walk, fps, [(0, 10, "bow")])


def test_the_residual_scale_multiplies_what_the_network_predicts(tmp_path, walk, tiny_config):
    """A denoiser that always predicts the same x0 residual r: the edit is source + r * scale
    (in the first window, whose context is the source; later ones are placed by what came before)."""
    cfg = tiny_config
    stats = NormalizationStats(np.array([-1.0, 0.0, -1.0]), np.array([1.0, 1.8, 1.0]))
    denoiser = MotionDenoiser(cfg)
    with torch.no_grad():
        denoiser.out.weight.zero_()
        denoiser.out.bias.fill_(0.01)
    moved = []
    for scale in (1.0, 3.0):
        path = tmp_path / f"constant_{scale}.safetensors"
        save_editor(path, denoiser, None, stats, SchedulerConfig(), window=16, context=2,
                    residual_scale=(scale, scale, scale), fp16=False)
        out = Editor(path).edit(walk, 30.0, [(0, 89, "lean forward")], sampler="ddim", foot_lock=False,
                                keep_other_parts=False)
        moved.append(np.abs(out[10:40] - walk[10:40]).mean())   # 10 fps frames 3-13: window 1
    assert moved[0] > 1e-4
    assert moved[1] / moved[0] == pytest.approx(3.0, rel=0.05)


def test_the_last_window_holds_only_the_clips_own_frames(editor):
    """34 frames at 10 fps: windows at 0, 14 and 28; the last one is 6 frames long instead of 16
    with the final source frame repeated 10 times (a body standing still the network never saw)."""
    widths = []
    hook = editor.denoiser.source_in.register_forward_hook(lambda m, args, out: widths.append(args[0].shape[1]))
    try:
        editor.edit(walk_keypoints(102, fps=30.0), 30.0, [(0, 101, "lean forward")], sampler="ddim")
    finally:
        hook.remove()
    assert widths == [16, 16, 6]


def test_the_change_filter_keeps_slow_motion_and_removes_frame_noise():
    """The edit's change is smoothed before it is applied: a quadratic trend (a raised arm
    easing in) passes exactly, frame-to-frame alternation (sampling noise) is cut by 4x+."""
    t = np.arange(40, dtype=np.float64)
    trend = (0.002 * (t - 20) ** 2)[:, None, None] * np.ones((1, 28, 3))       # (T, 28, 3)
    smoothed = smooth_in_time(trend, CHANGE_SMOOTHING)
    np.testing.assert_allclose(smoothed[3:-3], trend[3:-3], atol=1e-12)       # interior: exact
    noise = ((-1.0) ** t)[:, None, None] * np.full((1, 28, 3), 0.01)
    assert np.abs(smooth_in_time(noise, CHANGE_SMOOTHING)[3:-3]).max() < 0.25 * 0.01
    np.testing.assert_array_equal(smooth_in_time(np.zeros((5, 28, 3)), CHANGE_SMOOTHING), 0.0)
    assert CHANGE_SMOOTHING.sum() == pytest.approx(1.0)


def test_the_change_filter_keeps_a_sharp_peak():
    """A kick's lift (a 3-frame peak on one foot) over sampling noise on every joint: the noise
    is filtered as before, the peak is not rounded off."""
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, 0.003, (40, 28, 3))
    peak = np.zeros((40, 28, 3))
    peak[19:22, 10, 2] = [0.1, 0.25, 0.1]                                       # the left foot
    kept = smooth_change(noise + peak)
    rounded = smooth_in_time(noise + peak, CHANGE_SMOOTHING)
    assert rounded[20, 10, 2] < 0.15                                            # the filter alone
    assert 0.2 < kept[20, 10, 2] < (noise + peak)[20, 10, 2]                   # kept, never overshot
    others = np.ones(28, bool)
    others[10] = False
    np.testing.assert_allclose(kept[:, others], rounded[:, others], atol=0.003)   # noise: filtered
    np.testing.assert_array_equal(smooth_change(np.zeros((5, 28, 3))), 0.0)


def _sliding_foot(n=40):
    """A still body whose left foot is down and sliding 1 cm a frame over frames 10-29, up elsewhere."""
    joints = np.tile(walk_keypoints(1, fps=30.0)[:1], (n, 1, 1)).astype(np.float64)
    ball, ankle = FEET[0]
    ground = ground_height(joints)
    up = np.full(n, 0.2)
    up[10:30] = 0.0
    joints[:, ball, 2] = ground + up
    joints[:, ankle, 2] = ground + 0.08 + up
    joints[:, [ball, ankle], 0] += (0.01 * np.arange(n))[:, None]
    return joints, ground, ball, ankle


def test_a_planted_foot_is_held_and_nothing_else_moves():
    joints, ground, ball, ankle = _sliding_foot()
    out = lock_feet(joints, ground, 30.0, np.ones(len(joints)))
    assert np.ptp(out[10:30, ball, :2], axis=0).max() < 1e-9                      # held still
    np.testing.assert_allclose(out[:, ankle] - joints[:, ankle], out[:, ball] - joints[:, ball], atol=1e-12)  # rigid
    np.testing.assert_array_equal(out[..., 2], joints[..., 2])                      # heights kept
    others = [i for i in range(28) if i not in (ball, ankle)]   # the right foot stands still: stays
    np.testing.assert_allclose(out[:, others], joints[:, others], atol=1e-12)
    np.testing.assert_allclose(out[:5], joints[:5], atol=1e-12)                     # far from the contact
    np.testing.assert_allclose(out[35:], joints[35:], atol=1e-12)
    assert np.abs(np.diff(out[:, ball, 0])).max() < 0.04                           # faded in, no pop
    # where the edit does not reach (weight 0) the lock does not either
    np.testing.assert_array_equal(lock_feet(joints, ground, 30.0, np.zeros(len(joints))), joints)


def test_a_foot_planted_through_the_fade_stands_still_in_the_faded_motion():
    """The edit plants a foot 7 cm beside the source's plant, inside the range, and the
    contact lasts into the range's fade-out: held so that the faded foot stands still, nearly
    where the source has it when the contact lasts to the fade's end, at the edit's place when
    it ends as the fade begins; with no reference given the fade slides it."""
    joints, ground, ball, ankle = _sliding_foot()        # planted on frames 10-29
    source = joints.copy()
    source[:, [ball, ankle], 1] += 0.07                    # the source's plant: 7 cm aside
    for fade_start, near_source in ((20, True), (29, False)):
        weight = np.ones(len(joints))
        weight[fade_start:fade_start + 10] = np.linspace(1, 0, 12)[1:-1]
        weight[fade_start + 10:] = 0.0
        moves = (weight > 0).astype(float)
        for reference in (source, None):
            out = lock_feet(joints, ground, 30.0, moves, weight, reference)
            faded = source + weight[:, None, None] * (out - source)
            travel = np.linalg.norm(np.diff(faded[10:30, ball, :2], axis=0), axis=-1).sum()
            assert (travel < 1e-9) == (reference is not None), travel
        out = lock_feet(joints, ground, 30.0, moves, weight, source)
        faded_y = (source + weight[:, None, None] * (out - source))[10:30, ball, 1]
        offset = faded_y[0] - joints[10, ball, 1]            # from the edit's plant towards the source's
        assert (offset > 0.05) == near_source and 0 <= offset <= 0.07 + 1e-9, offset


def test_a_foot_the_edit_puts_under_the_floor_is_raised_onto_it():
    """A ball below the source's floor is raised onto it with its ankle (a foot through the
    floor in the render; floor-relative, the whole body looked lifted); only where the edit
    reaches, and nothing above the floor moves up or down."""
    joints, ground, ball, ankle = _sliding_foot()
    sunk = joints.copy()
    sunk[12:20, [ball, ankle], 2] -= 0.03                     # 3 cm into the floor while planted
    weight = np.ones(len(joints))
    weight[18:] = 0.0                                         # the edit's reach ends at frame 18
    out = lock_feet(sunk, ground, 30.0, weight)
    np.testing.assert_allclose(out[12:18, ball, 2], ground, atol=1e-12)
    np.testing.assert_allclose(out[:, ankle, 2] - sunk[:, ankle, 2], out[:, ball, 2] - sunk[:, ball, 2], atol=1e-12)
    np.testing.assert_array_equal(out[18:], sunk[18:])        # outside the edit: as it was
    np.testing.assert_array_equal(out[:12, :, 2], sunk[:12, :, 2])
    others = [i for i in range(28) if i not in (ball, ankle)]
    np.testing.assert_allclose(out[:, others], sunk[:, others], atol=1e-12)


def test_a_contact_that_runs_on_into_the_source_is_held_where_the_source_has_it():
    """Where the lock may not move a foot (weight 0: the unedited source after a range), a
    contact the edit puts down that runs on into those frames is held where they have it, so
    the fade does not slide the foot from the edit's plant to the source's."""
    joints, ground, ball, ankle = _sliding_foot()
    weight = np.ones(len(joints))
    weight[25:] = 0.0                                        # the contact's last 5 frames are the source's
    out = lock_feet(joints, ground, 30.0, weight)
    held = joints[25:30, ball, :2].mean(axis=0)
    np.testing.assert_allclose(out[10:25, ball, :2], np.broadcast_to(held, (15, 2)), atol=1e-12)
    np.testing.assert_array_equal(out[25:], joints[25:])     # the source's frames are not moved
    np.testing.assert_allclose(out[:, ankle] - joints[:, ankle], out[:, ball] - joints[:, ball], atol=1e-12)
    # a foot the edit never lifts (down from before the range to after it, or to the clip's
    # end: a wider stance) keeps the edit's place, held at its own mean
    joints[:, ball, 2] = ground
    for last in (29, len(joints) - 1):
        weight = np.zeros(len(joints))
        weight[10:last + 1] = 1.0
        out = lock_feet(joints, ground, 30.0, weight)
        mine = joints[10:last + 1, ball, :2].mean(axis=0)
        np.testing.assert_allclose(out[10:last + 1, ball, :2], np.broadcast_to(mine, (last - 9, 2)), atol=1e-12)


def test_foot_lock_only_moves_the_feet_inside_the_edit(editor, walk):
    edits = [(20, 70, "walk like an old man")]
    free = editor.edit(walk, 30.0, edits, sampler="ddim", foot_lock=False)
    held = editor.edit(walk, 30.0, edits, sampler="ddim")
    feet = [i for foot in FEET for i in foot]
    others = [i for i in range(28) if i not in feet]
    np.testing.assert_array_equal(held[:, others], free[:, others])
    np.testing.assert_array_equal(held[:20], walk[:20])
    np.testing.assert_array_equal(held[71:], walk[71:])
    # heights: a foot is only raised, the ankle with its ball or more (a heel lifted to stay in
    # the leg's reach), and never left under the floor
    lift = held[:, feet, 2] - free[:, feet, 2]
    assert lift.min() >= -1e-6
    assert (lift[:, 1::2] >= lift[:, 0::2] - 1e-6).all()
    assert held[:, feet[0::2], 2].min() >= ground_height(walk) - 1e-6


def _gliding_body(step: float, n: int = 40):
    """A body gliding ``step`` m a frame along -Y (its way forward) with its left foot on the
    ground, the hip 19 cm ahead of the ball at the start; the lock holds the foot where it
    stands on average, so the body moves on past it."""
    joints = np.tile(walk_keypoints(22, fps=30.0)[21:], (n, 1, 1)).astype(np.float64)
    joints[..., 1] -= (step * np.arange(n))[:, None]
    return joints, float(joints[:, FEET[0][0], 2].min())


def test_a_held_foot_the_body_moves_on_from_lifts_its_heel_into_the_legs_reach():
    from refit_addon.core.feet import LEGS, MAX_TOE_PITCH, REACH_SLACK

    (ball, ankle), (hip, knee) = FEET[0], LEGS[0]
    joints, ground = _gliding_body(0.025)
    out = lock_feet(joints, ground, 30.0, np.ones(len(joints)))
    assert np.ptp(out[5:35, ball, :2], axis=0).max() < 1e-9                        # the ball is held
    leg = np.linalg.norm(joints[0, knee] - joints[0, hip]) + np.linalg.norm(joints[0, ankle] - joints[0, knee])
    held = np.linalg.norm(joints[:, ankle] + (out[:, ball] - joints[:, ball]) - joints[:, hip], axis=-1)
    stretched = held > leg + REACH_SLACK + 1e-6              # where the hold alone would stretch the leg
    lifted = np.abs((out[:, ankle] - joints[:, ankle]) - (out[:, ball] - joints[:, ball])).max(-1) > 1e-12
    reach = np.linalg.norm(out[:, ankle] - joints[:, hip], axis=-1)
    pitch = np.arctan2(out[:, ankle, 2] - out[:, ball, 2], np.linalg.norm(out[:, ankle, :2] - out[:, ball, :2], axis=-1))
    in_reach = np.abs(reach - (leg + REACH_SLACK)) < 1e-6
    assert (lifted & in_reach).sum() >= 4 and not (lifted & ~stretched).any()
    assert (in_reach | np.isclose(pitch, MAX_TOE_PITCH))[lifted].all()            # just in reach, or on its toes
    assert pitch.max() <= MAX_TOE_PITCH + 1e-9
    np.testing.assert_allclose(np.linalg.norm(out[:, ankle] - out[:, ball], axis=-1),   # the foot keeps its length
                               np.linalg.norm(joints[:, ankle] - joints[:, ball], axis=-1), atol=1e-9)
    assert (out[lifted, ankle, 2] > joints[lifted, ankle, 2]).all()                # the heel goes up
    assert np.abs(np.diff(out[:, ankle], axis=0)).max() < 0.05                     # and comes down, no pop


def test_a_foot_held_ahead_of_the_hip_keeps_its_heel_down():
    """Out of reach either way: behind the hip the heel lifts; ahead of it a heel strikes first."""
    from refit_addon.core.feet import _heel_lifted

    hip = np.array([[0.0, 0.0, 0.77]])
    for side, lifts in ((1.0, False), (-1.0, True)):   # the toes point -Y; the ball ahead, then behind
        ball = np.array([[0.0, -0.55 * side, 0.0]])
        ankle = ball + np.array([[0.0, 0.13, 0.055]])
        assert np.linalg.norm(ankle - hip) > 0.8
        out = _heel_lifted(ball, ankle, hip, 0.8, np.array([True]))
        assert (out[0, 2] > ankle[0, 2]) == lifts
        if not lifts:
            np.testing.assert_array_equal(out, ankle)


def test_a_foot_travelling_along_the_ground_is_a_shuffle_and_is_not_held():
    from refit_addon.core.feet import MAX_SHIFT

    joints, ground, ball, ankle = _sliding_foot()
    long = joints.copy()                                   # 7 cm a frame over 20 frames: 1.5 m, not a plant
    long[:, [ball, ankle], 0] += (0.06 * np.arange(len(joints)))[:, None]
    assert np.ptp(long[10:30, ball, 0]) / 2 > MAX_SHIFT
    np.testing.assert_allclose(lock_feet(long, ground, 30.0, np.ones(len(long)))[:, ball], long[:, ball], atol=1e-12)


def _swinging_foot(top: float, n=36, fps=30.0):
    """A still body whose left ball swings 45 cm forward over frames 10-22 (up to 1.8 m/s, 0.4 s,
    peaking ``top`` above the ground), planted before and after."""
    joints = np.tile(walk_keypoints(1, fps=fps)[:1], (n, 1, 1)).astype(np.float64)
    ball, ankle = FEET[0]
    ground = ground_height(joints)
    u = np.clip((np.arange(n) - 10) / 12, 0, 1)
    forward = 0.45 * (1 - np.cos(np.pi * u)) / 2
    lift = top * np.sin(np.pi * u)
    joints[:, [ball, ankle], 0] += forward[:, None]
    joints[:, ball, 2] = ground + lift
    joints[:, ankle, 2] = ground + 0.08 + lift
    return joints, ground, ball


def test_a_foot_swinging_low_is_not_put_down_and_a_sliding_one_is():
    from refit_addon.core.feet import SWING_SPEED, horizontal_speed, put_down

    joints, ground, ball = _swinging_foot(top=0.03)       # under CONTACT_MARGIN all the way
    height, speed = joints[:, ball, 2] - ground, horizontal_speed(joints[:, ball], 30.0)
    assert height.max() < CONTACT_MARGIN and speed.max() > SWING_SPEED
    down = put_down(height, speed, 30.0, CONTACT_MARGIN)
    assert down[:10].all() and down[23:].all() and not down[14:19].any()
    flat = put_down(np.zeros(len(height)), speed, 30.0, CONTACT_MARGIN)   # as fast, never lifted: a slide
    assert flat.all()
    brief = np.zeros_like(speed)
    brief[15:17] = 2.0                                     # 2 frames (under SWING_SECONDS) fast: a slide
    assert put_down(height, brief, 30.0, CONTACT_MARGIN)[15:17].all()


def test_foot_lock_leaves_a_low_swing_moving_and_holds_the_plants_around_it():
    joints, ground, ball = _swinging_foot(top=0.03)
    joints[:10, ball, 0] += 0.005 * np.arange(10)          # the plant before creeps 5 mm a frame
    out = lock_feet(joints, ground, 30.0, np.ones(len(joints)))
    assert np.ptp(out[:7, ball, 0]) < 1e-9                 # held
    np.testing.assert_allclose(out[16, ball], joints[16, ball], atol=1e-12)   # mid-swing, past the fades
    assert np.diff(out[12:21, ball, 0]).min() > 0.02       # the swing keeps moving: no freeze


def test_the_sliding_measure_reads_a_low_swing_as_no_slide():
    """Only the step where the swing slows onto the ground counts (1 of 23 at 20 fps)."""
    from refit_addon.core import rigspace

    joints, ground, ball = _swinging_foot(top=0.03)
    assert rigspace.foot_sliding(joints[:, [ball]], 30.0, ground) < 0.05
    slid = joints.copy()
    slid[:, ball, 2] = ground                              # the same travel on the ground: sliding
    assert rigspace.foot_sliding(slid[:, [ball]], 30.0, ground) > 0.3


def test_edit_options_are_checked_once_and_name_what_is_wrong():
    from refit_addon.core.options import ADDON_DEFAULTS, ENGINE_DEFAULTS, EditOptions

    assert EditOptions().sampler == "ddim" and ENGINE_DEFAULTS.sampler == "ddpm"
    assert EditOptions(seed=np.int64(3), guidance=np.float32(2.5)).to_dict() == {
        "seed": 3, "sampler": "ddim", "guidance": 2.5, "foot_lock": True, "keep_other_parts": True,
        "continue_path": False, "allow_travel": False, "style_pace": True}
    assert ADDON_DEFAULTS == EditOptions(continue_path=True)     # the panel's and the batch script's
    for bad, words in (({"seed": 2 ** 70}, "seed must be a whole number"), ({"seed": -1}, "seed"),
                       ({"seed": True}, "seed"), ({"guidance": "3"}, "guidance must be a number"),
                       ({"guidance": float("nan")}, "guidance"), ({"sampler": "euler"}, "sampler must be"),
                       ({"foot_lock": "no"}, "foot_lock must be true or false"),
                       ({"continue_path": 1}, "continue_path must be true or false"),
                       ({"style_pace": None}, "style_pace must be true or false")):
        with pytest.raises(ValueError, match=words):
            EditOptions(**bad)


def test_the_engine_takes_options_or_their_fields_alike(editor, walk):
    from refit_addon.core.options import EditOptions

    edits = [(10, 40, "raise the right hand")]
    by_object = editor.edit(walk, 30.0, edits, EditOptions(seed=5, foot_lock=False))
    by_name = editor.edit(walk, 30.0, edits, sampler="ddim", seed=5, foot_lock=False)
    np.testing.assert_array_equal(by_object, by_name)
    with pytest.raises(ValueError, match="guidance must be"):
        editor.edit(walk, 30.0, edits, guidance=-1.0)


def test_a_weights_file_that_is_no_editing_model_is_refused_in_words(tmp_path, tiny_config):
    from refit_addon.core.model import load_checkpoint, save_checkpoint

    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"\x00\x01 not a checkpoint at all" * 10)
    empty = tmp_path / "empty.safetensors"
    empty.write_bytes(b"")
    for path in (garbage, empty):
        with pytest.raises(ValueError, match="is not a ReFit editing model"):
            Editor(path)
    stats = NormalizationStats(np.array([-1.0, 0.0, -1.0]), np.array([1.0, 1.8, 1.0]))
    good = tmp_path / "good.safetensors"
    save_editor(good, MotionDenoiser(tiny_config), None, stats, SchedulerConfig(), window=16, context=2, fp16=False)
    states, meta = load_checkpoint(good)
    states["denoiser"]["out.weight"][0, 0] = float("nan")
    nan = tmp_path / "nan.safetensors"
    save_checkpoint(nan, {"denoiser": _StateOnly(states["denoiser"])}, meta["config"],
                    {k: v for k, v in meta.items() if k not in ("format", "modules", "config", "dtype")})
    with pytest.raises(ValueError, match="not finite numbers"):
        Editor(nan)
    bad_window = tmp_path / "window.safetensors"
    save_editor(bad_window, MotionDenoiser(tiny_config), None, stats, SchedulerConfig(), window=16, context=0,
                fp16=False)
    with pytest.raises(ValueError, match="context frames"):
        Editor(bad_window)
    save_editor(bad_window, MotionDenoiser(tiny_config), None, stats, SchedulerConfig(), window=16, context=16,
                fp16=False)
    with pytest.raises(ValueError, match="window 16 with 16 context frames does not fit the network"):
        Editor(bad_window)


def test_what_the_engine_cannot_edit_is_refused_and_a_range_its_fades_eat_is_named(editor, walk):
    from refit_addon.core.engine import faded_ranges

    with pytest.raises(ValueError) as err:
        editor.edit(walk[:5], 30.0, [(0, 4, "bow")])               # 0.13 s
    assert str(err.value) == "the motion is 0.13 s long; ReFit edits at 10 fps and needs at least 0.2 s (3 frames at 10 fps)"
    three = walk[::3][:3]                                            # the context (2) plus one frame, at 10 fps
    assert editor.edit_motion(three, 10.0, [(0, 2, "bow")], sampler="ddim").joints.shape == (3, 28, 3)
    with pytest.raises(ValueError, match="convert centimetres"):
        editor.edit(walk * 100.0, 30.0, [(0, 40, "bow")])
    assert faded_ranges(90, 30.0, [(40, 43, "wave")])[0][1] < 0.5   # 4 frames between two 0.2 s fades
    assert faded_ranges(90, 30.0, [(20, 70, "wave"), (0, 3, "bow")]) == [((0, 3, "bow"), pytest.approx(0.606, abs=1e-3))]
    assert faded_ranges(90, 30.0, [(0, 89, "wave")]) == []             # the whole clip: no fade at all
    smooth = lambda r: r * r * (3 - 2 * r)  # noqa: E731
    # Touching ranges fade as one run (40-47, 0.2 s = 6 frames of fade): each is judged on its own frames.
    assert faded_ranges(90, 30.0, [(40, 42, "wave"), (43, 47, "bow")]) == [
        ((40, 42, "wave"), pytest.approx(smooth(3 / 7))), ((43, 47, "bow"), pytest.approx(smooth(4 / 7)))]
    assert faded_ranges(90, 30.0, [(40, 44, "wave"), (45, 70, "bow")]) == [((40, 44, "wave"), pytest.approx(smooth(5 / 7)))]


def test_guidance_past_the_measured_useful_range_is_refused():
    from refit_addon.core.options import MAX_GUIDANCE, EditOptions

    assert EditOptions(guidance=MAX_GUIDANCE).guidance == 10.0
    for w in (100.0, 1e6):
        with pytest.raises(ValueError, match="guidance must be a number from 0 to 10"):
            EditOptions(guidance=w)


def test_path_shifts_carry_the_source_from_where_the_edit_left_the_body(walk):
    """continue_path: from where a range starts fading out, the source is carried by the root
    distance the edit put between them; offsets add up over ranges; one under PATH_GAP_M
    (an arm raise) is not carried."""
    from refit_addon.core.engine import BLEND_SECONDS, PATH_GAP_M, path_shifts

    behind = walk.astype(np.float64).copy()
    behind[20:41, :, 0] -= np.linspace(0.0, 0.6, 21)[:, None]        # a slower walk: 0.6 m behind at 40
    behind[60:81, :, 1] += np.linspace(0.0, 0.3, 21)[:, None]        # a second range drifts 0.3 m sideways
    edits = [(20, 40, "walk like an old man"), (60, 80, "walk sideways")]
    shift_edit, shift = path_shifts(walk, behind, 30.0, edits)
    at = 40 - round(BLEND_SECONDS * 30.0)
    assert not shift[:at].any() and not shift_edit[:60].any()
    np.testing.assert_allclose(shift[at, :2], behind[at, 0, :2] - walk[at, 0, :2])
    np.testing.assert_allclose(shift[at:60], np.broadcast_to(shift[at], (60 - at, 3)))
    np.testing.assert_allclose(shift_edit[60:], np.broadcast_to(shift[at], (30, 3)))   # range 2 starts carried
    at2 = 80 - round(BLEND_SECONDS * 30.0)
    np.testing.assert_allclose(shift[-1, :2], shift[at, :2] + behind[at2, 0, :2] - walk[at2, 0, :2])
    near = walk.astype(np.float64).copy()
    near[20:41, :, 0] -= 0.5 * PATH_GAP_M
    assert not path_shifts(walk, near, 30.0, edits[:1])[1].any()


def test_continue_path_keeps_the_frames_after_a_range_as_the_source_carried(editor, walk, monkeypatch):
    """With continue_path the frames after a range are the source moved by the offset (pose and
    planted feet its own) and the root does not slide back; without it they are the source."""
    behind = walk.astype(np.float64).copy()
    behind[20:61, :, 0] -= np.linspace(0.0, 0.8, 41)[:, None]
    moves = np.zeros(walk.shape[:2])
    weight = np.zeros(len(walk))
    weight[20:61] = 1.0
    weight[55:61] = np.linspace(1.0, 0.0, 6)
    monkeypatch.setattr(editor, "_edit", lambda joints, fps, edits, options, progress: (
        behind + (joints - walk), moves, weight, ()))
    edits = [(20, 60, "walk like an old man")]
    rejoin = editor.edit_motion(walk, 30.0, edits, sampler="ddim")
    carried = editor.edit_motion(walk, 30.0, edits, sampler="ddim", continue_path=True)
    np.testing.assert_allclose(rejoin.joints[61:], walk[61:], atol=1e-5)
    assert not rejoin.shift.any()
    np.testing.assert_allclose(carried.joints[61:], walk[61:] + carried.shift[61:, None], atol=1e-5)
    assert np.linalg.norm(carried.shift[-1]) > 0.6
    speed = lambda m: np.linalg.norm(np.diff(m[:, 0, :2], axis=0), axis=1).max() * 30.0  # noqa: E731
    assert speed(carried.joints[50:70]) < 1.5 * speed(walk) < speed(rejoin.joints[50:70])


def test_a_range_after_a_carried_one_is_edited_where_the_body_now_is(editor, walk, monkeypatch):
    """continue_path, two ranges: the second's edit is carried by the first's offset."""
    behind = walk.astype(np.float64).copy()
    behind[20:61, :, 0] -= np.linspace(0.0, 0.8, 41)[:, None]
    weight = np.zeros(len(walk))
    weight[20:61] = weight[70:86] = 1.0
    monkeypatch.setattr(editor, "_edit", lambda joints, fps, edits, options, progress: (
        behind + (joints - walk), np.zeros(walk.shape[:2]), weight, ()))
    carried = editor.edit_motion(walk, 30.0, [(20, 60, "walk like an old man"), (70, 85, "wave")], sampler="ddim",
                                 continue_path=True)
    assert np.linalg.norm(carried.shift[70]) > 0.6
    np.testing.assert_allclose(carried.unfaded[70:86], walk[70:86] + carried.shift[70:86, None], atol=1e-4)


def test_an_in_place_motion_is_kept_in_place_unless_travel_is_allowed(editor, walk, monkeypatch):
    """A walk cycle on the spot edited into travel (as "walk faster" does) stays on the spot,
    its own sway kept; with allow_travel it travels; a walk that travels is not in place."""
    from refit_addon.core.engine import IN_PLACE_M, in_place

    cycle = walk.astype(np.float64).copy()
    cycle[..., :2] -= walk[:, :1, :2] - walk[:1, :1, :2]
    standing = np.repeat(walk[:1].astype(np.float64), len(walk), axis=0)
    assert in_place(cycle) and not in_place(walk) and not in_place(standing)   # standing still: no steps
    travelled = cycle.copy()
    travelled[:, :, 0] += np.linspace(0.0, 2.0, len(cycle))[:, None]       # 2 m of travel added
    moves = np.ones(cycle.shape[:2])
    monkeypatch.setattr(editor, "_edit", lambda joints, fps, edits, options, progress: (
        travelled + (joints - cycle), moves, np.ones(len(cycle)), ()))
    edits = [(0, len(cycle) - 1, "walk faster")]
    kept = editor.edit_motion(cycle.astype(np.float32), 30.0, edits, sampler="ddim")
    free = editor.edit_motion(cycle.astype(np.float32), 30.0, edits, sampler="ddim", allow_travel=True)
    spread = lambda m: np.linalg.norm(m[:, 0, :2] - m[:, 0, :2].mean(0), axis=1).max()  # noqa: E731
    assert kept.kept_in_place and not free.kept_in_place
    assert spread(kept.joints) <= IN_PLACE_M and spread(free.joints) > 0.9
    np.testing.assert_allclose(kept.joints[:, :, 2], free.joints[:, :, 2], atol=1e-6)   # heights untouched


def test_an_amount_past_the_trained_ones_is_said(editor):
    """'by 90 degrees' on an arm raise trained up to 45 (scripts/evaluate_amounts.py: the edit
    stops near 45) gets a warning in words; a trained amount, or none, does not."""
    far, trained, plain, metres = editor.understand(["raise the right arm by 90 degrees",
                                                     "raise the right arm by 30 degrees", "raise the right arm higher",
                                                     "crouch lower by 0.3 m"])
    assert far.known and far.warning() == ("'raise the right arm by 90 degrees' asks for 90 degrees; ReFit learned "
                                           "this edit up to 45 degrees, and the result stays near that: edit again "
                                           "from the result for more")
    assert trained.warning() is None and plain.warning() is None
    assert "asks for 30 cm; ReFit learned this edit up to 20 cm" in metres.warning()
    # amounts in words, as training says them too ("by thirty degrees")
    words, trained_words = editor.understand(["raise the right arm by ninety degrees",
                                              "lean forward by twenty degrees"])
    assert "asks for 90 degrees; ReFit learned this edit up to 45 degrees" in words.warning()
    assert trained_words.warning() is None


def test_kept_in_place_takes_off_the_added_travel_and_keeps_the_edits_own_sway():
    """An in-place source: the travel an edit added (a steady drift of the root) comes off every
    keypoint; a sway as long as the averaging window (IN_PLACE_SECONDS) stays whole."""
    from refit_addon.core.engine import IN_PLACE_SECONDS, kept_in_place

    fps, n = 30.0, 150
    t = np.arange(n)
    source = np.zeros((n, kp.NUM_KEYPOINTS, 3))
    source[..., 2] = 1.0
    source[..., 0] += 0.02 * np.sin(2 * np.pi * t / 23)[:, None] * np.arange(kp.NUM_KEYPOINTS)   # its own sway
    period = 2 * round(IN_PLACE_SECONDS * fps / 2) + 1                       # the window, in frames
    sway = 0.1 * np.sin(2 * np.pi * t / period)
    edited = source.copy()
    edited[..., 0] += (0.03 * t + sway)[:, None]                           # travel forward, and sway
    edited[..., 1] += (-0.01 * t)[:, None]
    out = kept_in_place(source, edited, fps)
    expected = source.copy()
    expected[..., 0] += sway[:, None]
    mid = slice(period, n - period)                                         # the window's ends repeat frames
    np.testing.assert_allclose(out[mid], expected[mid], atol=1e-6)
    np.testing.assert_array_equal(out[..., 2], edited[..., 2])               # heights untouched


def test_the_change_is_carried_to_the_inputs_frames_by_linear_interpolation():
    ramp = np.arange(5.0)[:, None]                                  # 10 fps: 0, 1, 2, 3, 4
    np.testing.assert_allclose(Editor._upsampled(ramp, 15, 30.0).ravel(),
                               [k / 3 for k in range(13)] + [4, 4])     # 30 fps, the last frame held


def test_what_each_keypoint_takes_of_touching_edits_stays_within_0_and_1(editor, walk):
    """At the switch the next instruction fades in over the previous one, it is not added."""
    edited = editor.edit_motion(walk, 30.0, [(0, 44, "raise the right hand"), (45, 89, "wave the right hand")],
                                sampler="ddim")
    assert edited.moves.max() <= 1.0 + 1e-9 and edited.moves.min() >= 0.0


def test_a_two_frame_motion_without_edits_comes_back_unchanged(editor, walk):
    np.testing.assert_array_equal(editor.edit(walk[:2], 30.0, []), walk[:2])


def test_edit_keypoints_edits_with_the_shipped_model():
    from refit_addon.core.engine import edit_keypoints

    walk = walk_keypoints(60, fps=30.0).astype(np.float32)
    out = edit_keypoints(walk, 30.0, [(10, 50, "raise the right hand higher")], sampler="ddim")
    assert out.shape == walk.shape
    right_wrist = kp.KEYPOINT_INDEX["right_wrist"]
    assert np.abs(out[10:50, right_wrist] - walk[10:50, right_wrist]).max() > 0.02      # the hand moved
    np.testing.assert_array_equal(out[:5], walk[:5])                                     # before the edit: the source


def test_a_speed_reads_as_one_in_other_words_and_nothing_else_does(editor):
    """"walk slower" is nearest to "walk" in the known table, yet reads as a speed
    (SPEED_SIMILARITY, SPEED_MARGIN); no held-out phrasing of another kind does, and no
    unknown text reads as a known speed (the engine re-times only those)."""
    from refit_addon.training import heldout_phrasings as hp

    speed = [t for (kind, _), texts in hp.ADJUSTMENT.items() if kind == "speed" for t in texts]
    other = [t for texts in hp.heldout().values() for t in texts if t not in speed] + ["walk sadly",
                                                                                      "walk like an old man"]
    unknown = [t for texts in hp.UNKNOWN.values() for t in texts]
    named = ["walk slower", "walk faster", "do it twice as fast", "slow it down"]
    readings = {r.text: r for r in editor.understand(speed + other + unknown + named)}
    assert all((readings[t].kind, readings[t].adjustment) == ("adjustment", "speed") for t in named)
    assert np.mean([readings[t].adjustment == "speed" for t in speed]) >= 0.85
    assert [t for t in other if readings[t].adjustment == "speed"] == []
    assert not any(readings[t].known and readings[t].adjustment == "speed" for t in unknown)
    assert editor.understand(["raise the right hand higher"])[0].adjustment == "arm_raise"
    assert readings["walk sadly"].to_dict()["adjustment"] == ""


def test_the_source_played_faster_or_slower_is_the_source_retimed():
    from refit_addon.core.retime import SPEED_RANGE, mean_speed, retimed, speed_factor

    source = walk_keypoints(120, fps=30.0).astype(np.float64)
    np.testing.assert_allclose(retimed(source, 10, 1.0, np.ones(40)), source[10:50])
    double = retimed(source, 10, 2.0, np.ones(40))
    np.testing.assert_allclose(double, source[10:90:2], atol=1e-12)
    np.testing.assert_allclose(retimed(source, 10, 1.5, np.ones(4))[1], (source[11] + source[12]) / 2, atol=1e-12)
    held = retimed(source, 100, 2.0, np.ones(30))
    np.testing.assert_allclose(held[-5:], np.repeat(source[-1:], 5, 0))       # the clip ran out: its last frame
    ramp = np.clip(np.arange(60) / 10, 0, 1)
    for rate in (0.5, 0.75, 1.5):
        played = retimed(source, 0, rate, ramp)
        assert speed_factor(source[:60], played, 30.0, ramp) == pytest.approx(rate, rel=0.08)
    assert speed_factor(source[:60], np.repeat(source[:1], 60, 0), 30.0, ramp) == SPEED_RANGE[0]
    still = np.repeat(source[:1], 60, 0)
    assert mean_speed(still, 30.0) == 0.0 and speed_factor(still, source[:60], 30.0, ramp) == 1.0
    assert speed_factor(source[:60], source[:60], 30.0, np.zeros(60)) == 1.0


def test_a_range_plays_faster_only_with_the_frames_after_it():
    """Playing faster takes source frames from after the range: with none left (the range
    ends a clip that does not repeat), the network's own edit stands (speed_edit -> None);
    a walk runs on a stride at a time; slower always plays."""
    from refit_addon.core.feet import STANDING
    from refit_addon.core.retime import largest_rate, speed_edit

    long = walk_keypoints(240, fps=30.0).astype(np.float64)
    source, ramp, none = long[:120], np.ones(60), np.array([], int)
    assert largest_rate(120, 10, np.ones(40)) == pytest.approx(1 + 70 / 39)
    assert largest_rate(120, 60, ramp) == 1.0
    faster = np.concatenate([source[:60], long[60:180:2]])                 # what a 2x edit shows
    played, rate, _ = speed_edit(source, faster, 30.0, 60, ramp, none)     # the walk runs on
    assert rate == pytest.approx(2.0, rel=0.05)
    stops = source.copy()                                 # the feet part more every frame to the end
    stops[60:, STANDING, 1] += 0.01 * np.arange(60)[:, None] * np.sign(stops[60:, STANDING, 1] - stops[60:, :1, 1])
    assert speed_edit(stops, np.concatenate([stops[:60], faster[60:]]), 30.0, 60, ramp, none) is None
    played, rate, in_step = speed_edit(long, np.concatenate([faster, long[120:]]), 30.0, 60, ramp, none)
    assert rate == pytest.approx(2.0, rel=0.05) and played.shape == (60, kp.NUM_KEYPOINTS, 3)
    assert in_step                                         # nothing fades out: nothing to meet
    slower = np.concatenate([source[:60], long[60 + np.arange(60) // 2]])        # each frame twice: half speed
    played, rate, _ = speed_edit(source, slower, 30.0, 60, ramp, none)
    assert rate < 0.6


def test_a_walk_that_repeats_runs_on_a_stride_at_a_time_and_another_does_not():
    """continued: a motion that repeats at its end (stride_period) gets frames past it, each a
    cycle earlier carried along the ground, without a pop at the seam, so a speed-up near the
    clip's end has source poses to play; one that does not repeat gets none."""
    from refit_addon.core.feet import STANDING
    from refit_addon.core.retime import CYCLE_M, continued, stride_period

    walk = walk_keypoints(200, fps=30.0).astype(np.float64)
    assert 30 <= stride_period(walk[:120], 30.0) <= 36         # the procedural walk's stride, 1.1 s
    more = continued(walk[:120], 30.0, 40)
    assert more.shape == (160, kp.NUM_KEYPOINTS, 3)
    np.testing.assert_array_equal(more[:120], walk[:120])
    np.testing.assert_allclose(more[120:, 0, :2], walk[120:160, 0, :2], atol=1e-6)   # the root walks on
    body = lambda x: x[:, STANDING] - x[:, :1]                 # noqa: E731
    assert np.linalg.norm(body(more[120:]) - body(walk[120:160]), axis=-1).mean(axis=1).max() <= CYCLE_M
    step = lambda x: np.linalg.norm(np.diff(x, axis=0), axis=-1).max()   # noqa: E731
    assert step(more) <= step(walk[:160]) + 1e-9                # no pop where it runs on
    drift = walk[:120].copy()                                   # the feet part more every frame: no repeat
    drift[60:, STANDING, 1] += 0.01 * np.arange(60)[:, None] * np.sign(drift[60:, STANDING, 1] - drift[60:, :1, 1])
    assert stride_period(drift, 30.0) is None
    np.testing.assert_array_equal(continued(drift, 30.0, 40), drift)
    waving = np.repeat(walk[:1], 120, axis=0)                  # still on its feet, the arms never the same
    hands = [kp.KEYPOINT_INDEX[f"{side}_{joint}"] for side in ("left", "right")
             for joint in ("elbow", "wrist", "index1", "ring1")]
    waving[:, hands] += np.cumsum(np.random.default_rng(0).normal(0.0, 0.08, (120, 1, 3)), axis=0)
    assert np.ptp(waving[:, STANDING] - waving[:, :1], axis=0).max() == 0   # the feet alone repeat
    assert stride_period(waving, 30.0) is None


def test_the_rate_moves_to_where_the_range_meets_the_source_in_step():
    """phase_matched: where the range fades out, the re-timed frames meet the source's own
    (feet within PHASE_M of where they are, relative to the pelvis), at a rate at least half
    as far from 1 as asked; with nothing fading, the rate asked."""
    from refit_addon.core.feet import STANDING
    from refit_addon.core.retime import PHASE_M, phase_matched, retimed

    source = walk_keypoints(200, fps=30.0).astype(np.float64)
    ramp = np.clip(np.minimum(np.arange(101), 100 - np.arange(101)) / 6, 0, 1)
    fading = np.arange(115, 121)
    body = source[:, STANDING] - source[:, :1]
    for asked in (0.7, 1.3):
        rate, in_step = phase_matched(source, 20, asked, ramp, fading)
        assert in_step
        assert abs(rate - 1) >= abs(asked - 1) / 2 and (rate - 1) * (asked - 1) > 0
        meets = np.linalg.norm(retimed(body, 20, rate, ramp)[fading - 20] - body[fading], axis=-1).mean()
        assert meets <= PHASE_M
        before = np.linalg.norm(retimed(body, 20, asked, ramp)[fading - 20] - body[fading], axis=-1).mean()
        assert before > 3 * PHASE_M                       # as asked, the range ended mid-step
    assert phase_matched(source, 20, 0.7, ramp, np.array([], int)) == (0.7, True)
    # too few frames after the range to land a whole step ahead: the rate nearest in step
    gap = lambda r: np.linalg.norm(retimed(body, 20, r, ramp)[fading - 20] - body[fading], axis=-1).mean()  # noqa: E731
    fastest = 1.2
    tried = np.arange(1.1, fastest + 0.005, 0.01)
    assert min(gap(r) for r in tried) > PHASE_M
    rate, in_step = phase_matched(source, 20, fastest, ramp, fading, fastest=fastest)   # asked 1.3, capped
    assert 1.1 <= rate <= fastest and gap(rate) == pytest.approx(min(gap(r) for r in tried)) and not in_step


def test_a_speed_edit_plays_the_source_at_the_rate_its_reading_asks_for():
    """With the shipped model: every frame of "walk slower" is a source pose (re-timed) at the
    rate of the known instruction it reads as (0.5x, moved at most half way to 1 to meet the
    source in step), the feet slide no more than the source's plus 2 points, and the result
    says so; "speed it up a lot" (2x) plays faster than 1.5x; a style is the network's own."""
    from refit_addon.core import rigspace
    from refit_addon.core.engine import default_editor, edit_weight
    from refit_addon.core.retime import played_at, retimed

    editor = default_editor()
    slower, much_faster = editor.understand(["walk slower", "speed it up a lot"])
    assert (slower.amount, much_faster.amount) == (0.5, 2.0) and "read as slower (0.5x)" in slower.summary()
    assert slower.to_dict()["amount"] == 0.5
    walk = walk_keypoints(150, fps=30.0).astype(np.float32)
    span = (20, 120, "walk slower")
    edited = editor.edit_motion(walk, 30.0, [span], sampler="ddim", foot_lock=False)
    ((said, rate),) = edited.retimed
    assert said == span and 0.5 <= rate <= 0.75 and edited.out_of_step == ()
    ramp = edit_weight(len(walk), 30.0, [span])[20:121]
    frames = np.arange(20, 121)
    assert rate == played_at(walk, 30.0, 20, 0.5, ramp, frames[(ramp < 1) & (frames > 70)])[1]
    np.testing.assert_allclose(edited.unfaded[20:121], retimed(walk, 20, rate, ramp), atol=1e-5)
    feet = [kp.KEYPOINT_INDEX[n] for n in ("left_ankle", "right_ankle", "left_foot", "right_foot")]
    ground = float(walk[:, feet, 2].min())
    locked = editor.edit_motion(walk, 30.0, [span], sampler="ddim", continue_path=True)
    inside = (np.arange(len(walk)) >= 20) & (np.arange(len(walk)) <= 120)
    assert rigspace.foot_sliding(locked.joints[:, feet], 30.0, ground, inside) <= \
        rigspace.foot_sliding(walk[:, feet], 30.0, ground, inside) + 0.02
    ((_, rate),) = editor.edit_motion(walk, 30.0, [(20, 120, "speed it up a lot")], sampler="ddim").retimed
    assert 1.5 <= rate <= 2.0
    assert editor.edit_motion(walk, 30.0, [(20, 120, "walk sadly")], sampler="ddim").retimed == ()


def test_a_speed_read_as_no_known_instruction_plays_at_the_networks_rate(editor, monkeypatch):
    """Where a speed reads as no known instruction (no amount), the source plays at the rate
    the network's own edit moves at (``retime.speed_edit``), not at a fixed one."""
    import dataclasses

    from refit_addon.core import engine as engine_module

    walk = walk_keypoints(150, fps=30.0).astype(np.float32)
    span = (20, 120, "walk slower")
    asked = []
    real_speed_edit = engine_module.speed_edit
    monkeypatch.setattr(engine_module, "speed_edit", lambda *a: asked.append(real_speed_edit(*a)) or asked[-1])
    understood = editor._understood
    monkeypatch.setattr(editor, "_understood", lambda texts: [dataclasses.replace(r, amount=None)
                                                              for r in understood(texts)])
    ((said, rate),) = editor.edit_motion(walk, 30.0, [span], sampler="ddim", foot_lock=False).retimed
    assert said == span and len(asked) == 1 and rate == asked[0][1]


def test_a_style_reads_with_the_pace_of_its_real_walks(editor):
    """A style instruction carries its style's pace (the known table's, from the training
    walks: an old walk goes at about 0.65 of a normal one); a style with too few walks to say,
    and other kinds, carry none."""
    readings = {r.text: r for r in editor.understand(["walk like an old man", "walk sadly", "walk energetically",
                                                      "walk like a woman", "raise the right hand higher",
                                                      "walk faster"])}
    assert readings["walk like an old man"].pace < 0.75
    assert readings["walk sadly"].pace == 1.0          # dataset-1's sad walks are too few to give a pace
    assert readings["walk energetically"].pace > 1.15
    assert readings["walk like a woman"].pace == 1.0        # feminine walks go at 1.06: within PACE_MIN
    assert "its real walks go 0.6" in readings["walk like an old man"].summary()
    assert "real walks" not in readings["walk like a woman"].summary()
    assert readings["raise the right hand higher"].pace == readings["walk faster"].pace == 1.0
    assert readings["walk like an old man"].to_dict()["pace"] == pytest.approx(readings["walk like an old man"].pace,
                                                                              abs=1e-4)
    with pytest.raises(ValueError, match="one positive pace per row"):
        understanding.KnownInstructions(["a"], ["style"], np.ones((1, 384)), paces=np.zeros(1))


def test_a_reading_says_what_the_instruction_asks_for(editor):
    """The reading names the edit it took the text to ask for: a known instruction its own, other
    text what the nearest known instructions vote or the instruction reader reads: a style, a
    direction of an adjustment (a mirror image asks for the mirrored turn), a speed's direction,
    a donor's action. An instruction used for every style but one asks to leave that one, and
    carries no pace."""
    texts = ["walk like an old man", "swing the arms a bit less", "swing the arms a bit more",
             "turn the head to the left", "turn the head to the right", "walk slower", "faster",
             "wave with the left hand", "keep it as is", "stop looking sad", "raise the right arm by 30 degrees"]
    readings = {r.text: r for r in editor.understand(texts)}
    assert {t: readings[t].asks for t in texts} == {
        "walk like an old man": "the old style", "swing the arms a bit less": "less arm swing",
        "swing the arms a bit more": "more arm swing", "turn the head to the left": "the head turned left",
        "turn the head to the right": "the head turned right", "walk slower": "slower",
        "faster": "faster", "wave with the left hand": "a wave", "keep it as is": "no change",
        "stop looking sad": "less of the sad style", "raise the right arm by 30 degrees": "the arm higher"}
    assert readings["stop looking sad"].pace == 1.0
    assert ", read as less arm swing, like " in readings["swing the arms a bit less"].summary()
    assert readings["walk like an old man"].to_dict()["asks"] == "the old style"
    known = understanding.KnownInstructions.load()
    assert "" not in known.asks and len(set(known.asks)) > 30
    with pytest.raises(ValueError, match="'asks', 'defaults' and amount entry per row"):
        understanding.KnownInstructions(["a"], ["style"], np.ones((1, 384)), asks=[])


def test_held_out_phrasings_mostly_read_as_the_edit_they_ask_for(editor):
    """Worded as training never words them, most instructions still read as asking for their
    edit (measured 85% of 124 with the instruction reader, 78% before it:
    ``scripts/calibrate_understanding.py``, model card)."""
    from refit_addon.training import heldout_phrasings

    asks = heldout_phrasings.asks()
    readings = editor.understand(list(asks))
    assert np.mean([r.asks == asks[r.text] for r in readings]) >= 0.8


def test_a_style_with_another_pace_plays_the_source_at_it_first(editor):
    """"walk like an old man" re-times its range of a walk before restyling it (every
    keypoint of the range moved, the rate reported); Style Sets the Pace off, or a style whose
    pace is near 1, keeps the source's timing; frames outside the range are the source's."""
    from refit_addon.core.engine import edit_weight
    from refit_addon.core.retime import retimed

    walk = walk_keypoints(240, fps=30.0).astype(np.float32)
    old = [(60, 179, "walk like an old man")]
    paced = editor.edit_motion(walk, 30.0, old, sampler="ddim")
    ((span, rate),) = paced.retimed
    assert span == old[0] and 0.5 <= rate < 0.8
    assert (paced.moves[60:180][paced.weight[60:180] > 0] == 1.0).all()
    np.testing.assert_array_equal(paced.joints[:50], walk[:50])
    assert editor.edit_motion(walk, 30.0, old, sampler="ddim", style_pace=False).retimed == ()
    assert editor.edit_motion(walk, 30.0, [(60, 179, "walk like a woman")], sampler="ddim").retimed == ()
    # The source the network restyles: the range played at that rate (as a speed is).
    base, ((_, played_rate, _),) = Editor._paced(walk.astype(np.float64), 30.0, old, {old[0][2]: 0.65})
    assert played_rate == rate
    np.testing.assert_array_equal(base[:60], walk[:60])
    np.testing.assert_array_equal(base[180:], walk[180:])
    ramp = edit_weight(len(walk), 30.0, old)[60:180]
    np.testing.assert_allclose(base[60:180], retimed(walk, 60, rate, ramp), atol=1e-6)
