"""Install a platform zip the way a user does, with no network and no torch, and edit with it.

    python scripts/check_bundle.py dist/refit-0.1.0-linux-x64.zip [--json out.json]

Makes a Python environment that has Blender (the ``bpy`` module, with what it requires) but
none of the engine's packages, then, in a fresh Blender user folder and with every network
connection refused:

1. installs the zip (*Install from Disk*: ``extensions.package_install_files``) and enables
   it, edits the demo walk ("raise the right hand higher", frames 10-40) through
   ``api.edit_action``, and saves the preferences;
2. starts Blender again (a new process, the same user folder) and edits once more.

Checks that torch, safetensors and tokenizers were imported from the extension's wheels,
that no pip ran and no connection was tried, that Install Dependencies is not offered, and
that the edit changed the arm and kept the legs. Prints the zip's size, the unpacked size, the time from install to the first
finished edit (torch's import included) and the first edit's time after the restart; exits
non-zero with the reason on any failure. Linux and macOS (the zip's platform must be this
machine's).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap
import zipfile
from importlib import metadata
from pathlib import Path

#: What the environment gets from this interpreter: bpy and what bpy requires, nothing else.
BLENDER_DISTRIBUTIONS = ("bpy", "numpy", "requests", "urllib3", "idna", "certifi", "charset-normalizer",
                         "zstandard", "cython")
ENGINE_MODULES = ("torch", "safetensors", "tokenizers")

_CHILD = textwrap.dedent("""
    import json, os, socket, sys, time
    start = time.perf_counter()

    def refuse(*args, **kwargs):
        raise OSError("check_bundle: a network connection was tried")
    socket.socket.connect = socket.socket.connect_ex = refuse
    socket.create_connection = refuse

    import bpy
    import numpy as np
    out = {"online_access": bool(bpy.app.online_access)}
    step = sys.argv[1]
    if step == "install":
        t = time.perf_counter()
        bpy.ops.extensions.package_install_files(repo="user_default", filepath=sys.argv[2], enable_on_install=True)
        out["install_s"] = time.perf_counter() - t
    elif bpy.app.version >= (4, 3, 0):
        bpy.ops.wm.read_userpref()        # the saved preferences enable it, as at a start
    else:   # bpy 4.2's module crashes in read_userpref (with no add-on too): enable it by name
        bpy.ops.preferences.addon_enable(module="bl_ext.user_default.refit")
    name = "bl_ext.user_default.refit"
    assert name in bpy.context.preferences.addons, f"{name} is not enabled"
    t = time.perf_counter()
    import importlib
    character = importlib.import_module(name + ".refit_addon.blender.character")
    api = importlib.import_module(name + ".refit_addon.api")
    bpy.ops.wm.read_homefile(use_empty=True)
    obj = character.build_refit_character("Hero", with_mesh=False)
    character.apply_walk(obj, 60)
    source = obj.animation_data.action
    result = api.edit_action(obj, [(10, 40, "raise the right hand higher")])
    out["first_edit_s"] = time.perf_counter() - t
    out["process_s"] = time.perf_counter() - start
    import torch, safetensors, tokenizers
    out["modules"] = {m.__name__: m.__file__ for m in (torch, safetensors, tokenizers)}
    out["pip_imported"] = "pip" in sys.modules
    out["install_dependencies_offered"] = bool(bpy.ops.refit.install_dependencies.poll())
    moved = {}
    for bone in ("R_Wrist", "L_Ankle"):
        src = obj.pose.bones[bone]
        heads = []
        for action in (source, result.action):
            obj.animation_data.action = action
            bpy.context.scene.frame_set(25)
            heads.append(np.array(obj.matrix_world @ src.head))
        moved[bone] = float(np.linalg.norm(heads[1] - heads[0]))
    out["moved_m"] = moved
    out["result"] = result.action.name
    if step == "install":
        bpy.ops.wm.save_userpref()
    print("CHECK_BUNDLE " + json.dumps(out))
""")


def environment_without_engine(folder: Path) -> Path:
    """A venv (no pip) whose site-packages links bpy and its requirements from this
    interpreter, and nothing else: torch and the rest can only come from the zip."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(folder)], check=True)
    python = folder / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    for dist_name in BLENDER_DISTRIBUTIONS:
        try:
            dist = metadata.distribution(dist_name)
        except metadata.PackageNotFoundError:
            continue
        tops = {Path(str(f)).parts[0] for f in dist.files or []}
        for top in tops:
            source = Path(dist.locate_file(top))
            if top.endswith(".pth") or top == ".." or not source.exists() or (site / top).exists():
                continue
            (site / top).symlink_to(source)
    found = subprocess.run([str(python), "-c", "import importlib.util as u; print([m for m in %r if u.find_spec(m)])"
                            % (ENGINE_MODULES,)], capture_output=True, text=True, check=True).stdout.strip()
    if found != "[]":
        raise RuntimeError(f"the environment without the engine still finds {found}")
    return python


def _unpacked_mb(zip_path: Path) -> float:
    with zipfile.ZipFile(zip_path) as zf:
        own = sum(i.file_size for i in zf.infolist() if not i.filename.startswith("wheels/"))
        wheels = 0
        for info in zf.infolist():
            if info.filename.endswith(".whl"):
                with zf.open(info) as wheel:   # a member is seekable: read as a zip where it lies
                    wheels += sum(i.file_size for i in zipfile.ZipFile(wheel).infolist())
    return (own + wheels) / 1e6


def _child(python: Path, user: Path, *args: str) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "BLENDER_"))}
    env["BLENDER_USER_RESOURCES"] = str(user)
    done = subprocess.run([str(python), "-c", _CHILD, *args], capture_output=True, text=True, env=env, timeout=900)
    line = next((ln for ln in done.stdout.splitlines() if ln.startswith("CHECK_BUNDLE ")), None)
    if done.returncode != 0 or line is None:
        raise RuntimeError(f"{args[0]} failed (exit {done.returncode}):\n{(done.stdout + done.stderr)[-3000:]}")
    return json.loads(line.split(" ", 1)[1])


def check(zip_path: Path) -> dict:
    """The figures of one zip; raises RuntimeError on what is wrong."""
    zip_path = zip_path.resolve()
    with tempfile.TemporaryDirectory() as tmp:
        python = environment_without_engine(Path(tmp) / "env")
        user = Path(tmp) / "user"
        first = _child(python, user, "install", str(zip_path))
        again = _child(python, user, "restart")
    problems = []
    for run in (first, again):
        for module, path in run["modules"].items():
            if str(user) not in path:
                problems.append(f"{module} came from {path}, not the extension's wheels")
        if run["pip_imported"]:
            problems.append("pip was imported")
        if run["install_dependencies_offered"]:
            problems.append("Install Dependencies is offered")
        if run["moved_m"]["R_Wrist"] < 0.05 or run["moved_m"]["L_Ankle"] > 1e-4:
            problems.append(f"the edit moved {run['moved_m']} (the right wrist should move, the left ankle not)")
    if problems:
        raise RuntimeError("; ".join(problems))
    return {"zip": zip_path.name, "zip_mb": zip_path.stat().st_size / 1e6, "unpacked_mb": _unpacked_mb(zip_path),
            "online_access": first["online_access"], "install_s": first["install_s"],
            "install_to_first_edit_s": first["install_s"] + first["first_edit_s"],
            "first_edit_after_restart_s": again["first_edit_s"], "restart_process_s": again["process_s"]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("zip", type=Path)
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args(argv)
    try:
        figures = check(args.zip)
    except RuntimeError as err:
        print(f"check_bundle: {err}", file=sys.stderr)
        return 1
    for key, value in figures.items():
        print(f"{key}: {value:.2f}" if isinstance(value, float) else f"{key}: {value}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
