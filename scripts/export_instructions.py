"""Write the table of instructions ReFit knows, for telling the user how it read theirs.

    python scripts/export_instructions.py [--cache /work/cache/refit_data]

Every instruction the training sampler can draw from a prepared cache
(``scripts/prepare_data.py``) on the train split (``WindowSampler.drawn_cases``: an
instruction only a test or val clip's case asks for is one the network never trained on, and
ReFit should not claim to know it), labelled with its kind (a style, a body-part swap, an
adjustment, keep; which adjustment), what it asks for in words ("less arm swing",
``instructions.asked_edit``), for an adjustment whether it asks for its direction's default
amount (what a wording that names none asks for: "look up a bit", not "look up a lot") and
the amount it asks for (a speed plays at it), for a style, its pace (``style_paces``), and
written with its sentence vector (fp16), pace, default mark and amount as tensors to
``refit_addon/weights/known_instructions.safetensors``, texts and kinds in the metadata, with
the largest amount training asked of each adjustment. All
of them, not a covering subset: the nearest one a user is shown should be the instruction
itself or its closest paraphrase, not a mirror image that happened to cover it. ``core/understanding.py`` reads it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from refit_addon.core.understanding import KINDS, KNOWN_PATH  # noqa: E402
from refit_addon.training.motion_cache import FPS  # noqa: E402

#: The sampler's task of a case -> the kind a user reads.
KIND_OF_TASK = {"style": "style", "part": "body part", "fine": "adjustment", "keep": "keep"}


def known_instructions(cache_dir: Path) -> tuple[dict[str, tuple[str, str]], dict[str, float], dict[str, str],
                                                 set[str], dict[str, float]]:
    """Every instruction the train split's sampler draws (``WindowSampler.drawn_cases``) -> its
    kind and, for an adjustment, which one ("arm_raise"), mirror images included; the pace of
    each style instruction that asks for one style (``style_paces``); what each asks for, in
    words (``asked_edit``); the adjustment instructions drawn for their direction's default
    amount (``default_amount``); and the amount each adjustment instruction is drawn for (one
    each; a mirror image no case draws has none: a turn mirrored is the other way)."""
    from refit_addon.core.text import mirror_text
    from refit_addon.training import instructions
    from refit_addon.training.motion_cache import MotionCache
    from refit_addon.training.sampler import WindowSampler

    cache = MotionCache.load(cache_dir)
    walk_paces = style_paces(cache)
    kinds: dict[str, tuple[str, str]] = {}
    asked: dict[str, set[str]] = {}          # style instruction -> the target styles it is used for
    cases: dict[str, list[tuple]] = {}       # instruction -> the cases that draw it
    for case in sorted(WindowSampler(cache, "train", normalize=False).drawn_cases(), key=repr):
        for text in instructions.instructions_for(case):
            cases.setdefault(text, []).append(case)
            for t in (text, mirror_text(text)):
                kinds.setdefault(t, label_of(case))
                if case[0] == "style" and kinds[t][0] == "style":
                    asked.setdefault(t, set()).add(case[2])
    paces = {t: next(walk_paces[s] for s in sorted(styles) if s in walk_paces) for t, styles in asked.items()
             if len({instructions.style_key(s) for s in styles}) == 1 and styles & set(walk_paces)}
    # (one style, "elderly" and "old" alike: "stop looking sad" asks for no one pace)
    asks = {t: asks_of([c for c in found if label_of(c) == kinds[t]])
            for t, found in cases.items()}     # the cases of the kind it is labelled with
    for t, words in list(asks.items()):        # a mirror image asks for the mirrored edit
        asks.setdefault(mirror_text(t), mirror_text(words))
    amounts = {t: float(c[2]) for t, found in cases.items() for c in found[:1]
               if c[0] == "fine" and label_of(c) == kinds[t]}
    defaults = {t for t, amount in amounts.items() if instructions.is_default_amount(kinds[t][1], amount)}
    defaults |= {mirror_text(t) for t in defaults if kinds.get(mirror_text(t)) == kinds[t]}
    return dict(sorted(kinds.items())), paces, asks, defaults, amounts


def label_of(case: tuple) -> tuple[str, str]:
    """A case's (kind, which adjustment or "")."""
    return KIND_OF_TASK[case[0]], case[1] if case[0] == "fine" else ""


def asks_of(cases: list[tuple]) -> str:
    """What an instruction drawn for ``cases`` asks for, in words: one case's ``asked_edit``;
    "less of the sad style" for one drawn for every target from one source ("stop looking
    sad"); else each, joined by "or"."""
    from refit_addon.training.instructions import asked_edit, style_name

    words = sorted({asked_edit(c) for c in cases})
    sources = {c[1] for c in cases if c[0] == "style"}
    if len(words) > 1 and all(c[0] == "style" for c in cases) and len(sources) == 1:
        return f"less of the {style_name(sources.pop())} style"
    return " or ".join(words)


def style_paces(cache, split: str = "train", min_takes: int = 10) -> dict[str, float]:
    """Style -> how fast its real walks travel against normal walks of the same content (body
    sizes per second, the median take over the median normal take, pooled over the walk
    contents both have): an old walk goes at about 0.65 of a normal one. The network edits
    frame by frame on time-aligned targets (training/alignment.py), so a style's pace is what it
    cannot learn; the engine plays the source at it (core/engine.py, ``understanding.PACE_MIN``).
    Only styles with ``min_takes`` walks or more: dataset-1's have one or two each, too few."""
    import torch

    from refit_addon.core import keypoints as kp
    from refit_addon.core.rigmaps import body_size
    from refit_addon.training import body

    speeds: dict[tuple[str, str], list[float]] = {}
    for i, clip in enumerate(cache.clips):
        if clip.split != split or not clip.style or not clip.content.startswith("walk"):
            continue
        deltas, root = cache.clip_motion(i)
        joints = body.keypoints(torch.from_numpy(deltas), torch.from_numpy(root)).numpy()
        size = body_size(dict(zip(kp.KEYPOINT_NAMES, joints[len(joints) // 2])))
        travel = np.linalg.norm(np.diff(joints[:, 0, :2], axis=0), axis=-1).mean() * FPS / size
        speeds.setdefault((clip.content, clip.style), []).append(float(travel))
    ratios: dict[str, list[float]] = {}
    for (content, style), found in speeds.items():
        normal = speeds.get((content, "normal"))
        if normal and style != "normal":
            ratios.setdefault(style, []).extend(np.asarray(found) / np.median(normal))
    return {style: float(np.median(r)) for style, r in sorted(ratios.items()) if len(r) >= min_takes}


def trained_amounts() -> dict[str, dict]:
    """Adjustment -> its unit and the largest amount training asked for (degrees or metres)."""
    from refit_addon.training.adjustments import KINDS

    return {name: {"unit": k.unit, "largest": max(abs(a) for a in k.amounts)}
            for name, k in KINDS.items() if k.unit in ("deg", "m")}


def export(cache_dir: Path, out: Path = KNOWN_PATH) -> int:
    import torch
    from safetensors.torch import save_file

    from refit_addon.core.text import TextEncoder

    kinds, paces, asks, defaults, amounts = known_instructions(cache_dir)
    assert set(KINDS) >= {kind for kind, _ in kinds.values()}
    texts = list(kinds)
    vectors = torch.from_numpy(TextEncoder(cache_path=cache_dir / "text_embeddings.npz").encode(texts))  # the trainer's
    pace = torch.tensor([paces.get(t, 1.0) for t in texts], dtype=torch.float32)
    tmp = out.with_suffix(".tmp")
    default = torch.tensor([t in defaults for t in texts], dtype=torch.uint8)
    amount = torch.tensor([amounts.get(t, float("nan")) for t in texts], dtype=torch.float32)
    save_file({"vectors": vectors.half().contiguous(), "paces": pace, "defaults": default, "amounts": amount},
              str(tmp),
              metadata={"texts": json.dumps(texts), "kinds": json.dumps([kinds[t][0] for t in texts]),
                        "adjustments": json.dumps([kinds[t][1] for t in texts]),
                        "asks": json.dumps([asks[t] for t in texts]),
                        "amounts": json.dumps(trained_amounts()), "text_encoder": TextEncoder.ENCODER_ID})
    tmp.chmod(0o644)
    tmp.replace(out)
    return len(texts)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", type=Path, default=Path("/work/cache/refit_data"))
    parser.add_argument("--out", type=Path, default=KNOWN_PATH)
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(2)
    n = export(args.cache, args.out)
    print(f"{args.out}: {n} instructions")
    return 0


if __name__ == "__main__":
    sys.exit(main())
