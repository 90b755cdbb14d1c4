"""benchmarks/kernel_profile.py: the names and sizes it gives perf, and its reading of perf's report."""

import importlib.util
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "kernel_profile.py"


def _script():
    spec = importlib.util.spec_from_file_location("kernel_profile", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_numba_symbol_is_named_by_its_module_and_function():
    kp = _script()
    mangled = "_ZN7ctr_fmu8_kernels7tangent18_increment_hessianB4v215B52c8tJTIeFIjxE5ArrayIdLi1E1C7mutable7alignedE"
    assert kp.symbol_name(mangled) == "tangent._increment_hessian"
    assert kp.symbol_name("_ZN7ctr_fmu8_kernels15elastic_tangent16_section_tangentB3v12E") == \
        "elastic_tangent._section_tangent"
    assert kp.symbol_name("cfunc._ZN7ctr_fmu8_kernels4warm14broyden_squareB3v1E") == "[wrapper] warm.broyden_square"
    assert kp.symbol_name("_ZN7cpython7ctr_fmu8_kernels4warm14broyden_squareB3v1E") == "[wrapper] warm.broyden_square"
    assert kp.symbol_name("NRT_incref") == "NRT_incref"


def test_each_function_extends_to_the_next_start_and_the_last_is_capped():
    kp = _script()
    lines = kp.perf_map_lines({0x7000: "b.g", 0x1000: "a.f", 0x1400: "a.h"}, max_size=0x800)
    assert lines == ["1000 400 a.f", "1400 800 a.h", "7000 800 b.g"]


def test_the_report_lines_are_read_as_symbol_and_share():
    kp = _script()
    report = """# Samples: 21K of event 'cpu-clock:ppp'
#
# Overhead  Symbol
# ........  ..................
#
    37.52%  [.] elastic_tangent._section_tangent
     4.45%  [k] exc_page_fault
     0.10%  [.] [wrapper] tangent.residual_jacobian
"""
    assert kp.report_shares(report) == [("elastic_tangent._section_tangent", 37.52),
                                        ("[wrapper] tangent.residual_jacobian", 0.10)]
