"""The /offboard/status record, built from the controller step's outputs (offboard.kernels.OUTPUT).

The record is declared once, as the log's schema (`runlog.schemas.OFFBOARD_STATUS`: names, order,
shapes, meaning); `record(t_us, o, at)` (OUTPUT as floats) and `record_of(t_us, O)` (an OUTPUT
row object) are generated from that declaration and the OUTPUT record's fields, for
`OffboardCore` (each step) and `aerotool.inprocess.fastloop` (its rows). Every
status field but t_s, phase and law is the OUTPUT field of the same name.
"""

from __future__ import annotations

from aerotool.runlog.schemas import OFFBOARD_STATUS_FIELDS, OFFBOARD_STATUS_SHAPES

from . import kernels as KN

__all__ = ["record", "record_of", "FIELDS", "NAN"]

FIELDS = OFFBOARD_STATUS_FIELDS
NAN = float("nan")
"""The one NaN object in every status record (dict == then compares records by value)."""


def _source(rows: bool) -> str:
    """record (rows: OUTPUT as floats) or record_of (an OUTPUT row object, its fields by name)."""
    out = KN.OUTPUT
    if rows:
        lines = ["def record(t_us, o, at=0):",
                 '    """The status dict of OUTPUT values o (floats; OUTPUT\'s fields from index',
                 '    at) of the step that answered the sample at t_us."""']
    else:
        lines = ["def record_of(t_us, O):",
                 '    """The status dict of the OUTPUT row O (its fields by name) of the step that',
                 '    answered the sample at t_us."""']
    items = []
    for name in FIELDS:
        n = OFFBOARD_STATUS_SHAPES[name]
        if name == "t_s":
            items.append('"t_s": t_us * 1e-6')
            continue
        i = out.offset(name)

        def at(k, i=i, name=name, n=n):     # the k-th number of the field
            if rows:
                return f"o[at + {i + k}]"
            return f"O.{name}[{k}]" if n else f"O.{name}"
        if name in ("phase", "law"):
            table = "PHASE_NAMES" if name == "phase" else "LAW_NAMES"
            items.append(f'"{name}": {table}[int({at(0)})]')
            continue
        if name not in out.names or (out.dtype.fields[name][0].shape or (0,))[0] != n:
            raise ValueError(f"/offboard/status field {name}: no OUTPUT field of that shape")
        if n:
            lines += [f"    v{i}_{k} = {at(k)}" for k in range(n)]
            vals = ", ".join(f"v{i}_{k} if v{i}_{k} == v{i}_{k} else NAN" for k in range(n))
            items.append(f'"{name}": [{vals}]')
        else:
            lines.append(f"    v{i} = {at(0)}")
            items.append(f'"{name}": v{i} if v{i} == v{i} else NAN')
    lines.append("    return {" + ", ".join(items) + "}")
    return "\n".join(lines)


_ns = {"NAN": NAN, "PHASE_NAMES": KN.PHASE_NAMES, "LAW_NAMES": KN.LAW_NAMES}
exec(compile(_source(True), "<offboard.status.record>", "exec"), _ns)   # noqa: S102
exec(compile(_source(False), "<offboard.status.record_of>", "exec"), _ns)   # noqa: S102
record, record_of = _ns["record"], _ns["record_of"]
