"""The cause of a missed shadowing prediction (:mod:`tiltbot_mj.studies.shadow`), read from the
two runs' states.

A restart of the rigid model from MuJoCo's state that does not predict MuJoCo's next
transition (same mode within the tolerance) gets a short cause, ``"KIND: detail"`` with KIND one
of ``CAUSES``, from what the two runs did around it (:func:`miss_cause`): an edge that MuJoCo's
soft contact lets go inside the floor, a rigid landing that rocks the foot over, a strike of one
foot that tips the other in MuJoCo only, a touch that only grazes the floor, two edges landing
nearly together, a tilt whose onset is decided by a fraction of a millimetre or a newton, an
edge that bounces before it leaves. The thresholds are the module's constants; every detail
names the edges and figures it was read from.

Frames and units: heights are the edges' world z (m, the floor at 0, negative inside it); edges
are indexed as ``EDGE_NAMES``; forces are the rigid model's normal contact forces (N).
"""

from __future__ import annotations

import math

import numpy as np

from tiltbot_mj import hybrid
from tiltbot_mj.contact.classifier import Z_FEET
from tiltbot_mj.contact.modes import DOUBLE_SUPPORT
from tiltbot_mj.studies import validate

TOUCH_M = 1e-3  # an edge this close to the floor (m) is touching in double support
INSIDE_M = 5e-5  # an edge deeper than this in the floor (m) after its release: soft release
GRAZE_SPEED = 0.05  # m/s: a touchdown slower than this is a grazing touch
NEAR_M = 1e-3  # two edges within this height (m) of each other land near-simultaneously
ZMP_NEAR_M = 2e-3  # a ZMP within this of the tilting edge for a while: a slow tilt onset

LOAD_RATE_S = 0.002  # s: the rigid load's rate is read over this long before the transition

EDGE_NAMES = hybrid.EDGE_NAMES  # ref_edge_neg, ref_edge_pos, opp_edge_neg, opp_edge_pos


def contact_edges(z: int, edges: np.ndarray) -> frozenset:
    """Indices (into ``EDGE_NAMES``) of the sole edges in contact in mode ``z``.

    ``edges`` (4, 2): the edges' world (x, z), m, at the instant. A tilted foot touches with its
    left (smaller world x) or right edge; in double support (z = -1) the edges within
    ``TOUCH_M`` of the floor count."""
    e = np.asarray(edges, float)
    if z == DOUBLE_SUPPORT:
        return frozenset(int(k) for k in np.flatnonzero(e[:, 1] <= TOUCH_M))
    out = set()
    for foot, state in enumerate(Z_FEET[int(z)]):
        a, b = 2 * foot, 2 * foot + 1
        left, right = (a, b) if e[a, 0] <= e[b, 0] else (b, a)
        out |= {"flat": {a, b}, "left": {left}, "right": {right}}.get(state, set())
    return frozenset(out)


CAUSES = (
    "hybrid stopped",
    "soft-contact release",
    "rocking impact",
    "tipping strike",
    "grazing touch",
    "near-simultaneous edges",
    "slow tilt onset",
    "bouncing release",
    "no transition",
    "other mode",
    "timing",
)  # the kinds of a miss's cause (miss_cause)


def _rigid_row(traj, t: float) -> int:
    """The restarted hybrid run's first row at or after time ``t`` (s), its last past the end:
    where the rigid loads (``traj.lam[row][edge][1]``, N) are read at MuJoCo's transition."""
    return min(int(np.searchsorted(traj.t, t)), len(traj.t) - 1)


def _instant_releases(traj, edge: int, edges: np.ndarray) -> tuple[bool, list]:
    """``(landed, released)`` at the hybrid's first touchdown of ``edge``: whether it landed,
    and the edges (indices) in contact before it that are released at that same instant (by
    the impact's choice of mode or by a release event at that time). ``edges`` (4, 2): the
    edges' world (x, z) near the instant (which edge of a tilted foot is left)."""
    name = EDGE_NAMES[edge]
    for i, e in enumerate(traj.events):
        if e["kind"] == "touchdown" and name in e.get("edges", ()):
            rel = set(contact_edges(e["z_from"], edges)) - contact_edges(e["z_to"], edges)
            z_last = e["z_to"]
            for f in traj.events[i + 1 :]:
                if f["t"] - e["t"] > 1e-9:
                    break
                if f["kind"] in ("tilt", "lift_off"):
                    rel |= {EDGE_NAMES.index(n) for n in f.get("edges", ())}
                    z_last = f["z_to"]
            rel |= set(contact_edges(e["z_to"], edges)) - contact_edges(z_last, edges)
            return True, sorted(rel)
    return False, []


def _early_touch(rec: dict, mj: dict, traj, tolerance_ms: float) -> str:
    """``"grazing touch: ..."`` when the hybrid's prediction is more than ``tolerance_ms``
    early and begins with the touchdown of an edge that in MuJoCo only grazes the floor at that
    time (comes within ``TOUCH_M`` and leaves again); else ``""``."""
    if rec["z_hybrid"] is None or rec["gap_ms"] >= -tolerance_ms:
        return ""
    t_h = rec["t_mujoco"] + rec["gap_ms"] * 1e-3
    touch = next(
        (e for e in traj.events if e["kind"] == "touchdown" and abs(e["t"] - t_h) <= 1e-6), None
    )
    if touch is None:
        return ""
    t = np.asarray(mj["t"])
    rows = (t >= t_h - 0.003) & (t <= t_h + 0.003)
    for name in touch.get("edges", ()):
        h = mj["edge_z"][rows, EDGE_NAMES.index(name)]
        if h.size and h.min() < TOUCH_M:
            down = int(
                np.sum(
                    mj["edge_z"][(t >= t_h - 0.003) & (t < rec["t_mujoco"]), EDGE_NAMES.index(name)]
                    <= 0
                )
            )
            how = (
                f"touches for {down} ms" if down else f"comes within {max(h.min(), 0) * 1e3:.2f} mm"
            )
            return (
                f"grazing touch: {name} lands at {t_h:.3f} s in the rigid model and stays down; "
                f"in MuJoCo it {how} and leaves"
            )
    return ""


def _slow_tilt_onset(mj: dict, k: int, e_now, before, after) -> str:
    """The *slow tilt onset* of :func:`miss_cause`, or ``""``: a flat foot (two edges
    ``before``) tilting onto one (``after``) whose measured ZMP stayed within ``ZMP_NEAR_M`` of
    that edge (world x in ``e_now``) for 5 ms or more of the rows before ``k``."""
    if len(before) != 2 or len(after) != 1:
        return ""
    dt = float(mj["t"][1] - mj["t"][0])
    zmp = mj["zmp"][max(k - int(round(validate.DOUBLE_SUPPORT_S / dt)), 0) : k]
    near = np.isfinite(zmp) & (np.abs(zmp - e_now[next(iter(after)), 0]) < ZMP_NEAR_M)
    if near.sum() * dt < 0.005:
        return ""
    return (
        f"slow tilt onset: the ZMP within {ZMP_NEAR_M * 1e3:g} mm of the edge for "
        f"{near.sum() * dt * 1e3:.0f} ms"
    )


def _bouncing_release(rec: dict, mj: dict, k_to: int, edge: int, traj, window: float) -> str:
    """The *bouncing release* of :func:`miss_cause`, or ``""``: an edge leaves MuJoCo's contact
    and MuJoCo's raw mode comes back to ``z_from`` within ``window`` (s) after row ``k_to`` (the
    edge bounces off the floor before it leaves for good) while the rigid normal force on
    ``edge`` is still positive at MuJoCo's first release (the rigid model then predicts the
    release late, or not in the window). The detail gives the returns and that force (N)."""
    t, z = np.asarray(mj["t"]), np.asarray(mj["z"])
    rows = z[k_to : int(np.searchsorted(t, t[k_to] + window))]
    returns = int(np.sum((rows[1:] == rec["z_from"]) & (rows[:-1] != rec["z_from"])))
    if not returns or len(traj.t) == 0:
        return ""
    row = _rigid_row(traj, rec["t_mujoco"])
    load = float(traj.lam[row][edge][1])
    if load <= 0.0:
        return ""
    back = np.flatnonzero(rows == rec["z_from"])
    span = (back[-1] + 1) * (t[1] - t[0]) * 1e3
    return (
        f"bouncing release: {EDGE_NAMES[edge]} bounces back {returns} times in {span:.0f} ms "
        f"in MuJoCo; the rigid edge still carries {load:.1f} N at its first release"
    )


def _light_edge(rec: dict, mj: dict, k_to: int, edge: int, traj, tolerance_ms: float) -> str:
    """The *slow tilt onset* of :func:`miss_cause` seen from the rigid side, or ``""``: where
    MuJoCo's ``edge`` leaves the floor (row ``k_to``, no deeper than ``INSIDE_M``) the rigid
    edge still carries a load, and at its rate over the last ``LOAD_RATE_S`` it would reach
    zero only later than ``tolerance_ms``: the rigid model predicts nothing within the
    tolerance (no transition in the window, or a later one; its own tilt onset is slow). Only
    for a foot that was flat (both its edges loaded in the rigid model). The detail gives that
    load (N), its share of the foot's load and its rate (N/ms)."""
    if not (rec["z_hybrid"] is None or rec["gap_ms"] > tolerance_ms) or len(traj.t) < 2:
        return ""
    t_h = np.asarray(traj.t)
    row = _rigid_row(traj, rec["t_mujoco"])
    prev = min(int(np.searchsorted(t_h, rec["t_mujoco"] - LOAD_RATE_S)), row)
    load = float(traj.lam[row][edge][1])
    other = float(traj.lam[row][edge ^ 1][1])  # the foot's other edge (indices in pairs)
    if load <= 0.0 or other <= 0.0 or mj["edge_z"][k_to, edge] < -INSIDE_M:
        return ""
    span = t_h[row] - t_h[prev]
    rate = (load - float(traj.lam[prev][edge][1])) / span if span > 0 else 0.0  # N/s
    if rate < 0 and load / -rate * 1e3 <= tolerance_ms:
        return ""
    trend = f"falling {-rate * 1e-3:.3f} N/ms" if rate < 0 else "not falling"
    return (
        f"slow tilt onset: MuJoCo's {EDGE_NAMES[edge]} leaves the floor where the rigid edge "
        f"still carries {load:.2f} N ({100 * load / (load + other):.0f} % of its foot's load), {trend}"
    )


def _bounce_back(rec: dict, mj: dict, k_to: int, leaving, traj, am, window: float) -> str:
    """The *bouncing release* of an edge the rigid model keeps, or ``""``: MuJoCo's leaving
    edge (one of ``leaving``) that the hybrid's predicted mode keeps in contact comes back into
    MuJoCo's contact within ``window`` (s) after row ``k_to``, having stayed within ``TOUCH_M``
    of the floor, while the rigid edge carries a load at MuJoCo's transition: MuJoCo's mode in
    between is a bounce of the soft contact. The detail gives how long the edge was off (ms),
    how high it rose (mm) and the rigid load (N)."""
    if rec["z_hybrid"] is None or rec["z_hybrid"] == rec["z_to"] or len(traj.t) == 0:
        return ""
    t, z = np.asarray(mj["t"]), np.asarray(mj["z"])
    end = int(np.searchsorted(t, t[k_to] + window))
    row = _rigid_row(traj, rec["t_mujoco"])
    kept = contact_edges(rec["z_hybrid"], am.edge_positions(mj["q"][k_to]))
    for j in sorted(set(leaving) & kept):
        load = float(traj.lam[row][j][1])
        back = next(
            (
                r
                for r in range(k_to, end)
                if j in contact_edges(int(z[r]), am.edge_positions(mj["q"][r]))
            ),
            None,
        )
        if back is None or load <= 0.0:
            continue
        rise = float(np.max(mj["edge_z"][k_to:back, j], initial=0.0))
        if rise < TOUCH_M:
            return (
                f"bouncing release: {EDGE_NAMES[j]} leaves MuJoCo's contact for "
                f"{(back - k_to) * (t[1] - t[0]) * 1e3:.0f} ms, at most {rise * 1e3:.2f} mm "
                f"above the floor, and comes back; the rigid edge stays down with {load:.1f} N"
            )
    return ""


def _rocking_impact(rec: dict, j: int, speed: float, released, before, after, e_now) -> str:
    """The *rocking impact* of :func:`miss_cause`, or ``""``: the rigid landing of ``j`` (at
    ``speed``, m/s) releases its foot's other edge, at once (one of ``released``) or within the
    filter's window (the hybrid's predicted mode has ``j`` and not it), where MuJoCo keeps both
    down (in ``after``; ``before``: the edges down before; ``e_now`` (4, 2): the edges' world
    (x, z))."""
    old = [r for r in released if r != j and r // 2 == j // 2 and r in after]
    if rec["z_hybrid"] is not None and not old:  # rocks over within the filter's window
        hyb = contact_edges(rec["z_hybrid"], e_now)
        old = [o for o in before & after if o // 2 == j // 2 and j in hyb and o not in hyb]
    if not old:
        return ""
    return (
        f"rocking impact: the rigid landing of {EDGE_NAMES[j]} at {speed:.2f} m/s releases "
        f"{EDGE_NAMES[old[0]]}, which MuJoCo keeps down"
    )


def _tipping_strike(rec: dict, ez, k: int, j: int, tipped, traj, speed: float, dt: float) -> str:
    """The *tipping strike* of :func:`miss_cause`, or ``""``: the other foot's ``j`` strikes
    the floor (at ``speed`` >= ``GRAZE_SPEED``, m/s) and in the same MuJoCo transition (from
    row ``k``) the stance foot tips off one edge (one of ``tipped``) onto its other, while in
    the restarted rigid run both its edges still carry a load at MuJoCo's transition: MuJoCo's
    strike, spread over its contact's touch, tips a foot that the rigid impulse leaves flat.
    The detail gives MuJoCo's touch (ms with ``j`` in the floor from row ``k``; rows ``dt`` s
    apart), the rigid edge's load (N) and its share of the foot's load."""
    if speed < GRAZE_SPEED or not tipped or len(traj.t) == 0:
        return ""
    row = _rigid_row(traj, rec["t_mujoco"])
    o = tipped[0]
    load, other = float(traj.lam[row][o][1]), float(traj.lam[row][o ^ 1][1])
    if load <= 0.0 or other <= 0.0:
        return ""
    off = np.flatnonzero(ez[k:, j] > 0.0)
    touch_ms = (int(off[0]) if off.size else len(ez) - k) * dt * 1e3
    return (
        f"tipping strike: {EDGE_NAMES[j]} strikes at {speed:.2f} m/s (in MuJoCo's floor for "
        f"{touch_ms:.0f} ms) and MuJoCo's stance foot tips off {EDGE_NAMES[o]}, where the rigid "
        f"edge still carries {load:.2f} N ({100 * load / (load + other):.0f} % of its foot's load)"
    )


def _near_simultaneous(ez, k: int, landing: list, before, dt: float) -> str:
    """The *near-simultaneous edges* of :func:`miss_cause`, or ``""``: two edges land in the one
    MuJoCo transition (row ``k``; the detail says how far apart), or another edge not down
    ``before`` is within ``NEAR_M`` of the first landing edge's height. ``ez`` (N, 4): the
    edges' heights per row, m; ``dt``: MuJoCo's row interval, s."""
    j = landing[0]
    if len(landing) > 1:
        down = [k + int(np.argmax(ez[k:, o] <= 0)) for o in landing[:2]]
        return (
            f"near-simultaneous edges: {EDGE_NAMES[landing[0]]} and "
            f"{EDGE_NAMES[landing[1]]} land {abs(down[1] - down[0]) * dt * 1e3:.0f} ms "
            "apart in MuJoCo"
        )
    near = [o for o in range(4) if o not in before and o != j and abs(ez[k, o] - ez[k, j]) < NEAR_M]
    if near:
        return (
            f"near-simultaneous edges: {EDGE_NAMES[j]} lands with {EDGE_NAMES[near[0]]} "
            f"within {NEAR_M * 1e3:g} mm of the floor"
        )
    return ""


def _let_go(rec: dict, ez, k_to: int, edge: int, after, e_now, speed: float) -> str:
    """The *soft-contact release* of a landing, or ``""``: MuJoCo's ``edge`` lands in the
    transition but is out of contact again in its new mode (row ``k_to``) while
    still deeper than ``INSIDE_M`` in the floor (``ez``: the edges' heights per row), where the
    rigid landing keeps it down (it is in contact in ``z_hybrid``): the soft contact returns the
    edge, the plastic rigid impact does not. ``speed``: the edge's landing speed, m/s."""
    if edge in after or rec["z_hybrid"] is None:
        return ""
    if edge not in contact_edges(rec["z_hybrid"], e_now) or ez[k_to, edge] >= -INSIDE_M:
        return ""
    return (
        f"soft-contact release: {EDGE_NAMES[edge]} lands at {speed:.2f} m/s and MuJoCo lets "
        f"it go {-ez[k_to, edge] * 1e3:.2f} mm inside the floor; the rigid landing keeps it down"
    )


def miss_cause(
    rec: dict, mj: dict, k_i: int, am, traj, *, window: float, tolerance_ms: float
) -> str:
    """A short cause of a missed prediction, ``"KIND: detail"`` (``CAUSES``), from the states.

    ``rec``: the transition record; ``mj``: MuJoCo's run (``validate.run_mujoco``); ``k_i``: the
    first row of the transition in it; ``traj``: the restarted hybrid run; ``window`` (s) and
    ``tolerance_ms``: the prediction window and the wider hit tolerance. Tested in this order:

    - *hybrid stopped*: the restarted run ended with an error;
    - *grazing touch* (early): the hybrid's transition is more than the tolerance early and
      begins with a rigid touchdown (it stays down) of an edge that MuJoCo only grazes then;
    - *soft-contact release*: an edge leaves MuJoCo's contact while still deeper than
      ``INSIDE_M`` in the floor (its force released by the soft contact, not by the motion);
    - *rocking impact* (:func:`_rocking_impact`): the rigid landing of an edge releases the
      foot's other edge, at once or within the filter's window (the foot rocks over onto it),
      where MuJoCo keeps both down;
    - *tipping strike* (:func:`_tipping_strike`): the other foot's edge strikes and MuJoCo's
      stance foot tips off one edge where the rigid foot stays flat with both edges loaded;
    - *grazing touch*: the rigid edge lands and leaves at one instant, or passes within
      ``TOUCH_M`` of the floor, or MuJoCo's edge arrives slower than ``GRAZE_SPEED``;
    - *near-simultaneous edges*: MuJoCo lands two edges in the one transition (the detail says
      how far apart), or another edge is within ``NEAR_M`` of the landing one's height;
    - *soft-contact release* of a landing (:func:`_let_go`), inside the floor;
    - *slow tilt onset*: a tilt from a flat foot whose ZMP stayed within ``ZMP_NEAR_M`` of the
      edge for 5 ms or more before it (the onset is decided by a fraction of a millimetre);
    - *bouncing release* (:func:`_bouncing_release`): MuJoCo's leaving edge bounces back
      before it leaves for good, while the rigid edge still carries a load;
    - *slow tilt onset* from the rigid side (:func:`_light_edge`), *bouncing release* of an
      edge the rigid model keeps (:func:`_bounce_back`);
    - else *no transition* (none in the window), *other mode*, or *timing* (the gap).
    """
    if traj.error:
        return f"hybrid stopped: {traj.error.split(':')[0]}"
    dt = float(mj["t"][1] - mj["t"][0])
    ez = mj["edge_z"]
    z = np.asarray(mj["z"])
    k = min(k_i, len(ez) - 1)
    # the filtered transition may begin with a merged short run (flicker, an exchange of
    # feet): the edges that land are read where it begins (k), those that leave where z_to
    # itself begins (k_to)
    later = np.flatnonzero(z[k:] == rec["z_to"])
    k_to = k + int(later[0]) if later.size else k
    e_now = am.edge_positions(mj["q"][k])
    before = contact_edges(rec["z_from"], am.edge_positions(mj["q"][max(k - 1, 0)]))
    after = contact_edges(rec["z_to"], am.edge_positions(mj["q"][k_to]))
    first = contact_edges(int(z[k]), e_now)
    leaving = sorted(before - after)
    landing = sorted((after | first) - before)
    early = _early_touch(rec, mj, traj, tolerance_ms)
    if early:
        return early
    if leaving and not landing:
        depth = float(np.min(ez[k_to, leaving]))
        if depth < -INSIDE_M:
            names = ", ".join(EDGE_NAMES[j] for j in leaving)
            return f"soft-contact release: {names} {-depth * 1e3:.2f} mm inside the floor"
    if landing:
        j = landing[0]
        v = abs(float(ez[max(k - 1, 0), j] - ez[max(k - 2, 0), j]) / dt)
        landed, released = _instant_releases(traj, j, e_now)
        rocking = _rocking_impact(rec, j, v, released, before, after, e_now)
        if rocking:
            return rocking
        tipped = [o for o in leaving if o // 2 != j // 2 and o ^ 1 in after]
        tip = _tipping_strike(rec, ez, k, j, tipped, traj, v, dt)
        if tip:
            return tip
        h_min = min((am.edge_positions(qq)[j, 1] for qq in traj.q), default=math.inf)
        if j in released or v < GRAZE_SPEED or (not landed and h_min < TOUCH_M):
            how = (
                "lands and leaves at once"
                if j in released
                else f"comes within {max(h_min, 0.0) * 1e3:.2f} mm"
            )
            return f"grazing touch: {EDGE_NAMES[j]} at {v:.3f} m/s, the rigid edge {how}"
        near = _near_simultaneous(ez, k, landing, before, dt)
        if near:
            return near
        let_go = _let_go(rec, ez, k_to, j, after, e_now, v)
        if let_go:
            return let_go
    if leaving and not landing:
        onset = (
            _slow_tilt_onset(mj, k, e_now, before, after)
            or (
                rec["z_hybrid"] in (None, rec["z_to"])
                and _bouncing_release(rec, mj, k_to, leaving[0], traj, window)
            )
            or _light_edge(rec, mj, k_to, leaving[0], traj, tolerance_ms)
            or _bounce_back(rec, mj, k_to, leaving, traj, am, window)
        )
        if onset:
            return onset
    if rec["z_hybrid"] is None:
        return "no transition: none predicted within the window"
    if rec["z_hybrid"] != rec["z_to"]:
        return f"other mode: the hybrid goes to {rec['z_hybrid']}"
    late = "late" if rec["gap_ms"] > 0 else "early"
    return f"timing: the hybrid {late} by {abs(rec['gap_ms']):.1f} ms"
