"""The rollout log's derived quantities: mode sequence and stance changes."""

import numpy as np

from tiltbot_mj.sim.log import RolloutLog, stance_runs


def _log(z, dt=1e-3):
    z = np.asarray(z)
    n = z.size
    return RolloutLog(
        t=np.arange(n) * dt,
        q=np.zeros((n, 8)),
        qd=np.zeros((n, 8)),
        tau=np.zeros((n, 5)),
        z=z,
        zmp=np.full(n, np.nan),
        filter_active=np.zeros(n, bool),
        zmp_bounds=np.full((n, 2), np.nan),
    )


def test_modes_list_each_change_with_its_start_time():
    log = _log([0] * 3 + [2] * 4 + [3] * 2 + [2])
    modes = log.modes()
    assert [z for _, z in modes] == [0, 2, 3, 2]
    np.testing.assert_allclose([t for t, _ in modes], log.t[[0, 3, 7, 9]], rtol=0, atol=0)


def test_stance_changes_ignore_flight_and_double_support_between_stances():
    # ref flat 0.2 s, double support, opp tilted then flat 0.2 s, flight, ref 0.2 s
    z = [2] * 200 + [-1] * 30 + [6] * 10 + [5] * 190 + [0] * 40 + [3] * 200
    log = _log(z)
    assert log.stance_changes() == 2
    starts, feet = stance_runs(log.t, log.z)
    np.testing.assert_array_equal(feet, [0, 1, 0])
    np.testing.assert_allclose(starts, log.t[[0, 230, 470]])
    # a short flight inside one stance does not split it
    assert _log([2] * 200 + [0] * 20 + [2] * 200).stance_changes() == 0


def test_brief_rocks_onto_the_other_foot_are_not_steps():
    # a 0.1 s rock onto the opposite foot inside a reference-foot stance is not a step
    z = [2] * 200 + [5] * 100 + [2] * 200 + [5] * 300
    log = _log(z)
    assert log.stance_changes() == 1
    assert log.stance_changes(min_stance=0.0) == 3


def test_no_single_support_no_change():
    assert _log([0] * 50 + [-1] * 50).stance_changes() == 0
