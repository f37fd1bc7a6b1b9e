"""The bpy-free core stays bpy-free: no module of refit_addon/core or refit_addon/training
imports Blender (bpy, mathutils, bmesh), so the engine and training run and test without it."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "refit_addon"
MODULES = sorted(p for folder in ("core", "training") for p in (PACKAGE / folder).glob("*.py"))


def _imported(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def test_every_core_and_training_module_is_checked():
    assert len(MODULES) >= 30 and PACKAGE / "core" / "engine.py" in MODULES
    assert "bpy" in _imported(PACKAGE / "api.py")       # the check sees an import of Blender


@pytest.mark.parametrize("path", MODULES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_core_and_training_never_import_blender(path):
    assert not _imported(path) & {"bpy", "mathutils", "bmesh"}
