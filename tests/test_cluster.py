"""Batch studies on a Dask cluster (``--scheduler ADDRESS``): a ``LocalCluster`` of two worker
processes runs the 20-sample estimation study and a small randomised campaign, and their results
equal, bit for bit, those of the local process pool and of an in-process run."""

import json
import socket
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict

import numpy as np
import pytest
from conftest import TABLE2_Q_B
from distributed import Client, LocalCluster

from ctr_fmu.cli.main import main
from ctr_fmu.validation import campaign, cluster
from ctr_fmu.validation.cluster import SchedulerUnavailable, connect, scheduler_executor
from ctr_fmu.validation.study import run_study

STUDY = dict(samples=20, seed=3, noise_n=0.05, progress=False)  # noisy readings: the per-sample seed matters
CAMPAIGN_SEED, CAMPAIGN_CASES = 1, 2


@pytest.fixture(scope="module")
def scheduler():
    """The address of a local Dask cluster: 2 worker processes of one thread each (fresh processes:
    they load, or compile, numba's kernels on their first sample; no timeout applies to that)."""
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as local:
        yield local.scheduler_address


def _sample_fields(study):
    """Every field of every sample but its wall time."""
    return [{k: v for k, v in vars(s).items() if k != "seconds"} for s in study.samples]


def _assert_bitwise_equal(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.keys() == y.keys()
        for key in x:
            if isinstance(x[key], np.ndarray):
                assert np.array_equal(x[key], y[key], equal_nan=True), (key, x[key], y[key])
            else:
                assert x[key] == y[key], (key, x[key], y[key])


@pytest.fixture(scope="module")
def local_study(robot):
    """The 20-sample study through the local process pool (2 processes)."""
    with ProcessPoolExecutor(max_workers=2) as pool:
        return run_study(robot, TABLE2_Q_B, executor=pool, **STUDY)


def test_a_twenty_sample_study_on_the_cluster_equals_the_local_pool(robot, scheduler, local_study):
    with scheduler_executor(scheduler) as executor:
        remote = run_study(robot, TABLE2_Q_B, executor=executor, **STUDY)
    # with 0.05 N of reading noise on forces of up to 5 N a few estimates fail (seed 3: samples 8 and 17), on
    # the cluster exactly as in the pool
    assert remote.converged == local_study.converged >= 15
    assert [s.index for s in remote.samples] == list(range(20))
    _assert_bitwise_equal(_sample_fields(remote), _sample_fields(local_study))
    # the noise differs from sample to sample (seeded by (seed, index)): the estimates are not the truth
    assert min(s.force_error for s in remote.samples) > 1e-6


def test_estimate_study_command_runs_on_the_scheduler(scheduler, local_study, capsys, tmp_path):
    plot = tmp_path / "study.png"
    code = main(["estimate-study", "--samples", "4", "--seed", str(STUDY["seed"]), "--noise-n", str(STUDY["noise_n"]),
                 "--scheduler", scheduler, "--plot", str(plot)])
    out = capsys.readouterr().out
    assert code == 0 and "converged: 4/4" in out and plot.is_file()
    # the first 4 forces of a seed are those of its 20-sample study: the command's table shows the
    # same estimates, to its printed precision
    for s in local_study.samples[:4]:
        assert np.array2string(s.estimated_force, precision=3) in out


def _case_fields(results):
    """The inputs and classified calls of every case, without the calls' wall times."""
    out = []
    for r in results:
        d = asdict(r)
        d["calls"] = [{k: v for k, v in c.items() if k != "seconds"} for c in d["calls"]]
        out.append(d)
    return out


def test_a_campaign_on_the_cluster_equals_the_in_process_run(scheduler, capsys):
    code = campaign.main(["--cases", str(CAMPAIGN_CASES), "--seed", str(CAMPAIGN_SEED), "--scheduler", scheduler, "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["scheduler"] == scheduler and summary["cases"] == CAMPAIGN_CASES
    local = campaign.run_campaign(CAMPAIGN_CASES, seed=CAMPAIGN_SEED)
    remote = [{**r, "calls": [{k: v for k, v in c.items() if k != "seconds"} for c in r["calls"]]}
              for r in summary["case_results"]]
    assert remote == json.loads(json.dumps(_case_fields(local)))  # through JSON, as the command printed it
    assert sum(len(r["calls"]) for r in remote) >= 2 * CAMPAIGN_CASES


def test_a_scheduler_file_is_accepted(scheduler, tmp_path):
    path = tmp_path / "scheduler.json"
    with Client(scheduler) as client:
        client.write_scheduler_file(str(path))
    client = connect(str(path))
    try:
        assert client.scheduler.address == scheduler
        assert len(client.scheduler_info()["workers"]) == 2
    finally:
        client.close()


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_is_a_clear_error(monkeypatch, capsys):
    address = f"tcp://127.0.0.1:{_closed_port()}"
    with pytest.raises(SchedulerUnavailable, match=r"--scheduler tcp://127\.0\.0\.1:\d+: no Dask scheduler answered within 1 s"):
        connect(address, timeout=1.0)
    with pytest.raises(SchedulerUnavailable, match="neither a scheduler address"):
        connect("no-such-file.json", timeout=1.0)
    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT", 1.0)
    assert main(["estimate-study", "--samples", "2", "--scheduler", address]) == 2
    assert "error: --scheduler" in capsys.readouterr().err
    assert campaign.main(["--cases", "1", "--scheduler", address]) == 2
    assert "error: --scheduler" in capsys.readouterr().err


def test_a_client_that_cannot_start_its_event_loop_is_a_clear_error(monkeypatch):
    """distributed's Client asserts when its event-loop thread does not start within 10 s (seen once
    on an overloaded 2-core CI machine): the option is named instead of a bare AssertionError."""
    import distributed

    def stalled(*args, **kwargs):
        raise AssertionError

    monkeypatch.setattr(distributed, "Client", stalled)
    with pytest.raises(SchedulerUnavailable, match=r"--scheduler tcp://127\.0\.0\.1:1: the Dask client could not start"):
        connect("tcp://127.0.0.1:1", timeout=1.0)


def test_a_missing_distributed_package_names_the_option_and_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(SchedulerUnavailable, match=r'--scheduler needs dask.s distributed package .*ctr-fmu\[cluster\]'):
        connect("tcp://127.0.0.1:8786")


def test_workers_and_scheduler_are_exclusive(capsys):
    with pytest.raises(SystemExit):
        main(["estimate-study", "--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"])
    assert "not allowed with" in capsys.readouterr().err
