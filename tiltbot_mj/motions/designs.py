"""The shipped motion designs: the parameters of the stepover and of the walk, and the
scenario dicts they generate (``scenarios/stepover.toml``, ``scenarios/walk.toml``; written by
``scripts/make_motions.py`` and ``scripts/make_walk.py``).

Stepover (:func:`stepover_dict`): :func:`tiltbot_mj.motions.stepover.dynamic_stepover_poses`
with a design's poses and the key-pose table of
:func:`tiltbot_mj.motions.stepover.dynamic_stepover_table` with its times. The shipped design
:data:`STEPOVER` shows the paper's result (without the ZMP filter the robot falls after the
landing, with it the new stance foot stays flat) in both engines, and their modes agree over
the whole run (``research/search_stepover_wholerun.py``, docs/motions.md). The design shipped
before, :data:`STEPOVER_HOPPING`, was found by seeded random searches
(``research/search_stepover.py``) with its legs after the landing and the filter's margin
tuned for robustness (``research/tune_stepover.sh``). Both land vertically: the swing ends
with the foot flat ``hover`` m above its landing spot and comes down in ``descent_time``
(docs/validation.md).

Walk (:func:`walk_dict`): :func:`tiltbot_mj.motions.gait.scenario_dict` of
:class:`tiltbot_mj.motions.gait.WalkParams` with :data:`WALK` (found by
``research/search_walk.py``, knee-forward branch; docs/motions.md): with correction it
walks in MuJoCo and in the hybrid engine, without it it falls in both, and the corrected walk
is a stable period-1 orbit (``tiltbot analyze walk``). Legs are whole milliseconds
(:data:`LEG_RESOLUTION`), so that a period is a whole number of control steps.
"""

from __future__ import annotations

from tiltbot_mj.motions import gait
from tiltbot_mj.motions import stepover as motions

# The shipped stepover: a slow weight shift in double support (1.59 s) onto a short step, the
# landing foot pressed 6 mm into its plan so that it carries load from the touchdown, and one
# planned take-off (the rise of the old foot, leg 8) before its swing. Found by
# research/search_stepover_wholerun.py from a design of research/search_stepover_robust.py's
# box: whole-run agreement of the two engines, then robustness too, in the objective; the tilt
# recovery's gain (STEPOVER_RECOVERY_KP) and the swing's amplitude (a_hip, a_knee: x 0.7) set
# by hand after it (docs/motions.md).
STEPOVER_POSES = dict(
    step=0.0828,
    lift=0.0204,
    press=0.0061,
    swing_lam=0.7298,
    n_shift=2,
    lam_tall=0.7488,
    a_hip=0.1455,
    a_knee=-0.1223,
    hover=0.0133,
)
STEPOVER_TIMES = dict(
    swing_time=2.4742,
    shift_time=1.5918,
    lift_time=0.3315,
    rise_time=0.1979,
    osc_time=0.5235,
    t_start=0.2,
    descent_time=0.2405,
)
# proportions of the weight-shift legs and of the swing's legs (dynamic_stepover_table)
STEPOVER_LEG_WEIGHTS = dict(shift_weights=(0.4596, 0.5404), osc_weights=(0.490872, 1.0, 0.995918))
STEPOVER_MARGIN = 0.019366  # m, the ZMP filter's security margin
# The filter acts only while the foot's predicted load exceeds this share of the weight
# (control.zmp_filter, "Unloading"): at the planned take-off (the rise of the old foot, leg 8)
# the foot then tilts onto its left edge and takes off from it in both engines, where a ZMP held
# on its bound to the end unloaded both edges together and MuJoCo's foot lifted flat while the
# rigid one tilted (docs/validation.md; 0.3-0.5 give the same shadowing over the design family,
# 0.5 with the recovery gain below the closest whole-run agreement)
STEPOVER_MIN_LOAD = 0.5
# s simulated after the swing ends (the landing is just before it); with the min_load the roll
# down from the take-off's landing comes 0.2 s later than without (5.5 s), and "stand-new" asks
# for 0.5 s flat at the end
STEPOVER_HOLD_AFTER = 3.5
# 1/s^2, the tilt recovery's gain on the foot's tilt (control.recovery: 1600 by default): the
# foot landed on its edge after the take-off rolls down flat 5.5 ms apart in the two engines
# (15 ms at 2400, the gain before STEPOVER_MIN_LOAD, where it gave 7.3 ms and 41 at 1600)
STEPOVER_RECOVERY_KP = 2000.0
STEPOVER = dict(
    poses=STEPOVER_POSES,
    times=STEPOVER_TIMES,
    leg_weights=STEPOVER_LEG_WEIGHTS,
    margin=STEPOVER_MARGIN,
    hold_after=STEPOVER_HOLD_AFTER,
    recovery_kp=STEPOVER_RECOVERY_KP,
    min_load=STEPOVER_MIN_LOAD,
)
# The stepover shipped before (up to commit 8f55ab9; research/search_stepover.py, then its legs
# after the landing and the margin tuned by research/tune_stepover.sh): a weight shift of
# 0.32 s that hops onto the new foot, then rocking. Robust over the family too, but its
# sequence of modes parts between the engines after 3.0 s; the studies that ran on it
# (research/stepover_*.py, search_stepover.py) build on it, so that they reproduce.
STEPOVER_HOPPING = dict(
    poses=dict(
        step=0.1148,
        lift=0.0132,
        press=0.0021,
        swing_lam=0.7298,
        n_shift=2,
        lam_tall=0.7793,
        a_hip=0.0848,
        a_knee=-0.2748,
        hover=0.015,
    ),
    times=dict(
        swing_time=2.4742,
        shift_time=0.316099,
        lift_time=0.134373,
        rise_time=0.158578,
        osc_time=0.837736,
        t_start=0.2,
        descent_time=0.18,
    ),
    leg_weights=dict(shift_weights=(0.619335, 0.380665), osc_weights=(0.490872, 1.0, 0.995918)),
    margin=0.019366,
    hold_after=2.4,
    recovery_kp=None,
)
STEPOVER_ERROR_THRESHOLD = 5000.0  # rad/s^2: the filter acts whenever in stable contact

# The hopping walk (scenario walk), found by research/search_walk_lift.py around WALK_SLOW_LIFT
# with the lift of the old foot (legs 5 and 11) in 0.207 s instead of 0.22: the quicker lift
# makes the uncorrected walk fall on floors where the slower one slides and keeps walking, and
# of the designs drawn it is one whose hybrid orbit stays period-1 (docs/motions.md).
WALK = dict(
    time_scale=1.4882,
    swing_time=0.2215,
    com_start=-0.0587,
    back=0.1721,
    lift=0.0378,
    tilt_time=0.1882,
    lift_time=0.1391,
    start_guess=gait.KNEE_FORWARD,
)
# The hopping walk shipped before (research/search_walk.py; lift legs 0.22 s): the search's
# centre, and the walk of the shadowing test that needs each kind of miss.
WALK_SLOW_LIFT = dict(
    time_scale=1.4682,
    swing_time=0.2181,
    com_start=-0.0603,
    back=0.1789,
    lift=0.0392,
    tilt_time=0.1815,
    lift_time=0.15,
    start_guess=gait.KNEE_FORWARD,
)
# The walk without flight (scenario walk_flightless, research/search_walk_flightless.py, both
# engines): a shorter step (0.186 m against 0.22) and a smaller tilt (0.20 rad against 0.25),
# no flight at any step where WALK hops 75-95 ms, a period-1 orbit in MuJoCo too, and the
# filter's contrast over the robustness family; its first exchange of feet is read
# differently by the two engines (docs/motions.md), so it does not replace WALK.
WALK_FLIGHTLESS = dict(
    time_scale=1.3547,
    swing_time=0.2254,
    com_start=-0.0761,
    back=0.1498,
    lift=0.0212,
    tilt_time=0.231,
    step=0.1859,
    com_land=0.1295,
    tilt=-0.1996,
    lift_mid=0.0473,
    shift_time=0.1827,
    lift_time=0.1503,
    com_shift=-0.0455,
    start_guess=gait.KNEE_FORWARD,
)
WALK_STEPS = 22
LEG_RESOLUTION = 0.001  # s: legs in whole control steps (the stroboscopic map needs them)
# ZMP filter: 2 cm security margin; never switched off by the control error (the tilting
# legs are excluded by control.correction_legs instead, and the landing's error spikes would
# otherwise switch it off exactly when the stance foot starts to tilt unintentionally).
# The margin can decide the walk's periodic orbit: with 2 cm the corrected walk settles onto
# a period-1 orbit (hybrid stroboscopic map: largest Floquet multiplier 9e-5); an earlier
# design with 5 cm never settled (one multiplier 9.4, the stance ankle rate, growing through
# unplanned heel tilts) although it still walked 22 steps in MuJoCo.
WALK_MARGIN = 0.02
WALK_ERROR_THRESHOLD = 1e6
# The tilt recovery in the swing legs (gait.FLAT_LEGS), per shipped walk: WALK_SLOW_LIFT's
# corrected runs succeeded with it in 142 of 150 MuJoCo variants (106 without), WALK's in 148
# (docs/motions.md);
# WALK_FLIGHTLESS keeps without it, because in MuJoCo it turns its period-1 orbit (angles one
# period apart within 6e-14 rad) into a period-2 one (0.11 rad apart), for no robustness it
# lacks (60 / 60 and 57 / 60 with correction, MuJoCo / hybrid).
WALK_RECOVERY = {"walk": True, "walk_flightless": False}


def stepover_dict(
    pose_params: dict | None = None, time_params: dict | None = None, design: dict | None = None
) -> dict:
    """The stepover scenario dict of ``design`` (default :data:`STEPOVER`; or
    :data:`STEPOVER_HOPPING`) with its poses and times updated by the given parameters."""
    des = STEPOVER if design is None else design
    pp = {**des["poses"], **(pose_params or {})}
    tp = {**des["times"], **des["leg_weights"], **(time_params or {})}
    hold_after = tp.pop("hold_after", des["hold_after"])
    poses = motions.dynamic_stepover_poses(**pp)
    tr = motions.dynamic_stepover_table(poses, **tp)
    t_swing_end = (
        tp["t_start"] + tp["swing_time"] + (tp["descent_time"] if "hover" in poses else 0.0)
    )  # the table's own rule
    control = {
        "correction": True,
        "margin": des["margin"],
        "double_support": "com",
        "error_threshold": STEPOVER_ERROR_THRESHOLD,
        # the tilt recovery (control.Controller) in the swing of the old foot over the new
        # one: the last three legs, after the rise, where the plan has the new foot flat
        # and a landing on one of its edges is undone
        "recovery_legs": list(range(len(tr["durations"]) - 3, len(tr["durations"]))),
    }
    if des.get("recovery_kp") is not None:
        control["recovery_kp"] = float(des["recovery_kp"])
    if des.get("min_load"):
        control["min_load"] = float(des["min_load"])
    return {
        "name": "stepover",
        "description": (
            "Stepover: the swing foot passes over the stance foot through the "
            "stretched pose and lands; the old foot lifts and swings on"
        ),
        "sim": {"duration": round(t_swing_end + hold_after, 3)},
        "initial": {"q0": [0.0, 0.0, 0.0, *map(float, poses["start"])], "place": "ref_flat"},
        "control": control,
        "trajectory": tr,
    }


def walk_dict(
    params: dict | None = None, design: dict | None = None, recovery: bool = True
) -> dict:
    """The walk scenario dict of the design ``design`` (default ``WALK``) updated by ``params``;
    ``recovery``: the tilt recovery in the swing legs (:data:`WALK_RECOVERY`)."""
    p = gait.WalkParams(**{**(WALK if design is None else design), **(params or {})})
    return gait.scenario_dict(
        p,
        steps=WALK_STEPS,
        margin=WALK_MARGIN,
        error_threshold=WALK_ERROR_THRESHOLD,
        leg_resolution=LEG_RESOLUTION,
        recovery=recovery,
    )
