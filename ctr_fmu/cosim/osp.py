"""The palpation system file run by a third-party master: OSP libcosim (``pip install libcosimpy``).

:func:`run_libcosim` loads an ``.ssp`` archive of :func:`ctr_fmu.cosim.ssp.build_ssp` with
``CosimExecution.from_ssp_file`` (libcosim's fixed-step algorithm, a Jacobi scheme: every unit reads
the outputs of the previous communication point), drives the robot's ``q_b`` inputs along the
scenario's trajectory through an override manipulator (``q_b(t)`` applied to the step from ``t``, as
:class:`~ctr_fmu.cosim.master.Master` applies its external signals) and reads every output of every
unit after each step through a last-value observer.

Teardown order: libcosim frees the FMU instances (pythonfmu calls back into this interpreter to
release the Python slaves) when the execution is destroyed, in libcosimpy's ``__del__``. An execution
left to the interpreter's exit (in a reference cycle, say) is destroyed during the interpreter's
teardown. That order aborted now and then with "corrupted double-linked list" until the exit guard
of :mod:`ctr_fmu.cosim.library_exit` (docs/toolchains.md "Exit codes under libcosim"); even so,
:func:`run_libcosim` destroys the observer, the manipulator and the execution before it returns.
:data:`EXIT_CHECK` is a script that leaves them to the exit, run by the tests and by
``benchmarks/libcosim_exit.py``.
"""

from __future__ import annotations

import gc
from pathlib import Path

import numpy as np

from .variables import q_b_rows

__all__ = ["EXIT_CHECK", "output_table", "record_outputs", "run_libcosim"]

# python -c EXIT_CHECK <palpate.ssp> <steps>: a few steps, then the execution is left in a reference
# cycle, so that the interpreter's last collection at exit destroys it (the order that aborted)
EXIT_CHECK = """
import sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimManipulator import CosimManipulator
from libcosimpy.CosimObserver import CosimObserver

log_output_level(CosimLogLevel.WARNING)
execution = CosimExecution.from_ssp_file(sys.argv[1])
observer, manipulator = CosimObserver.create_last_value(), CosimManipulator.create_override()
execution.add_observer(observer)
execution.add_manipulator(manipulator)
for _ in range(int(sys.argv[2])):
    assert execution.step()


class Cycle:
    pass


cycle = Cycle()
cycle.parts = (cycle, execution, observer, manipulator)
del cycle, execution, observer, manipulator
"""


def output_table(execution) -> dict:
    """``{element: (slave index, [(output name, value reference, type)])}`` of a libcosim execution."""
    from libcosimpy.CosimEnums import CosimVariableCausality

    outputs = {}
    for info in execution.slave_infos():
        index = execution.slave_index_from_instance_name(info.name.decode())
        outputs[info.name.decode()] = (index, [(v.name.decode(), v.reference, v.type)
                                               for v in execution.slave_variables(index)
                                               if v.causality == CosimVariableCausality.OUTPUT.value])
    return outputs


def record_outputs(observer, outputs: dict, rows: dict) -> None:
    """Append every Real and Boolean output of :func:`output_table`'s ``outputs`` that the last-value
    ``observer`` holds to ``rows["<element>.<output>"]``."""
    from libcosimpy.CosimEnums import CosimVariableType

    for element, (index, variables) in outputs.items():
        for type_, read in ((CosimVariableType.REAL, observer.last_real_values),
                            (CosimVariableType.BOOLEAN, observer.last_boolean_values)):
            chosen = [(name, vr) for name, vr, kind in variables if kind == type_.value]
            if chosen:
                for (name, _), value in zip(chosen, read(index, [vr for _, vr in chosen])):
                    rows.setdefault(f"{element}.{name}", []).append(value)


def run_libcosim(ssp_path, scenario, verbose: bool = False) -> dict[str, np.ndarray]:
    """Run the palpation system of ``ssp_path`` for ``scenario`` (a
    :class:`~ctr_fmu.cli.cosim.Scenario`): ``{"time": ..., "<element>.<output>": ...}``, one row per
    communication point after the initial one (rows 1..n of a :class:`~ctr_fmu.cosim.master.Master` log).
    ``verbose``: libcosim's debug log, with the units' log lines, on stderr (else its warnings only)."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.DEBUG if verbose else CosimLogLevel.WARNING)
    n_steps = round(scenario.stop_time / scenario.step)
    execution = CosimExecution.from_ssp_file(str(Path(ssp_path)), step_size=round(scenario.step * 1e9))
    observer = CosimObserver.create_last_value()
    manipulator = CosimManipulator.create_override()
    execution.add_observer(observer)
    execution.add_manipulator(manipulator)
    try:
        outputs = output_table(execution)
        robot = execution.slave_index_from_instance_name("robot")
        q_vrs = {v.name.decode(): v.reference for v in execution.slave_variables(robot)}
        q_vrs = [q_vrs[name] for name, _, _ in q_b_rows(scenario.n_tubes)]
        signals = [scenario.q_b_signal(j) for j in range(2 * scenario.n_tubes)]
        for vr, signal in zip(q_vrs, signals):
            execution.real_initial_value(robot, vr, signal(0.0))
        rows: dict[str, list] = {"time": []}
        for k in range(n_steps):
            t = k * scenario.step
            manipulator.slave_real_values(robot, q_vrs, [signal(t) for signal in signals])
            if not execution.step():
                raise RuntimeError(f"libcosim: the step from t = {t:.9g} s failed")
            rows["time"].append(t + scenario.step)
            record_outputs(observer, outputs, rows)
        return {name: np.array(values) for name, values in rows.items()}
    finally:
        del observer, manipulator, execution
        gc.collect()
