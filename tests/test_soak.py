"""A tiny soak (scripts/soak.py, n = 5): random settings run without a failure, and its
counts add up to what each rollout, repeated on its own, gives."""

import importlib.util
import json
import pathlib

REPO = pathlib.Path(__file__).resolve().parents[1]


def _soak():
    spec = importlib.util.spec_from_file_location("soak", REPO / "scripts" / "soak.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_tiny_soak_has_no_failure(tmp_path, capsys):
    soak = _soak()
    out = tmp_path / "soak.json"
    rc = soak.main(["--n", "5", "--seed", "3", "--hybrid", "0.4", "--json", str(out)])
    text = capsys.readouterr()
    assert rc == 0, text.err
    results = json.loads(out.read_text())
    assert [r["i"] for r in results] == list(range(5))
    assert {r["outcome"] for r in results} <= {"finished", "fell", "diverged"}
    line = text.out.splitlines()[0]
    for outcome in ("finished", "fell", "diverged"):
        n = sum(r["outcome"] == outcome for r in results)
        assert f"{n} {outcome}" in line
    assert "0 failures" in line
    # The settings are a pure function of (seed, i): rollout 2 on its own is the same run.
    again = soak.run_one(dict(soak.draw(3, 2, 0.4), cli=False))
    first = results[2]
    assert again["sets"] == first["sets"] and again["outcome"] == first["outcome"]
    assert again["t_end"] == first["t_end"]


def test_a_broken_rollout_is_a_failure(monkeypatch):
    """An unexpected exception inside a rollout is reported as a failure, not swallowed."""
    soak = _soak()
    from tiltbot_mj.sim import rollout

    def boom(*a, **k):
        raise RuntimeError("injected")
    monkeypatch.setattr(rollout, "run", boom)
    res = soak.run_one(dict(soak.draw(0, 0, 0.0), cli=False))
    assert res["outcome"] == "failure" and "injected" in res["error"]
    assert soak.main(["--n", "1"]) == 1
