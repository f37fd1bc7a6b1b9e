"""Do instructions worded in ways training never saw work as well as the training wordings?

Styles: each held-out normal walk of the split (Bandai dataset-2: walks and walking turns) is
edited over its whole length into each of the six other dataset-2 styles, once per phrasing:
``--train-phrasings`` of the instructions training used for that case
(``instructions.style_instructions``, drawn with the seed) and every held-out phrasing of the
style (``training/heldout_phrasings.py``, never trained on). The style measure
(``training/style_measure.py``, trained on the train split's real takes only; its accuracy on
the split's real takes is printed first) judges each result: an edit succeeds when it reads
as the style asked for, on the engine's keypoints and on the bones (the edit fitted onto the
ReFit body from the walk's own bones, as the add-on does). ``--split train --walks N`` edits
walks training saw instead: whether the network fits its own training walks, not whether it
generalizes.

Adjustments: for each kind and direction with held-out phrasings, ``--clips`` held-out clips
(locomotion for arm swing and speed; ones where the amount fits, ``adjustments.feasible``)
are edited over their whole length with ``--train-phrasings`` training instructions that
name no amount (they ask for the direction's default amount, ``instructions.default_amount``)
and with every held-out phrasing, which names none either. Success is the benchmark's
(``metrics.fine_success``): the quantity moved the asked way by at least half the default
amount. Kick height is left out (its phrasings name no leg).

Body parts: for each donor action and side with phrasings, ``--clips`` of the split's donor
segments of it, each transplanted onto a base clip as the evaluation's body-part triplets are,
edited over the window with ``--train-phrasings`` training instructions of it and with every
phrasing of it; an edit reaches the action when the part's pose ends nearer the target's
than the source's (``metrics.part_success``).

Under each table: how often held-out edits reached their target where ReFit's reading named
the edit asked for (``Reading.asks``) and where it named another.

``--phrasings development`` puts the development list (``heldout_phrasings.DEV_*``) in the
held-out list's place: what a change to how instructions are read is chosen on, so the
held-out list stays a test.

    python scripts/evaluate_phrasings.py --cache ../cache/refit_data [--only styles|adjustments|parts] [--out eval/]
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from refit_addon.core.engine import EDITOR_PATH, Editor  # noqa: E402
from refit_addon.core.feet import ground_height  # noqa: E402
from refit_addon.core.posefit import fit_edit, fit_pose, load_initializer  # noqa: E402
from refit_addon.core.rigmaps import refit_keypoint_rig  # noqa: E402
from refit_addon.training import adjustments, body, heldout_phrasings  # noqa: E402
from refit_addon.training.evaluation import AdjustmentSpec  # noqa: E402
from refit_addon.training.instructions import (adjustment_instructions, default_amount, style_instructions,  # noqa: E402
                                               style_key)
from refit_addon.training.metrics import fine_success  # noqa: E402
from refit_addon.training.motion_cache import MotionCache  # noqa: E402
from refit_addon.training.sampler import LOCOMOTION, WindowSampler  # noqa: E402
from refit_addon.training.style_measure import FEATURE_GROUPS, STYLES, WALKS, StyleMeasure, walk_takes  # noqa: E402


#: --phrasings -> (style phrasings, adjustment phrasings, body-part phrasings, each phrasing's edit) of that list.
PHRASINGS = {"held-out": (heldout_phrasings.STYLE, heldout_phrasings.ADJUSTMENT, heldout_phrasings.PART,
                          heldout_phrasings.edits),
             "development": (heldout_phrasings.DEV_STYLE, heldout_phrasings.DEV_ADJUSTMENT, heldout_phrasings.DEV_PART,
                             heldout_phrasings.dev_edits)}


def phrasings(args, style: str, content: str, rng: np.random.Generator) -> dict[str, list[str]]:
    """{"training": ``--train-phrasings`` drawn training instructions, "held-out": every
    phrasing of the style in ``--phrasings``' list}."""
    known = style_instructions("normal", style, content)
    n = min(args.train_phrasings, len(known))
    return {"training": [known[i] for i in rng.choice(len(known), n, replace=False)],
            "held-out": list(PHRASINGS[args.phrasings][0][style_key(style)])}


def side_of(kind: str, text: str) -> str:
    """The side a phrasing names ("right hand"), "both" for the arms when it names none."""
    if "" in adjustments.KINDS[kind].sides:
        return ""
    return "left" if "left" in text else "right" if "right" in text else "both"


def clips_for(cache: MotionCache, split: str, kind: str, side: str, amount: float, n: int, rng,
              keypoints: dict[int, torch.Tensor]) -> list[np.ndarray]:
    """(T, 28, 3) keypoints at 10 fps of ``n`` held-out clips an edit of ``amount`` fits;
    ``keypoints`` holds each clip's first 200 frames once computed (the kinds share clips)."""
    ids = [i for i, c in enumerate(cache.clips) if c.split == split
           and (kind not in ("arm_swing", "speed") or c.content in LOCOMOTION)]
    column = adjustments.KINDS[kind].amounts.index(amount)
    out = []
    for i in rng.permutation(ids):
        if i not in keypoints:
            deltas, root = cache.clip_motion(int(i))
            keypoints[i] = body.keypoints(torch.from_numpy(deltas), torch.from_numpy(root))[:200]
        if adjustments.feasible(kind, keypoints[i][None], np.array([side], dtype=object))[0, column]:
            out.append(keypoints[i].numpy())
        if len(out) == n:
            break
    return out


def aligned_targets_read_right(cache: MotionCache, measure: StyleMeasure, split: str) -> dict[str, float]:
    """Style -> the share of the split's normal walks' style pairs whose time-aligned target
    (``WindowSampler.style_group`` over the whole clip) the measure reads as that style."""
    sampler = WindowSampler(cache, split=split, normalize=False, proportion_spread=0.0, mirror_share=0.0)
    right = defaultdict(list)
    for p, (s, t, _) in enumerate(cache.pairs):
        source, target = cache.clips[s], cache.clips[t]
        if source.split == split and source.style == "normal" and source.content in WALKS \
                and source.name.startswith("dataset-2") and target.style in STYLES:
            group = sampler.style_group(np.array([p]), np.array([0]), source.n_frames)
            right[target.style].append(measure.style(body.keypoints(*group.target)[0].numpy()) == target.style)
    return {style: float(np.mean(right[style])) for style in STYLES[1:] if right[style]}


def style_table(cache: MotionCache, editor: Editor, args, rng: np.random.Generator) -> tuple[list[str], dict]:
    """Each held-out normal walk edited, whole, into the six other dataset-2 styles, judged by
    the style measure: the table's lines and the results."""
    start = time.perf_counter()
    measure = StyleMeasure.train(cache)
    takes = list(walk_takes(cache, args.split))
    real = [(clip, measure.style(motion)) for clip, motion in takes]
    accuracy = {s: np.mean([p == c.style for c, p in real if c.style == s]) for s in STYLES}
    lines = [f"## Style instructions on the {args.split} split's normal walks", "",
             f"Style measure: trained in {time.perf_counter() - start:.1f} s on the train split's real takes; "
             f"on the {len(real)} real takes of the {args.split} split it names "
             f"{sum(p == c.style for c, p in real)} right "
             f"({', '.join(f'{s} {100 * a:.0f}%' for s, a in accuracy.items())}).", ""]
    aligned = aligned_targets_read_right(cache, measure, args.split)
    lines += ["The style pairs' time-aligned targets (what training asks of the network, whole clips, "
              "normal walks as sources) read as their style: "
              + ", ".join(f"{s} {100 * a:.0f}%" for s, a in aligned.items()) + ".", ""]
    walks = [(clip, motion) for clip, motion in takes if clip.style == "normal"][:args.walks]
    per_take = defaultdict(list)   # (content, style) -> each real take's evidence for its style
    for clip, motion in takes:
        if clip.style != "normal":
            per_take[(clip.content, clip.style)].append(measure.evidence(motion, clip.style))
    real = {key: {k: np.mean([e[k] for e in found]) for k in FEATURE_GROUPS} for key, found in per_take.items()}
    results = []           # (style, group, text, walk, read as, read as in the bones)
    evidence = defaultdict(list)   # style -> (edit's, the real take's) evidence gained over the source
    rig, initializer = refit_keypoint_rig(), load_initializer()
    start = time.perf_counter()
    for clip, motion in walks:
        source = fit_pose(rig, motion, initializer=initializer)    # the walk on the ReFit body's bones
        floor = ground_height(motion)
        for style in STYLES[1:]:
            takes_of = real.get((clip.content, style))     # their mean evidence
            base = measure.evidence(motion, style)
            for group, texts in phrasings(args, style, clip.content, rng).items():
                for text in texts:
                    m = editor.edit_motion(motion.astype(np.float32), 10.0, [(0, len(motion) - 1, text)],
                                           sampler=args.sampler, seed=args.seed)
                    edited = m.joints
                    deltas, root, _ = fit_edit(rig, source.deltas, source.root, m.unfaded, m.moves, m.weight,
                                               floor=floor)
                    bones = rig.keypoints_from_deltas(torch.from_numpy(deltas), torch.from_numpy(root)).numpy()
                    results.append((style, group, text, clip.name, measure.style(edited), measure.style(bones),
                                    group == "held-out" and read_right(editor, args, text)))
                    if takes_of:
                        gain = measure.evidence(edited, style)
                        evidence[style].append(({k: gain[k] - base[k] for k in base},
                                                {k: takes_of[k] - base[k] for k in base}))
    seconds = time.perf_counter() - start

    def share(rows, read=4):
        return 100.0 * np.mean([r[0] == r[read] for r in rows]) if rows else float("nan")

    by = defaultdict(list)
    for r in results:
        by[(r[0], r[1])].append(r)
    table = ["| style | training phrasings | held-out phrasings | difference | in the bones: training / held-out |",
             "|---|---|---|---|---|"]
    for style in STYLES[1:]:
        t, h = share(by[(style, "training")]), share(by[(style, "held-out")])
        tb, hb = share(by[(style, "training")], 5), share(by[(style, "held-out")], 5)
        table.append(f"| {style} | {t:.0f}% ({len(by[(style, 'training')])}) | {h:.0f}% "
                     f"({len(by[(style, 'held-out')])}) | {h - t:+.0f} | {tb:.0f}% / {hb:.0f}% |")
    training, heldout = ([r for r in results if r[1] == g] for g in ("training", "held-out"))
    t_all, h_all = share(training), share(heldout)
    table.append(f"| all | {t_all:.1f}% | {h_all:.1f}% | {h_all - t_all:+.1f} | "
                 f"{share(training, 5):.1f}% / {share(heldout, 5):.1f}% |")
    table += ["", "In the bones: each edit fitted onto the ReFit body from the walk's own bones, as the add-on "
              "does (`posefit.fit_edit`), and the measure reads the fitted body's keypoints.", "",
              by_reading([(r[6], r[0] == r[4]) for r in heldout])]
    per_text = defaultdict(list)
    for r in results:
        per_text[(r[0], r[1], r[2])].append(r[4])
    worst = sorted(per_text.items(), key=lambda kv: np.mean([g == kv[0][0] for g in kv[1]]))[:8]
    tail = ["", f"{len(walks)} walks x 6 styles, {len(results)} edits in {seconds:.0f} s. Phrasings that reached "
            "their style least often (share, what they read as most):"]
    for (style, group, text), got in worst:
        common = Counter(got).most_common(1)[0][0]     # ties: the first read, the same every run
        tail.append(f"- {style}, {group}: '{text}' {100 * np.mean([g == style for g in got]):.0f}% (mostly {common})")
    tail += ["", "What the edits change in the measure's eyes: the evidence for the style over normal that "
             "each part of the features gains over the source walk (logit units, mean over edits), the edit's / the "
             "real takes' of that style and content (this split's, on average):", "",
             "| style | " + " | ".join(FEATURE_GROUPS) + " |", "|---|" + "---|" * len(FEATURE_GROUPS)]
    for style in STYLES[1:]:
        pairs = evidence.get(style)
        if pairs:
            tail.append(f"| {style} | " + " | ".join(
                f"{np.mean([e[k] for e, _ in pairs]):+.1f} / {np.mean([r[k] for _, r in pairs]):+.1f}"
                for k in FEATURE_GROUPS) + " |")
    edits = [dict(zip(("style", "group", "text", "walk", "read_as", "read_as_in_the_bones", "reading_right"), r))
             for r in results]
    return lines + table + tail, {"measure_accuracy": {s: float(a) for s, a in accuracy.items()}, "edits": edits}


def adjustment_table(cache: MotionCache, editor: Editor, args, rng: np.random.Generator) -> tuple[list[str], list]:
    """Each adjustment kind and direction on held-out clips, training wordings that name no
    amount against held-out phrasings: the table's lines and the results."""
    start = time.perf_counter()
    rows, results, keypoints = [], [], {}     # keypoints: clip -> its frames, shared by the kinds
    for (kind, direction), heldout in PHRASINGS[args.phrasings][1].items():
        if kind == "kick_height":
            continue
        spec = adjustments.KINDS[kind]
        amount = default_amount(kind, direction)
        by_side = {}
        for text in heldout:
            by_side.setdefault(side_of(kind, text), []).append(text)
        shares = {"training": [], "held-out": []}
        for side, texts in by_side.items():
            known = [t for t in adjustment_instructions(kind, amount, side, spec.amounts, spec.unit)
                     if "degrees" not in t and "centimetres" not in t]     # no amount named, as held-out
            for joints in clips_for(cache, args.split, kind, side, amount, args.clips, rng, keypoints):
                ask = AdjustmentSpec(kind, side, amount, (0, len(joints)), amount)
                drawn = [known[i] for i in rng.choice(len(known), min(args.train_phrasings, len(known)), replace=False)]
                for group, phrasings in (("training", drawn), ("held-out", texts)):
                    for text in phrasings:
                        edited = editor.edit(joints.astype(np.float32), 10.0, [(0, len(joints) - 1, text)],
                                             sampler=args.sampler, seed=args.seed)
                        ok = fine_success(ask, joints, edited)
                        shares[group].append(ok)
                        results.append(dict(kind=kind, direction=direction, side=side, group=group, text=text,
                                            success=bool(ok),
                                            reading_right=group == "held-out" and read_right(editor, args, text)))
        t, h = (100.0 * np.mean(shares[g]) if shares[g] else float("nan") for g in ("training", "held-out"))
        rows.append(f"| {kind} {'+' if direction > 0 else '-'} ({amount:g}) | {t:.0f}% ({len(shares['training'])}) | "
                    f"{h:.0f}% ({len(shares['held-out'])}) | {h - t:+.0f} |")
    table = ["## Adjustments", "",
             "| kind, direction (default amount) | training phrasings | held-out phrasings | difference |",
             "|---|---|---|---|", *rows]
    tg = [r["success"] for r in results if r["group"] == "training"]
    hg = [r["success"] for r in results if r["group"] == "held-out"]
    table.append(f"| all | {100 * np.mean(tg):.1f}% | {100 * np.mean(hg):.1f}% | {100 * (np.mean(hg) - np.mean(tg)):+.1f} |")
    table += ["", by_reading([(r["reading_right"], r["success"]) for r in results if r["group"] == "held-out"]),
              "", f"{len(results)} edits in {time.perf_counter() - start:.0f} s."]
    return table, results


def part_table(cache: MotionCache, editor: Editor, args, rng: np.random.Generator) -> tuple[list[str], list]:
    """Each donor action and side with phrasings on ``--clips`` of the split's donor segments of
    it, each transplanted onto a base clip as the evaluation's body-part triplets are
    (``evaluation.body_part_triplet``, the donor's likeliest part); training instructions of it
    against the list's phrasings: the table's lines and the results."""
    from refit_addon.training.evaluation import body_part_triplet
    from refit_addon.training.instructions import instructions_for
    from refit_addon.training.metrics import part_success

    start = time.perf_counter()
    sampler = WindowSampler(cache, args.split, mcm_ratio=0.0, seed=args.seed, normalize=False)
    rows, results, absent = [], [], []
    for (action, side), heldout in PHRASINGS[args.phrasings][2].items():
        name = f"{action} {side}".strip()
        segments = [k for k, seg in enumerate(sampler.segments) if seg[3:] == (action, side)]
        if not segments:
            absent.append(name)
            continue
        known = instructions_for(("part", action, side))
        shares = {"training": [], "held-out": []}
        for k in rng.permutation(segments)[:args.clips]:
            triplet = body_part_triplet(sampler, int(k), rng, likeliest=True)
            source = triplet.source
            drawn = [known[i] for i in rng.choice(len(known), min(args.train_phrasings, len(known)), replace=False)]
            for group_name, phrasings in (("training", drawn), ("held-out", heldout)):
                for text in phrasings:
                    edited = editor.edit(source.astype(np.float32), 10.0, [(0, len(source) - 1, text)],
                                         sampler=args.sampler, seed=args.seed)
                    ok = part_success(triplet, edited)
                    shares[group_name].append(ok)
                    results.append(dict(action=action, side=side, group=group_name, text=text, success=bool(ok),
                                        reading_right=group_name == "held-out" and read_right(editor, args, text)))
        t, h = (100.0 * np.mean(shares[g]) for g in ("training", "held-out"))
        rows.append(f"| {name} | {t:.0f}% ({len(shares['training'])}) | {h:.0f}% ({len(shares['held-out'])}) "
                    f"| {h - t:+.0f} |")
    tg = [r["success"] for r in results if r["group"] == "training"]
    hg = [r["success"] for r in results if r["group"] == "held-out"]
    table = ["## Body parts", "",
             "| donor action, side | training phrasings | held-out phrasings | difference |", "|---|---|---|---|", *rows,
             f"| all | {100 * np.mean(tg):.1f}% | {100 * np.mean(hg):.1f}% | {100 * (np.mean(hg) - np.mean(tg)):+.1f} |",
             "", "Reached: the part's pose (`metrics.pose_cm`, on the frames the target leaves the source) ends nearer "
             "the target's (the base clip with the donor's part) than the source's (`metrics.part_success`).",
             "", by_reading([(r["reading_right"], r["success"]) for r in results if r["group"] == "held-out"])]
    if absent:
        table += ["", f"No {args.split}-split donor segment for: {', '.join(absent)}."]
    table += ["", f"{len(results)} edits in {time.perf_counter() - start:.0f} s."]
    return table, results


def read_right(editor: Editor, args, text: str) -> bool:
    """Whether ReFit reads the phrasing ``text`` (of ``--phrasings``' list) as asking for its
    edit (``Reading.asks``)."""
    return editor.understand([text])[0].asks == _asked(args.phrasings)[text]


@functools.cache
def _asked(phrasings: str) -> dict[str, str]:
    """Each phrasing of the ``--phrasings`` list -> what it asks for, in a reading's words."""
    return {t: words for t, (_, words) in PHRASINGS[phrasings][3]().items()}


def by_reading(rows: list[tuple[bool, bool]]) -> str:
    """A line: how often held-out edits reached their target, (reading right, success) each,
    where the reading named the edit asked for and where it named another."""
    def share(right):
        hits = [ok for r, ok in rows if r == right]
        return f"{100 * np.mean(hits):.0f}% of {len(hits)}" if hits else "none"
    return (f"Held-out phrasings whose reading named the edit asked for (`Reading.asks`) reached it in "
            f"{share(True)} edits; those read as another edit, in {share(False)}.")


#: --only -> the table it writes.
TABLES = {"styles": style_table, "adjustments": adjustment_table, "parts": part_table}


def phrasing_tables(cache: MotionCache, editor: Editor, args) -> tuple[list[str], dict]:
    """The tables ``args`` asks for (all, or ``args.only``): their lines, printed as each ends,
    and their results by name."""
    title = "Held-out" if args.phrasings == "held-out" else "Development (as held-out)"
    lines = [f"# {title} phrasings ({args.split} split, {args.sampler}, {args.weights.name})", ""]
    results = {}
    for name, table in TABLES.items():
        if args.only in (None, name):
            part, results[name] = table(cache, editor, args, np.random.default_rng(args.seed))
            lines += part + [""]
            print("\n".join(part) + "\n", flush=True)
    return lines, results


def options(argv=None) -> argparse.Namespace:
    """The command line's options (``scripts/evaluate.py --phrasings`` takes the defaults)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", type=Path, default=ROOT.parent / "cache" / "refit_data", help="prepare_data.py output")
    ap.add_argument("--weights", type=Path, default=EDITOR_PATH, help="editing checkpoint")
    ap.add_argument("--split", default="test", choices=("test", "val", "train"),
                    help="train: whether the network fits the walks it was trained on")
    ap.add_argument("--sampler", default="ddim")
    ap.add_argument("--only", choices=tuple(TABLES), help="one of the tables (default all)")
    ap.add_argument("--clips", type=int, default=6,
                    help="adjustments: clips per kind and direction; parts: donor segments per action and side")
    ap.add_argument("--walks", type=int, default=None, help="styles: the split's first this many normal walks")
    ap.add_argument("--train-phrasings", type=int, default=3, help="training instructions per clip (or walk and style)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--phrasings", default="held-out", choices=tuple(PHRASINGS),
                    help="development: the list changes to reading are chosen on, in the held-out list's place")
    ap.add_argument("--out", type=Path, help="write phrasings.md and phrasings.json here")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = options(argv)
    torch.set_num_threads(1)
    lines, results = phrasing_tables(MotionCache.load(args.cache), Editor(args.weights), args)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "phrasings.md").write_text("\n".join(lines))
        (args.out / "phrasings.json").write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
