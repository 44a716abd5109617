"""Compiling and loading fibrelammps' C++ LAMMPS plugins.

Plugin sources live in the top-level ``plugins/`` folder (installed as the package
``fibrelammps._plugins``). Each style has its own folder with one ``.cpp``. They are
compiled with the system C++ compiler against the headers that the LAMMPS wheel ships,
into a cache folder keyed by a hash of sources, compiler and LAMMPS version, so that a
source edit or a LAMMPS upgrade rebuilds and an unchanged install reuses the build.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
from importlib import resources
from pathlib import Path

from ._lammps import lammps_include_dirs, lammps_version_info

#: plugin name -> (folder under plugins/, style kind, style name)
PLUGINS = {
    "angle_fibre_bend": ("angle_fibre_bend", "angle", "fibre/bend"),
    "fix_fibre_implicit": ("fix_fibre_implicit", "fix", "fibre/implicit"),
    "fix_fibre_rotfric": ("fix_fibre_rotfric", "fix", "fibre/rotfric"),
    "pair_fibre_contact": ("pair_fibre_contact", "pair", "fibre/contact"),
}


class PluginBuildError(RuntimeError):
    """A plugin failed to compile."""


def source_root() -> Path:
    return Path(str(resources.files("fibrelammps._plugins")))


def cache_root() -> Path:
    env = os.environ.get("FIBRELAMMPS_CACHE")
    base = Path(env) if env else Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "fibrelammps"
    return base / "plugins"


def _compiler() -> str:
    cxx = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++") or shutil.which("clang++")
    if not cxx:
        raise PluginBuildError("no C++ compiler found (install g++, or set CXX)")
    return cxx


def _sources(name: str) -> list[Path]:
    folder = source_root() / PLUGINS[name][0]
    common = source_root() / "common"
    return sorted(folder.glob("*.cpp")) + sorted(folder.glob("*.h")) + sorted(common.glob("*.h"))


def extra_flags() -> list[str]:
    """Compiler flags added to every plugin build from ``FIBRELAMMPS_PLUGIN_FLAGS`` (e.g.
    ``-march=native`` on the machine that runs; the flags are part of the cache key)."""
    return shlex.split(os.environ.get("FIBRELAMMPS_PLUGIN_FLAGS", ""))


def _build_key(name: str, cxx: str) -> str:
    h = hashlib.sha256()
    if extra_flags():  # (no flags: the keys of before)
        h.update(repr(extra_flags()).encode())
    for p in _sources(name):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    h.update(cxx.encode())
    h.update(repr(sorted(lammps_version_info().items())).encode())
    return h.hexdigest()[:16]


def build_plugin(name: str, force: bool = False) -> Path:
    """Compile one plugin (if needed) and return the path of its shared object."""
    if name not in PLUGINS:
        raise KeyError(f"unknown plugin {name!r}; known: {sorted(PLUGINS)}")
    cxx = _compiler()
    key = _build_key(name, cxx)
    out = cache_root() / key / f"{name}.so"
    if out.exists() and not force:
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    srcs = [p for p in _sources(name) if p.suffix == ".cpp"]
    cmd = [cxx, "-std=c++17", "-O3", "-fPIC", "-shared", "-DNDEBUG", *extra_flags()]
    for d in lammps_include_dirs():
        cmd += ["-I", str(d)]
    # write to a temporary name, then rename: a concurrent or interrupted build never
    # leaves a half-written .so where a run would load it
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
    os.close(fd)
    cmd += [str(s) for s in srcs] + ["-o", tmp]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        os.unlink(tmp)
        raise PluginBuildError(f"compiling plugin {name} failed:\n{' '.join(cmd)}\n{proc.stderr[-4000:]}")
    os.replace(tmp, out)
    return out


def build_all(force: bool = False) -> dict[str, Path]:
    """Compile every plugin; return name -> shared object path."""
    return {name: build_plugin(name, force=force) for name in PLUGINS}


def load_commands(names) -> list[str]:
    """LAMMPS ``plugin load`` commands for the named plugins (building them if needed)."""
    return [f"plugin load {build_plugin(n)}" for n in names]
