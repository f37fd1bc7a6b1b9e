"""How much of the style pairs' change an editing model explains, window by window.

Whole-walk style edits rarely read as their style (model card, "Does a style instruction
reach its style?"). This tells a network that does not fit the change from one that fits it
and loses it on the way: for style windows of a split (the training sampler's style pairs,
no mirror, no proportion change), the share of the change (target - source) the network
explains on the new frames (``metrics.explained_share``, R²: 1 = all of it, 0 = no nearer
than the source) with its prediction at the noisiest step, where nothing of the change is
left in the input, given the instruction ("text") and the null text ("null"): the
difference is what the instruction tells it. A sample, not this mean, is what an edit
writes; one drawn from the pairs' own spread would score 2 R² - 1.

The window's context frames are the source's own ("from source": where every edit begins,
the change ramping in after them as in training) or the target's ("from target": where an
edit goes on). Each source clip is paired with two or three takes of a style, so no
prediction from the source and the instruction alone explains all of each take: "the takes'
own mean" is what their mean explains (``takes_ceiling``), about the most a network can reach
from the source's context. Several ``--weights`` are measured on the same windows.

    python scripts/style_fit.py --cache cache/refit_data [--weights A.safetensors B.safetensors]
                                [--split train] [--windows 600]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from refit_addon.core import engine  # noqa: E402
from refit_addon.core.diffusion import DDPMScheduler  # noqa: E402
from refit_addon.training.metrics import explained_share  # noqa: E402
from refit_addon.training.motion_cache import MotionCache  # noqa: E402
from refit_addon.training.sampler import WindowSampler  # noqa: E402
from refit_addon.training.style_measure import STYLES  # noqa: E402


def style_windows(cache: MotionCache, split: str, n: int, window: int, seed: int):
    """n style windows as (sampler, pair ids, starts): the training sampler's pair weights."""
    sampler = WindowSampler(cache, split, window, seed=seed, mirror_share=0.0)
    keep = np.array([cache.clips[cache.pairs[p, 1]].style in STYLES[1:] for p in sampler.pair_ids])
    ids, weights = sampler.pair_ids[keep], sampler.pair_weights[keep] / sampler.pair_weights[keep].sum()
    pair = ids[sampler.rng.choice(len(ids), n, p=weights)]
    start = sampler.rng.integers(0, sampler.lengths[cache.pairs[pair, 0]] - window + 1)
    return sampler, pair, start


def fit_table(editor: engine.Editor, sampler: WindowSampler, pair, start, onset: float, seed: int) -> dict:
    """Style -> (windows, text R², null R²) with the context the source's (onset 1) or the
    target's (onset 0)."""
    sampler.stats, sampler.onset_share = editor.stats, onset
    batch = sampler.finish([sampler.style_group(pair, start, editor.window)], proportions=False, mirror=False,
                           shuffle=False)
    source, c = batch["source"], editor.context
    residual = (batch["target"] - source) / editor.residual_scale
    text = torch.from_numpy(editor.text.encode(batch["text"])).float()
    null = torch.zeros_like(text)
    progress = batch["progress"]
    generator = torch.Generator().manual_seed(seed)
    config = asdict(editor.scheduler_config)
    last = torch.full((len(source),), config["num_train_timesteps"] - 1, dtype=torch.long)
    with torch.no_grad():
        noisy = DDPMScheduler(**config).add_noise(residual, torch.randn(residual.shape, generator=generator), last)
        noisy[:, :c] = residual[:, :c]
        told = editor.denoiser(noisy, source, last, progress, text)
        untold = editor.denoiser(noisy, source, last, progress, null)
    styles = np.array([sampler.cache.clips[sampler.cache.pairs[p, 1]].style for p in pair])
    table = {}
    for style in (*STYLES[1:], "all"):
        rows = np.ones(len(styles), bool) if style == "all" else styles == style
        if rows.any():
            r = torch.from_numpy(rows)
            table[style] = (int(rows.sum()), *(explained_share(p[r].numpy(), residual[r].numpy(), c)
                                               for p in (told, untold)))
    return table


def takes_ceiling(editor: engine.Editor, sampler: WindowSampler, pair, start) -> dict:
    """Style -> R² of the mean of all the takes of that style paired with each window's source
    clip, on those takes (2-3 each), corrected for their number (n / (n - 1) the spread about
    their own mean): what a prediction that knows only the source and the style can reach."""
    cache, c = sampler.cache, editor.context
    takes = {}
    for p in sampler.pair_ids:
        s, t, _ = cache.pairs[p]
        takes.setdefault((s, cache.clips[t].style), []).append(p)
    sampler.stats, sampler.onset_share = editor.stats, 0.0
    sums = {}
    for p, a in zip(pair, start):
        s, t, _ = cache.pairs[p]
        style = cache.clips[t].style
        group = np.array(takes[(s, style)])
        if len(group) < 2:
            continue
        batch = sampler.finish([sampler.style_group(group, np.full(len(group), a), editor.window)],
                               proportions=False, mirror=False, shuffle=False)
        change = ((batch["target"] - batch["source"]) / editor.residual_scale).numpy()[:, c:]
        spread = np.square(change - change.mean(0)).sum() * len(group) / (len(group) - 1)
        for key in (style, "all"):
            old = sums.get(key, (0.0, 0.0))
            sums[key] = (old[0] + spread, old[1] + np.square(change).sum())
    return {k: 1.0 - spread / energy for k, (spread, energy) in sums.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cache", type=Path, default=ROOT / "cache" / "refit_data", help="prepare_data.py output")
    ap.add_argument("--weights", type=Path, nargs="+", default=[engine.EDITOR_PATH])
    ap.add_argument("--split", default="train", choices=("train", "val", "test"))
    ap.add_argument("--windows", type=int, default=600)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    cache = MotionCache.load(args.cache)
    for weights in args.weights:
        editor = engine.Editor(weights)
        sampler, pair, start = style_windows(cache, args.split, args.windows, editor.window, args.seed)
        print(f"\n{weights} ({sum(p.numel() for p in editor.denoiser.parameters()) / 1e6:.2f}M parameters), "
              f"{args.split} split, {args.windows} style windows, R² of the change on the new frames:\n")
        print("| style | windows | from source: text / null | from target: text / null | the takes' own mean |")
        print("|---|---:|---|---|---:|")
        tables = [fit_table(editor, sampler, pair, start, onset, args.seed) for onset in (1.0, 0.0)]
        ceiling = takes_ceiling(editor, sampler, pair, start)
        for style, (n, *source_fit) in tables[0].items():
            target_fit = tables[1][style][1:]
            print(f"| {style} | {n} | " + " | ".join(" / ".join(f"{v:+.2f}" for v in fit)
                                                    for fit in (source_fit, target_fit))
                  + f" | {ceiling.get(style, float('nan')):+.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
