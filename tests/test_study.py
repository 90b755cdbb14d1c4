"""The seed's Fig. 3 study through a process pool, and the estimation command line."""

import json
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from conftest import TABLE2_Q_B

from ctr_fmu.cli.main import main
from ctr_fmu.validation.study import report, run_study


def test_fifty_random_forces_round_trip_through_a_process_pool(robot):
    """Seed III-B: 50/50 random tip forces in [-5, 5] N per axis estimated with negligible error."""
    with ProcessPoolExecutor(max_workers=2) as pool:
        study = run_study(robot, TABLE2_Q_B, samples=50, seed=0, executor=pool, progress=False)
    assert study.converged == 50, report(study)
    assert max(s.force_error for s in study.samples) < 1e-6
    assert max(s.tip_error for s in study.samples) < 1e-6
    assert "converged: 50/50" in report(study)


def test_estimate_command_json(robot, capsys):
    from ctr_fmu import forward

    eq = forward(robot, TABLE2_Q_B, [0.3, -0.2, 0.4])
    code = main(["estimate", "--d-mm", "40", "80", "--alpha-deg", "0", "0", "--json",
                 "--tau-b", *[repr(float(v)) for v in eq.tau_b]])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["converged"]
    assert np.allclose(out["tip_force_N"], [0.3, -0.2, 0.4], atol=1e-6)
    assert out["unique"] is None and out["alternative_tip_forces_N"] == []  # stopped at the first exact fit


def test_estimate_command_checks_uniqueness_when_asked(robot, capsys):
    """Every start runs: at 0.01 N of reading noise another force (0.34, 2.77, 0.41 N, 1.3
    reading_std from the readings) explains these readings too."""
    from ctr_fmu import estimate, forward

    eq = forward(robot, TABLE2_Q_B, [0.3, -0.2, 0.4])
    est = estimate(robot, TABLE2_Q_B, eq.tau_b, check_uniqueness=True)
    assert est.unique is False and len(est.alternatives) == 1
    tau = [repr(float(v)) for v in eq.tau_b]
    assert main(["estimate", "--check-uniqueness", "--tau-b", *tau]) == 0
    assert "unique no (1 other force(s) fit)" in capsys.readouterr().out
    assert main(["estimate", "--tau-b", *tau]) == 0
    assert "unique not checked (--check-uniqueness)" in capsys.readouterr().out


def test_estimate_command_rejects_bad_readings(capsys):
    code = main(["estimate", "--tau-b", "nan", "0", "0", "0"])
    assert code == 2 and "tau_b[0]" in capsys.readouterr().err
