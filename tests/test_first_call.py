"""The first call works (docs/discretisation.md section 6): compilation happens before any solver
clock starts, a cold cache says so in one line, and a time-limit message names the limit."""

from pathlib import Path

from conftest import TABLE2_Q_B

import ctr_fmu
from ctr_fmu.statics import warmup


def test_time_limit_message_names_the_limit(robot):
    eq = ctr_fmu.forward(robot, TABLE2_Q_B, [0.5, 0.5, 0.5], max_time=1e-6)
    assert not eq.converged and "time limit of 1e-06 s reached" in eq.message


def test_estimation_time_limit_message_names_the_limit(robot):
    """Cold (multistart: each start gets what is left) and warm from a state that needs iterations
    (the tracking iteration gives up at the limit, the safeguarded solver reports it)."""
    eq = ctr_fmu.forward(robot, TABLE2_Q_B, [0.5, 0.5, 0.5])
    cold = ctr_fmu.estimate(robot, TABLE2_Q_B, eq.tau_b, max_time=1e-6)
    assert not cold.converged and "time limit of 1e-06 s reached" in cold.message
    unloaded = ctr_fmu.forward(robot, TABLE2_Q_B, [0.0, 0.0, 0.0])
    warm = ctr_fmu.estimate(robot, TABLE2_Q_B, eq.tau_b, guess=unloaded, max_time=1e-6)
    assert not warm.converged and "time limit of 1e-06 s reached" in warm.message


def test_cold_cache_prints_one_line_then_nothing(robot, monkeypatch, capsys):
    ctr_fmu.forward(robot, TABLE2_Q_B, [0.0, 0.0, 0.0])
    assert warmup.cache_is_warm()  # compiled or loaded in this process
    monkeypatch.setitem(warmup._state, "done", False)
    monkeypatch.setattr(warmup, "cache_is_warm", lambda: False)
    warmup.ensure_compiled()
    warmup.ensure_compiled()
    lines = capsys.readouterr().err.splitlines()
    lo, hi = warmup.COLD_COMPILE_SECONDS
    assert len(lines) == 1 and "compiling the numba kernels" in lines[0] and f"{lo}-{hi} s" in lines[0]


def test_a_changed_kernel_source_drops_the_cached_kernels(tmp_path):
    """numba keys a cache by the kernel's own file only: an edit of a helper elsewhere must drop it."""
    from ctr_fmu._kernels._jit import STAMP, drop_stale_cache

    (tmp_path / "helper.py").write_text("x = 1\n")
    assert drop_stale_cache(tmp_path) and (tmp_path / "__pycache__" / STAMP).is_file()
    cached = tmp_path / "__pycache__" / "kernel.f-1.py311.nbi"
    cached.write_bytes(b"index")
    assert not drop_stale_cache(tmp_path) and cached.exists()  # unchanged sources: the cache stays
    (tmp_path / "helper.py").write_text("x = 2\n")
    assert drop_stale_cache(tmp_path) and not cached.exists()


def test_a_changed_kernel_source_drops_the_cached_kernels_under_numba_cache_dir(tmp_path):
    """With NUMBA_CACHE_DIR set numba caches a folder's kernels in its own folder there (named as
    numba's UserProvidedCacheLocator names it): an edit of a helper must drop those too."""
    import numba
    from numba.core.caching import UserProvidedCacheLocator

    from ctr_fmu._kernels._jit import STAMP, cache_folders, drop_stale_cache

    sources, user = tmp_path / "kernels", tmp_path / "numba-cache"
    sources.mkdir()
    (sources / "helper.py").write_text("x = 1\n")
    (sources / "kernel.py").write_text("import numba\n\n@numba.njit(cache=True)\ndef f(x):\n    return x + 1\n")
    saved = numba.config.CACHE_DIR
    try:  # numba's own locator for the kernel's file: the folder cache_folders names
        numba.config.CACHE_DIR = str(user)
        located = UserProvidedCacheLocator.from_function(lambda: 0, str(sources / "kernel.py")).get_cache_path()
    finally:
        numba.config.CACHE_DIR = saved
    folder = cache_folders(sources, str(user))[1]
    assert Path(located) == folder
    assert drop_stale_cache(sources, str(user)) and (folder / STAMP).is_file()
    cached = folder / "kernel.f-4.py311.nbi"
    cached.write_bytes(b"index")
    assert not drop_stale_cache(sources, str(user)) and cached.exists()
    (sources / "helper.py").write_text("x = 2\n")
    assert drop_stale_cache(sources, str(user)) and not cached.exists()
