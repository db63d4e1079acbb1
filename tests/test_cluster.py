"""Dask: a real local cluster of two worker processes gives the serial run's numbers, also
when a worker is killed in the middle of the run."""

import json
import logging
import os
import signal
import sys
import threading
import time

import pandas as pd
import pytest

from montecarlo.cli import main
from montecarlo.io.study import load_study
from montecarlo.run.runner import run_study
from studies import SMALL, write_study

distributed = pytest.importorskip("distributed")

TEXT = SMALL.replace("samples = 600", "samples = 1000")


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    return load_study(write_study(tmp_path_factory.mktemp("study"), TEXT))


@pytest.fixture(scope="module")
def serial(study, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    return run_study(study, out, workers=1, chunk_samples=500).folder


@pytest.fixture
def cluster():
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=logging.ERROR
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        yield cluster, client


def _same_results(folder, reference):
    a, b = (json.loads((f / "summary.json").read_text()) for f in (folder, reference))
    assert a["cells"] == b["cells"] and a["recommended"] == b["recommended"]
    pd.testing.assert_frame_equal(
        pd.read_parquet(folder / "samples.parquet"), pd.read_parquet(reference / "samples.parquet")
    )


def test_cluster_run_equals_the_serial_run(study, serial, cluster, tmp_path):
    scheduler, _ = cluster
    result = run_study(study, tmp_path, scheduler=scheduler.scheduler_address, chunk_samples=500)
    _same_results(result.folder, serial)


def test_a_worker_killed_mid_run_loses_and_doubles_nothing(study, serial, cluster, tmp_path):
    scheduler, client = cluster
    outcome = {}

    def run():
        try:
            outcome["result"] = run_study(study, tmp_path, scheduler=scheduler.scheduler_address, chunk_samples=500)
        except BaseException as error:  # surfaced below
            outcome["error"] = error

    thread = threading.Thread(target=run)
    thread.start()
    checkpoints = tmp_path / study.name / "chunks"
    deadline = time.time() + 120
    while time.time() < deadline and not list(checkpoints.glob("*.parquet")):
        time.sleep(0.05)
    done_when_killed = len(list(checkpoints.glob("*.parquet")))
    pids = client.run(os.getpid)
    os.kill(next(iter(pids.values())), signal.SIGKILL)
    thread.join(timeout=300)
    assert not thread.is_alive()
    if "error" in outcome:
        raise outcome["error"]
    assert 1 <= done_when_killed < 4  # the kill came in the middle of the run
    assert len(list(checkpoints.glob("*.parquet"))) == 4
    _same_results(outcome["result"].folder, serial)


def test_scheduler_without_dask_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    study = write_study(tmp_path)
    assert main(["run", str(study), "--out", str(tmp_path / "out"), "--scheduler", "tcp://127.0.0.1:8786"]) == 2
    err = capsys.readouterr().err
    assert "montecarlo[distributed]" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_unreachable_scheduler_is_one_line_and_exit_2(tmp_path, capsys):
    study = write_study(tmp_path)
    code = main(["run", str(study), "--out", str(tmp_path / "out"), "--scheduler", "tcp://127.0.0.1:9", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "cannot reach the Dask scheduler" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()
