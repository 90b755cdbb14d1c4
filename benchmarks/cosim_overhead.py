"""Per-step overhead of the FMI layer on a warm estimation step (issue 5's benchmark).

    OMP_NUM_THREADS=1 python benchmarks/cosim_overhead.py [steps [shape samples [robot file]]]

The robot file defaults to the Table I robot (linear bases); ``models/table1-cubic.toml`` is the
intervention's (order 3, issue 14 part 5). Builds the estimator FMU in a temporary directory, then
times, on the same stream of readings,
the tracker called directly, the in-process component, the tracker of the FMU's shipped model
code, and the FMU through fmpy's list API and through the master's fixed buffers (medians).
"""

import importlib
import sys
import time
from functools import partial

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

import ctr_fmu
from ctr_fmu.cli.main import DEFAULT_ROBOT as ROBOT_FILE  # noqa: E402
from ctr_fmu.cosim import Component, EstimatorUnit
from ctr_fmu.cosim.master import getter, setter


def per_step_costs(fmu_path, unzip_dir, steps: int = 200, robot_file=ROBOT_FILE) -> dict:
    """Median wall time (s) of one warm estimator step, interleaved step by step on the same inputs:
    ``component``, ``fmu`` (fmpy's FMU2Slave list API) and ``fmu_master_io`` (the master's reads,
    through preallocated arrays): setReal of the 8 inputs, doStep, getReal of every Real output,
    getBoolean of ``converged``; next to ``direct`` and ``direct_fmu_code``, the library calls the
    unit makes (tracker step and backbone samples) with the same copy of the model code (the
    installed ctr_fmu, the FMU's shipped package), so that each difference is the FMI layer alone."""
    robot = ctr_fmu.load_robot(robot_file)
    md = read_model_description(str(fmu_path))
    model = md.coSimulation.modelIdentifier
    samples = int({v.name: v for v in md.modelVariables}["shape_samples"].start)
    rows, eq = [], None
    for k in range(steps + 1):
        q = [0.04, 0.078 - 1e-5 * k, 0.002 * k, -0.001 * k]
        eq = ctr_fmu.forward(robot, q, [0.1 + 1e-3 * k, -0.2, 0.05], guess=eq)
        rows.append(q + eq.tau_b.tolist())
    unzipped = extract(str(fmu_path), unzipdir=unzip_dir)
    fmus = [FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=model, instanceName=f"estimator{i}")
            for i in range(2)]
    component = Component(EstimatorUnit(robot_file, shape_samples=samples), "estimator")
    table = component.variables
    # q_b and the four readings (the readings_* pair stays unset, unchecked)
    in_vr, out_vr, conv_vr = list(table.vrs("input"))[:8], list(table.vrs("output", "Real")), [table.vr("converged")]
    for slave in fmus + [component]:
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.setReal(in_vr, rows[0])
        slave.exitInitializationMode()
    # the FMU's copy of the model, as its script imported it into this process
    script = next(m for name, m in sys.modules.items() if name.startswith(f"{model.lower()}_"))  # <model>_<digest>
    shipped = importlib.import_module(getattr(script, model).__mro__[1].__module__.split(".")[0])
    trackers = {"direct": ctr_fmu.EstimatorTracker(robot),
                "direct_fmu_code": shipped.EstimatorTracker(shipped.load_robot(robot_file))}
    for tracker in trackers.values():
        tracker.step(rows[0][:4], rows[0][4:])
    def io(slave, master_io):
        """(set inputs, get Real outputs, get converged): fmpy's list API or the master's."""
        if not master_io:
            return (partial(slave.setReal, in_vr), partial(slave.getReal, out_vr), partial(slave.getBoolean, conv_vr))
        return setter(slave, "Real", in_vr), getter(slave, "Real", out_vr), getter(slave, "Boolean", conv_vr)

    paths = (("direct", None, trackers["direct"]), ("component", component, io(component, False)),
             ("direct_fmu_code", None, trackers["direct_fmu_code"]), ("fmu", fmus[0], io(fmus[0], False)),
             ("fmu_master_io", fmus[1], io(fmus[1], True)))
    times = {name: [] for name, _, _ in paths}
    for k, row in enumerate(rows[1:]):
        for name, slave, how in paths:
            t0 = time.perf_counter()
            if slave is None:
                how.step(row[:4], row[4:]).equilibrium.backbone(samples)
            else:
                set_inputs, get_outputs, get_converged = how
                set_inputs(row)
                slave.doStep(k * 0.01, 0.01)
                get_outputs()
                get_converged()
            times[name].append(time.perf_counter() - t0)
    for slave in fmus + [component]:
        slave.terminate()
        slave.freeInstance()
    return {name: float(np.median(v)) for name, v in times.items()}


if __name__ == "__main__":
    import tempfile
    from pathlib import Path

    from ctr_fmu.cosim.fmu import build_fmu
    from ctr_fmu.model.shipped import model_path

    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 500
    samples = int(sys.argv[2]) if len(sys.argv) > 2 else 50
    robot_file = Path(model_path(sys.argv[3])) if len(sys.argv) > 3 else ROBOT_FILE
    with tempfile.TemporaryDirectory() as tmp:
        path = build_fmu("estimator", robot_file, tmp, shape_samples=samples)
        costs = per_step_costs(path, Path(tmp) / "unzipped", steps, robot_file)
    order = ctr_fmu.load_robot(robot_file).discretisation.basis_order
    print(f"estimator ({robot_file.name}, basis order {max(order)}), {samples} shape samples, median of {steps} warm steps:")
    for name, base in (("direct", None), ("component", "direct"), ("direct_fmu_code", None),
                       ("fmu", "direct_fmu_code"), ("fmu_master_io", "direct_fmu_code")):
        value = costs[name]
        extra = "" if base is None else (f"  FMI layer +{(value - costs[base]) * 1e6:.0f} us "
                                         f"= +{100 * (value - costs[base]) / costs[base]:.1f} % over {base}")
        print(f"  {name:<16} {value * 1e3:8.3f} ms{extra}")
