"""Fuzzing the API and the jobs file with bad values: only the API's own errors, in words, and
nothing of the user's changed (a fixed seed, a few hundred cases)."""

from __future__ import annotations

import importlib.util
import math
import sys

import numpy as np
import pytest

from helpers import ROOT, snapshot

BAD = [None, "", "x", "ddpm ", -1, 0, 2 ** 70, 1.5, math.nan, math.inf, -math.inf, True, [], {}, [1], [[1, 2]],
       [(5, "a", "b")], [(5, 10, None)], [(5.5, 10, "wave")], [(10, 5, "wave")], [(1, 400, "wave")], (1, 2),
       (math.nan, 5), "20:60", object(), b"bytes", -0.0, 1e308]
ARGS = ("edits", "seed", "sampler", "guidance", "foot_lock", "keep_other_parts", "frame_range", "bone_map", "weights")


def test_the_api_answers_bad_values_in_words_and_changes_nothing(refit, walking_rig, stand_in_engine):
    import bpy

    rng = np.random.default_rng(0)
    source = walking_rig.animation_data.action
    allowed = (ValueError, refit.api.MissingDependencyError)
    refused = 0
    for case in range(240):
        names = rng.choice(ARGS, size=int(rng.integers(1, 3)), replace=False)
        kwargs = {str(n): BAD[int(rng.integers(len(BAD)))] for n in names}
        edits = kwargs.pop("edits", [(5, 20, "raise the right hand")])
        before = snapshot(walking_rig)
        try:
            result = refit.api.edit_action(walking_rig, edits, **kwargs)
        except allowed as err:
            refused += 1
            assert str(err).strip(), (case, kwargs)
            assert snapshot(walking_rig) == before, (case, kwargs)
            continue
        except Exception as err:   # noqa: BLE001  (the finding: anything else is a bug)
            pytest.fail(f"case {case} {edits!r} {kwargs!r}: {type(err).__name__}: {err}")
        assert result.source == source and result.action != source     # a result, the source kept
        bpy.data.actions.remove(result.action)
        refit.compat.assign_action(walking_rig, source, None)
    assert refused > 150


def test_the_jobs_file_reader_answers_any_entry_in_words():
    spec = importlib.util.spec_from_file_location("refit_batch_fuzz", ROOT / "scripts" / "refit_batch.py")
    batch = importlib.util.module_from_spec(spec)
    sys.modules["refit_batch_fuzz"] = batch
    spec.loader.exec_module(batch)
    keys = ("blend", "object", "edits", "save", "bvh", "bvh_out", "bvh_scale", "frame_range", "seed", "sampler",
            "guidance", "foot_lock", "keep_other_parts", "preview", "overwrite_inputs", "unknown")
    rng = np.random.default_rng(1)
    for case in range(400):
        item = {str(k): BAD[int(rng.integers(len(BAD)))]
                for k in rng.choice(keys, size=int(rng.integers(1, 4)), replace=False)}
        item = item if rng.random() < 0.9 else BAD[int(rng.integers(len(BAD)))]
        job, problems = batch.job_from_json(item, ROOT)
        assert (job is None) == bool(problems), (case, item)
        assert all(isinstance(p, str) and p.strip() for p in problems), (case, item)
