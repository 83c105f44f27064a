"""``tiltbot report``, ``run --report``, ``sweep --report`` and ``validate --report``: the page
holds the run's own numbers, is the same for the same directory, and in a real browser
(headless Chromium) draws every plot, shows the video, fetches nothing from the network and
logs no error."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from browser import visit
from cli_helpers import run_cli, snapshot

from tiltbot_mj.sim import io
from tiltbot_mj.sim import scenario as scn
from tiltbot_mj.sim.plots import bool_spans, mode_spans
from tiltbot_mj.studies import report

DURATION = 0.6


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A short rendered drop onto an edge with its report, as a user makes it."""
    out = tmp_path_factory.mktemp("report") / "drop_edge"
    from tiltbot_mj.apps import cli

    rc = cli.main(
        ["run", "drop_edge", "--duration", str(DURATION), "--render", "--report", "--quiet"]
        + ["--width", "320", "--height", "240", "--out", str(out)]
    )
    assert rc == 0
    return out


def _figures(html: str) -> list:
    """The plotly figures of a page, read back from each ``Plotly.newPlot(id, data, layout``."""
    import plotly.graph_objects as go

    dec = json.JSONDecoder()
    figs = []
    for m in re.finditer(r'Plotly\.newPlot\(\s*"[^"]+",\s*', html):
        data, end = dec.raw_decode(html, m.end())
        layout, _ = dec.raw_decode(html, html.index("{", end))
        figs.append(go.Figure({"data": data, "layout": layout}, skip_invalid=False))
    return figs


def _values(a) -> np.ndarray:
    """A trace's x or y as a float array (plotly writes NumPy arrays as typed binary data:
    ``{"dtype": "f4", "bdata": base64}``)."""
    if isinstance(a, dict):
        import base64

        a = np.frombuffer(base64.b64decode(a["bdata"]), dtype=a["dtype"])
    return np.asarray(a, dtype=float)


def test_run_report_holds_the_logs_numbers(run_dir):
    html = (run_dir / "report.html").read_text()
    log = io.log_from_npz(run_dir / "log.npz")
    (fig,) = _figures(html)
    traces = {t.name: t for t in fig.data}
    q = np.asarray(log.q)
    np.testing.assert_array_equal(
        _values(traces["α, reference foot"].y), q[:, 2].astype(np.float32)
    )
    np.testing.assert_array_equal(_values(traces["ZMP (measured)"].x), log.t.astype(np.float32))
    bounds = np.asarray(log.zmp_bounds)
    np.testing.assert_array_equal(_values(traces["b_lower"].y), bounds[:, 0].astype(np.float32))
    np.testing.assert_array_equal(_values(traces["τ3"].y), log.tau[:, 2].astype(np.float32))
    # beta_d: the scenario's own trajectory, evaluated here at the drawn times
    traj = scn.load("drop_edge", [f"sim.duration={DURATION}"]).trajectory_obj()
    ts = _values(traces["β2_d"].x)
    want = np.array([traj(float(t))[0][1] for t in ts])
    np.testing.assert_allclose(_values(traces["β2_d"].y), want, atol=1e-6)
    # one background band per run of constant z in the log, and each mode in the timeline
    z = np.asarray(log.z, int)
    changes = int(np.count_nonzero(np.diff(z))) + 1
    bands = [tr for tr in fig.data if tr.name == "bands" and tr.yaxis == "y"]
    rects = sum(list(tr.x).count(None) for tr in bands)
    assert len(bands) == len(set(z.tolist())) and rects == changes == len(mode_spans(log.t, z))
    filter_bands = [tr for tr in fig.data if tr.name == "bands" and tr.yaxis == "y2"]
    assert sum(list(tr.x).count(None) for tr in filter_bands) == len(
        bool_spans(log.t, log.filter_active)
    )
    timeline = {t.name for t in fig.data if t.legendgroup and t.legendgroup.startswith("z")}
    assert len(timeline) == len(set(z.tolist()))
    s = json.loads((run_dir / "summary.json").read_text())
    assert f"{s['distance']:.6g}" in html and s["scenario"] in html
    assert 'src="video.mp4"' in html
    assert "<script src" not in html and "<link" not in html  # nothing loaded from outside


def test_report_is_the_same_for_the_same_directory(run_dir, tmp_path):
    first = (run_dir / "report.html").read_bytes()
    report.write_report(run_dir, force=True)
    assert (run_dir / "report.html").read_bytes() == first


def test_run_report_in_chromium(run_dir, tmp_path):
    v = visit(run_dir / "report.html", tmp_path / "run.png")
    assert v.errors == [] and [m for m in v.console if m[0] in ("error", "warning")] == []
    assert v.plots == 1 and v.drawn[0] >= 20  # alpha, ZMP, bounds, 10 beta, 5 tau, modes
    assert v.video is not None and v.video["error"] is None and v.video["readyState"] >= 1
    assert v.video["videoWidth"] == 320
    assert abs(v.video["duration"] - DURATION) < 0.1
    page = (run_dir / "report.html").resolve().as_uri()
    assert v.requests[0] == page
    assert set(v.requests[1:]) <= {(run_dir / "video.mp4").resolve().as_uri()}
    from PIL import Image

    img = np.asarray(Image.open(v.screenshot).convert("RGB"))
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50  # drawn, not a blank page


def test_a_forced_rerun_without_video_reports_none(tmp_path, capsys):
    """``run --force --report`` into a directory with an earlier run's video: the video is an
    output not remade, so it goes, and the new page does not point at it."""
    out = tmp_path / "run"
    common = ["run", "drop_flat", "--duration", "0.2", "--out", out, "--quiet", "--report"]
    rc, _, err = run_cli(common + ["--render", "--width", "160", "--height", "120"], capsys)
    assert rc == 0 and (out / "video.mp4").exists(), err
    assert 'src="video.mp4"' in (out / "report.html").read_text()
    rc, _, err = run_cli(common + ["--force"], capsys)
    assert rc == 0, err
    assert not (out / "video.mp4").exists()
    html = (out / "report.html").read_text()
    assert 'src="video.mp4"' not in html and 'id="video-missing"' in html


def test_a_page_that_reaches_out_is_caught(run_dir, tmp_path):
    """The checks above can fail: the page's policy blocks a request to the network and the
    browser reports it."""
    page = tmp_path / "report.html"
    html = (run_dir / "report.html").read_text()
    page.write_text(html.replace("</main>", '<img src="http://192.0.2.1/x.png"></main>'))
    v = visit(page)
    assert any(m[0] == "error" and "Content Security Policy" in m[1] for m in v.console)


def test_sweep_report(tmp_path, capsys):
    out = tmp_path / "sweep"
    rc, _, err = run_cli(
        ["sweep", "drop_edge", "--param", "control.kp=200:400:2", "--param", "control.kd=10:30:2"]
        + ["--set", "sim.duration=0.3", "--workers", "1", "--out", out, "--report", "--quiet"],
        capsys,
    )
    assert rc == 0, err
    html = (out / "report.html").read_text()
    (fig,) = _figures(html)
    _, rows = report._read_csv(out / "results.csv")
    up = [r for r in rows if not r["fell"]]
    stays = next(t for t in fig.data if t.name == "stays up")
    assert sorted(_values(stays.x)) == sorted(r["control.kp"] for r in up)
    assert len(re.findall(r"<tr><td>", html)) == len(rows) == 4
    v = visit(out / "report.html")
    assert v.errors == [] and [m for m in v.console if m[0] == "error"] == []
    assert v.plots == 1 and v.drawn[0] >= 1 and len(v.requests) == 1


def test_validate_report_overlays_both_engines(tmp_path, capsys):
    out = tmp_path / "validate"
    rc, _, err = run_cli(["validate", "--case", "drop_edge", "--report", "--out", out], capsys)
    assert rc == 0, err
    res = json.loads((out / "validate.json").read_text())
    assert [r["name"] for r in res["scenarios"]] == ["drop_edge"]
    traces = io.read_npz(out / "traces.npz")
    (fig,) = _figures((out / "report.html").read_text())
    by_name = {t.name: t for t in fig.data}
    for engine in ("mujoco", "hybrid"):
        np.testing.assert_array_equal(
            _values(by_name[engine].y), traces[f"drop_edge/{engine}/q"][:, 2].astype(np.float32)
        )
    # the engines agree on this case: their alpha traces are close, as validate says
    a = traces["drop_edge/mujoco/q"][:, 2]
    b = traces["drop_edge/hybrid/q"][:, 2]
    n = min(len(a), len(b))
    assert np.sqrt(np.mean((a[:n] - b[:n]) ** 2)) == pytest.approx(
        res["scenarios"][0]["alpha_rms"], rel=1e-6
    )
    v = visit(out / "report.html")
    assert v.errors == [] and v.plots == 1 and v.drawn[0] == 6 and len(v.requests) == 1


def test_report_bad_input(tmp_path, capsys, run_dir):
    empty = tmp_path / "empty"
    empty.mkdir()
    for args, needle in (
        (["report", tmp_path / "missing"], "not a directory"),
        (["report", empty], "holds no run, sweep or validation results"),
        (["report", run_dir], "exists; pass --force"),
        (["validate", "--shadow", "--report"], "do not apply to --shadow"),
    ):
        before = snapshot(run_dir)
        rc, out, err = run_cli(args, capsys)
        assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1, (args, err)
        assert snapshot(run_dir) == before
    assert list(empty.iterdir()) == []
    assert not (tmp_path / "missing").exists()
