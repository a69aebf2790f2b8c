"""The one loader of generated kernel modules: cache folder, content digest, atomic write, import.

Every code generator (the core engine's sensitivity kernels, :mod:`flightsamp.sensitivity.kernels`; the simulators'
kernels, :mod:`flightsamp.sim.kernels` and :mod:`flightsamp.sim.diff_drive`) writes its Python source into :func:`cache_dir` under a name
that carries a digest of everything the source depends on (generator version, options, the readable model files), so
a changed model gives a new file and numba's own on-disk cache (``cache=True``, in ``__pycache__`` next to the file)
stays valid for an unchanged one. Files are written through a temporary file and :func:`os.replace`, so concurrent
processes never import a half-written module; imported modules are kept per process in a :class:`ModuleCache`.
"""

from __future__ import annotations

import hashlib
import importlib.util
import logging
import os
import sys
import threading
from collections.abc import Callable, Hashable
from pathlib import Path
from types import ModuleType

log = logging.getLogger(__name__)

#: Typical first-run compile times on the 2-core machine class, s, for the "compiling kernels" message: one closed
#: loop's sensitivity kernels with the C backend (gcc, then numba's wrappers) or the numba backend, the SIL simulator's
#: kernels, and the kinospline steering kernels. ``tools/bench/first_plan.py`` measures the first plan's compile items
#: in units of a reference compile (``compile_over_reference``), from which these are set.
COMPILE_ESTIMATE_S = {"c": 5.0, "numba": 30.0, "sim": 50.0, "kinospline": 20.0}


def cache_dir() -> Path:
    """The folder of generated sources: ``$FLIGHTSAMP_CACHE_DIR``, default ``~/.cache/flightsamp/kernels`` (created)."""
    d = Path(os.environ.get("FLIGHTSAMP_CACHE_DIR", Path.home() / ".cache" / "flightsamp" / "kernels"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def digest(text: str) -> str:
    """The 16 hex digits (SHA-256 prefix) that name a generated file for ``text`` (all it depends on)."""
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def read_sources(files) -> str:
    """The concatenated text of the readable model files a generated module is traced from."""
    return "".join(Path(f).read_text() for f in files)


def numba_cache_dirs(module_path: Path) -> list[Path]:
    """The folders where numba's on-disk cache (``cache=True``) may keep the functions of the module at
    ``module_path``: the user-provided ``$NUMBA_CACHE_DIR`` (numba's ``UserProvidedCacheLocator`` layout, a
    sub-folder named after the module's folder and its SHA-1), which numba tries first, and ``__pycache__`` next
    to the module."""
    from numba.core import caching, config

    module_path = Path(module_path)
    dirs = []
    if config.CACHE_DIR:
        dirs.append(Path(config.CACHE_DIR) / caching.UserProvidedCacheLocator.get_suitable_cache_subpath(str(module_path)))
    dirs.append(module_path.parent / "__pycache__")
    return dirs


def numba_cached(module_path: Path) -> bool:
    """Whether numba's on-disk cache already holds functions of the module at ``module_path``: its index files
    ``STEM.FUNCTION-LINE.pyXY.nbi`` in one of :func:`numba_cache_dirs`."""
    stem = Path(module_path).stem
    return any(any(d.glob(f"{stem}.*.nbi")) for d in numba_cache_dirs(module_path))


def announce_compile(what: str, estimate_s: float) -> None:
    """Says, before the work, that ``what`` is compiling (logger ``flightsamp``, INFO: the CLI shows it on a terminal,
    or with -v; -q hides it)."""
    log.info("compiling %s (first run only, ≈ %.0f s)", what, estimate_s)


def write_once(path: Path, generate: Callable[[], str]) -> None:
    """Write ``generate()`` to ``path`` unless it exists, atomically (a temporary file, then :func:`os.replace`)."""
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(generate())
        os.replace(tmp, path)


def import_path(path: Path, prefix: str) -> ModuleType:
    """Import the module file ``path`` as ``PREFIX_STEM`` (registered in :data:`sys.modules`, which numba's cache
    needs to find the functions again)."""
    name = f"{prefix}_{Path(path).stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def load_generated(path: Path, generate: Callable[[], str], prefix: str, announce: tuple[str, float] | None = None) -> ModuleType:
    """The generated numba module at ``path``: says it compiles (``announce`` = (what, estimate s)) when numba has not
    cached it yet, writes the source (:func:`write_once`) and imports it (:func:`import_path`)."""
    if announce is not None and not numba_cached(path):
        announce_compile(*announce)
    write_once(path, generate)
    return import_path(path, prefix)


class ModuleCache:
    """The generated modules already imported in this process, by key; building one holds a lock, so concurrent
    threads build each module once."""

    def __init__(self) -> None:
        self._modules: dict[Hashable, ModuleType] = {}
        self._lock = threading.Lock()

    def __contains__(self, key: Hashable) -> bool:
        return key in self._modules

    def get(self, key: Hashable, build: Callable[[], ModuleType]) -> ModuleType:
        """The module of ``key``, built by ``build()`` on first use."""
        with self._lock:
            if key not in self._modules:
                self._modules[key] = build()
            return self._modules[key]
