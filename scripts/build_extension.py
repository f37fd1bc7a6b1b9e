"""Build the ReFit extension zips and validate them with Blender's own extension tool.

    python scripts/build_extension.py [--output-dir dist]                 # the plain zip
    python scripts/build_extension.py --bundle [--platforms linux-x64,...] [--wheel-cache DIR]

The plain zip (``refit-<version>.zip``) holds the add-on and its weights; the engine's
packages come from Install Dependencies or an external Python. ``--bundle`` builds one zip
per platform (``refit-<version>-<platform>.zip``) that also carries them as wheels, as
Blender's manual asks of extensions: torch (CPU build), safetensors, tokenizers and what
they need, for Python 3.11; nothing Blender ships itself (numpy, requests, ...). Blender
installs the wheels with the extension, so a user installs one file and edits offline.

Wheels are fetched with pip for each target platform into ``--wheel-cache`` (default
``~/.cache/refit/wheels``, outside git) and reused from there: a platform whose wheels are
all cached is built with no network. pip resolves dependencies against the machine it runs
on (markers such as ``platform_system == "Linux"``), so each requirement is fetched on its
own (``--no-deps``) and its dependencies are read from the wheel and evaluated for the
target platform here.

Both kinds run ``blender_ext.py build`` then ``validate`` on every zip: the same tool as
``blender --command extension build``, taken from the bpy wheel
(``<site-packages>/bpy/<version>/scripts/addons_core/bl_pkg/cli/blender_ext.py``) or from
``--blender-ext``, so no Blender binary is needed. Prints each zip's path and the platforms
that could not be built, with pip's reason; exits non-zero if none could.
"""

from __future__ import annotations

import argparse
import email.parser
import glob
import importlib.util
import json
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
import zipfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CACHE = Path.home() / ".cache" / "refit" / "wheels"
#: What the engine imports that Blender does not ship (numpy is Blender's own).
BUNDLED_REQUIREMENTS = ("torch==2.13.0", "safetensors", "tokenizers==0.23.3")
#: Packages in Blender's own Python (4.2-5.0): never bundled, even where a wheel asks for them.
BLENDER_SHIPS = frozenset({"numpy", "requests", "urllib3", "idna", "certifi", "charset-normalizer", "zstandard",
                           "cython"})
#: Dependencies that mark a GPU build of torch: a platform zip carries the CPU build or nothing.
GPU_PREFIXES = ("nvidia-", "cuda-", "triton")
#: Blender platform -> pip platform tags to accept (Blender's names: blender_ext.py).
PLATFORM_TAGS = {
    "linux-x64": ["manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"],
    "linux-arm64": ["manylinux_2_28_aarch64", "manylinux_2_17_aarch64", "manylinux2014_aarch64"],
    "windows-x64": ["win_amd64"],
    "windows-arm64": ["win_arm64"],
    "macos-arm64": [f"macosx_{v}_0_arm64" for v in range(15, 10, -1)],
    "macos-x64": [f"macosx_{v}_{m}_x86_64" for v, m in ((12, 0), (11, 0), (10, 15), (10, 13), (10, 9))],
}
#: The environment markers of each platform's Blender Python.
_MARKERS = {
    "linux-x64": ("Linux", "linux", "x86_64", "posix"),
    "linux-arm64": ("Linux", "linux", "aarch64", "posix"),
    "windows-x64": ("Windows", "win32", "AMD64", "nt"),
    "windows-arm64": ("Windows", "win32", "ARM64", "nt"),
    "macos-arm64": ("Darwin", "darwin", "arm64", "posix"),
    "macos-x64": ("Darwin", "darwin", "x86_64", "posix"),
}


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


def _manifest() -> dict:
    return tomllib.loads((ROOT / "blender_manifest.toml").read_text())


def build(output_dir: Path, blender_ext: Path | None = None) -> Path:
    """The plain zip, built and validated; return its path."""
    tool = blender_ext or find_blender_ext()
    manifest = _manifest()
    output_dir.mkdir(parents=True, exist_ok=True)
    zip_path = output_dir / f"{manifest['id']}-{manifest['version']}.zip"
    _run(tool, "build", "--source-dir", str(ROOT), "--output-filepath", str(zip_path))
    _run(tool, "validate", str(zip_path))
    return zip_path


# ------------------------------------------------------------------------------------- wheels


@dataclass(frozen=True)
class Wheel:
    path: Path
    name: str           # normalized distribution name
    version: str
    license: str
    author: str
    year: int           # the year its files were written (the release's), else the build's


def _normalized(name: str) -> str:
    return name.lower().replace("_", "-").replace(".", "-")


def read_wheel(path: Path) -> tuple[Wheel, list[str]]:
    """The wheel's identity and license, and its Requires-Dist lines."""
    with zipfile.ZipFile(path) as zf:
        meta_name = next(n for n in zf.namelist() if n.endswith(".dist-info/METADATA"))
        meta = email.parser.Parser().parsestr(zf.read(meta_name).decode("utf-8", "replace"))
        year = max(info.date_time[0] for info in zf.infolist())
    license_ = (meta.get("License-Expression") or "").strip()
    if not license_:
        classifiers = [c.split("::")[-1].strip() for c in meta.get_all("Classifier", []) if c.startswith("License ::")]
        short = (meta.get("License") or "").strip().splitlines()
        license_ = ", ".join(classifiers) or (short[0][:60] if short else "see the wheel's metadata")
    author = (meta.get("Author") or meta.get("Author-email") or meta.get("Maintainer") or "").split("<")[0]
    if year <= 1980:   # a reproducible build stamps the zip epoch: say the year it was bundled
        year = time.gmtime().tm_year
    wheel = Wheel(path, _normalized(meta["Name"]), meta["Version"], license_,
                  author.strip(" ,\"'") or meta["Name"], year)
    return wheel, meta.get_all("Requires-Dist", [])


def _environment(platform: str) -> dict[str, str]:
    system, sys_platform, machine, os_name = _MARKERS[platform]
    return {"platform_system": system, "sys_platform": sys_platform, "platform_machine": machine,
            "os_name": os_name, "python_version": "3.11", "python_full_version": "3.11.11",
            "implementation_name": "cpython", "platform_python_implementation": "CPython", "extra": ""}


def _pip_download(requirement: str, platform: str, dest: Path, offline: bool) -> Path:
    """One wheel for ``requirement`` on ``platform`` (no dependencies) into ``dest``."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "--only-binary=:all:", "--python-version", "3.11",
               "--implementation", "cp", "--dest", tmp, "--disable-pip-version-check", "--quiet"]
        for tag in PLATFORM_TAGS[platform]:
            cmd += ["--platform", tag]
        if offline:
            cmd += ["--no-index", "--find-links", str(dest)]
        done = subprocess.run(cmd + [requirement], capture_output=True, text=True)
        if done.returncode != 0:   # pip words "no such wheel" under a constraint as a conflict
            first = next((ln for ln in (done.stderr + done.stdout).splitlines() if ln.startswith("ERROR")),
                         done.stderr.strip()[-300:])
            raise LookupError(f"the package index has no wheel of {requirement} for {platform} and CPython 3.11"
                              f" (pip: {first.removeprefix('ERROR: ')})")
        (got,) = Path(tmp).glob("*.whl")
        target = dest / got.name
        if not target.exists():
            shutil.move(str(got), target)
        return target


def fetch_wheels(platform: str, cache: Path) -> list[Wheel]:
    """Every wheel the bundled requirements need on ``platform``, from the cache or pip.

    A resolved set is remembered (``resolved.json``) so a later build reads no index."""
    from packaging.requirements import Requirement
    from packaging.version import Version

    dest = cache / platform
    dest.mkdir(parents=True, exist_ok=True)
    lock = dest / "resolved.json"
    key = " ".join(BUNDLED_REQUIREMENTS)
    if lock.exists():
        known = json.loads(lock.read_text())
        if known.get("requirements") == key and all((dest / f).exists() for f in known["wheels"]):
            return [read_wheel(dest / f)[0] for f in known["wheels"]]
    env = _environment(platform)
    chosen: dict[str, Wheel] = {}
    wanted: dict[str, list[Requirement]] = {}
    queue = [Requirement(r) for r in BUNDLED_REQUIREMENTS]
    while queue:
        req = queue.pop(0)
        name = _normalized(req.name)
        if name in BLENDER_SHIPS or (req.marker is not None and not req.marker.evaluate(env)):
            continue
        wanted.setdefault(name, []).append(req)
        if name in chosen:
            if not req.specifier.contains(Version(chosen[name].version), prereleases=True):
                raise LookupError(f"{name} {chosen[name].version} does not meet {req} (asked by another wheel)")
            continue
        spec = f"{req.name}{req.specifier}"
        try:
            path = _pip_download(spec, platform, dest, offline=True)
        except LookupError:
            path = _pip_download(spec, platform, dest, offline=False)
        wheel, requires = read_wheel(path)
        gpu = sorted({Requirement(r).name for r in requires if Requirement(r).name.startswith(GPU_PREFIXES)
                      and (Requirement(r).marker is None or Requirement(r).marker.evaluate(env))})
        if gpu:
            raise LookupError(f"{wheel.path.name} is a GPU build (it needs {', '.join(gpu[:3])}, ...: gigabytes); "
                              "the package index has no CPU build of it for this platform")
        chosen[name] = wheel
        queue += [Requirement(r) for r in requires]
    wheels = sorted(chosen.values(), key=lambda w: w.name)
    tmp = lock.with_suffix(".tmp")
    tmp.write_text(json.dumps({"requirements": key, "wheels": [w.path.name for w in wheels]}, indent=1))
    tmp.replace(lock)
    return wheels


# ------------------------------------------------------------------------------------ bundles


def _stage(stage: Path, wheels: dict[str, list[Wheel]]) -> None:
    """The source folder of a bundled build: the add-on, its wheels, and a manifest that lists
    them, the platforms, and every bundled part's copyright; no network permission (nothing
    is downloaded)."""
    manifest = _manifest()
    for entry in ("__init__.py", "LICENSE", "README.md"):
        shutil.copy2(ROOT / entry, stage / entry)
    shutil.copytree(ROOT / "refit_addon", stage / "refit_addon",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    (stage / "wheels").mkdir()
    files, parts = set(), {}
    for platform_wheels in wheels.values():
        for w in platform_wheels:
            if not (stage / "wheels" / w.path.name).exists():
                shutil.copy2(w.path, stage / "wheels" / w.path.name)
            files.add(f"./wheels/{w.path.name}")
            parts[(w.name, w.version)] = f"{w.year} {w.author}: {w.name} {w.version} ({w.license})"
    manifest["platforms"] = sorted(wheels)
    manifest["wheels"] = sorted(files)
    manifest["copyright"] = list(manifest.get("copyright", [])) + sorted(parts.values())
    manifest["permissions"].pop("network", None)
    (stage / "blender_manifest.toml").write_text(_toml(manifest))


def _toml(data: dict) -> str:
    """The manifest as TOML: keys of strings and lists of strings, then its tables."""
    def value(v):
        return json.dumps(v) if isinstance(v, str) else "[\n" + "".join(f"  {json.dumps(x)},\n" for x in v) + "]"

    lines = [f"{k} = {value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for table, entries in ((k, v) for k, v in data.items() if isinstance(v, dict)):
        lines += ["", f"[{table}]"] + [f"{k} = {value(v)}" for k, v in entries.items()]
    return "\n".join(lines) + "\n"


def build_bundles(output_dir: Path, platforms: list[str], cache: Path,
                  blender_ext: Path | None = None) -> tuple[list[Path], dict[str, str]]:
    """One validated zip per platform whose wheels can be had; -> zips, {platform: why not}."""
    tool = blender_ext or find_blender_ext()
    manifest = _manifest()
    wheels, failed = {}, {}
    for platform in platforms:
        try:
            wheels[platform] = fetch_wheels(platform, cache)
        except LookupError as err:
            failed[platform] = str(err)
    if not wheels:
        return [], failed
    output_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        stage = Path(tmp) / "refit"
        stage.mkdir()
        _stage(stage, wheels)
        out = Path(tmp) / "out"
        out.mkdir()
        _run(tool, "build", "--source-dir", str(stage), "--output-dir", str(out), "--split-platforms")
        zips = []
        for platform in sorted(wheels):
            built = out / f"{manifest['id']}-{manifest['version']}-{platform.replace('-', '_')}.zip"
            target = output_dir / f"{manifest['id']}-{manifest['version']}-{platform}.zip"
            _run(tool, "validate", str(built))
            partial = target.with_suffix(".zip.part")
            shutil.move(str(built), partial)
            partial.replace(target)
            zips.append(target)
    return zips, failed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output-dir", type=Path, default=ROOT / "dist", help="where the zips go (default: dist/)")
    parser.add_argument("--blender-ext", type=Path, default=None, help="path to Blender's blender_ext.py")
    parser.add_argument("--bundle", action="store_true", help="one zip per platform with the engine's wheels")
    parser.add_argument("--platforms", default=",".join(PLATFORM_TAGS),
                        help=f"with --bundle: comma-separated, of {', '.join(PLATFORM_TAGS)} (default: all)")
    parser.add_argument("--wheel-cache", type=Path, default=DEFAULT_CACHE, help=f"default: {DEFAULT_CACHE}")
    args = parser.parse_args(argv)
    if not args.bundle:
        print(build(args.output_dir.resolve(), args.blender_ext))
        return 0
    platforms = [p.strip() for p in args.platforms.split(",") if p.strip()]
    unknown = [p for p in platforms if p not in PLATFORM_TAGS]
    if unknown:
        parser.error(f"unknown platform {', '.join(unknown)}: use {', '.join(PLATFORM_TAGS)}")
    zips, failed = build_bundles(args.output_dir.resolve(), platforms, args.wheel_cache.expanduser(),
                                 args.blender_ext)
    for path in zips:
        print(path)
    for platform, why in failed.items():
        print(f"not built: {platform}: {why}", file=sys.stderr)
    return 0 if zips else 1


if __name__ == "__main__":
    sys.exit(main())
