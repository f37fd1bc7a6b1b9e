"""Fine-tune the instruction reader (core/reader.py) on the instructions ReFit knows.

Every row of the known-instruction table (``scripts/export_instructions.py``) and every wording
of ``reader_wording.py`` is a training string labelled with its edit: its kind and what it asks
for ("adjustment", "less arm swing").
Batches draw edits uniformly, then a string of each, since styles are most of the table; the
loss is the cross-entropy of the cosines to the edits' prototypes over a temperature, the
prototypes starting at the mean vector of each edit's strings. The encoder's first layers stay
frozen, so their token vectors are computed once for every string.
"""

from __future__ import annotations

import random
import time
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from ..core.minilm import SentenceEncoder
from ..core.reader import Asked, InstructionReader


@dataclass
class ReaderTraining:
    base_layers: int = 4          # the encoder's layers kept as shipped; the other 2 are fine-tuned
    steps: int = 900
    batch: int = 128
    lr: float = 5e-5              # the fine-tuned layers
    prototype_lr: float = 1e-3
    temperature: float = 0.05
    weight_decay: float = 0.01
    seed: int = 0


def token_states(encoder: SentenceEncoder, texts: list[str], layers: int) -> list[torch.Tensor]:
    """Each string's (L, D) token vectors after the encoder's first ``layers`` layers."""
    with torch.no_grad():
        return [encoder.model.token_states(*encoder.tokens(t), layers)[0] for t in texts]


def _batch(states: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """Token vectors of several strings, padded: (B, L, D) and the (B, L) real-token mask."""
    length = max(len(s) for s in states)
    x = torch.zeros(len(states), length, states[0].shape[1])
    real = torch.zeros(len(states), length, dtype=torch.long)
    for i, s in enumerate(states):
        x[i, :len(s)], real[i, :len(s)] = s, 1
    return x, real


def reader_vectors(reader: InstructionReader, states: list[torch.Tensor], chunk: int = 512) -> torch.Tensor:
    """(N, D) the reader's vectors of precomputed token vectors."""
    with torch.no_grad():
        return torch.cat([reader.embed(*_batch(states[i:i + chunk])) for i in range(0, len(states), chunk)])


def train_reader(encoder: SentenceEncoder, texts: list[str], labels: list[Asked], cfg: ReaderTraining,
                 log=print) -> InstructionReader:
    """A reader fine-tuned to tell the edits of ``texts`` (each labelled in ``labels``) apart."""
    random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)
    edits = sorted(set(labels))
    index = {e: i for i, e in enumerate(edits)}
    y = torch.tensor([index[e] for e in labels])
    reader = InstructionReader(encoder.model, edits, cfg.base_layers).requires_grad_(True)
    start = time.time()
    states = token_states(encoder, texts, cfg.base_layers)
    log(f"token vectors of {len(texts)} strings in {time.time() - start:.0f} s")
    with torch.no_grad():
        vectors = reader_vectors(reader, states)
        reader.prototypes.copy_(torch.stack([vectors[y == i].mean(0) for i in range(len(edits))]))
    rows = [torch.nonzero(y == i).flatten().tolist() for i in range(len(edits))]
    opt = torch.optim.AdamW([{"params": reader.layers.parameters(), "lr": cfg.lr},
                             {"params": [reader.prototypes], "lr": cfg.prototype_lr}], weight_decay=cfg.weight_decay)
    start = time.time()
    for step in range(1, cfg.steps + 1):
        picked = [random.choice(rows[random.randrange(len(edits))]) for _ in range(cfg.batch)]
        x, real = _batch([states[i] for i in picked])
        loss = F.cross_entropy(reader.logits(reader.embed(x, real)) / cfg.temperature, y[picked])
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % 100 == 0 or step == cfg.steps:
            log(f"step {step}/{cfg.steps}: loss {loss.item():.4f} ({time.time() - start:.0f} s)")
    return reader.eval().requires_grad_(False)


def reading_accuracy(reader: InstructionReader, encoder: SentenceEncoder, asked: dict[str, Asked]) -> float:
    """The share of ``asked`` (text -> its edit) the reader reads as its edit."""
    texts = list(asked)
    return sum(r == asked[t] for t, r in zip(texts, reader.read(encoder, texts))) / max(len(texts), 1)


def nearest_accuracy(known, encoder, asked: dict[str, Asked]) -> float:
    """The share of ``asked`` whose nearest known instruction (``understanding.KnownInstructions``,
    by the ``core/text.py`` encoder's cosine) asks for its edit: what the reader is measured against."""
    texts = list(asked)
    nearest = (encoder.encode(texts) @ known.vectors.T).argmax(axis=1)
    return sum((known.kinds[i], known.asks[i]) == asked[t] for t, i in zip(texts, nearest)) / max(len(texts), 1)
