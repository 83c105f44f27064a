"""A tiny soak: rollouts with random settings (scenario, engine, gains, margin, filter,
initial noise, timestep, duration) end as finished, fell or diverged, never otherwise; the log
they report (also a diverged one's) holds finite numbers; and the same settings give the same
run again. (``research/soak.py`` runs hundreds of these.)"""

import numpy as np
import pytest

from tiltbot_mj import load_model
from tiltbot_mj.sim import rollout, scenario

SCENARIOS = ("stand", "drop_flat", "drop_edge", "flight", "tilt_push", "stepover", "walk")


def _draw(i: int) -> tuple[str, str, int, list[str]]:
    """Settings of rollout ``i``: scenario, engine, seed, ``--set`` overrides (sane ranges: a
    gain up to 2e5 1/s^2 diverges at a 1 ms step, which is an outcome, not a failure)."""
    rng = np.random.default_rng([3, i])
    engine = "hybrid" if rng.random() < 0.4 else "mujoco"
    duration = rng.uniform(0.05, 0.3) if engine == "hybrid" else rng.uniform(0.1, 1.5)
    sets = [
        f"sim.duration={duration!r}",
        f"sim.timestep={[0.00025, 0.0005, 0.001][rng.integers(3)]!r}",
        "sim.control_dt=0.001",
        f"control.kp={float(np.exp(rng.uniform(np.log(50.0), np.log(2e5))))!r}",
        f"control.kd={float(rng.uniform(0.0, 120.0))!r}",
        f"control.margin={float(rng.uniform(0.0, 0.06))!r}",
        f"control.correction={'true' if rng.random() < 0.8 else 'false'}",
        f'control.variant="{["all", "ankle"][rng.integers(2)]}"',
        f"initial.noise={float(rng.uniform(0.0, 0.05))!r}",
        f"initial.noise_qd={float(rng.uniform(0.0, 0.5))!r}",
    ]
    return SCENARIOS[rng.integers(len(SCENARIOS))], engine, int(rng.integers(2**31)), sets


def _run(model, i: int):
    """``(outcome, log)`` of rollout ``i``; any exception but a divergence propagates."""
    name, engine, seed, sets = _draw(i)
    try:
        log = rollout.run(model, scenario.load(name, sets), engine=engine, seed=seed)
    except rollout.SimulationDiverged as exc:
        return "diverged", exc.log
    return ("fell" if log.fell else "finished"), log


@pytest.mark.parametrize("i", range(5))
def test_random_settings_end_in_a_known_outcome_with_a_finite_log(i):
    model = load_model()
    outcome, log = _run(model, i)
    assert outcome in {"finished", "fell", "diverged"}
    for k in ("t", "q", "qd", "tau"):
        assert np.all(np.isfinite(np.asarray(getattr(log, k), float))), k
    if outcome == "finished":
        name, _, _, sets = _draw(i)
        assert abs(log.t[-1] - scenario.load(name, sets).sim.duration) <= 0.0005 + 1e-9  # the grid
    # the settings are a pure function of i, and a rollout of them is deterministic
    again, log2 = _run(model, i)
    assert again == outcome and np.array_equal(log2.q, log.q)
