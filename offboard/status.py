"""The /offboard/status record, built from the controller step's outputs (offboard.kernels.OUTPUT).

The record is declared once, as the log's schema (`wirelog.schemas.OFFBOARD_STATUS`: names, order,
shapes, meaning); `record(t_us, o, at)` is generated from that declaration and the OUTPUT
record's field offsets, for `OffboardCore` (each step) and `aerotool.fastloop` (its rows). Every
status field but t_s, phase and law is the OUTPUT field of the same name.
"""

from __future__ import annotations

from wirelog.schemas import OFFBOARD_STATUS_FIELDS, OFFBOARD_STATUS_SHAPES

from . import kernels as KN

__all__ = ["record", "FIELDS", "NAN"]

FIELDS = OFFBOARD_STATUS_FIELDS
NAN = float("nan")
"""The one NaN object in every status record (dict == then compares records by value)."""


def _source() -> str:
    out = KN.OUTPUT
    lines = ["def record(t_us, o, at=0):",
             '    """The status dict of OUTPUT values o (floats; OUTPUT\'s fields from index at)',
             '    of the step that answered the sample at t_us."""']
    items = []
    for name in FIELDS:
        n = OFFBOARD_STATUS_SHAPES[name]
        if name == "t_s":
            items.append('"t_s": t_us * 1e-6')
            continue
        i = out.offset(name)
        if name in ("phase", "law"):
            table = "PHASE_NAMES" if name == "phase" else "LAW_NAMES"
            items.append(f'"{name}": {table}[int(o[at + {i}])]')
            continue
        if name not in out.names or (out.dtype.fields[name][0].shape or (0,))[0] != n:
            raise ValueError(f"/offboard/status field {name}: no OUTPUT field of that shape")
        if n:
            lines += [f"    v{i}_{k} = o[at + {i + k}]" for k in range(n)]
            vals = ", ".join(f"v{i}_{k} if v{i}_{k} == v{i}_{k} else NAN" for k in range(n))
            items.append(f'"{name}": [{vals}]')
        else:
            lines.append(f"    v{i} = o[at + {i}]")
            items.append(f'"{name}": v{i} if v{i} == v{i} else NAN')
    lines.append("    return {" + ", ".join(items) + "}")
    return "\n".join(lines)


_ns = {"NAN": NAN, "PHASE_NAMES": KN.PHASE_NAMES, "LAW_NAMES": KN.LAW_NAMES}
exec(compile(_source(), "<offboard.status.record>", "exec"), _ns)   # noqa: S102
record = _ns["record"]
