"""The instruction reader (core/reader.py, training/reader.py) and what an edit follows when it
overrules the nearest known instructions (``KnownInstructions.follow``)."""

from __future__ import annotations

import random

import numpy as np
import pytest
import torch

from refit_addon.core import understanding
from refit_addon.core.procedural import walk_keypoints
from refit_addon.core.reader import READER_PATH, load_reader
from refit_addon.core.text import TextEncoder
from refit_addon.training import heldout_phrasings
from refit_addon.training.reader import ReaderTraining, nearest_accuracy, reading_accuracy, train_reader


@pytest.fixture(scope="module")
def editor(tiny_editor):
    return tiny_editor


@pytest.fixture(scope="module")
def known():
    return understanding.KnownInstructions.load()


@pytest.fixture(scope="module")
def sentence_encoder():
    return TextEncoder().load()


@pytest.fixture(scope="module")
def reader(sentence_encoder):
    return load_reader(sentence_encoder)


def test_the_reader_reads_the_training_instructions_as_their_edit(reader, sentence_encoder, known):
    """Every edit of the known table is one of the reader's, and it reads a sample of the
    training instructions as the edit they were trained for."""
    assert set(reader.edits) == set(zip(known.kinds, known.asks))
    rows = random.Random(1).sample(range(len(known.texts)), 300)
    asked = {known.texts[i]: (known.kinds[i], known.asks[i]) for i in rows}
    assert reading_accuracy(reader, sentence_encoder, asked) >= 0.97


def test_the_reader_reads_held_out_phrasings_better_than_the_nearest_known_instruction(reader, sentence_encoder,
                                                                                       known):
    """Worded as training never words them, the reader names the asked edit more often than the
    nearest known instruction does (model card: 86% against 76% of 124)."""
    asked = heldout_phrasings.edits()
    by_nearest = nearest_accuracy(known, TextEncoder(), asked)
    by_reader = reading_accuracy(reader, sentence_encoder, asked)
    assert by_reader >= 0.8 and by_reader >= by_nearest + 0.05


def test_development_and_held_out_phrasings_are_apart_from_training_and_each_other(known):
    dev, held = set(heldout_phrasings.dev_edits()), set(heldout_phrasings.edits())
    assert len(dev) >= 60 and not dev & held
    assert not dev & set(known.texts)
    assert set(heldout_phrasings.dev_edits().values()) <= set(zip(known.kinds, known.asks))


def test_a_misread_instruction_follows_a_known_one_of_the_edit_the_reader_reads(editor, known):
    """"less arm swing" is nearest to more arm swing; the reader reads less, and the edit follows the
    nearest known less-arm-swing instruction, which names the same sides as the text."""
    less, right, exact = editor.understand(["less arm swing", "look over to the right side",
                                            "swing the arms a bit less"])
    assert known.asks[known.row[less.nearest[0][0]]] != "less arm swing"    # the encoder's nearest
    assert less.asks == "less arm swing" and less.follows is not None
    followed = known.row[less.follows[0]]
    assert (known.kinds[followed], known.asks[followed]) == ("adjustment", "less arm swing")
    assert less.follows[1] >= understanding.KNOWN_SIMILARITY
    assert f", edited as '{less.follows[0]}' (" in less.summary()
    assert less.to_dict()["follows"]["text"] == less.follows[0]
    assert right.asks == "the head turned right" and "right" in right.follows[0] and "left" not in right.follows[0]
    assert exact.follows is None and exact.to_dict()["follows"] is None      # a known instruction is itself


def test_an_edit_that_follows_a_known_instruction_is_that_instruction_s_edit(editor):
    """What the reading says is what the edit does: the same keypoints as the followed text's edit."""
    walk = walk_keypoints(90, fps=30.0).astype(np.float32)
    (reading,) = editor.understand(["less arm swing"])
    mine = editor.edit(walk, 30.0, [(0, 89, "less arm swing")], sampler="ddim", seed=3)
    followed = editor.edit(walk, 30.0, [(0, 89, reading.follows[0])], sampler="ddim", seed=3)
    np.testing.assert_array_equal(mine, followed)
    assert np.abs(mine - walk).max() > 1e-3


def test_follow_keeps_the_text_where_reader_and_vote_agree_or_no_known_instruction_is_near(known):
    vector = np.zeros(known.vectors.shape[1], np.float32)
    assert known.follow("anything", vector, ("style", "the old style"), ("style", "the old style")) is None
    assert known.follow("anything", vector, ("style", "the old style"), ("adjustment", "less arm swing")) is None
    row = known.row["swing the arms a bit less"]
    assert known.follow("fewer arm swings", known.vectors[row], ("adjustment", "more arm swing"),
                        ("adjustment", "less arm swing")) == row


def test_a_reader_file_of_another_kind_is_refused(tmp_path, sentence_encoder):
    with pytest.raises(FileNotFoundError, match="train_reader.py"):
        load_reader(sentence_encoder, tmp_path / "missing.safetensors")
    with pytest.raises(ValueError, match="is not an instruction reader"):
        load_reader(sentence_encoder, understanding.KNOWN_PATH)
    assert READER_PATH.exists()


def test_training_a_reader_teaches_it_edits_the_encoder_confuses(sentence_encoder, known):
    """A few steps on two opposite edits' instructions, which all-MiniLM-L6-v2 puts close, are
    enough for the reader to tell them apart on those instructions."""
    edits = [("adjustment", "more arm swing"), ("adjustment", "less arm swing")]
    rows = [i for i, e in enumerate(zip(known.kinds, known.asks)) if e in edits]
    picked = random.Random(0).sample(rows, 60)
    texts, labels = [known.texts[i] for i in picked], [(known.kinds[i], known.asks[i]) for i in picked]
    torch.set_num_threads(1)
    reader = train_reader(sentence_encoder, texts, labels, ReaderTraining(steps=40, batch=32), log=lambda _: None)
    assert sorted(reader.edits) == sorted(edits)
    assert reading_accuracy(reader, sentence_encoder, dict(zip(texts, labels))) >= 0.95
