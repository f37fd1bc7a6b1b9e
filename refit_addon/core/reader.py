"""What an instruction asks for, read by the sentence encoder with its last layers fine-tuned.

all-MiniLM-L6-v2 places opposite edits close: "less arm swing" is 0.93 from "more arm swing",
and the nearest known instruction to "look over to the right side" turns the head left. The
reader runs the shipped encoder's first ``base_layers`` layers as they are, then its own copy
of the last ones, fine-tuned on every known instruction to tell the edits apart
(``training/reader.py``, ``scripts/train_reader.py``). An instruction reads as the edit whose
prototype (one unit vector per edit: a kind and what it asks for, "adjustment", "less arm
swing") is nearest. ``understanding.understand`` lets it overrule the nearest instructions'
vote (model card, ``instruction_reader.safetensors``).

Never imports bpy.
"""

from __future__ import annotations

import copy
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from . import WEIGHTS_DIR
from .minilm import MiniLM, SentenceEncoder, pooled, run_layers

READER_PATH = WEIGHTS_DIR / "instruction_reader.safetensors"
#: An edit as the reader names it: (kind, what it asks for), as the known-instruction table labels its rows.
Asked = tuple[str, str]


class InstructionReader(nn.Module):
    """The encoder's last layers, fine-tuned, and a prototype per edit."""

    def __init__(self, encoder: MiniLM, edits: list[Asked], base_layers: int):
        super().__init__()
        if not 0 <= base_layers < len(encoder.layers):
            raise ValueError(f"a reader runs its own layers after 0 to {len(encoder.layers) - 1} of the encoder's")
        self.edits, self.base_layers = [tuple(e) for e in edits], base_layers
        self.layers = copy.deepcopy(encoder.layers[base_layers:])
        self.prototypes = nn.Parameter(torch.zeros(len(edits), encoder.word.embedding_dim))

    def embed(self, states: torch.Tensor, real: torch.Tensor) -> torch.Tensor:
        """(B, D) the reader's unit vectors of token vectors after the encoder's base layers."""
        return pooled(run_layers(self.layers, states, real), real)

    def logits(self, vectors: torch.Tensor) -> torch.Tensor:
        """(B, E) cosine of each reader vector to each edit's prototype."""
        return vectors @ F.normalize(self.prototypes, dim=1).T

    def read(self, encoder: SentenceEncoder, texts: list[str]) -> list[Asked]:
        """The edit each text asks for; one string at a time, as the encoder encodes."""
        from .threads import single_threaded_torch

        out = []
        with torch.no_grad(), single_threaded_torch():
            for text in texts:
                ids, real = encoder.tokens(text)
                states = encoder.model.token_states(ids, real, self.base_layers)
                out.append(self.edits[int(self.logits(self.embed(states, real)).argmax())])
        return out


def save_reader(path: str | Path, reader: InstructionReader, extra: dict | None = None) -> None:
    from .model import save_checkpoint
    from .text import ENCODER_ID

    save_checkpoint(path, {"reader": reader}, {"base_layers": reader.base_layers},
                    {"edits": [list(e) for e in reader.edits], "text_encoder": ENCODER_ID, **(extra or {})},
                    fp16=True)


def load_reader(encoder: SentenceEncoder, path: str | Path = READER_PATH) -> InstructionReader:
    """The shipped reader on top of ``encoder`` (the shipped all-MiniLM-L6-v2)."""
    from .model import load_checkpoint
    from .text import ENCODER_ID

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no instruction reader at {path}: reinstall ReFit, or train it with "
                                "scripts/train_reader.py")
    try:
        states, meta = load_checkpoint(path)
        if meta.get("text_encoder") != ENCODER_ID:
            raise ValueError(f"it was trained on text encoder {meta.get('text_encoder')!r}")
        reader = InstructionReader(encoder.model, meta["edits"], int(meta["config"]["base_layers"]))
        reader.load_state_dict(states["reader"])
    except Exception as err:
        raise ValueError(f"{path} is not an instruction reader this version can load "
                         f"({type(err).__name__}: {err})") from None
    return reader.eval().requires_grad_(False)
