"""``shonan bench paper`` (shonan_bench.report): the report's tables and files, and trials
through Dask identical to the serial run."""

import csv
import os
import re
import subprocess
import sys
from dataclasses import astuple, replace

import pytest

from conftest import lab_env
from shonan_bench import paper, report


def test_dask_cluster_gives_the_serial_results():
    """The same seeded trials on a 2-worker Dask cluster (``--scheduler``): every field equal
    to the serial run's except the timings."""
    distributed = pytest.importorskip("dask.distributed")
    configs = [(20, 0.5, seed) for seed in range(4)] + [(50, 0.2, 0)]
    methods = ["SA", "LM", "C-RAveSS"]
    serial = paper.run_trials(configs, methods)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        with report.parallel_map(scheduler=cluster.scheduler_address) as dask_map:
            parallel = paper.run_trials(configs, methods, map=dask_map)
    untimed = [astuple(replace(t, seconds=0.0)) for t in serial]
    assert [astuple(replace(t, seconds=0.0)) for t in parallel] == untimed
    assert len(untimed) == 15 and sum(t.success for t in parallel) >= 10


def test_headline_names_rows_that_do_not_reproduce():
    table = report.Table(
        "t",
        "Table X",
        ["row", "value", "same"],
        [["a", 1.0, True], ["b", 2.0, False], ["c", 3.0, None]],
        checks=["same"],
    )
    assert report.headline({"t": table}) == ["- Table X: 1 of 2 checks reproduce; not: b (same)"]
    assert "| b | 2 | **no** |" in table.markdown()


@pytest.mark.e2e
def test_quick_report_end_to_end(tmp_path):
    """--quick --workers 2: the Markdown, one CSV per table and the figures; the cycle rows
    (no dataset needed) hold the asserted claims."""
    pytest.importorskip("dask.distributed")
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "shonan_gtsam",
            "bench",
            "paper",
            "--quick",
            "--workers",
            "2",
            "--out",
            "report.md",
            "--csv",
            "csv",
            "--figures",
            "figures",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env=lab_env(),
    )
    assert run.returncode == 0, run.stderr
    text = (tmp_path / "report.md").read_text()
    assert "Command: `shonan bench paper --quick --workers 2" in text and "2 Dask workers" in text
    # progress over the trials, Dask's own logging kept quiet
    assert re.search(r"shonan bench paper: table2_trials 6/6 done, \d+ s", run.stderr)
    assert "distributed." not in run.stderr, run.stderr
    if not os.environ.get("SHONAN_GTSAM_DATA"):  # said before the runs, with the sources
        assert "datasets not found locally" in run.stderr.splitlines()[0]
        assert "  smallGrid3D: https://" in run.stderr
    assert "- Shonan Table 2: the claims: 7 of 7 checks reproduce" in run.stdout
    claims = list(csv.DictReader((tmp_path / "csv" / "shonan_table2_claims.csv").open()))
    assert [(r["n"], r["σ"], r["SA success %"], r["LM < 100%"]) for r in claims] == [
        ("20", "0.2", "100", "yes"),
        ("20", "0.5", "100", "yes"),
        ("50", "0.5", "100", "yes"),
    ]
    assert float(claims[2]["BD/SA time"]) > 1
    assert (tmp_path / "figures" / "table2_time_vs_n.png").stat().st_size > 0
    assert "![table2_time_vs_n](figures/table2_time_vs_n.png)" in text
    if os.environ.get("SHONAN_GTSAM_DATA"):
        assert (tmp_path / "figures" / "table1_smallGrid3D.png").is_file()
        row = re.search(r"\| smallGrid3D \| 125 \| 297 \| 5 \| 5 \| yes \|.*", text).group(0)
        assert "| 485.0 | 484.97607 |" in row
