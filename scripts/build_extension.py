"""Build the ReFit extension zip and validate it with Blender's own extension tool.

    python scripts/build_extension.py [--output-dir dist] [--blender-ext PATH]

Runs ``blender_ext.py build`` then ``blender_ext.py validate`` on the zip: the same tool as
``blender --command extension build``, taken from the bpy wheel
(``<site-packages>/bpy/<version>/scripts/addons_core/bl_pkg/cli/blender_ext.py``) or from
``--blender-ext``, so no Blender binary is needed. Prints the zip's path; exits non-zero with
the tool's message when either step fails.
"""

from __future__ import annotations

import argparse
import glob
import importlib.util
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def find_blender_ext() -> Path:
    """blender_ext.py inside the installed bpy wheel (found without importing bpy)."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit("build_extension: bpy is not installed; pass --blender-ext PATH/blender_ext.py")
    base = Path(list(spec.submodule_search_locations)[0])
    found = sorted(glob.glob(str(base / "*" / "scripts" / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py")))
    if not found:
        raise SystemExit(f"build_extension: no blender_ext.py under {base}")
    return Path(found[-1])


def _run(tool: Path, *args: str) -> str:
    done = subprocess.run([sys.executable, str(tool), *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"build_extension: {args[0]} failed: {(done.stdout + done.stderr).strip()}")
    return done.stdout


def build(output_dir: Path, blender_ext: Path | None = None) -> Path:
    """Build and validate; return the zip's path."""
    tool = blender_ext or find_blender_ext()
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    output_dir.mkdir(parents=True, exist_ok=True)
    zip_path = output_dir / f"{manifest['id']}-{manifest['version']}.zip"
    _run(tool, "build", "--source-dir", str(ROOT), "--output-filepath", str(zip_path))
    _run(tool, "validate", str(zip_path))
    return zip_path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output-dir", type=Path, default=ROOT / "dist", help="where the zip goes (default: dist/)")
    parser.add_argument("--blender-ext", type=Path, default=None, help="path to Blender's blender_ext.py")
    args = parser.parse_args(argv)
    print(build(args.output_dir.resolve(), args.blender_ext))
    return 0


if __name__ == "__main__":
    sys.exit(main())
