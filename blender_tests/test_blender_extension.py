"""Packaging: the zip Blender's tool builds, installing it, and registering without the engine."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import textwrap
import tomllib
import zipfile

import pytest

from helpers import EXTENSION_MODULE, ROOT


#: Shipped files that only training reads: never in a zip.
TRAINING_ONLY = ("refit_addon/weights/retrieval_encoder.safetensors", "refit_addon/weights/RETRIEVAL.md")


def _script(name: str):
    """A script of scripts/ as a module (registered first: its dataclasses look their module up)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def test_zip_holds_only_what_runs(extension_zip):
    names = zipfile.ZipFile(extension_zip).namelist()
    assert "__init__.py" in names and "blender_manifest.toml" in names and "LICENSE" in names
    assert "refit_addon/api.py" in names and "refit_addon/ui/ops.py" in names
    assert "refit_addon/core/posefit.py" in names
    weights = ROOT / "refit_addon" / "weights"
    for path in weights.rglob("*"):  # shipped checkpoints and the text encoder travel along
        name = path.relative_to(ROOT).as_posix()
        if path.is_file() and name not in TRAINING_ONLY:
            assert name in names, name
    assert "refit_addon/weights/minilm/model.safetensors" in names
    for name in names:
        assert not name.startswith(("blender_tests/", "scripts/", "docs/", ".", "refit_addon/training/")), name
        assert name not in TRAINING_ONLY, name
        assert "__pycache__" not in name and not name.endswith(".pyc"), name


def test_license_file_is_the_manifests():
    assert "GNU GENERAL PUBLIC LICENSE" in (ROOT / "LICENSE").read_text()
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert manifest["license"] == ["SPDX:GPL-3.0-or-later"]
    assert any("CC BY-NC 4.0" in line for line in manifest["copyright"])
    assert any("all-MiniLM-L6-v2 (Apache-2.0)" in line for line in manifest["copyright"])


@pytest.fixture(scope="module")
def bundled_zip(tmp_path_factory):
    """The linux-x64 platform zip, its wheels from the machine's wheel cache (fetched once)."""
    if sys.platform != "linux" or os.uname().machine != "x86_64":
        pytest.skip("the bundled zip is checked on linux-x64")
    build = _script("build_extension")
    zips, failed = build.build_bundles(tmp_path_factory.mktemp("bundle"), ["linux-x64"], build.DEFAULT_CACHE)
    assert not failed, failed
    return zips[0]


def test_bundled_zip_lists_its_wheels(bundled_zip):
    """Built and validated by Blender's tool; its manifest carries the engine's wheels for one
    platform (none of Blender's own), names each in its copyright, and asks for no network."""
    assert bundled_zip.name.endswith("-linux-x64.zip")
    with zipfile.ZipFile(bundled_zip) as zf:
        manifest = tomllib.loads(zf.read("blender_manifest.toml").decode())
        names = set(zf.namelist())
    assert manifest["platforms"] == ["linux-x64"]
    wheels = [w.rsplit("/", 1)[1] for w in manifest["wheels"]]
    assert {w[2:] for w in manifest["wheels"]} <= names
    dists = {w.split("-")[0].lower() for w in wheels}
    assert {"torch", "safetensors", "tokenizers"} <= dists
    assert not dists & {"numpy", "requests", "urllib3", "idna", "certifi", "zstandard", "cython"}
    assert all(("manylinux" in w and "x86_64" in w) or w.endswith("-none-any.whl") or "abi3-manylinux" in w
               for w in wheels), wheels
    torch_wheel = next(w for w in wheels if w.startswith("torch-"))
    assert "+cpu" in torch_wheel or "nvidia" not in " ".join(wheels)
    for w in wheels:
        dist, version = w.split("-")[:2]
        assert any(f"{dist.lower().replace('_', '-')} {version}" in line for line in manifest["copyright"]), w
    assert set(manifest["permissions"]) == {"files"}
    assert not any(n.startswith("refit_addon/training/") for n in names)


def test_bundled_zip_installs_and_edits_offline(bundled_zip):
    """The real path: a Python with bpy and no torch, a fresh user folder, the network refused;
    install from disk, enable, edit the demo walk; restart and edit again (scripts/check_bundle.py)."""
    figures = _script("check_bundle").check(bundled_zip)
    assert figures["online_access"] is False
    assert figures["install_to_first_edit_s"] > 0 and figures["first_edit_after_restart_s"] > 0


def test_install_dependencies_is_for_the_plain_zip_only(refit, tmp_path, monkeypatch):
    import bpy

    assert not refit.deps.bundled()
    assert bpy.ops.refit.install_dependencies.poll()
    bundled = tmp_path / "blender_manifest.toml"
    bundled.write_text('wheels = ["./wheels/x-1-py3-none-any.whl"]\n' + (ROOT / "blender_manifest.toml").read_text())
    monkeypatch.setattr(refit.deps, "MANIFEST", str(bundled))
    assert refit.deps.bundled()
    assert not bpy.ops.refit.install_dependencies.poll()
    monkeypatch.setattr(refit.deps, "missing", lambda edit=True: ["torch==2.13.0"])
    with pytest.raises(refit.deps.MissingDependencyError, match="install its zip for this platform again"):
        refit.deps.require()


def test_manifest_versions():
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert manifest["id"] == "refit" and manifest["schema_version"] == "1.0.0"
    assert manifest["blender_version_min"] == "4.2.0"
    assert manifest["blender_version_max"] == "5.1.0"  # exclusive: admits 5.0.x
    assert manifest["license"] == ["SPDX:GPL-3.0-or-later"]
    assert set(manifest["permissions"]) == {"files", "network"}


def test_engine_requirements_match_requirements_txt(refit):
    lines = {ln.split("#")[0].strip() for ln in (ROOT / "requirements.txt").read_text().splitlines()}
    assert set(refit.deps.ENGINE_REQUIREMENTS) <= lines
    assert set(refit.deps.EDIT_MODULES.values()) <= set(refit.deps.ENGINE_REQUIREMENTS)


def test_installed_and_enabled(refit):
    import bpy

    assert EXTENSION_MODULE in bpy.context.preferences.addons
    prefs = bpy.context.preferences.addons[EXTENSION_MODULE].preferences
    assert type(prefs).bl_idname == EXTENSION_MODULE
    assert refit.package.ADDON_PACKAGE == EXTENSION_MODULE
    for op in ("edit_motion", "edit_add", "show_action", "compare", "refine", "delete_result",
               "detect_rig_map", "install_dependencies"):
        assert hasattr(bpy.ops.refit, op)
    assert hasattr(bpy.types, "REFIT_PT_main")
    deps_dir = refit.deps.deps_dir(EXTENSION_MODULE)
    assert deps_dir.startswith(os.environ["BLENDER_USER_RESOURCES"]) and deps_dir.endswith("deps")


def test_state_changing_operators_are_undoable(refit):
    for cls in refit.ops.CLASSES:
        if cls.bl_idname.startswith("refit.") and cls.bl_idname not in (
                "refit.install_dependencies", "refit.use_external_python"):
            assert {'REGISTER', 'UNDO'} <= cls.bl_options, cls.bl_idname


_WITHOUT_TORCH = textwrap.dedent("""
    import importlib.machinery, os, sys, tempfile
    os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp()

    class WithoutEngine(importlib.machinery.PathFinder):
        # The path finder, blind to the engine packages: as if they were not installed.
        @classmethod
        def find_spec(cls, name, path=None, target=None):
            if name.split(".")[0] in ("torch", "safetensors", "tokenizers"):
                return None
            return importlib.machinery.PathFinder.find_spec(name, path, target)

    sys.meta_path[:] = [WithoutEngine if f is importlib.machinery.PathFinder else f for f in sys.meta_path]
    import bpy
    bpy.ops.extensions.package_install_files(repo="user_default", filepath=sys.argv[1], enable_on_install=True)
    assert "bl_ext.user_default.refit" in bpy.context.preferences.addons, "not enabled"
    assert "torch" not in sys.modules
    deps = sys.modules["bl_ext.user_default.refit.refit_addon.blender.deps"]
    print("MISSING", deps.missing(edit=True))
    bpy.ops.wm.read_homefile(use_empty=True)
    arm = bpy.data.objects.new("Rig", bpy.data.armatures.new("Rig"))
    bpy.context.scene.collection.objects.link(arm)
    bpy.context.view_layer.objects.active = arm
    arm.animation_data_create()
    arm.animation_data.action = bpy.data.actions.new("walk")
    try:
        bpy.ops.refit.edit_motion(refit_only=True)
    except RuntimeError as err:
        print("ERROR", err)
""")


def test_registers_and_reports_without_torch(extension_zip, tmp_path):
    script = tmp_path / "no_torch.py"
    script.write_text(_WITHOUT_TORCH)
    done = subprocess.run([sys.executable, str(script), str(extension_zip)], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "MISSING ['torch==2.13.0', 'safetensors'" in done.stdout
    error = next(line for line in done.stdout.splitlines() if line.startswith("ERROR"))
    assert "packages are missing: torch==2.13.0" in error and "Install Dependencies" in error


def _tiny_wheel(folder) -> str:
    """A one-module wheel written by hand (no build backend needed, installs offline)."""
    path = folder / "refit_probe_pkg-1.0-py3-none-any.whl"
    dist = "refit_probe_pkg-1.0.dist-info"
    files = {
        "refit_probe_pkg/__init__.py": "VALUE = 42\n",
        f"{dist}/METADATA": "Metadata-Version: 2.1\nName: refit-probe-pkg\nVersion: 1.0\n",
        f"{dist}/WHEEL": "Wheel-Version: 1.0\nGenerator: hand\nRoot-Is-Purelib: true\nTag: py3-none-any\n",
    }
    with zipfile.ZipFile(path, "w") as zf:
        for name, text in files.items():
            zf.writestr(name, text)
        zf.writestr(f"{dist}/RECORD", "".join(f"{n},,\n" for n in files) + f"{dist}/RECORD,,\n")
    return str(path)


def test_installer_runs_pip_into_a_target_folder(refit, tmp_path):
    """The installer machinery (pip --target in a subprocess, then sys.path) on a local wheel."""
    target = tmp_path / "deps"
    installer = refit.deps.Installer(str(target), [_tiny_wheel(tmp_path)], extra_args=["--no-index"])
    assert installer.start().wait(timeout=180) == 0, "\n".join(installer.lines)
    assert installer.status == "Dependencies installed"
    refit.deps.add_to_path(str(target))
    try:
        import refit_probe_pkg

        assert refit_probe_pkg.VALUE == 42
    finally:
        sys.path.remove(str(target))
        sys.modules.pop("refit_probe_pkg", None)


def test_external_python_must_match_blender(refit, tmp_path):
    python = refit.deps.inspect_python(sys.executable)
    assert python.version == sys.version_info[:2] and python.site_packages
    with pytest.raises(ValueError, match="no Python interpreter"):
        refit.deps.inspect_python(str(tmp_path / "nope"))


def test_use_external_python_operator(refit, tmp_path):
    import bpy

    prefs = bpy.context.preferences.addons[EXTENSION_MODULE].preferences
    try:
        assert bpy.ops.refit.use_external_python(executable=sys.executable) == {'FINISHED'}
        assert prefs.external_status.startswith("Using") and prefs.external_status.endswith("Python 3.11")
        with pytest.raises(RuntimeError, match="no Python interpreter"):
            bpy.ops.refit.use_external_python(executable=str(tmp_path / "python"))
    finally:
        prefs.external_python = prefs.external_status = ""


def test_install_operator_modal_polls_pip(refit, tmp_path):
    """Install Dependencies' modal path (run by hand: headless Blender has no event loop)."""
    import time
    import types

    import bpy

    methods = {k: v for k, v in vars(refit.ops.REFIT_OT_install_dependencies).items() if callable(v)}
    op = type("Install", (), methods)()
    op.reports = []
    op.report = lambda kind, msg: op.reports.append((set(kind), msg))
    wm = bpy.context.window_manager
    context = types.SimpleNamespace(window_manager=types.SimpleNamespace(
        refit_job=wm.refit_job, windows=[], event_timer_remove=lambda timer: None))
    target = tmp_path / "deps"
    op._install = refit.deps.Installer(str(target), [_tiny_wheel(tmp_path)], extra_args=["--no-index"]).start()
    op._timer = object()
    wm.refit_job.installing = True
    deadline = time.monotonic() + 180
    result = {'PASS_THROUGH'}
    while result == {'PASS_THROUGH'} and time.monotonic() < deadline:
        time.sleep(0.2)
        result = op.modal(context, types.SimpleNamespace(type='TIMER', value='NOTHING'))
    try:
        assert result == {'FINISHED'}, op.reports
        assert not wm.refit_job.installing and wm.refit_job.install_status == "Dependencies installed"
        assert str(target) in sys.path
    finally:
        if str(target) in sys.path:
            sys.path.remove(str(target))
        wm.refit_job.install_status = ""


def test_register_and_unregister_twice_are_harmless(refit):
    """A script that enables or disables the add-on twice gets no 'already registered' error."""
    import bpy

    package = sys.modules[refit.module_name]
    package.register()                      # already registered by the install: nothing happens
    assert "refit" in bpy.types.Scene.bl_rna.properties
    package.unregister()
    package.unregister()
    assert "refit" not in bpy.types.Scene.bl_rna.properties
    package.register()
    package.register()
    assert "refit" in bpy.types.Scene.bl_rna.properties and bpy.ops.refit.edit_motion.poll() in (True, False)
