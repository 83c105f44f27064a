"""``tiltbot report DIR``: one self-contained HTML page of a run, a sweep or a validation.

The page works offline: plotly's JavaScript bundle (shipped in the ``plotly`` wheel) is
inlined, the images are embedded as data URIs and a run's video is referenced as
``video.mp4`` next to the page. A Content-Security-Policy in the page forbids every network
request, so a page that tried to fetch something would show it as an error in the browser's
console instead of silently going online.

What ``DIR`` holds decides the report (:func:`kind_of`):

- a run (``summary.json`` and ``log.npz``, from ``tiltbot run``): the summary (scenario,
  engine, correction, fall and its time, stance changes, distance), the video, the interactive
  figure (:func:`tiltbot_mj.studies.report_figures.run_figure`), the mode sequence and the
  snapshot series;
- a sweep (``sweep.json`` and ``results.csv``, from ``tiltbot sweep``): the outcome over the
  swept keys and the table;
- a robustness study (``robustness.json``, ``robustness.csv``): the rates and the table;
- a validation (``validate.json`` and ``traces.npz``, from ``tiltbot validate --out DIR``):
  per case the comparison's numbers and both engines overlaid.

The page is a pure function of the directory's files (fixed element ids, no time stamps):
the same directory gives the same ``report.html``, byte for byte.
"""

from __future__ import annotations

import base64
import csv
import html
import json
import math
import pathlib
import typing

from tiltbot_mj.studies.cmdline import EXIT_OK, BadInput

HELP = "write DIR/report.html: a self-contained page of a run, sweep or validation directory"
REPORT = "report.html"
KINDS = {
    "run": ("summary.json", "log.npz"),
    "sweep": ("sweep.json", "results.csv"),
    "robustness": ("robustness.json", "robustness.csv"),
    "validate": ("validate.json", "traces.npz"),
}
# No request leaves the page: scripts and styles are inline, images data URIs, the video the
# file next to the page.
CSP = (
    "default-src 'none'; script-src 'unsafe-inline' 'unsafe-eval'; "
    "style-src 'unsafe-inline'; img-src data: blob:; media-src 'self'; font-src data:"
)
PLOTLY_CONFIG = {"displaylogo": False, "scrollZoom": True, "responsive": True}
MAX_TABLE_ROWS = 2000
CSS = """
body { font-family: system-ui, sans-serif; margin: 0; color: #222; background: #fafafa; }
main { max-width: 1200px; margin: auto; padding: 1em 2em 3em; background: #fff; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; font-size: 0.9em; }
td, th { border: 1px solid #ddd; padding: 2px 8px; text-align: right; }
table.kv td { text-align: left; } .row { display: flex; flex-wrap: wrap; gap: 1.5em; }
.row > * { flex: 1 1 420px; }
th { background: #f0f0f0; } td.k { text-align: left; font-weight: 600; }
.scroll { max-height: 30em; overflow: auto; }
.bad { color: #b00; font-weight: 600; } .good { color: #070; font-weight: 600; }
video, img { max-width: 100%; border: 1px solid #ddd; }
"""


def kind_of(directory: pathlib.Path) -> str:
    """The kind of results ``directory`` holds (a key of :data:`KINDS`).

    Raises:
      BadInput: not a directory, or none of the kinds' files are there.
    """
    if not directory.is_dir():
        raise BadInput(f"{directory} is not a directory; pass the --out directory of a run")
    for kind, files in KINDS.items():
        if all((directory / f).is_file() for f in files):
            return kind
    raise BadInput(
        f"{directory} holds no run, sweep or validation results (no summary.json with log.npz, "
        "sweep.json, robustness.json or validate.json); make them with tiltbot run, sweep, "
        "robustness or validate --out DIR"
    )


# ----------------------------------------------------------------------------- page parts


def _esc(v) -> str:
    return html.escape(str(v))


def _fmt(v) -> str:
    if isinstance(v, bool) or v is None:
        return {True: "yes", False: "no", None: "–"}[v]
    if isinstance(v, float):
        return "–" if not math.isfinite(v) else f"{v:.6g}"
    return str(v)


def key_table(pairs: typing.Iterable[tuple[str, typing.Any]]) -> str:
    """A two-column table of (name, value) rows."""
    body = "".join(
        f'<tr><td class="k">{_esc(k)}</td><td>{_esc(_fmt(v))}</td></tr>' for k, v in pairs
    )
    return f'<table class="kv">{body}</table>'


def grid_table(columns: typing.Sequence[str], rows: typing.Sequence[dict]) -> str:
    """A table with a header row, at most :data:`MAX_TABLE_ROWS` rows, in a scroll box."""
    head = "".join(f"<th>{_esc(c)}</th>" for c in columns)
    body = "".join(
        "<tr>" + "".join(f"<td>{_esc(_fmt(r.get(c)))}</td>" for c in columns) + "</tr>"
        for r in rows[:MAX_TABLE_ROWS]
    )
    more = (
        f"<p>{len(rows) - MAX_TABLE_ROWS} more rows in the CSV file.</p>"
        if len(rows) > MAX_TABLE_ROWS
        else ""
    )
    return f'<div class="scroll"><table><tr>{head}</tr>{body}</table></div>{more}'


def image(path: pathlib.Path, alt: str) -> str:
    """``path`` (a PNG) as an embedded image, or a note when it is missing."""
    if not path.is_file():
        return f"<p>({_esc(path.name)} is missing.)</p>"
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{_esc(alt)}" src="data:image/png;base64,{data}">'


def figure(fig, div_id: str) -> str:
    """A plotly figure as a ``<div>`` and its drawing script (plotly.js is in the page head)."""
    return fig.to_html(full_html=False, include_plotlyjs=False, div_id=div_id, config=PLOTLY_CONFIG)


def page(title: str, sections: typing.Sequence[tuple[str, str]]) -> str:
    """The whole document: ``sections`` are (heading, HTML) pairs under the title."""
    from plotly.offline import get_plotlyjs

    body = "".join(
        f'<section id="{_esc(_anchor(h))}"><h2>{_esc(h)}</h2>{content}</section>'
        for h, content in sections
    )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f'<meta http-equiv="Content-Security-Policy" content="{CSP}">'
        f"<title>{_esc(title)}</title><style>{CSS}</style>"
        f"<script>{get_plotlyjs()}</script></head>"
        f"<body><main><h1>{_esc(title)}</h1>{body}</main></body></html>\n"
    )


def _anchor(heading: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in heading.lower()).strip("-")


# ----------------------------------------------------------------------------- the kinds


def run_page(directory: pathlib.Path) -> str:
    """The report of a run directory (``summary.json``, ``log.npz``, the PNGs, the video)."""
    from tiltbot_mj.sim import io
    from tiltbot_mj.sim import scenario as scn
    from tiltbot_mj.sim.plots import MODE_LABELS
    from tiltbot_mj.studies.report_figures import run_figure

    s = _read_json(directory / "summary.json")
    try:
        log = io.log_from_npz(directory / "log.npz")
    except (OSError, KeyError, ValueError) as exc:
        raise BadInput(
            f"{directory / 'log.npz'} cannot be read ({exc}); rerun tiltbot run"
        ) from None
    log.fell = bool(s.get("fell"))
    log.fall_time = math.nan if s.get("fall_time") is None else float(s["fall_time"])
    trajectory, traj_note = None, ""
    try:
        trajectory = scn.from_dict(io.json_restore(s["settings"])).trajectory_obj()
    except (KeyError, TypeError, ValueError) as exc:
        traj_note = (
            f"<p>(β_d not drawn: the scenario in summary.json is not readable: {_esc(exc)})</p>"
        )
    correction = "on" if s.get("correction") else "off"
    title = f"{s.get('scenario', directory.name)} ({s.get('engine')}, correction {correction})"
    fell = (
        f'<span class="bad">fell at t = {s["fall_time"]:.3f} s</span>'
        if s.get("fell")
        else '<span class="good">did not fall</span>'
    )
    summary = key_table(
        [
            ("scenario", s.get("scenario")),
            ("description", s.get("description")),
            ("engine", s.get("engine")),
            ("correction", correction),
            ("simulated time (s)", s.get("simulated_time")),
            ("stance changes (steps)", s.get("stance_changes")),
            ("distance of the hip (m)", s.get("distance")),
            ("correction active (share of steps)", s.get("filter_active_fraction")),
            ("final mode z", MODE_LABELS.get(s.get("final_z"), s.get("final_z"))),
            ("seed", s.get("seed")),
            ("physics steps", s.get("steps")),
            ("wall time of the simulation (s)", s.get("sim_wall_s")),
        ]
    )
    if s.get("incomplete"):
        summary += f'<p class="bad">Incomplete: {_esc(s.get("error"))}</p>'
    video = (
        '<video id="video" controls preload="metadata" src="video.mp4"></video>'
        if (directory / "video.mp4").is_file()
        else '<p id="video-missing">No video: run with <code>--render</code>.</p>'
    )
    modes = s.get("modes") or []
    mode_rows = [{"t (s)": m[0], "z": MODE_LABELS.get(int(m[1]), m[1])} for m in modes]
    sections = [
        ("Summary and video", f'<div class="row"><div><p>{fell}</p>{summary}</div>{video}</div>'),
        (
            "Signals",
            "<p>Drag to zoom (all panels share the time axis), double-click to reset.</p>"
            + figure(run_figure(log, trajectory), "run-figure")
            + traj_note,
        ),
        (
            "Mode sequence",
            f"<details><summary>{len(modes)} mode changes</summary>"
            + grid_table(["t (s)", "z"], mode_rows)
            + "</details>",
        ),
        ("Snapshots", image(directory / "snapshots.png", "snapshot series")),
        ("Static figure", image(directory / "plot.png", "paper-style figure")),
    ]
    return page(title, sections)


def _read_json(path: pathlib.Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise BadInput(f"{path} cannot be read ({exc}); remake the directory") from None


def _read_csv(path: pathlib.Path) -> tuple[list[str], list[dict]]:
    """Columns and rows of a results CSV; numbers as floats, true/false as booleans."""

    def cell(v: str):
        if v in ("true", "false"):
            return v == "true"
        try:
            return float(v)
        except ValueError:
            return v

    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        rows = [{k: cell(v) for k, v in r.items()} for r in reader]
        return list(reader.fieldnames or []), rows


def sweep_page(directory: pathlib.Path) -> str:
    """The report of a sweep directory (``sweep.json``, ``results.csv``)."""
    from tiltbot_mj.studies.report_figures import sweep_figure

    meta = _read_json(directory / "sweep.json")
    columns, rows = _read_csv(directory / "results.csv")
    keys = [p["key"] for p in meta.get("params", [])]
    name = meta.get("scenario", directory.name)
    if isinstance(name, dict):
        name = name.get("name", directory.name)
    title = f"sweep of {name}"
    info = key_table(
        [
            ("jobs", meta.get("jobs")),
            ("swept keys", ", ".join(keys)),
            ("stay up", sum(not r["fell"] for r in rows)),
            ("workers", meta.get("workers")),
            ("wall time (s)", meta.get("elapsed_s")),
        ]
    )
    sections = [("Summary", info)]
    if keys and rows:
        sections.append(("Outcome", figure(sweep_figure(rows, keys, title), "sweep-figure")))
    sections.append(("Table", grid_table(columns, rows)))
    return page(title, sections)


def robustness_page(directory: pathlib.Path) -> str:
    """The report of a robustness study (``robustness.json``, ``robustness.csv``, its PNG)."""
    meta = _read_json(directory / "robustness.json")
    columns, rows = _read_csv(directory / "robustness.csv")
    flat = [(k, v) for k, v in meta.items() if not isinstance(v, (dict, list))]
    title = f"robustness of {meta.get('scenario', directory.name)}"
    return page(
        title,
        [
            ("Summary", key_table(flat)),
            ("Rates", image(directory / "robustness.png", "success rates")),
            ("Table", grid_table(columns, rows)),
        ],
    )


def validate_page(directory: pathlib.Path) -> str:
    """The report of ``tiltbot validate --out DIR``: per case its numbers and both engines."""
    from tiltbot_mj.sim import io
    from tiltbot_mj.studies.report_figures import validate_figure

    res = _read_json(directory / "validate.json")
    traces = io.read_npz(directory / "traces.npz")
    sections = []
    for k, r in enumerate(res.get("scenarios", [])):
        name = r["name"]
        engines = {
            e: {f: traces[f"{name}/{e}/{f}"] for f in ("t", "q", "z", "zmp")}
            for e in ("mujoco", "hybrid")
            if f"{name}/{e}/t" in traces
        }
        verdict = (
            '<span class="good">agrees</span>'
            if r.get("agrees") and not r.get("hybrid_error")
            else '<span class="bad">differs</span>'
        )
        numbers = key_table(
            [
                ("modes, MuJoCo", r.get("modes_mujoco")),
                ("modes, hybrid", r.get("modes_hybrid")),
                ("largest transition gap (s)", r.get("max_transition_gap_s")),
                ("α RMS difference (rad)", r.get("alpha_rms")),
                ("q RMS difference", r.get("q_rms")),
                ("ZMP RMS difference (m)", r.get("zmp_rms")),
                ("compared over (s)", r.get("window_s")),
                ("duration (s)", r.get("duration_s")),
                ("hybrid engine stopped", r.get("hybrid_error") or None),
            ]
        )
        window = r.get("window_s")
        window = window if window is not None and window < r.get("duration_s", 0) else None
        fig = figure(validate_figure(name, engines, window), f"case-{k}") if engines else ""
        if window is not None:
            fig += (
                f"<p>Compared up to the dotted line ({window:.3f} s): from there MuJoCo with "
                f"its {_esc(r.get('horizon_variant'))} disagrees with itself.</p>"
            )
        sections.append((name, f"<p>{verdict}: {_esc(r.get('description', ''))}</p>{numbers}{fig}"))
    return page("validation: the hybrid model against MuJoCo", sections)


PAGES = {
    "run": run_page,
    "sweep": sweep_page,
    "robustness": robustness_page,
    "validate": validate_page,
}


def write_report(directory: str | pathlib.Path, force: bool = False) -> pathlib.Path:
    """Write ``directory/report.html`` (atomically) and return its path.

    Raises:
      BadInput: the directory holds no results, or ``report.html`` exists and not ``force``.
    """
    from tiltbot_mj.sim import io

    directory = pathlib.Path(directory)
    kind = kind_of(directory)
    out = directory / REPORT
    if out.exists() and not force:
        raise BadInput(f"{out} exists; pass --force to replace it")
    text = PAGES[kind](directory)
    io.write_bytes(out, text.encode("utf-8"))
    return out


def add_arguments(p) -> None:
    """Options of ``tiltbot report``."""
    p.add_argument(
        "directory",
        metavar="DIR",
        help="the --out directory of a run, sweep, robustness study or validation",
    )
    p.add_argument("--force", action="store_true", help="replace an existing report.html")
    p.add_argument("--quiet", action="store_true", help="no result line")


def main(args) -> int:
    """``tiltbot report DIR``."""
    out = write_report(args.directory, args.force)
    if not args.quiet:
        print(f"report: {out} (open it in a browser; it needs no network)")
    return EXIT_OK
