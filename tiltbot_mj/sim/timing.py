"""A scenario's timing: the physics step, the control period and the contact time constant,
checked against each other and resolved with the model's defaults.

``sim.control_dt`` is a multiple of ``sim.timestep`` and at most 1 ms (the log is sampled at
every control step); ``sim.contact_timeconst`` is at least two physics steps, below which
MuJoCo would raise it silently (its ``refsafe``). Every check raises ``ValueError`` with one
line that names the key and the fix.
"""

from __future__ import annotations

MAX_CONTROL_DT = 1e-3  # the log is sampled at every control step, at most 1 ms apart


def check_timeconst(timestep: float, timeconst: float) -> None:
    if timeconst < 2 * timestep * (1 - 1e-9):
        raise ValueError(
            f"sim.contact_timeconst = {timeconst} is below two physics steps (2 x "
            f"sim.timestep = {2 * timestep:g}), where MuJoCo would raise it silently; "
            f"set contact_timeconst >= {2 * timestep:g} or lower sim.timestep"
        )


def check_dt(timestep: float, control_dt: float) -> int:
    if control_dt > MAX_CONTROL_DT * (1 + 1e-9):
        raise ValueError(
            f"sim.control_dt = {control_dt} exceeds 1 ms (the log must be sampled "
            "at most 1 ms apart); set sim.control_dt <= 0.001"
        )
    n = round(control_dt / timestep)
    if n < 1 or abs(n * timestep - control_dt) > 1e-9 * control_dt:
        raise ValueError(
            f"sim.control_dt = {control_dt} is not a multiple of sim.timestep = "
            f"{timestep}; set control_dt to k * timestep"
        )
    return n


def resolve_timing(sc, model_timestep: float) -> tuple[float, float, int]:
    """``(timestep, control_dt, nstep)``: the timing of the scenario ``sc`` (a
    ``tiltbot_mj.sim.scenario.Scenario``) with the model's defaults.

    ``nstep`` physics steps per control step. Raises ``ValueError`` when control_dt is not a
    multiple of timestep or exceeds 1 ms.
    """
    ts = sc.sim.timestep if sc.sim.timestep is not None else float(model_timestep)
    cdt = sc.sim.control_dt if sc.sim.control_dt is not None else ts
    if sc.sim.control_dt is None and ts > MAX_CONTROL_DT * (1 + 1e-9):
        raise ValueError(
            f"sim.timestep = {ts} exceeds 1 ms and the control step defaults to "
            "it; use sim.timestep <= 0.001"
        )
    n = check_dt(ts, cdt)
    if sc.sim.contact_timeconst is not None:
        check_timeconst(ts, sc.sim.contact_timeconst)
    return ts, cdt, n
