"""Shared fixtures. Blender tests (``test_blender_*.py``) run on the bpy module, headless.

- Blender's user folder is a fresh temp dir (``BLENDER_USER_RESOURCES``, set here before
  anything imports bpy), so installing the extension never touches the real user's setup.
- ``refit`` builds the extension zip with Blender's own tool, installs it the way a user
  does (``extensions.package_install_files``) and hands out the *installed* package.
- Every Blender test starts from an empty file (``read_homefile``, which keeps the
  installed extension enabled; ``read_factory_settings`` would disable it).
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys
import tarfile
import tempfile
import types
from pathlib import Path

import numpy as np
import pytest

from helpers import (BANDAI_CLIP, BANDAI_WALK_CLIP, CMU_WALK_CLIP, DATA_DIR, EXTENSION_MODULE, ROOT, TINY_CONFIG, StandInEngine,
                     animate_walk, build_refit_armature, save_tiny_editor)

_USER_DIR = tempfile.mkdtemp(prefix="refit-blender-user-")
os.environ["BLENDER_USER_RESOURCES"] = _USER_DIR
atexit.register(shutil.rmtree, _USER_DIR, ignore_errors=True)


@pytest.fixture(autouse=True, scope="session")
def one_torch_thread():
    """The tests' tensors are tiny: one thread is faster, and with a second process on the
    machine's 2 cores, two spinning OpenMP threads made some tests several times slower."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _is_blender_test(request) -> bool:
    return request.node.path.name.startswith("test_blender_")


@pytest.fixture(autouse=True)
def _empty_file(request):
    """Reset Blender to an empty file around each Blender test."""
    if not _is_blender_test(request):
        yield
        return
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    yield
    bpy.ops.wm.read_homefile(use_empty=True)


@pytest.fixture(scope="session")
def extension_zip(tmp_path_factory) -> Path:
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import build_extension
    finally:
        sys.path.remove(str(ROOT / "scripts"))
    return build_extension.build(tmp_path_factory.mktemp("dist"))


@pytest.fixture(scope="session")
def refit(extension_zip) -> types.SimpleNamespace:
    """The installed, enabled extension: its modules, as Blender imported them."""
    import bpy

    if EXTENSION_MODULE not in bpy.context.preferences.addons:   # not yet by an earlier session in this process
        result = bpy.ops.extensions.package_install_files(
            repo='user_default', filepath=str(extension_zip), enable_on_install=True)
        assert result == {'FINISHED'}
    # FINISHED is answered even when the add-on was refused: check it really is enabled.
    assert EXTENSION_MODULE in bpy.context.preferences.addons, "the extension installed but did not enable"
    pkg = sys.modules[EXTENSION_MODULE + ".refit_addon"]
    from importlib import import_module

    mods = {name: import_module(f"{pkg.__name__}.{path}") for name, path in (
        ("api", "api"), ("compat", "blender.compat"), ("deps", "blender.deps"), ("read", "blender.read"),
        ("write", "blender.write"), ("ops", "ui.ops"), ("skeleton", "core.skeleton"))}
    return types.SimpleNamespace(package=pkg, module_name=EXTENSION_MODULE, **mods)


@pytest.fixture(scope="session")
def tiny_config():
    """helpers.TINY_CONFIG as a DenoiserConfig."""
    from refit_addon.core.model import DenoiserConfig

    return DenoiserConfig(**TINY_CONFIG)


@pytest.fixture(scope="session")
def tiny_editor(tmp_path_factory, tiny_config):
    """The real sampling code on a model whose quality does not matter (scripts/evaluate.py
    measures that)."""
    return save_tiny_editor(tmp_path_factory.mktemp("editor") / "tiny.safetensors", tiny_config)


@pytest.fixture
def walking_rig(refit):
    """The ReFit body with a 48-frame walk (frames 1-48), active and selected."""
    obj = build_refit_armature(refit)
    animate_walk(refit, obj)
    return obj


def _shared_clip(tmp_path_factory, archive_name: str, name: str) -> Path:
    """A BVH clip, streamed out of a shared archive (skips without the data)."""
    archive = DATA_DIR / archive_name
    if not archive.exists():
        pytest.skip(f"{archive_name} not found at {archive}")
    out = tmp_path_factory.mktemp("bvh") / name
    with tarfile.open(archive, "r:xz") as tf:
        for member in tf:
            if member.name.endswith("/" + name):
                out.write_bytes(tf.extractfile(member).read())
                return out
    pytest.skip(f"{name} is not in {archive}")


@pytest.fixture(scope="session")
def bandai_bvh(tmp_path_factory) -> Path:
    """A standing Bandai Namco take (waving goodbye)."""
    return _shared_clip(tmp_path_factory, "bandai-namco.tar.xz", BANDAI_CLIP)


@pytest.fixture(scope="session")
def bandai_walk_bvh(tmp_path_factory) -> Path:
    """The Bandai Namco walk that scripts/benchmark_rigspace.py edits, for the feet of style edits."""
    return _shared_clip(tmp_path_factory, "bandai-namco.tar.xz", BANDAI_WALK_CLIP)


@pytest.fixture(scope="session")
def cmu_walk_bvh(tmp_path_factory) -> Path:
    """The CMU walk (CC_Base rig) that scripts/benchmark_rigspace.py edits faster."""
    return _shared_clip(tmp_path_factory, "cmu-iclone.tar.xz", CMU_WALK_CLIP)


# ---------------------------------------------------------------------------------------------
# The editing engine's stand-in

@pytest.fixture
def stand_in_engine(refit, monkeypatch):
    """The stand-in as the editor every edit loads (the API's and the operators' alike)."""
    engine = StandInEngine(refit)
    monkeypatch.setattr(refit.api, "_editor", lambda _engine, weights=None: engine)
    return engine


# ---------------------------------------------------------------------------------------------
# Reading results back
