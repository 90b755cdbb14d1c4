"""Per-step cost of the estimator as an FMI 3.0 FMU against the FMI 2.0 FMU (issue 16 part 5).

    OMP_NUM_THREADS=1 python benchmarks/fmi3_overhead.py [steps [shape samples]]

Builds both estimator FMUs in a temporary directory, then times them interleaved step by step on
the same stream of readings through fmpy's list API: set the 8 inputs, doStep, get every Float64
(FMI 3: the scalars and the one shape array) or Real (FMI 2: the scalars and the 3 n shape
scalars) output and ``converged``. Prints the medians (s) and checks that both gave the same numbers.
"""

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

import ctr_fmu
from ctr_fmu.cli.main import DEFAULT_ROBOT as ROBOT_FILE
from ctr_fmu.cosim.fmubuild import build_fmu


def _open(path: Path, unzip_dir: Path):
    """(slave, set, get, input vrs, Float output vrs, converged vr, values per get) of an FMU."""
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    kind = FMU3Slave if md.fmiVersion.startswith("3") else FMU2Slave
    slave = kind(guid=md.guid, unzipDirectory=extract(str(path), unzipdir=unzip_dir),
                 modelIdentifier=md.coSimulation.modelIdentifier, instanceName="estimator")
    floats = [v for v in md.modelVariables if v.causality == "output" and v.type in ("Real", "Float64")]
    count = sum(int(np.prod([int(d.start) for d in v.dimensions])) if v.dimensions else 1 for v in floats)
    names = ["D1_m", "D2_m", "a1_rad", "a2_rad", "tau_D1_N", "tau_D2_N", "tau_a1_Nm", "tau_a2_Nm"]
    slave.instantiate()
    if kind is FMU3Slave:
        slave.enterInitializationMode(startTime=0.0)
        set_, get = slave.setFloat64, lambda vrs: slave.getFloat64(vrs, nValues=count)
    else:
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        set_, get = slave.setReal, slave.getReal
    return slave, set_, get, [vr[n] for n in names], [v.valueReference for v in floats], [vr["converged"]]


def per_step_costs(fmu2: Path, fmu3: Path, work: Path, steps: int = 200) -> dict:
    """Median wall time (s) of one warm step of each FMU, interleaved, and the largest difference
    between their outputs (the FMI 3 shape array compared with the FMI 2 shape scalars reordered)."""
    robot = ctr_fmu.load_robot(ROBOT_FILE)
    rows, eq = [], None
    for k in range(steps + 1):
        q = [0.04, 0.078 - 1e-5 * k, 0.002 * k, -0.001 * k]
        eq = ctr_fmu.forward(robot, q, [0.1 + 1e-3 * k, -0.2, 0.05], guess=eq)
        rows.append(q + eq.tau_b.tolist())
    units = {"fmi2": _open(fmu2, work / "fmi2"), "fmi3": _open(fmu3, work / "fmi3")}
    for slave, set_, _, ins, _, _ in units.values():
        set_(ins, rows[0])
        slave.exitInitializationMode()
    times = {name: [] for name in units}
    outputs = {name: [] for name in units}
    for k, row in enumerate(rows[1:]):
        for name, (slave, set_, get, ins, outs, conv) in units.items():
            t0 = time.perf_counter()
            set_(ins, row)
            slave.doStep(0.01 * k, 0.01)
            values = get(outs)
            slave.getBoolean(conv)
            times[name].append(time.perf_counter() - t0)
            outputs[name].append(values)
    for slave, *_ in units.values():
        slave.terminate()
        slave.freeInstance()
    two, three = np.array(outputs["fmi2"]), np.array(outputs["fmi3"])
    n = (two.shape[1] - 7) // 3  # tip force, tip, 3 n shape scalars, residual
    shape2 = two[:, 6:6 + 3 * n].reshape(-1, 3, n).transpose(0, 2, 1).reshape(-1, 3 * n)  # to (sample, xyz)
    reordered = np.column_stack([two[:, :6], shape2, two[:, 6 + 3 * n:]])
    return {name: float(np.median(t)) for name, t in times.items()} | {"max_abs_diff": float(np.abs(three - reordered).max())}


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    steps = int(argv[0]) if argv else 200
    samples = int(argv[1]) if len(argv) > 1 else 50
    with tempfile.TemporaryDirectory(prefix="ctr_fmu_fmi3_bench_") as tmp:
        work = Path(tmp)
        fmu2 = build_fmu("estimator", ROBOT_FILE, work / "2", shape_samples=samples, fmi_version=2)
        fmu3 = build_fmu("estimator", ROBOT_FILE, work / "3", shape_samples=samples, fmi_version=3)
        costs = per_step_costs(fmu2, fmu3, work, steps)
    print(f"{steps} warm estimator steps, {samples} shape samples (medians): FMI 2 {costs['fmi2'] * 1e3:.3f} ms, "
          f"FMI 3 {costs['fmi3'] * 1e3:.3f} ms, FMI 3 - FMI 2 {(costs['fmi3'] - costs['fmi2']) * 1e6:+.0f} us; "
          f"max |FMI 3 - FMI 2| over every output {costs['max_abs_diff']:.3g}")


if __name__ == "__main__":
    main()
