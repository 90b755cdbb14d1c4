"""A guard against the use-after-free of pythonfmu's FMU binary at process exit (Linux).

The binary that pythonfmu 0.7.0 (FMI 2) and pythonfmu3 0.3.4 (FMI 3) put in every FMU keeps its
interpreter state in a namespace-scope ``std::shared_ptr`` and releases it twice when the process
exits: once in the C++ destructor of that global (run by the exit handlers), and once more in the
library's ``__attribute__((destructor))`` ``finalizePythonInterpreter`` (run by ``_dl_fini`` after
them), which reads the destroyed pointer, zeroes it and decrements the use count of the control
block the first release has already freed. The decrement lands in the allocator's metadata of the
freed chunk: most exits survive it, a few percent abort with "corrupted double-linked list"
(docs/toolchains.md "Exit codes under libcosim"; the same read is the ``Invalid read ... in
finalizePythonInterpreter`` of a valgrind run).

:func:`guard_library_exit` removes the second release: it calls the library's exported
``finalizePythonInterpreter`` itself from the interpreter's ``atexit`` (before the C++ exit
handlers), so the global is already empty when the destructors run and both become no-ops. The
instances a master has not freed yet keep the state alive through their own copies. The library is
held open (``RTLD_NOLOAD``: only one the master has loaded) so that it cannot be unloaded before
the handler runs.
"""

from __future__ import annotations

import atexit
import ctypes
import os
import sys
import threading
from pathlib import Path

__all__ = ["guard_library_exit"]

_LOCK = threading.Lock()
_GUARDED: dict[str, ctypes.CDLL] = {}


def _loaded_library(path: Path) -> ctypes.CDLL | None:
    """The handle of ``path`` if the process has loaded it already, else ``None``."""
    try:
        return ctypes.CDLL(str(path), mode=os.RTLD_NOLOAD | os.RTLD_LOCAL)
    except OSError:
        return None


def _release_all() -> None:
    """The handler: the state's global released once, while it is still alive."""
    with _LOCK:
        for library in _GUARDED.values():
            library.finalizePythonInterpreter()


def guard_library_exit(resources: str | os.PathLike) -> list[str]:
    """Register the FMU binary beside ``resources`` (the FMU's ``resources`` folder, as the master
    gives it to the instance) for the exit release of the module docstring; returns the paths now
    guarded (empty off Linux, or when no binary of the FMU is loaded)."""
    if not sys.platform.startswith("linux"):
        return []
    binaries = Path(resources).parent / "binaries"
    with _LOCK:
        for path in sorted(binaries.glob("*/*.so")):
            key = str(path.resolve())
            if key in _GUARDED:
                continue
            library = _loaded_library(path)
            if library is None or not hasattr(library, "finalizePythonInterpreter"):
                continue
            library.finalizePythonInterpreter.argtypes, library.finalizePythonInterpreter.restype = [], None
            if not _GUARDED:
                atexit.register(_release_all)
            _GUARDED[key] = library
        return sorted(_GUARDED)

