"""benchmarks/ab_compare.py: the base revision is a package of its own, sharing no module with the
working tree's."""

import importlib
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "benchmarks" / "ab_compare.py"


def _script():
    spec = importlib.util.spec_from_file_location("ab_compare", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.skipif(subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True).returncode != 0,
                    reason="needs the git checkout")
def test_the_base_revision_imports_as_a_separate_package(tmp_path):
    ab = _script()
    folder = ab.export_package("HEAD", tmp_path)
    assert (folder / "_kernels" / "residual.py").is_file() and (folder / "models" / "table1.toml").is_file()
    assert not (tmp_path / "ctr_fmu").exists()
    sys.path.insert(0, str(tmp_path))
    try:
        base = importlib.import_module(ab.BASE_NAME)
        residual = importlib.import_module(ab.BASE_NAME + "._kernels.residual")
        import ctr_fmu._kernels.residual as new_residual

        assert Path(residual.__file__).resolve().is_relative_to(tmp_path.resolve())
        assert residual is not new_residual and residual.evaluate is not new_residual.evaluate
        assert base.forward.__module__.startswith(ab.BASE_NAME)
        shipped = importlib.import_module(ab.BASE_NAME + ".model.shipped")
        assert shipped.shipped_models().resolve() == (folder / "models").resolve()
    finally:
        sys.path.remove(str(tmp_path))
        for name in [m for m in sys.modules if m == ab.BASE_NAME or m.startswith(ab.BASE_NAME + ".")]:
            del sys.modules[name]


def test_a_placed_copy_holds_the_values_in_memory_of_its_own():
    import numpy as np

    ab = _script()
    rng = np.random.default_rng(1)
    x = np.arange(12.0).reshape(3, 4)
    copies = [ab._placed_copy(x, rng) for _ in range(8)]
    for y in copies:
        assert np.array_equal(y, x) and y.shape == x.shape and y.flags.c_contiguous
        assert not np.shares_memory(y, x)
    assert len({y.ctypes.data % 512 for y in copies}) > 1  # the offsets differ
    for place in (None, 0, 8, 16, 48):
        y = ab._placed_copy(x, place)
        assert np.array_equal(y, x) and y.flags.c_contiguous and not np.shares_memory(y, x)
        assert y.ctypes.data % 64 == (place or 0)


def test_the_alignment_benchmark_times_every_placement_against_the_aligned_one():
    spec = importlib.util.spec_from_file_location("buffer_alignment", REPO / "benchmarks" / "buffer_alignment.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = module.measure("residual", 1, rounds=2, calls=3)
    assert set(out) == set(module.PLACEMENTS)
    assert out[0][1] == 1.0 and all(t > 0.0 and r > 0.0 for t, r in out.values())
