"""The plant's own watchdog (pure: no I/O, no clock), so a plant never runs on forever (issue 14).

`run_limit_us(mission)` (max_duration_s + RUN_LIMIT_TAIL_S) and `check(...)`, a divergence check
on the true state (NED / FRD); the limits and why: docs/DEVNOTES.md "Hard edges".
"""

from __future__ import annotations

import math

__all__ = ["MAX_POSITION_M", "MAX_SPEED_M_S", "MAX_RATE_RAD_S", "RUN_LIMIT_TAIL_S",
           "EVENT_NAME", "run_limit_us", "check"]

MAX_POSITION_M = 1e5
"""|pos| (world NED, from the origin) beyond this is divergence, m."""
MAX_SPEED_M_S = 1e3
"""|vel| (world NED) beyond this is divergence, m/s."""
MAX_RATE_RAD_S = 1e3
"""|omega| (body FRD) beyond this is divergence, rad/s."""
RUN_LIMIT_TAIL_S = 10.0
"""The plant's run limit is the mission's max_duration_s plus this, simulated s."""
EVENT_NAME = "watchdog"

_P2, _V2, _W2 = MAX_POSITION_M ** 2, MAX_SPEED_M_S ** 2, MAX_RATE_RAD_S ** 2


def run_limit_us(mission) -> int:
    """The plant's simulated-time run limit for `mission`, us."""
    return int(round((mission.run.max_duration_s + RUN_LIMIT_TAIL_S) * 1e6))


def check(t_us: int, pos, vel, omega, limit_us: int) -> tuple[str, str] | None:
    """None while the state is sane and t_us <= limit_us, else (EVENT_NAME, one-line text).

    pos NED m, vel NED m/s, omega FRD rad/s (3 floats each); t_us simulated time, us."""
    p2 = pos[0] * pos[0] + pos[1] * pos[1] + pos[2] * pos[2]
    v2 = vel[0] * vel[0] + vel[1] * vel[1] + vel[2] * vel[2]
    w2 = omega[0] * omega[0] + omega[1] * omega[1] + omega[2] * omega[2]
    # `not (x <= limit)` is also true for NaN (an infinity squared stays infinite)
    if p2 <= _P2 and v2 <= _V2 and w2 <= _W2:
        if t_us <= limit_us:
            return None
        return EVENT_NAME, (f"run limit: simulated time {t_us * 1e-6:.3f} s passed the plant's "
                            f"limit of {limit_us * 1e-6:g} s ([run] max_duration_s + "
                            f"{RUN_LIMIT_TAIL_S:g} s)")
    t_s = t_us * 1e-6
    for label, sq, limit, unit in (("|vel|", v2, MAX_SPEED_M_S, "m/s"),
                                   ("|omega|", w2, MAX_RATE_RAD_S, "rad/s"),
                                   ("|pos|", p2, MAX_POSITION_M, "m")):
        if not sq <= limit * limit:
            value = math.sqrt(sq) if sq == sq else math.nan
            return EVENT_NAME, (f"diverged: {label} = {value:.3g} {unit} > {limit:g} {unit} at "
                                f"t = {t_s:.3f} s (physics left reality: check the mission's "
                                f"vehicle and contact values)")
    raise AssertionError("unreachable")  # pragma: no cover
