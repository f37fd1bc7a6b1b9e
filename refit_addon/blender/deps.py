"""The engine's Python packages: what is missing, where they go, how they get installed.

The platform zips (``scripts/build_extension.py --bundle``) carry the packages as wheels,
which Blender installs with the extension: nothing here runs for them (``bundled()``).
The plain zip, for people who bring their own torch, installs them on request into the
extension's own user folder (``extension_path_user(..., "deps")``) with Blender's own
Python, ``python -m pip install --target``, in a subprocess:

- no admin rights: the folder belongs to the user, Blender's own site-packages is never touched;
- no clobbering: the folder is *appended* to ``sys.path``, so whatever Blender (or another
  add-on) already imported wins, and ReFit's copies serve only what is otherwise missing;
- no frozen UI: the subprocess runs beside Blender and the add-on polls its output;
- no pip needed in Blender: if its Python has no pip module, pip runs from the wheel that
  ``ensurepip`` ships.

Alternatively an *external Python* (a venv or conda env of the same Python version that
already has torch) can lend its site-packages.
"""

from __future__ import annotations

import glob
import importlib
import importlib.util
import json
import os
import subprocess
import sys
import threading
from collections import deque
from dataclasses import dataclass

#: The engine's packages, pinned as in the project's requirements.txt (a test keeps them equal).
ENGINE_REQUIREMENTS = (
    "torch==2.13.0",
    "numpy<2",
    "safetensors",
    "tokenizers==0.23.3",
)

#: Import name -> requirement, for what a re-fit needs and what editing needs on top.
FIT_MODULES = {"numpy": "numpy<2", "torch": "torch==2.13.0", "safetensors": "safetensors"}
EDIT_MODULES = {**FIT_MODULES, "tokenizers": "tokenizers==0.23.3"}
#: The extension's own manifest (the root package's folder).
MANIFEST = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                        "blender_manifest.toml")


class MissingDependencyError(RuntimeError):
    """An engine package (or the engine itself) is not installed: the message says what to do."""


def missing(*, edit: bool = True) -> list[str]:
    """Requirements whose module cannot be found (without importing anything)."""
    modules = EDIT_MODULES if edit else FIT_MODULES
    return [req for name, req in modules.items()
            if name not in sys.modules and importlib.util.find_spec(name) is None]


def bundled() -> bool:
    """True for a platform zip: its manifest lists the wheels Blender installed with it."""
    import tomllib

    try:
        with open(MANIFEST, "rb") as f:
            return bool(tomllib.load(f).get("wheels"))
    except (OSError, tomllib.TOMLDecodeError):
        return False


def require(*, edit: bool = True) -> None:
    """Raise MissingDependencyError naming the missing packages and how to get them."""
    lost = missing(edit=edit)
    if lost and bundled():
        raise MissingDependencyError(
            "ReFit's bundled packages did not load: " + ", ".join(lost)
            + ". Remove ReFit and install its zip for this platform again (Preferences > Get Extensions)")
    if lost:
        raise MissingDependencyError(
            "ReFit's engine packages are missing: " + ", ".join(lost)
            + ". Open Preferences > Add-ons > ReFit and press Install Dependencies "
              "(or set an external Python that has them)")


def deps_dir(package: str, *, create: bool = True) -> str:
    """The extension's user folder for installed packages (a user data folder outside an extension)."""
    import bpy

    if package.startswith("bl_ext."):
        return bpy.utils.extension_path_user(package, path="deps", create=create)
    return bpy.utils.user_resource('DATAFILES', path=os.path.join(package, "deps"), create=create)


def add_to_path(*paths: str) -> None:
    """Append existing folders to sys.path (after Blender's own), once each."""
    for path in paths:
        if path and os.path.isdir(path) and path not in sys.path:
            sys.path.append(path)
    importlib.invalidate_caches()


@dataclass(frozen=True)
class ExternalPython:
    """An interpreter whose site-packages ReFit borrows."""

    executable: str
    version: tuple[int, int]
    site_packages: tuple[str, ...]

    def describe(self) -> str:
        return f"Using {len(self.site_packages)} folder(s) of Python {self.version[0]}.{self.version[1]}"


def inspect_python(executable: str) -> ExternalPython:
    """Ask an interpreter for its version and site-packages; ValueError if it cannot serve Blender."""
    if not os.path.isfile(executable):
        raise ValueError(f"no Python interpreter at {executable!r}")
    probe = ("import json, sys, sysconfig; p = sysconfig.get_paths(); "
             "print(json.dumps({'version': sys.version_info[:2], 'paths': [p['purelib'], p['platlib']]}))")
    try:
        done = subprocess.run([executable, "-c", probe], capture_output=True, text=True, timeout=30,
                              env={**os.environ, "PYTHONNOUSERSITE": "1"})
    except (OSError, subprocess.TimeoutExpired) as err:
        raise ValueError(f"could not run {executable!r}: {err}") from err
    if done.returncode != 0:
        raise ValueError(f"{executable!r} failed: {done.stderr.strip().splitlines()[-1:]}")
    info = json.loads(done.stdout.strip().splitlines()[-1])
    version = tuple(info["version"])
    if version != tuple(sys.version_info[:2]):
        raise ValueError(f"{executable!r} is Python {version[0]}.{version[1]}, Blender runs "
                         f"Python {sys.version_info[0]}.{sys.version_info[1]}: their packages cannot mix")
    return ExternalPython(executable, version, tuple(dict.fromkeys(info["paths"])))


def use_external_python(executable: str) -> ExternalPython:
    """Check an interpreter and append its site-packages to sys.path; ValueError says why not."""
    python = inspect_python(executable)
    add_to_path(*python.site_packages)
    return python


def pip_command() -> list[str]:
    """How to run pip with Blender's Python: its pip module, else the wheel ensurepip ships."""
    if importlib.util.find_spec("pip") is not None:
        return [sys.executable, "-m", "pip"]
    import ensurepip

    wheels = sorted(glob.glob(os.path.join(os.path.dirname(ensurepip.__file__), "_bundled", "pip-*.whl")))
    if not wheels:
        raise MissingDependencyError("this Blender's Python has neither pip nor ensurepip's pip wheel; "
                                     "set an external Python in ReFit's preferences instead")
    return [sys.executable, os.path.join(wheels[-1], "pip")]


class Installer:
    """``pip install --target`` in a subprocess; poll ``status``/``done`` from the UI thread."""

    def __init__(self, target: str, requirements=ENGINE_REQUIREMENTS, *, extra_args=()):
        self.target = target
        self.command = [*pip_command(), "install", "--target", target, "--upgrade",
                        "--no-input", "--disable-pip-version-check", "--progress-bar", "off",
                        *extra_args, *requirements]
        self.lines: deque[str] = deque(maxlen=200)
        self.returncode: int | None = None
        self._process: subprocess.Popen | None = None
        self._reader: threading.Thread | None = None

    def start(self) -> "Installer":
        os.makedirs(self.target, exist_ok=True)
        env = {**os.environ, "PYTHONNOUSERSITE": "1", "PIP_NO_WARN_SCRIPT_LOCATION": "1"}
        self._process = subprocess.Popen(self.command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, text=True, env=env)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        return self

    def _read(self) -> None:
        for line in self._process.stdout:
            if line.strip():
                self.lines.append(line.rstrip())
        self.returncode = self._process.wait()

    @property
    def done(self) -> bool:
        return self.returncode is not None

    @property
    def status(self) -> str:
        """One line for the UI: pip's latest output, or the outcome."""
        if self.returncode == 0:
            return "Dependencies installed"
        if self.returncode is not None:
            errors = [ln for ln in self.lines if "ERROR" in ln]
            return "Install failed: " + (errors[-1] if errors else (self.lines[-1] if self.lines else "pip failed"))
        return self.lines[-1][:120] if self.lines else "Starting pip..."

    def cancel(self) -> None:
        if self._process is not None and self.returncode is None:
            self._process.terminate()

    def wait(self, timeout: float | None = None) -> int:
        self._reader.join(timeout)
        return self.returncode
