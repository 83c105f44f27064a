"""Where and why MuJoCo and the hybrid simulator part on the hopping stepover (``stepover_hopping``,
the design shipped before; the evidence behind its comparison window, MuJoCo's reproducibility
horizon ``validate.horizon``).

Prints three tables (about a minute):

1. MuJoCo against itself: the whole stepover at other timesteps, solref time constants and
   friction coefficients, each compared with MuJoCo at the model's defaults: the first time
   alpha differs by more than 0.01 rad (the agreement tolerance) and the alpha RMS up to the
   window end and over the whole run.
2. Restarts: the hybrid started from MuJoCo's state (q, qd, mode) 10 ms before each of
   MuJoCo's transitions with the same controller (time shifted), against MuJoCo's
   continuation: local agreement, free of the sensitivity to earlier differences.
3. A restart at the horizon in MuJoCo itself with mu = 1 (the model), mu = 10 (friction
   holding, the paper's assumption) and other contact parameters, and the hybrid's stick/slip
   switches of the whole run (its contacts slide by Coulomb's law with the model's mu).

Run: ``python research/stepover_divergence.py``.
"""

import copy

import numpy as np

import tiltbot_mj
from tiltbot_mj.hybrid import simulator as hybrid
from tiltbot_mj.studies import validate

TOL = 0.01  # rad, the alpha agreement tolerance


def with_friction(model, mu):
    m = copy.deepcopy(model)
    for n in ("floor", "foot_ref", "foot_opp"):
        m.geom(n).friction[0] = mu
    return m


def restarted(case, mj, t0, dur):
    """A case starting from MuJoCo's row at t0, its controller's time shifted by t0."""
    k = int(round(t0 / (mj["t"][1] - mj["t"][0])))

    def make():
        ctrl = case.make_torque()
        return lambda t, q, qd, z: ctrl(t + t0, q, qd, z)

    return k, validate.Case(
        f"{case.name}@{t0}", "", mj["q"][k].copy(), mj["qd"][k].copy(), dur, make
    )


def seq(segs, t0=0.0):
    return " ".join(f"{z}@{t + t0:.3f}" for t, z in segs[1:]) or "-"


def main():
    model = tiltbot_mj.load_model()
    am = hybrid.analytic_model(model)
    mu = hybrid.friction_of(model)
    case = validate.load_case(model, "stepover_hopping")
    base = validate.run_mujoco(model, case)
    window, variant = validate.horizon(model, case, base)
    print(f"Reproducibility horizon: {window:.3f} s (MuJoCo with its {variant} differs)\n")
    nw = int(round(window / 0.001)) + 1

    print(f"1. MuJoCo variants vs MuJoCo defaults (window {window} s)\n")
    print("| variant | first abs(d alpha) > 0.01 s | alpha RMS window | alpha RMS run | modes |")
    print("|---|---|---|---|---|")
    variants = [
        ("timestep 0.5 ms", validate.set_contact(model, 0.0005)),
        ("timestep 0.2 ms", validate.set_contact(model, 0.0002)),
        ("timeconst 2 ms", validate.set_contact(model, None, 0.002)),
        ("timestep 0.1 ms, timeconst 1 ms", validate.set_contact(model, 0.0001, 0.001)),
        ("mu 10", with_friction(model, 10.0)),
    ]
    for label, m in variants:
        r = validate.run_mujoco(m, case)
        n = min(len(r["t"]), len(base["t"]))
        da = r["q"][:n, 2] - base["q"][:n, 2]
        i = np.flatnonzero(np.abs(da) > TOL)
        first = f"{r['t'][i[0]]:.3f}" if i.size else "never"
        print(
            f"| {label} | {first} | {np.sqrt(np.mean(da[:nw] ** 2)):.1e} | "
            f"{np.sqrt(np.mean(da**2)):.2f} | {seq(validate.segments(r['t'], r['z']))} |"
        )
    print(f"| defaults | - | - | - | {seq(validate.segments(base['t'], base['z']))} |")

    traj = hybrid.simulate(am, case.q0, case.qd0, case.make_torque(), case.duration, mu=mu)
    n = min(len(traj.t), len(base["t"]))
    da = traj.q[:n, 2] - base["q"][:n, 2]
    i = np.flatnonzero(np.abs(da) > TOL)
    first = f"{traj.t[i[0]]:.3f}" if i.size else "never"
    print(
        f"| hybrid (whole run) | {first} | {np.sqrt(np.mean(da[:nw] ** 2)):.1e} | "
        f"{np.sqrt(np.mean(da**2)):.2f} | {seq(validate.hybrid_segments(traj))} "
        f"(fell {traj.fell} at {traj.fall_time:.3f}) |"
    )

    print("\n2. Hybrid restarted from MuJoCo's state\n")
    print("| t0 s | z0 | duration s | alpha RMS | MuJoCo modes | hybrid modes |")
    print("|---|---|---|---|---|---|")
    # a restart 10 ms before each of MuJoCo's (filtered) transitions, run past the next one
    tr_mj = [t for t, _ in validate.segments(base["t"], base["z"], edge_z=base["edge_z"])[1:]]
    restarts = [(1.0, 0.5)] + [
        (round(t - 0.01, 3), round(min((nxt - t) + 0.03, 0.3), 3))
        for t, nxt in zip(tr_mj, tr_mj[1:] + [case.duration])
    ][:12]
    for t0, dur in restarts:
        k, c = restarted(case, base, t0, dur)
        tr = hybrid.simulate(am, c.q0, c.qd0, c.make_torque(), dur, z0=int(base["z"][k]), mu=mu)
        m_ = len(tr.t)
        d = base["q"][k : k + m_, 2] - tr.q[:, 2]
        print(
            f"| {t0} | {base['z'][k]} | {dur} | {np.sqrt(np.mean(d**2)):.1e} | "
            f"{seq(validate.segments(base['t'][k : k + m_], base['z'][k : k + m_]))} | "
            f"{seq(validate.hybrid_segments(tr), t0)} |"
        )

    t3 = round(window, 3)
    print(f"\n3. MuJoCo restarted at the horizon, {t3} s\n")
    print("| variant | modes |")
    print("|---|---|")
    for label, m in [
        ("defaults (mu 1)", model),
        ("mu 10", with_friction(model, 10.0)),
        ("timestep 0.5 ms", validate.set_contact(model, 0.0005)),
        ("timeconst 2 ms", validate.set_contact(model, None, 0.002)),
    ]:
        k, c = restarted(case, base, t3, 0.2)
        r = validate.run_mujoco(m, c)
        print(f"| {label} | {seq(validate.segments(r['t'], r['z']), t3)} |")
    print("\nHybrid stick/slip switches of the whole run (Coulomb, mu = model's):")
    for e in traj.events:
        if e["kind"] in ("slip", "stick"):
            print(f"  {e['t']:.4f} {e['kind']} foot {e.get('foot')} (z = {e['z_to']})")


if __name__ == "__main__":
    main()
