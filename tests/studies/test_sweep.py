"""Sweeps: parameter plans, metrics, equal tables on 1 / 2 workers and a dask cluster, resume."""

import csv
import functools
import itertools
import json
import math
import multiprocessing
import time

import numpy as np
import pytest

from tiltbot_mj.apps import cli
from tiltbot_mj.sim import rollout, scenario
from tiltbot_mj.sim.log import RolloutLog
from tiltbot_mj.studies import sweep

L, HF = 0.205, 0.00706

# Short walks that move from t = 0, so every parameter set gives a different run.
BASE = ["sim.duration=0.2", "trajectory.t_start=0.0"]
# the stand scenario: a cosine trajectory whose amplitudes matter (its file is stable)
PARAMS = ["control.kp=200:600:2", "trajectory.amplitude[2]=0.05:0.15:2"]


def _params(texts=PARAMS):
    return [sweep.parse_param(t) for t in texts]


def _table(rows, drop=("wall_s",)):
    return [{k: v for k, v in r.items() if k not in drop} for r in rows]


def _same(a, b):
    assert len(a) == len(b)
    for ra, rb in zip(a, b):
        assert ra.keys() == rb.keys()
        for k in ra:
            va, vb = ra[k], rb[k]
            if isinstance(va, float) and math.isnan(va):
                assert isinstance(vb, float) and math.isnan(vb), k
            else:
                assert va == vb, k


# ------------------------------------------------------------------ plans


def test_grid_is_the_product_of_linspaces_first_param_slowest():
    ps = _params(["a.b=0:1:3", "c.d=-2:2:2"])
    got = sweep.plan(ps)
    want = [{"a.b": x, "c.d": y} for x, y in itertools.product(np.linspace(0, 1, 3), [-2.0, 2.0])]
    assert got == want


def test_random_sets_are_seeded_uniform_draws():
    ps = _params(["a.b=1:3", "c[2]=-1:0:7"])
    got = sweep.plan(ps, random=5, seed=11)
    u = np.random.default_rng(11).random((5, 2))
    want = [{"a.b": 1 + 2 * r[0], "c[2]": -1 + r[1]} for r in u]
    assert [sorted(g) for g in got] == [sorted(w) for w in want]
    for g, w in zip(got, want):
        assert [g[k] for k in w] == pytest.approx([w[k] for k in w])
    assert sweep.plan(ps, random=5, seed=11) == got
    assert sweep.plan(ps, random=5, seed=12) != got


@pytest.mark.parametrize(
    "text, match",
    [
        ("control.kp", "KEY=LO:HI:N"),
        ("control.kp=1:x:3", "numbers"),
        ("control.kp=3:1:2", "LO > HI"),
        ("control.kp=1:2:0", "positive"),
        ("control.kp=1:2:1", "N = 1"),
        ("control.kp=1:inf:2", "finite"),
    ],
)
def test_bad_params_are_rejected(text, match):
    with pytest.raises(ValueError, match=match):
        sweep.parse_param(text)


def test_element_override_keeps_the_other_elements():
    base = scenario.load("stand", BASE)
    ps = _params(["trajectory.amplitude[1]=0:1:2", "trajectory.offset[4]=0:1:2"])
    sets = sweep.job_overrides(
        base, {"trajectory.amplitude[1]": 0.25, "trajectory.offset[4]": -0.5}, ps
    )
    sc = scenario.load("stand", BASE + sets)
    want_amp = list(base.trajectory.amplitude)
    want_amp[1] = 0.25
    want_off = list(base.trajectory.offset)
    want_off[4] = -0.5
    assert sc.trajectory.amplitude == want_amp and sc.trajectory.offset == want_off
    with pytest.raises(ValueError, match="out of range"):
        sweep.job_overrides(
            base, {"trajectory.amplitude[7]": 0.0}, _params(["trajectory.amplitude[7]=0:1:2"])
        )


# ------------------------------------------------------------------ metrics


def _hip_x(q):
    xi, eta, alpha, b1, b2 = q[:5]
    t1, t2 = alpha + b1, alpha + b1 + b2
    return xi - HF * math.sin(alpha) - L * math.sin(t1) - L * math.sin(t2)


def test_metrics_of_a_synthetic_log(model):
    q0 = np.array([0.1, 0.0, 0.0, 0.2, -0.3, 0.1, 0.0, 0.0])
    q1 = np.array([0.4, 0.0, 0.05, -0.4, 0.6, 0.0, 0.2, 0.1])
    n = 5
    zmp = np.array([0.0, 0.05, np.nan, -0.07, 0.01])
    bounds = np.array([[-0.08, 0.08]] * 2 + [[np.nan, np.nan]] + [[-0.08, 0.08]] * 2)
    # rows 0.1 s apart: each stance lasts 0.2 s, long enough to count as a step
    log = RolloutLog(
        t=np.arange(n) * 0.1,
        q=np.array([q0, q0, q0, q0, q1]),
        qd=np.zeros((n, 8)),
        tau=np.zeros((n, 5)),
        z=np.array([2, 2, 0, 5, 5]),
        zmp=zmp,
        filter_active=np.array([1, 0, 0, 1, 1], bool),
        zmp_bounds=bounds,
        fell=True,
        fall_time=0.4,
    )
    m = sweep.metrics(model, log)
    assert m["distance"] == pytest.approx(_hip_x(q1) - _hip_x(q0), abs=1e-12)
    assert m["zmp_margin"] == pytest.approx(0.01)  # row 3: -0.07 is 0.01 inside b_lower
    assert m["filter_active_fraction"] == pytest.approx(0.6)
    assert m["stance_changes"] == 1 and m["fell"] and m["fall_time"] == 0.4


# ------------------------------------------------------------------ runs


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory):
    out = tmp_path_factory.mktemp("w1")
    return out, sweep.run_sweep("stand", _params(), out, overrides=BASE, workers=1)


@pytest.mark.slow
def test_rows_match_direct_rollouts_and_files_agree(one_worker, model):
    out, res = one_worker
    assert [r["job"] for r in res.rows] == [0, 1, 2, 3]
    # Job 2 is kp = 600, amplitude[2] = 0.05: run it here, directly.
    base = scenario.load("stand", BASE)
    sc = scenario.load(
        "stand",
        BASE
        + ["control.kp=600.0"]
        + sweep.job_overrides(
            base, {"control.kp": 600.0, "trajectory.amplitude[2]": 0.05}, _params()
        ),
    )
    direct = sweep.metrics(model, rollout.run(model, sc))
    row = res.rows[2]
    assert (row["control.kp"], row["trajectory.amplitude[2]"]) == (600.0, 0.05)
    for k, v in direct.items():
        assert row[k] == pytest.approx(v, nan_ok=True), k
    assert len({r["distance"] for r in res.rows}) == 4  # the parameters matter

    with open(out / "results.csv") as f:
        lines = list(csv.DictReader(f))
    assert list(lines[0]) == [
        "job",
        "control.kp",
        "trajectory.amplitude[2]",
        "fell",
        "fall_time",
        "stance_changes",
        "distance",
        "zmp_margin",
        "filter_active_fraction",
        "incomplete",
        "wall_s",
    ]
    assert [float(x["distance"]) for x in lines] == [r["distance"] for r in res.rows]
    import pyarrow.parquet as pq

    table = pq.read_table(out / "results.parquet").to_pylist()
    _same(table, res.rows)
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["jobs"] == 4 and meta["workers"] == 1 and meta["elapsed_s"] > 0
    assert (out / "summary.png").stat().st_size > 1000


@pytest.mark.slow
def test_two_workers_give_the_same_table(one_worker, tmp_path):
    _, res1 = one_worker
    res2 = sweep.run_sweep("stand", _params(), tmp_path, overrides=BASE, workers=2)
    assert res2.workers == 2
    _same(_table(res2.rows), _table(res1.rows))


def _staggered_warm_up(counter, step_s):
    with counter.get_lock():
        k = counter.value
        counter.value += 1
    time.sleep(step_s * k)


def test_a_local_pool_is_ready_only_once_every_worker_is_warm():
    """The jobs' clock starts after the slowest worker's start-up: each worker takes one ping,
    even when one of them is ready a second before the other."""
    counter = multiprocessing.get_context("spawn").Value("i", 0)
    t0 = time.perf_counter()
    with sweep.local_pool(2, functools.partial(_staggered_warm_up, counter, 1.0)) as (_, pids):
        waited = time.perf_counter() - t0
        warmed = counter.value
    assert len(set(pids)) == 2
    assert warmed == 2 and waited >= 1.0


def test_dask_local_cluster_gives_the_same_table(one_worker, tmp_path):
    distributed = pytest.importorskip("distributed")
    _, res1 = one_worker
    # In-process workers (light), but a real TCP scheduler on loopback, as a remote one would be.
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=2,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        res = sweep.run_sweep(
            "stand", _params(), tmp_path, overrides=BASE, dask_scheduler=cluster.scheduler_address
        )
    assert res.workers == 2
    _same(_table(res.rows), _table(res1.rows))


@pytest.mark.slow
def test_interrupted_sweep_resumes_and_keeps_finished_rows(one_worker, tmp_path):
    _, full = one_worker

    def stop_after_two(done, total):
        if done >= 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(
            "stand", _params(), tmp_path, overrides=BASE, workers=1, progress=stop_after_two
        )
    lines = (tmp_path / sweep.JOURNAL).read_text().splitlines()
    assert len(lines) >= 2 and not (tmp_path / "results.csv").exists()
    kept = {json.loads(x)["row"]["job"]: json.loads(x)["row"]["wall_s"] for x in lines}
    # A line torn by a crash is ignored: that job runs again.
    with open(tmp_path / sweep.JOURNAL, "a") as f:
        f.write('{"sweep": "cut in the mid')
    res = sweep.run_sweep("stand", _params(), tmp_path, overrides=BASE, workers=1)
    assert res.resumed == len(kept)
    _same(_table(res.rows), _table(full.rows))
    for r in res.rows:  # finished rows were taken from the journal, not rerun
        if r["job"] in kept:
            assert r["wall_s"] == kept[r["job"]]
    # A third run reruns nothing.
    again = sweep.run_sweep("stand", _params(), tmp_path, overrides=BASE, workers=1)
    assert again.resumed == 4 and again.elapsed_s == 0.0


def test_a_different_sweep_in_the_same_directory_needs_force(one_worker):
    out, _ = one_worker
    other = _params(["control.kp=300:400:2"])
    with pytest.raises(ValueError, match="different sweep"):
        sweep.run_sweep("stand", other, out, overrides=BASE, workers=1)


@pytest.mark.slow
def test_command_line(tmp_path, capsys):
    out = tmp_path / "s"
    argv = [
        "sweep",
        "walk",
        "--param",
        "control.kp=300:500:2",
        "--workers",
        "1",
        "--out",
        str(out),
        "--quiet",
    ] + [a for s in BASE for a in ("--set", s)]
    assert cli.main(argv) == 0
    assert {p.name for p in out.iterdir()} >= set(sweep.OUTPUTS) | {sweep.JOURNAL}
    assert cli.main(["sweep", "walk", "--param", "control.kp=3:1:2", "--out", str(out)]) == 2
    assert "LO > HI" in capsys.readouterr().err
    assert (
        cli.main(["sweep", "walk", "--param", "control.nope=1:2:2", "--out", str(tmp_path / "t")])
        == 2
    )


def test_a_set_of_a_swept_key_is_bad_input(tmp_path, capsys):
    """``--set KEY`` of a key that ``--param`` sweeps would be replaced in every job without a
    word (a sweep of control.kp ran at the swept gains, not at 300): one line, exit 2, nothing
    written."""
    from tiltbot_mj.apps import cli

    out = tmp_path / "out"
    argv = ["sweep", "stand", "--param", "control.kp=100:200:2", "--set", "control.kp=300"]
    rc = cli.main([*argv, "--out", str(out)])
    stdout, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert rc == 2 and stdout == "" and len(lines) == 1 and "--set control.kp" in lines[0], err
    assert not out.exists()
