"""The compiler switch: numba's ``njit`` (cached), or the plain Python functions.

Set ``CTR_FMU_NO_JIT=1`` to run every kernel as plain Python (slow; used by the tests to check
that the compiled path computes the same numbers as the interpreted one).

Compiled kernels get one specialisation per argument *type* (docs/discretisation.md section 6):
a kernel called from another one with a constant (a block id, a mode index, a flag) would by
numba's default be compiled once per constant value, typed as a literal; :class:`_TypeDispatcher`
widens literal arguments to their types first, which cuts the specialisations (and the cold
compile time) without changing any kernel.

numba keys a cached kernel by its own source file's stamp only, so a kernel that calls (or inlines)
a helper of another file would keep stale machine code when only the helper changed (an upgrade, a
``git pull``, an edit). :func:`drop_stale_cache` guards against that: the digest of every kernel
source is kept in ``kernel-sources.nbstamp`` beside the cached kernels (``__pycache__``, and the
folder numba uses for them under ``NUMBA_CACHE_DIR`` when that is set: :func:`cache_folders`), and
when it differs the cached kernels are deleted before anything compiles.

A renamed copy of the package (the one an FMU ships, docs/cosim.md; its top-level name is not
``ctr_fmu``) keeps its numba cache beside its sources whatever ``NUMBA_CACHE_DIR`` says, so that the
build compiles into the cache the FMU ships and a host that sets the variable still loads that cache
instead of compiling the copy again (:data:`IN_TREE_CACHE`; a read-only extraction falls through to
numba's other locations as before).

A kernel that only reads and writes its callers' arrays compiles without numba's reference counting
(numba's ``_nrt=False``): otherwise every array view it makes (a row, a slice, an inlined helper's
array argument) costs a call to ``NRT_incref`` and one to ``NRT_decref``. They were a tenth of the
analytic Jacobian's and of the residual's time (docs/benchmarks.md, session 11). A kernel that
allocates says so, ``@njit(allocates=True)``; numba refuses to compile an allocation in the others.
None of the others may call one that allocates: once that one is compiled, numba accepts the call,
and the array it returns is never freed (tests/test_kernel_compilation.py holds both).

Every kernel compiles with LLVM's ``contract`` flag (:data:`FLOAT_FLAGS`, numba's ``fastmath``
option with that flag alone): a product added to a sum may become one fused multiply-add, rounded
once instead of twice. Nothing is reordered, no operation is assumed finite and no reciprocal is
approximated, so every result stays exact to round-off; its last bits depend on where LLVM fuses,
which is the same for a given numba and CPU feature set (a CPU without FMA rounds twice). The
kernels' inner loops run as many multiplies as adds, and a machine that executes both in one
instruction ran the residual 4-6 % and the analytic Jacobian 6-7 % faster (docs/benchmarks.md,
session 18). Every kernel has the flag, so a kernel compiles to the same code whichever caller
reaches it first (with the flag on some kernels only, their shared callees' bits depended on that:
session 9).
"""

import hashlib
import os
from pathlib import Path

STAMP = "kernel-sources.nbstamp"
FLOAT_FLAGS = {"contract"}  # LLVM may fuse a multiply and an add into one FMA (module docstring)
IN_TREE_CACHE = __name__.split(".")[0] != "ctr_fmu"  # a renamed copy: its cache stays in its tree


def cache_folders(folder: Path, cache_dir: str = "") -> list[Path]:
    """Where numba keeps the cached kernels of ``folder``'s sources: its ``__pycache__`` and, with a
    ``cache_dir`` (numba's ``config.CACHE_DIR``, from ``NUMBA_CACHE_DIR``), the folder numba's
    ``UserProvidedCacheLocator`` names for them there."""
    folders = [folder / "__pycache__"]
    if cache_dir:
        from numba.core.caching import UserProvidedCacheLocator

        folders.append(Path(cache_dir) / UserProvidedCacheLocator.get_suitable_cache_subpath(str(folder / "_.py")))
    return folders


def drop_stale_cache(folder: Path = Path(os.path.abspath(__file__)).parent, cache_dir: str = "") -> bool:
    """Delete ``folder``'s cached kernels (in each of :func:`cache_folders`) if its sources changed
    since they were compiled; returns whether it did. A read-only cache is left as it is (numba then
    recompiles in memory). The folder is named as numba names it (the module's absolute path, links
    not resolved), which the user cache folder's name depends on."""
    digest = hashlib.sha256(b"".join(f.name.encode() + f.read_bytes() for f in sorted(folder.glob("*.py")))).hexdigest()
    dropped = False
    for cache in cache_folders(folder, cache_dir):
        stamp = cache / STAMP
        try:
            if stamp.read_text() == digest:
                continue
        except OSError:
            pass
        try:
            for f in cache.glob("*.nb[ic]"):
                f.unlink()
            cache.mkdir(parents=True, exist_ok=True)
            stamp.write_text(digest)
        except OSError:
            continue
        dropped = True
    return dropped


if os.environ.get("CTR_FMU_NO_JIT", "") not in ("", "0"):

    def njit(fn=None, **_):
        return fn if fn is not None else (lambda f: f)

    JIT = False
else:
    import numba
    import numba.core.cpu
    from numba.core import config, types
    from numba.core.registry import CPUDispatcher

    class _TypeDispatcher(CPUDispatcher):
        """A CPU dispatcher that compiles calls from compiled code for unliteral argument types."""

        def get_call_template(self, args, kws):
            return super().get_call_template(tuple(types.unliteral(a) for a in args),
                                             {k: types.unliteral(v) for k, v in kws.items()})

    def _compile(fn, opts):
        saved = config.CACHE_DIR
        if IN_TREE_CACHE:  # numba picks the cache's location here, from config.CACHE_DIR first
            config.CACHE_DIR = ""
        try:
            dispatcher = numba.njit(**opts)(fn)
        finally:
            config.CACHE_DIR = saved
        dispatcher.__class__ = _TypeDispatcher
        return dispatcher

    REFCOUNT_OPTION = hasattr(numba.core.cpu.CPUTargetOptions, "_nrt")  # private; without it all kernels count

    def njit(fn=None, allocates=False, **kw):
        opts = dict(cache=True, nogil=True, fastmath=FLOAT_FLAGS)
        if not allocates and REFCOUNT_OPTION:
            opts["_nrt"] = False
        opts.update(kw)
        return _compile(fn, opts) if fn is not None else (lambda f: _compile(f, opts))

    JIT = True
    drop_stale_cache(cache_dir="" if IN_TREE_CACHE else config.CACHE_DIR)


def kernel_dispatchers():
    """``(module, dispatcher)`` of every compiled kernel defined in ``ctr_fmu._kernels`` (its modules
    imported here); nothing on the plain-Python path."""
    import importlib
    import pkgutil

    package = importlib.import_module(__name__.rsplit(".", 1)[0])
    for info in pkgutil.iter_modules(package.__path__):
        module = importlib.import_module(f"{package.__name__}.{info.name}")
        for obj in vars(module).values():
            if getattr(obj, "__module__", None) == module.__name__ and hasattr(obj, "overloads"):
                yield module, obj
