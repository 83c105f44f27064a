"""Options of the hybrid simulator: integrator, tolerances, Zeno rule, friction.

:class:`HybridOptions` is the typed set (frozen); ``HybridSimulator(am, **options)`` and
:func:`tiltbot_mj.hybrid.simulate` take its fields as keyword options. ``DEFAULT_OPTIONS`` is a
read-only mapping of the field names to their defaults, in field order.
"""

from __future__ import annotations

import dataclasses
import math
import types


@dataclasses.dataclass(frozen=True)
class HybridOptions:
    """The simulator's options (units in the comments)."""

    method: str = "DOP853"  # explicit Runge-Kutta of order 8 with dense output (RK45: ~1.4x
    # faster, differs by up to ~1e-11 rad in smooth runs, ~1e-9 in
    # chatter)
    rtol: float = 1e-10
    atol: float = 1e-11
    touch_slack: float = 1e-9  # m: offset of a touchdown surface for an edge that starts on
    # the ground
    force_slack: float = 1e-9  # N: offset of a force surface for a force that starts at 0
    touch_tol: float = 1e-8  # m: edges this close to the ground at a touchdown land together
    start_tol: float = 1e-6  # m: edges this close to the ground in q0 are in contact
    # (z0=None)
    zeno_dt: float = 2e-4  # s: impacts of one foot closer than this settle it flat;
    # impacts of the two feet closer than this settle in double
    # support
    release_vtol: float = 1e-9  # m/s: a released edge of the other foot may move down this fast
    # after an impact and still count as leaving the ground
    settle_force: float | None = None  # N: tilt threshold of a settled flat foot (None: 1e-3
    # of the weight)
    max_events: int = 5000
    fall_height: float = 0.0  # m: a fall is a clearance of the fall test (a point of the
    # model's FallGeometry minus its radius, a foot's top corner) at or below this
    mu: float | None = None  # Coulomb friction coefficient (None: infinite, contacts never
    # slide)
    slip: bool = True  # contacts slide when their sticking force reaches the cone
    # (False: friction always holds, as in the paper; exits of the
    # cone are then only reported in traj.warnings)
    stick_vtol: float = 1e-7  # m/s: a sliding contact this slow is tested for sticking

    @classmethod
    def from_kwargs(cls, **options) -> HybridOptions:
        """The options with ``options`` replacing defaults; TypeError naming the known
        options if one is unknown."""
        unknown = set(options) - set(DEFAULT_OPTIONS)
        if unknown:
            raise TypeError(
                f"unknown option(s) {', '.join(sorted(unknown))}; known: "
                f"{', '.join(DEFAULT_OPTIONS)}"
            )
        return cls(**options)

    @property
    def friction(self) -> float:
        """The friction coefficient as a number (``inf`` when ``mu`` is None)."""
        return math.inf if self.mu is None else float(self.mu)

    @property
    def slip_on(self) -> bool:
        """Contacts may slide: ``slip`` is set and ``mu`` is given."""
        return bool(self.slip) and self.mu is not None


DEFAULT_OPTIONS = types.MappingProxyType(
    {f.name: f.default for f in dataclasses.fields(HybridOptions)}
)
