"""Training windows: (source, target, instruction) triplets of the three tasks, built online.

Each sample is one auto-regressive window (appendix B.4-B.5: 16 frames at 10 fps, the first 2
context) of a cached clip on the ReFit body, and a target made from it by one task:

- style: the time-aligned window of a take of the same content in another style
  (pairs balanced over target style and direction, ``_balanced``);
- body_part: MotionCutMix of a donor's gesture / kick / bow / locomotion into the window
  (``cutmix``); its share of all samples is ``mcm_ratio`` (appendix Table A2), coordinator label 1;
- fine: a fine-grained adjustment with an exact target (``adjustments``), over the whole
  window or ramping in after the context frames, as happens where an edited range begins;
- keep: target = source with a "no change" instruction, so the model learns to preserve.

Half the edited windows start unedited: their context frames are the source's and the edit
ramps in after them (fine-grained: ``ramp_share``; style and body part: ``onset_share``, a
linear blend from the source): at inference the first window of every edit starts from the
source, and a model trained mostly on edited contexts learned to continue an edit far better
than to begin one (model card, "Design choices, measured").

Then, per sample: random limb proportions (each bone x U(0.9, 1.1), left = right) through
forward kinematics, a left/right mirror half of the time (keypoints, instruction words and
mask together), model space (Y up), canonicalization of source and target by the same
transform (the source window's first frame, ``canonical``), and normalization with the
cache's stats. Everything is drawn from one seeded generator, so a seed fixes the batches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..core import keypoints as kp
from ..core.canonical import NormalizationStats, blender_to_model, facing_angle, yaw_matrix
from ..core.model import MAX_PROGRESS
from . import adjustments, body, cutmix
from .instructions import InstructionBank, style_key
from .motion_cache import MotionCache, instruction_cases

TASKS = ("style", "body_part", "fine", "keep")
CONTEXT = 2
#: The share of MotionCutMix samples the editing model trains on (appendix Table A2: small
#: shares suit fine-grained edits, larger ones body-part replacement).
MCM_RATIO = 0.2
DEFAULT_TASK_WEIGHTS = {"style": 0.4, "fine": 0.45, "keep": 0.15}
#: Locomotion contents: the only clips whose arm swing is edited (and whose speed is evaluated).
LOCOMOTION = ("walk", "run", "dash", "walk-back", "walk-left", "walk-right", "walk-turn-left", "walk-turn-right")


@dataclass
class Group:
    """Samples of one task before proportions, mirroring and canonicalization."""

    source: tuple[torch.Tensor, torch.Tensor]   # world deltas (n, T, 22, 3, 3), pelvis (n, T, 3)
    target: tuple[torch.Tensor, torch.Tensor]
    text: np.ndarray       # (n,) instruction indices
    mask: np.ndarray       # (n, 28)
    progress: np.ndarray   # (n,)
    task: str
    composed: bool = False
    amount: np.ndarray | None = None   # fine: per sample, the adjustment kind, its side and amount
    side: np.ndarray | None = None
    kind: np.ndarray | None = None


def _progress(start, length) -> np.ndarray:
    return np.minimum(np.asarray(start, np.float64) / np.asarray(length, np.float64), MAX_PROGRESS)


class WindowSampler:
    """Batches of training windows from a ``MotionCache`` (see the module docstring).

    ``task_weights`` share the samples MotionCutMix leaves (1 - ``mcm_ratio``) between
    style, fine and keep; ``kind_weights`` (default 1 each) share the fine samples between
    the adjustment kinds, to train the kinds a model follows worst more often;
    ``style_weights`` (target style -> factor, default 1) do the same for the style pairs.
    ``normalize=False`` returns canonical model-space metres (for fitting the stats).
    """

    def __init__(self, cache: MotionCache, split: str = "train", window: int = 16, mcm_ratio: float = MCM_RATIO,
                 task_weights: dict[str, float] | None = None, kind_weights: dict[str, float] | None = None,
                 style_weights: dict[str, float] | None = None, seed: int = 0, mirror_share: float = 0.5,
                 proportion_spread: float = 0.1, ramp_share: float = 0.5, onset_share: float = 0.5,
                 hard_mask_share: float = 0.3, max_softness: float = 0.5, normalize: bool = True):
        if normalize and cache.stats is None:
            raise ValueError("the cache has no normalization stats; run scripts/prepare_data.py")
        self.cache, self.split, self.window = cache, split, window
        self.rng = np.random.default_rng(seed)
        self.mirror_share, self.proportion_spread = mirror_share, proportion_spread
        self.ramp_share, self.onset_share = ramp_share, onset_share
        self.hard_mask_share, self.max_softness = hard_mask_share, max_softness
        self.stats: NormalizationStats | None = cache.stats if normalize else None
        self.bank = InstructionBank(cache.instructions)
        self.mirror_text = np.array(self.bank.mirror)
        for case in instruction_cases(cache.clips, cache.pairs, cache.segments):
            self.bank.indices(case)   # fails now, not mid-training, if the cache predates a template
        self.table = body.FrameTable(cache.quats, cache.roots)
        clips = cache.clips
        self.starts = np.array([c.start for c in clips])
        self.lengths = np.array([c.n_frames for c in clips])
        in_split = np.array([c.split == split for c in clips])
        long_enough = self.lengths >= window
        self.clip_ids = np.flatnonzero(in_split & long_enough)
        if not len(self.clip_ids):
            raise ValueError(f"no clip of split {split!r} has {window} frames")
        self.locomotion_ids = np.array([i for i in self.clip_ids if clips[i].content in LOCOMOTION], np.int64)
        self.speed_ids = self.clip_ids[self.lengths[self.clip_ids] >= 2 * window]

        self.pair_ids = np.array([p for p, (s, _, _) in enumerate(cache.pairs) if in_split[s] and long_enough[s]],
                                 np.int64)
        keys = [self._pair_key(p) for p in self.pair_ids]
        self.pair_weights = self._balanced(keys)
        if style_weights:
            targets = np.array([target for target, _ in keys])
            unknown = set(style_weights) - set(targets)
            if unknown:
                raise ValueError(f"style_weights are for the target styles {', '.join(sorted(set(targets)))}; "
                                 f"got {sorted(unknown)}")
            self.pair_weights = self.pair_weights * np.array([style_weights.get(t, 1.0) for t in targets])
            self.pair_weights /= self.pair_weights.sum()
        self.segments = [s for s in cache.segments if in_split[s[0]] and long_enough[s[0]]]
        self.segment_weights = self._balanced([(a, side) for _, _, _, a, side in self.segments])
        self.kicks = [k for k in cache.kicks if in_split[k[0]] and long_enough[k[0]]]
        self.fine_kinds = [k for k in adjustments.KINDS
                           if (k != "kick_height" or self.kicks) and (k != "arm_swing" or len(self.locomotion_ids))
                           and (k != "speed" or len(self.speed_ids))]
        unknown = set(kind_weights or {}) - set(adjustments.KINDS)
        if unknown:
            raise ValueError(f"kind_weights are for {', '.join(adjustments.KINDS)}; got {sorted(unknown)}")
        kw = np.array([(kind_weights or {}).get(k, 1.0) for k in self.fine_kinds], np.float64)
        self.kind_probs = None if kind_weights is None else kw / kw.sum()   # None: uniform

        weights = dict(DEFAULT_TASK_WEIGHTS if task_weights is None else task_weights)
        unknown = set(weights) - {"style", "fine", "keep"}
        if unknown:
            raise ValueError(f"task_weights are for style, fine and keep (body_part is mcm_ratio); got {unknown}")
        if not len(self.pair_ids):
            weights["style"] = 0.0
        real = np.array([weights.get(t, 0.0) for t in TASKS])
        real = (1.0 - mcm_ratio) * real / real.sum()
        real[TASKS.index("body_part")] = mcm_ratio if self.segments else 0.0
        self.task_probs = real / real.sum()

    def drawn_cases(self) -> set[tuple]:
        """Every instruction case this sampler can draw: its split's style pairs and donor
        segments, its adjustment kinds, keep. A model trained on the train split's has seen
        these instructions and no others (a punch donor is only in the test and val splits)."""
        cases = instruction_cases(self.cache.clips, [self.cache.pairs[p] for p in self.pair_ids], self.segments)
        return {c for c in cases if c[0] != "fine" or c[1] in self.fine_kinds}

    # -- drawing -----------------------------------------------------------------------------

    def _pair_key(self, pair: int) -> tuple[str, str]:
        s, t, _ = self.cache.pairs[pair]
        source, target = (style_key(self.cache.clips[c].style) for c in (s, t))
        return target, "to_normal" if target == "normal" else "from_normal" if source == "normal" else "restyle"

    @staticmethod
    def _balanced(keys: list) -> np.ndarray:
        """Sampling weights giving each key a total share proportional to the square root of
        its count: rare styles and gestures (a dozen dataset-1 takes) are seen far more often
        than their share of the data, without the few takes dominating the task."""
        if not keys:
            return np.zeros(0)
        _, inverse, counts = np.unique(np.array([str(k) for k in keys]), return_inverse=True, return_counts=True)
        w = 1.0 / np.sqrt(counts[inverse])
        return w / w.sum()

    def _windows(self, ids: np.ndarray, n: int, min_free: np.ndarray | int = 0) -> tuple[np.ndarray, np.ndarray]:
        """n (clip, start) drawn uniformly over all windows of ``ids`` (longer clips more often)."""
        room = self.lengths[ids] - self.window + 1 - min_free
        ids, room = ids[room > 0], room[room > 0]
        clip = ids[self.rng.choice(len(ids), n, p=room / room.sum())]
        starts = self.rng.integers(0, self.lengths[clip] - self.window + 1 - min_free)
        return clip, starts

    def _around(self, clip: np.ndarray, anchor: np.ndarray) -> np.ndarray:
        """Window starts placing ``anchor`` frames among a window's new (non-context) frames."""
        start = anchor - self.rng.integers(CONTEXT, self.window, len(anchor))
        return np.clip(start, 0, self.lengths[clip] - self.window)

    def _texts(self, cases: list[tuple]) -> np.ndarray:
        """One paraphrase index per case, uniformly."""
        pick = self.rng.random(len(cases))
        return np.array([options[int(u * len(options))]
                         for options, u in zip((self.bank.indices(c) for c in cases), pick)], np.int64)

    def _pick(self, options: tuple, n: int) -> np.ndarray:
        """n uniform picks among ``options`` (strings stay Python objects)."""
        return np.array(options, dtype=object)[self.rng.integers(0, len(options), n)]

    def _profiles(self, n: int, share: float, length: int | None = None) -> np.ndarray:
        """(n, length) edit shares: the whole window, or (a ``share`` of them) ramping in after
        the context frames over 2-5 frames."""
        length = length or self.window
        profile = np.ones((n, length))
        for i in np.flatnonzero(self.rng.random(n) < share):
            profile[i] = adjustments.ramp_profile(length, CONTEXT, None, int(self.rng.integers(2, 6)))
        return profile

    def frames(self, clip: np.ndarray, offsets) -> tuple[torch.Tensor, torch.Tensor]:
        """Motion at clip-relative (fractional) frames ``offsets`` (n, T)."""
        return self.table(self.starts[clip][:, None] + np.asarray(offsets, np.float64))

    def _span(self, start: np.ndarray, length: int) -> np.ndarray:
        return np.asarray(start)[:, None] + np.arange(length)

    # -- tasks (explicit inputs, any length: the evaluation triplets reuse them) ---------------

    def style_group(self, pair: np.ndarray, start: np.ndarray, length: int) -> Group:
        """Source windows of the pairs' source clips and the aligned target takes, registered."""
        source_clip, target_clip, offset = self.cache.pairs[pair].T
        source = self.frames(source_clip, self._span(start, length))
        target_at = self.cache.paths[offset[:, None] + self._span(start, length)]
        target_d, target_root = self.frames(target_clip, target_at)
        turn, target_root = cutmix.registration(target_d[:, 0], target_root, source[0][:, 0], source[1][:, 0])
        target = (turn[:, None, None] @ target_d, target_root)
        clips = self.cache.clips
        text = self._texts([("style", clips[s].style, clips[t].style, clips[s].content)
                            for s, t in zip(source_clip, target_clip)])
        return Group(source, target, text, np.ones((len(pair), kp.NUM_KEYPOINTS), np.float32),
                     _progress(start, self.lengths[source_clip]), "style")

    def keep_group(self, clip: np.ndarray, start: np.ndarray, length: int) -> Group:
        motion = self.frames(clip, self._span(start, length))
        everything = np.ones((len(clip), kp.NUM_KEYPOINTS), np.float32)
        return Group(motion, motion, self._texts([("keep",)] * len(clip)), everything,
                     _progress(start, self.lengths[clip]), "keep")

    def body_part_group(self, clip: np.ndarray, start: np.ndarray, segment: list[int], donor_start: np.ndarray,
                        parts: list[str], softness: np.ndarray, length: int) -> Group:
        """Base windows with a donor segment's part blended in (``cutmix.cut_mix``)."""
        base = self.frames(clip, self._span(start, length))
        donor_clip = np.array([self.segments[s][0] for s in segment])
        donor = self.frames(donor_clip, self._span(donor_start, length))
        weights = np.zeros((len(clip), kp.NUM_BODY_JOINTS))
        for part in set(parts):
            rows = np.array([p == part for p in parts])
            weights[rows] = cutmix.part_weights(part, softness[rows])
        weights = torch.from_numpy(weights)
        target = cutmix.cut_mix(base, donor, weights)
        text = self._texts([("part", *self.segments[s][3:]) for s in segment])
        mask = np.stack([kp.part_mask(p) for p in parts])
        return Group(base, target, text, mask, _progress(start, self.lengths[clip]), "body_part", True)

    def fine_group(self, kind: np.ndarray, clip: np.ndarray, start: np.ndarray, side: np.ndarray,
                   profile: np.ndarray, amount: np.ndarray | None = None) -> Group:
        """Adjustments ``kind`` (n,) of windows (n, T = profile's length); ``amount`` None: drawn
        among the amounts that are exact for each window (any amount when none is). The windows
        are read and measured together; each kind then edits its own rows."""
        n, length = profile.shape
        share = torch.from_numpy(profile).float()
        source = self.frames(clip, self._span(start, length))
        joints = body.keypoints(*source)
        target = tuple(x.clone() for x in source)
        drawn = amount is None
        amount = np.zeros(n) if drawn else np.array(amount, np.float64)
        for name in np.unique(kind):
            rows = np.flatnonzero(kind == name)
            spec = adjustments.KINDS[name]
            if name == "speed":
                if drawn:
                    amount[rows] = self.rng.choice(spec.amounts, len(rows))
                times = start[rows, None] + adjustments.warp_times(amount[rows], profile[rows])
                edited = self.frames(clip[rows], times)
            else:
                part = (source[0][rows], source[1][rows])
                if drawn:
                    ok = adjustments.feasible(name, joints[rows], side[rows]).numpy()
                    ok[~ok.any(1)] = True
                    pick = np.argmax(self.rng.random(ok.shape) * ok, axis=1)   # uniform among feasible
                    amount[rows] = np.array(spec.amounts)[pick]
                edited = adjustments.adjust(name, *part, joints[rows], amount[rows], side[rows], share[rows])
            target[0][rows], target[1][rows] = edited
        text = self._texts([("fine", name, float(a), s) for name, a, s in zip(kind, amount, side)])
        mask = np.stack([adjustments.edit_mask(name, s) for name, s in zip(kind, side)])
        return Group(source, target, text, mask, _progress(start, self.lengths[clip]), "fine",
                     amount=amount, side=np.asarray(side), kind=np.asarray(kind))

    # -- random groups -------------------------------------------------------------------------

    def _draw(self, task: str, n: int) -> list[Group]:
        w = self.window
        if task == "style":
            pair = self.pair_ids[self.rng.choice(len(self.pair_ids), n, p=self.pair_weights)]
            source = self.cache.pairs[pair, 0]
            return [self.style_group(pair, self.rng.integers(0, self.lengths[source] - w + 1), w)]
        if task == "keep":
            return [self.keep_group(*self._windows(self.clip_ids, n), w)]
        if task == "body_part":
            clip, start = self._windows(self.clip_ids, n)
            segment = self.rng.choice(len(self.segments), n, p=self.segment_weights)
            donor_clip = np.array([self.segments[s][0] for s in segment])
            begin, end = (np.array([self.segments[s][k] for s in segment]) for k in (1, 2))
            anchor = begin + (self.rng.random(n) * (end - begin)).astype(int)
            parts = []
            for s, u in zip(segment, self.rng.random(n)):
                options = cutmix.donor_parts(*self.segments[s][3:])
                parts.append(options[np.searchsorted(np.cumsum([p for _, p in options]), u)][0])
            softness = np.where(self.rng.random(n) < self.hard_mask_share, 0.0,
                                self.rng.uniform(0, self.max_softness, n))
            return [self.body_part_group(clip, start, list(segment), self._around(donor_clip, anchor), parts,
                                         softness, w)]
        kind = (self._pick(tuple(self.fine_kinds), n) if self.kind_probs is None else
                np.array(self.fine_kinds, dtype=object)[self.rng.choice(len(self.fine_kinds), n, p=self.kind_probs)])
        clip, start = self._windows(self.clip_ids, n)
        side = np.empty(n, dtype=object)
        for name in np.unique(kind):
            side[kind == name] = self._pick(adjustments.KINDS[name].sides, int((kind == name).sum()))
        profile = self._profiles(n, self.ramp_share)
        for name, ids, free in (("speed", self.speed_ids, w), ("arm_swing", self.locomotion_ids, 0)):
            rows = np.flatnonzero(kind == name)
            clip[rows], start[rows] = self._windows(ids, len(rows), min_free=free)
        rows = np.flatnonzero(kind == "kick_height")
        picks = self.rng.choice(len(self.kicks), len(rows)) if len(rows) else np.zeros(0, int)
        clip[rows] = [self.kicks[p][0] for p in picks]
        start[rows] = self._around(clip[rows], np.array([self.kicks[p][1] for p in picks], int))
        side[rows] = [self.kicks[p][2] for p in picks]
        profile[rows] = 1.0   # the peak must get the full amount
        return [self.fine_group(kind, clip, start, side, profile)]

    # -- batches -------------------------------------------------------------------------------

    def sample(self, batch_size: int) -> dict:
        """One batch (see ``finish`` for its keys), tasks drawn by ``task_probs``.

        Runs on one torch thread whatever the process uses: the sampler's tensors are small,
        and on a busy 2-core machine a second thread only adds waiting (measured 30x slower).
        """
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            tasks = self.rng.choice(len(TASKS), batch_size, p=self.task_probs)
            groups = [g for t in range(len(TASKS)) if (tasks == t).any()
                      for g in self._draw(TASKS[t], int((tasks == t).sum()))]
            return self.finish(groups)
        finally:
            torch.set_num_threads(threads)

    def finish(self, groups: list[Group], proportions: bool = True, mirror: bool = True, shuffle: bool = True) -> dict:
        """Groups -> batch: proportions, FK, onsets, mirroring, canonical model space, normalization.

        Keys: source, target (B, T, 84) float32; progress (B,); text (list of B strings);
        text_index (B,) into the cache's instruction list; mask (B, 28); task (B,) index into
        TASKS; composed (B,) coordinator label (1 = MotionCutMix).
        """
        cat = torch.cat
        src_d, src_root = (cat([g.source[k] for g in groups]) for k in (0, 1))
        tgt_d, tgt_root = (cat([g.target[k] for g in groups]) for k in (0, 1))
        n = len(src_d)
        if proportions:
            scale = body.random_bone_scales(self.rng, n, self.proportion_spread)
            ratio = torch.from_numpy(body.leg_ratio(scale))
            scale = torch.from_numpy(scale)[:, None]
            src_root, tgt_root = body.rescale_root(src_root, ratio), body.rescale_root(tgt_root, ratio)
        else:
            scale = None
        joints = body.keypoints(cat([src_d, tgt_d]), cat([src_root, tgt_root]),
                                None if scale is None else cat([scale, scale])).numpy()
        source, target = joints[:n], joints[n:]
        starting = np.concatenate([np.full(len(g.text), g.task in ("style", "body_part")) for g in groups])
        onset = self._profiles(n, self.onset_share, source.shape[1])[starting, :, None, None]
        target[starting] = source[starting] + onset * (target[starting] - source[starting])
        text = np.concatenate([g.text for g in groups])
        mask = np.concatenate([g.mask for g in groups])
        if mirror:
            flip = self.rng.random(n) < self.mirror_share
            source[flip] = kp.mirror_keypoints(source[flip])
            target[flip] = kp.mirror_keypoints(target[flip])
            text[flip] = self.mirror_text[text[flip]]
            mask[flip] = mask[flip][:, kp.MIRROR_PERMUTATION]
        source, target = (torch.from_numpy(x) for x in canonicalize_pair(blender_to_model(source),
                                                                           blender_to_model(target)))
        if self.stats is not None:
            source, target = self.stats.normalize(source), self.stats.normalize(target)
        order = self.rng.permutation(n) if shuffle else np.arange(n)
        rows = torch.from_numpy(order)
        task = np.concatenate([np.full(len(g.text), TASKS.index(g.task)) for g in groups])
        composed = np.concatenate([np.full(len(g.text), float(g.composed)) for g in groups])
        progress = np.concatenate([g.progress for g in groups])
        return {
            "source": source[rows].reshape(n, -1, kp.NUM_KEYPOINTS * 3).float(),
            "target": target[rows].reshape(n, -1, kp.NUM_KEYPOINTS * 3).float(),
            "progress": torch.from_numpy(progress[order].astype(np.float32)),
            "text": [self.bank.strings[i] for i in text[order]],
            "text_index": torch.from_numpy(text[order].astype(np.int64)),
            "mask": torch.from_numpy(mask[order].astype(np.float32)),
            "task": torch.from_numpy(task[order].astype(np.int64)),
            "composed": torch.from_numpy(composed[order].astype(np.float32)),
        }


def canonicalize_pair(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Source and target windows (B, T, 28, 3), model space, through the transform that
    canonicalizes each source window (``canonical.canonicalize_segment``, batched)."""
    yaw = -facing_angle(source[:, 0])
    turn = yaw_matrix(yaw).astype(source.dtype)                        # (B, 3, 3)
    pelvis = source[:, 0, 0] * np.array([1.0, 0.0, 1.0], source.dtype)
    shift = -np.einsum("bij,bj->bi", turn, pelvis)

    def apply(x):
        return x @ turn[:, None].swapaxes(-1, -2) + shift[:, None, None]

    return apply(source), apply(target)


def fit_normalization(cache: MotionCache, n_windows: int = 20000, window: int = 16, seed: int = 0,
                      **sampler_options) -> NormalizationStats:
    """Stats (central 95% per axis) of canonical source and target windows of the training split."""
    sampler = WindowSampler(cache, "train", window, seed=seed, normalize=False, **sampler_options)
    batches = [sampler.sample(1000) for _ in range(max(1, n_windows // 1000))]
    data = np.concatenate([b[k].numpy().reshape(-1, 3) for b in batches for k in ("source", "target")])
    return NormalizationStats.fit(data)
