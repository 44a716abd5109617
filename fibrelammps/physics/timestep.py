"""Time step from the stability and accuracy limits of the explicit overdamped update."""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class TimestepPlan:
    """The limits (s) that set the time step and which one is smallest."""

    limits: dict = field(default_factory=dict)  # name -> seconds
    safety: float = 0.5
    dt: float = 0.0
    user_dt: float | None = None
    warnings: list = field(default_factory=list)
    explicit_limits: dict = field(default_factory=dict)  # not binding (implicit step), s

    @property
    def limiting(self) -> str:
        if not self.limits:  # e.g. the implicit step at rest: nothing limits it
            return "user" if self.user_dt is not None else "none"
        return min(self.limits, key=self.limits.get)

    @property
    def stability_limit(self) -> float:
        return min((v for k, v in self.limits.items() if not k.startswith("accuracy")), default=math.inf)


def plan_timestep(limits: dict, safety: float, user_dt: float | None = None) -> TimestepPlan:
    """Choose dt = safety * min(limits) unless the user set one (then warn if it exceeds a limit).

    Parameters
    ----------
    limits : dict
        name -> limit in s. Names starting with ``accuracy`` are accuracy limits,
        the rest stability limits of the explicit scheme.
    safety : float
        Fraction of the smallest limit used.
    user_dt : float, optional
        A time step the user set, s.
    """
    limits = {k: v for k, v in limits.items() if v is not None and math.isfinite(v) and v > 0}
    plan = TimestepPlan(limits=limits, safety=safety, user_dt=user_dt)
    auto = safety * min(limits.values()) if limits else 1e-5
    if user_dt is None:
        plan.dt = auto
    else:
        plan.dt = user_dt
        for name, lim in sorted(limits.items(), key=lambda kv: kv[1]):
            if user_dt > lim:
                kind = "accuracy" if name.startswith("accuracy") else "stability"
                plan.warnings.append(
                    f"run.timestep = {user_dt:.3g} s exceeds the {kind} limit '{name}' = {lim:.3g} s"
                    f" (auto would use {auto:.3g} s)"
                )
    return plan
