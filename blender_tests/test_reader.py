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
from refit_addon.training.reader_wording import reader_wordings

from helpers import save_tiny_editor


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
    training instructions, and of its own wordings, as the edit they were trained for."""
    assert set(reader.edits) == set(zip(known.kinds, known.asks))
    rows = random.Random(1).sample(range(len(known.texts)), 300)
    asked = {known.texts[i]: (known.kinds[i], known.asks[i]) for i in rows}
    assert reading_accuracy(reader, sentence_encoder, asked) >= 0.97
    wordings = reader_wordings()
    own = dict(random.Random(1).sample(sorted(wordings.items()), 300))
    assert reading_accuracy(reader, sentence_encoder, own) >= 0.97


def test_the_reader_reads_held_out_phrasings_better_than_the_nearest_known_instruction(reader, sentence_encoder,
                                                                                       known):
    """Worded as training never words them, the reader names the asked edit more often than the
    nearest known instruction does (model card: 86% against 72% of 124)."""
    asked = heldout_phrasings.edits()
    by_nearest = nearest_accuracy(known, TextEncoder(), asked)
    by_reader = reading_accuracy(reader, sentence_encoder, asked)
    assert by_reader >= 0.85 and by_reader >= by_nearest + 0.1


def test_development_and_held_out_phrasings_are_apart_from_training_and_each_other(known):
    """The lists share no string with each other or the table, and ask for the table's edits
    but a punch, which no train-split donor has (model card, "Body-part actions worded otherwise")."""
    dev, held = set(heldout_phrasings.dev_edits()), set(heldout_phrasings.edits())
    assert len(dev) >= 60 and not dev & held
    assert not dev & set(known.texts)
    edits = set(zip(known.kinds, known.asks))
    punch = ("body part", "a punch")
    assert set(heldout_phrasings.dev_edits().values()) - edits == set(heldout_phrasings.edits().values()) - edits \
        == {punch}


def test_the_reader_s_own_wordings_are_apart_from_what_it_is_measured_on(known):
    """The wordings the reader alone trains on name every adjustment and style, agree
    with the table where they are one of its strings, and share no string with the development
    or held-out phrasings."""
    wordings = reader_wordings()
    assert not set(wordings) & (set(heldout_phrasings.dev_edits()) | set(heldout_phrasings.edits()))
    assert all(wordings[t] == (known.kinds[known.row[t]], known.asks[known.row[t]])
               for t in wordings if t in known.row)
    edits = set(zip(known.kinds, known.asks))
    assert set(wordings.values()) <= edits
    styles = {e for e in heldout_phrasings.edits().values() if e[0] == "style"}   # every style, plain included
    assert {e for e in edits if e[0] == "adjustment"} | styles <= set(wordings.values())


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


def test_follow_keeps_the_text_only_for_a_number_a_body_part_read_as_voted_or_nothing_of_the_read_edit_near(known):
    """A style follows the nearest known instruction of the style read, read as voted or not; so
    does an adjustment, unless its words name an amount in a unit (the network reads the number);
    a body part read as voted keeps its own words."""
    vector = np.zeros(known.vectors.shape[1], np.float32)
    old = ("style", "", "the old style")
    assert known.follow("anything", vector, old, ("style", "the old style")) is None
    assert known.follow("anything", vector, old, ("adjustment", "less arm swing")) is None
    row = known.row["swing the arms a bit less"]
    less = ("adjustment", "less arm swing")
    more_voted, less_voted = ("adjustment", "arm_swing", "more arm swing"), ("adjustment", "arm_swing", "less arm swing")
    assert known.follow("fewer arm swings", known.vectors[row], more_voted, less) == row
    assert known.follow("fewer arm swings", known.vectors[row], less_voted, less) == row
    row = known.row["raise the right arm by 30 degrees"]
    higher, higher_voted = ("adjustment", "the arm higher"), ("adjustment", "arm_raise", "the arm higher")
    assert known.follow("put the right arm up by 30 degrees", known.vectors[row], higher_voted, higher) is None
    assert known.follow("put the right arm up 30 cm", known.vectors[row], higher_voted, higher) is None
    row = known.row["wave the right hand"]
    wave = (known.kinds[row], known.asks[row])
    assert wave[0] == "body part"
    assert known.follow("give a wave with the right hand", known.vectors[row], (*wave[:1], "", wave[1]), wave) is None
    row = known.row["walk like an old person"]
    assert known.follow("walk like an old fellow", known.vectors[row], old, ("style", "the old style")) == row


def test_an_adjustment_read_as_voted_follows_only_an_instruction_naming_its_sides():
    """Read as voted, the side is the text's: with no known instruction of that side, the edit
    keeps the text's words rather than take another side's."""
    known = understanding.KnownInstructions(
        ["raise the right arm higher", "raise the arms higher"], ["adjustment", "adjustment"], np.eye(2, 4),
        ["arm_raise", "arm_raise"], asks=["the arm higher", "the arm higher"])
    higher, higher_voted = ("adjustment", "the arm higher"), ("adjustment", "arm_raise", "the arm higher")
    near_both = np.array([0.7, 0.7, 0.0, np.sqrt(0.02)], np.float32)
    assert known.follow("the left hand up more", near_both, higher_voted, higher) is None
    assert known.follow("the right hand up more", near_both, higher_voted, higher) == 0
    assert known.follow("the hands up more", near_both, higher_voted, higher) == 1


def test_an_adjustment_naming_no_size_follows_an_instruction_of_the_default_amount():
    """Read as voted, "look up" asks for the default amount: it follows "look up a bit" though
    "look up a lot" is nearer; "look up loads" names a size and follows the nearest. So does a
    speed, whose direction the reader gives."""
    known = understanding.KnownInstructions(
        ["look up a bit", "look up a lot"], ["adjustment", "adjustment"], np.eye(2, 4), ["head_pitch", "head_pitch"],
        asks=["looking up more", "looking up more"], defaults=[True, False])
    up, up_voted = ("adjustment", "looking up more"), ("adjustment", "head_pitch", "looking up more")
    nearer_a_lot = np.array([0.7, 0.71, 0.0, np.sqrt(1 - 0.7 ** 2 - 0.71 ** 2)], np.float32)
    assert known.follow("look up", nearer_a_lot, up_voted, up) == 0
    assert known.follow("look up loads", nearer_a_lot, up_voted, up) == 1
    assert known.follow("look up a tiny bit", nearer_a_lot, up_voted, up) == 1   # sized: the nearest's words
    speeds = understanding.KnownInstructions(
        ["move slightly slower", "move in slow motion"], ["adjustment", "adjustment"], np.eye(2, 4),
        ["speed", "speed"], asks=["slower", "slower"], defaults=[False, True])
    voted_speed = ("adjustment", "speed", understanding.SPEED_ASKS)    # a speed's vote: no direction
    nearer_slightly = nearer_a_lot[[1, 0, 2, 3]]
    assert speeds.follow("walk slower", nearer_slightly, voted_speed, ("adjustment", "slower")) == 1
    assert speeds.follow("walk a bit slower", nearer_slightly, voted_speed, ("adjustment", "slower")) == 0
    with pytest.raises(ValueError):
        understanding.KnownInstructions(["a"], ["adjustment"], np.ones((1, 4)), defaults=[True, False])


def test_the_shipped_table_marks_default_amount_instructions(known):
    """Wordings that name no size, or the size the direction's default is ("a bit" of two),
    are marked; larger ones are not."""
    marked = dict(zip(known.texts, known.defaults))
    assert marked["look up a bit"] and marked["raise the right hand"] and marked["do it faster"]
    assert not marked["look up a lot"] and not marked["swing the arms much more"] and not marked["much faster"]
    assert not any(d for d, k in zip(known.defaults, known.kinds) if k != "adjustment")


def test_an_adjustment_in_unseen_words_is_edited_as_its_nearest_known_instruction(editor, known):
    """"arch back more", a held-out phrasing, reads as leaning back as the nearest instructions
    vote: the edit follows a known lean-back instruction, and does what that one does."""
    (reading,) = editor.understand(["arch back more"])
    assert reading.asks == "leaning back more" and reading.follows is not None
    followed = known.row[reading.follows[0]]
    assert (known.kinds[followed], known.adjustments[followed], known.asks[followed]) == \
        ("adjustment", "lean", "leaning back more")
    walk = walk_keypoints(90, fps=30.0).astype(np.float32)
    np.testing.assert_array_equal(editor.edit(walk, 30.0, [(0, 89, "arch back more")], sampler="ddim", seed=3),
                                  editor.edit(walk, 30.0, [(0, 89, reading.follows[0])], sampler="ddim", seed=3))


def test_raise_the_right_hand_higher_is_edited_from_its_own_words(editor):
    """Its nearest known instruction of the arm raised, "raise the right hand", is a body-part
    instruction too, whose parts take in the spine: following it would free a part the text
    holds, so the edit keeps to the words that say "higher" (``understanding.PART_SLACK``)."""
    (reading,) = editor.understand(["raise the right hand higher"])
    assert reading.asks == "the arm higher" and reading.follows is None


def test_a_style_follows_its_nearest_instruction_whatever_sides_the_text_seems_to_name():
    """"no energy left" names no side: a style follows the nearest instruction of the style, where an
    arm's edit keeps to instructions naming its side."""
    known = understanding.KnownInstructions(
        ["walk and turn left tiredly", "walk tiredly", "raise the left arm higher", "raise the right arm higher"],
        ["style", "style", "adjustment", "adjustment"], np.eye(4), ["", "", "arm_raise", "arm_raise"],
        asks=["the tired style", "the tired style", "the arm higher", "the arm higher"])
    tired, lower = ("style", "", "the tired style"), ("adjustment", "arm_raise", "the arm lower")
    near_plain = np.array([0.3, 0.95, 0.0, 0.0], np.float32)
    assert known.follow("walk as if no energy is left", near_plain, tired, ("style", "the tired style")) == 1
    near_right = np.array([0.0, 0.0, 0.68, 0.73], np.float32)   # nearer the right arm, but the text says left
    assert known.follow("the left hand higher", near_right, lower, ("adjustment", "the arm higher")) == 2


def test_a_voted_adjustment_turned_the_other_way_follows_a_less_near_instruction():
    """Between the two floors a known instruction of the read edit is followed only where the
    reader turns the voted adjustment's direction, not where it reads another edit."""
    known = understanding.KnownInstructions(
        ["look up", "look down", "walk like an old man"], ["adjustment", "adjustment", "style"], np.eye(3, 4),
        ["head_pitch", "head_pitch", ""], asks=["looking up more", "looking down more", "the old style"])

    def at(cosine):   # a unit vector at this cosine from "look down", orthogonal to the other rows
        return np.array([0.0, cosine, 0.0, np.sqrt(1 - cosine ** 2)], np.float32)

    between = (understanding.DIRECTION_SIMILARITY + understanding.KNOWN_SIMILARITY) / 2
    up, old, down = ("adjustment", "head_pitch", "looking up more"), ("style", "", "the old style"), \
        ("adjustment", "looking down more")
    assert known.follow("look at the floor", at(between), up, down) == 1
    assert known.follow("look at the floor", at(between), old, down) is None
    assert known.follow("look at the floor", at(understanding.DIRECTION_SIMILARITY - 0.05), up, down) is None
    assert known.follow("look at the floor", at(understanding.KNOWN_SIMILARITY + 0.01), old, down) == 1
    speed = ("adjustment", "speed", understanding.SPEED_ASKS)
    assert known.follow("look at the floor", at(0.99), speed, down) is None     # a voted speed stays a speed


def test_a_style_read_as_one_the_checkpoint_chose_an_instruction_for_is_edited_as_that_instruction(
        tmp_path, tiny_config, known, editor):
    """A checkpoint's ``STYLE_INSTRUCTIONS`` name the wording of a style its network renders most
    often: a known instruction of that style, or a text that follows one, is edited as it; the
    chosen instruction itself, other styles and other kinds keep what they followed before."""
    from refit_addon.core.engine import STYLE_INSTRUCTIONS

    chosen = "make the movement look elderly"
    styled = save_tiny_editor(tmp_path / "chosen.safetensors", tiny_config,
                              {STYLE_INSTRUCTIONS: {"the old style": {"text": chosen},
                                                    "the sad style": {"text": "no such instruction"}}})
    assert editor.understand(["walk like an old person"])[0].follows is None    # no choice: itself
    known_old, itself, sad, less = styled.understand(
        ["walk like an old person", chosen, "walk sadly", "less arm swing"])
    assert known.asks[known.row["walk like an old person"]] == "the old style"
    assert known_old.follows[0] == chosen and known_old.asks == "the old style"
    assert f"edited as '{chosen}'" in known_old.summary()
    assert itself.follows is None and itself.asks == "the old style"
    assert sad.follows is None and sad.asks == "the sad style"     # a chosen text the table lacks is ignored
    assert less.asks == "less arm swing" and less.follows is not None and less.follows[0] != chosen


def test_the_shipped_editor_names_an_instruction_for_every_style_the_style_measure_knows(known):
    """``scripts/choose_style_instructions.py`` wrote them: a training instruction of each style
    that names no content, so a dance asked to look elderly is not asked to walk."""
    from refit_addon.core.engine import STYLE_INSTRUCTIONS, default_editor
    from refit_addon.training.instructions import asked_edit, style_instructions
    from refit_addon.training.style_measure import STYLES

    editor = default_editor()
    chosen = {asks: c["text"] for asks, c in editor.metadata[STYLE_INSTRUCTIONS].items()}
    assert len(chosen) == len(STYLES) - 1
    for style in STYLES[1:]:
        asks = asked_edit(("style", "normal", style, "any"))
        assert chosen[asks] in style_instructions("normal", style, "any") and "walk" not in chosen[asks]
        assert known.asks[known.row[chosen[asks]]] == asks
        (reading,) = editor.understand([style_instructions("normal", style, "walk")[0]])
        assert reading.follows[0] == chosen[asks]     # a training instruction of the style is edited as it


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
