"""The sweep file: parsing, the points it generates (grid or Latin hypercube) and the missions.

`load_sweep(path)` -> `Sweep`; `Sweep.tasks(mode)` -> a validated `Task` (mission TOML and
`run_id`) per (point, seed). The format: README "Sweeps" and docs/DEVNOTES.md "Sweeps"; every
problem is a one-line `UsageError` before anything flies. Pure apart from reading the two files.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from aerotool.errors import UsageError

TOP_KEYS = ("name", "base", "runs", "samples", "seed", "seeds", "time_limit_s", "axes", "set",
            "cases")
CASE_LABEL = "case"
"""runs = "cases": the column (and point key) holding each case's `name`."""
DEFAULT_TIME_LIMIT_S = 120.0
MAX_RUNS = 1_000_000
MODES = ("inprocess", "wire")


class SweepError(UsageError):
    """A bad sweep file: one line naming the file and the key."""


@dataclass(frozen=True)
class Axis:
    """One swept key. key: as written ("section.field" or "section.field.N")."""
    key: str
    section: str
    field: str
    index: int | None
    values: tuple = ()                     # a list axis (grid and random)
    lo: float | None = None                # a range axis
    hi: float | None = None
    steps: int | None = None
    integer: bool = False

    def grid_values(self) -> tuple:
        if self.values:
            return self.values
        if self.steps == 1:
            vals = [self.lo]
        else:
            vals = [self.lo + (self.hi - self.lo) * i / (self.steps - 1)
                    for i in range(self.steps)]
        return tuple(int(round(v)) for v in vals) if self.integer else tuple(vals)

    def sample(self, u: float):
        """The value at u in [0, 1) (the Latin hypercube's coordinate)."""
        if self.values:
            return self.values[min(int(u * len(self.values)), len(self.values) - 1)]
        v = self.lo + (self.hi - self.lo) * u
        return int(round(v)) if self.integer else v


@dataclass(frozen=True)
class Task:
    """One run: its id, the swept values, the seed and the mission as TOML text."""
    run_id: str
    index: int
    point: dict
    seed: int
    mission_text: str
    source: str
    mode: str = "inprocess"
    feasibility: str = "ok"

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Sweep:
    path: str
    text: str
    name: str
    base_path: str
    base_text: str
    runs: str
    samples: int | None
    lhs_seed: int
    seeds: tuple
    axes: tuple
    fixed: dict = field(default_factory=dict)
    time_limit_s: float = DEFAULT_TIME_LIMIT_S
    cases: tuple = ()                      # runs = "cases": ((name, {key: value}), ...)

    @property
    def case_keys(self) -> tuple:
        """The mission keys some case sets, in order of first appearance."""
        out: list = []
        for _, changes in self.cases:
            out += [k for k in changes if k not in out]
        return tuple(out)

    @property
    def keys(self) -> tuple:
        head = (CASE_LABEL, *self.case_keys) if self.runs == "cases" else ()
        return head + tuple(a.key for a in self.axes)

    def points(self) -> list[dict]:
        """The swept values of every point, in order (grid: the first axis varies slowest)."""
        if self.runs in ("grid", "cases"):
            keys = tuple(a.key for a in self.axes)
            grid = [dict(zip(keys, combo))
                    for combo in itertools.product(*(a.grid_values() for a in self.axes))]
            if self.runs == "grid":
                return grid
            ck = self.case_keys        # a key a case leaves alone: None (the base's value)
            return [{CASE_LABEL: name, **{k: changes.get(k) for k in ck}, **g}
                    for name, changes in self.cases for g in grid]
        import numpy as np

        rng = np.random.default_rng(self.lhs_seed)
        n = self.samples
        cols = []
        for a in self.axes:
            u = (rng.permutation(n) + rng.random(n)) / n
            cols.append([a.sample(float(x)) for x in u])
        return [dict(zip(self.keys, vals)) for vals in zip(*cols)]

    def definition(self) -> dict:
        """The sweep as the results file's metadata holds it (JSON-safe)."""
        return {"name": self.name, "path": self.path, "text": self.text,
                "base": self.base_path, "base_text": self.base_text, "runs": self.runs,
                "samples": self.samples, "seed": self.lhs_seed, "seeds": list(self.seeds),
                "axes": [{"key": a.key, "values": list(a.grid_values()) if self.runs == "grid"
                          or a.values else None, "from": a.lo, "to": a.hi, "steps": a.steps}
                         for a in self.axes],
                "set": self.fixed, "time_limit_s": self.time_limit_s,
                "cases": [{"name": n, **c} for n, c in self.cases]}

    def tasks(self, mode: str = "inprocess", check=None) -> list[Task]:
        """Every (point, seed) as a Task, each mission validated (module doc). check(mission,
        source): an extra check of each distinct mission (the runner's refusals)."""
        from aerotool.mission.feasibility import assess
        from aerotool.mission.model import MissionError, parse_mission

        base_data = tomllib.loads(self.base_text)
        base = parse_mission(self.base_text, self.base_path)
        out: list[Task] = []
        for i, point in enumerate(self.points()):
            where = ", ".join(f"{k} = {_show(v)}" for k, v in point.items())
            source = f"{self.path} ({where})"
            data = json.loads(json.dumps(base_data))          # a deep copy of plain values
            for k, v in {**self.fixed, **point}.items():
                if self.runs == "cases" and (k == CASE_LABEL or v is None):
                    continue               # the label, or a key this case leaves alone
                _assign(data, base, _split(k, self.path), v, f"{self.path}: {k!r}")
            text = dumps_toml(data)
            try:
                m = parse_mission(text, source)
            except MissionError as e:
                raise SweepError(str(e)) from None
            if check is not None:
                check(m, source)
            feas = verdict(assess(m))
            digest = _resolved(m)
            for seed in self.seeds:
                h = hashlib.sha256(f"{mode}\n{seed}\n{digest}".encode()).hexdigest()[:16]
                out.append(Task(h, i, point, int(seed), text, source, mode, feas))
        return out


def verdict(findings) -> str:
    """`aerotool check`'s verdict as the table's feasibility column: "impossible: KEYS: TEXT"
    (the first refusal), "risky: KEYS: TEXT | ..." (every warning), or "ok"."""
    bad = [f for f in findings if f.level == "impossible"]
    if bad:
        return f"impossible: {bad[0].keys}: {bad[0].text}"
    risky = [f for f in findings if f.level == "risky"]        # notes leave it "ok"
    if risky:
        return "risky: " + " | ".join(f"{f.keys}: {f.text}" for f in risky)
    return "ok"


def _show(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else json.dumps(v)


def _resolved(m) -> str:
    """Every resolved value of a mission, canonical (its text and path left out)."""
    d = {}
    for sec, names in _field_names(type(m)):
        obj = getattr(m, sec)
        d[sec] = {n: getattr(obj, n) for n in names}
    return json.dumps(d, sort_keys=True, default=list)


@functools.lru_cache(maxsize=None)
def _field_names(cls) -> tuple:
    return tuple((f.name, tuple(g.name for g in dataclasses.fields(f.type if isinstance(f.type, type)
                                                                    else type(f.default_factory())))
                  ) for f in dataclasses.fields(cls) if f.name not in ("text", "path", "derived"))


@functools.lru_cache(maxsize=4096)
def _split(key: str, path: str) -> tuple[str, str, int | None]:
    """("section", "field", index or None) of a dotted key; SweepError if no such key."""
    from aerotool.mission.model import mission_fields

    fields = mission_fields()
    parts = key.split(".")
    if len(parts) not in (2, 3):
        raise SweepError(f"{path}: {key!r}: expected a mission key \"section.key\" or "
                         f"\"section.key.N\" (a vector component)")
    section, name = parts[0], parts[1]
    if section not in fields:
        raise SweepError(f"{path}: {key!r}: unknown section [{section}]; expected one of "
                         f"{', '.join(fields)}")
    known = {k: d for k, d, _ in fields[section]}
    if name not in known:
        raise SweepError(f"{path}: {key!r}: [{section}] has no key {name!r}; expected one of "
                         f"{', '.join(known)}")
    index = None
    if len(parts) == 3:
        if not isinstance(known[name], tuple):
            raise SweepError(f"{path}: {key!r}: [{section}] {name} is not a vector: no "
                             f"component .{parts[2]}")
        if not parts[2].isdigit():
            raise SweepError(f"{path}: {key!r}: expected a component index 0, 1, 2, ... after "
                             f"{section}.{name}, got {parts[2]!r}")
        index = int(parts[2])
    return section, name, index


def _assign(data: dict, base, where: tuple, value, what: str) -> None:
    section, name, index = where
    sec = data.setdefault(section, {})
    if index is None:
        sec[name] = value
        return
    cur = sec.get(name)
    if cur is None:
        attr = "meta" if section == "mission" else section
        cur = getattr(getattr(base, attr), name)
    cur = list(cur)
    if index >= len(cur):
        raise SweepError(f"{what}: [{section}] {name} has {len(cur)} components "
                         f"(0..{len(cur) - 1})")
    cur[index] = value
    sec[name] = cur


# ---------------------------------------------------------------------------------------------
# TOML out (the mission dicts: tables of scalars and lists)

def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)                  # a TOML basic string is JSON's escaping
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"no TOML form for {v!r}")


def dumps_toml(data: dict) -> str:
    """A mission dict as TOML: [section] tables of key = value (what tomllib gave back)."""
    lines = []
    for k, v in data.items():
        if not isinstance(v, dict):
            lines.append(f"{json.dumps(k)} = {_toml_value(v)}")
    for sec, body in data.items():
        if isinstance(body, dict):
            lines.append(f"\n[{sec}]")
            for k, v in body.items():
                lines.append(f"{json.dumps(k)} = {_toml_value(v)}")
    return "\n".join(lines).lstrip("\n") + "\n"


# ---------------------------------------------------------------------------------------------
# reading the sweep file

def _packaged(name: str) -> Path:
    from aerotool import mission
    return Path(mission.__file__).resolve().parent / name


def _number(path, key, v, *, integer=False) -> Any:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and
                                                                  not isinstance(v, int)):
        raise SweepError(f"{path}: {key}: expected {'an integer' if integer else 'a number'}, "
                         f"got {v!r}")
    if not math.isfinite(v):
        raise SweepError(f"{path}: {key}: expected a finite number, got {v!r}")
    return v


def _axis(path: str, key: str, spec, runs: str) -> Axis:
    section, name, index = _split(key, path)
    where = f"[axes] {key!r}"
    if isinstance(spec, list):
        if not spec:
            raise SweepError(f"{path}: {where}: expected at least one value, got []")
        return Axis(key, section, name, index, values=tuple(spec))
    if not isinstance(spec, dict):
        raise SweepError(f"{path}: {where}: expected a list of values or a table "
                         f"{{from, to, steps}}, got {spec!r}")
    unknown = set(spec) - {"from", "to", "steps"}
    if unknown:
        raise SweepError(f"{path}: {where}: unknown key {sorted(unknown)[0]!r}; expected from, "
                         f"to, steps")
    for k in ("from", "to"):
        if k not in spec:
            raise SweepError(f"{path}: {where}: missing {k!r} (a table is "
                             f"{{from, to, steps}})")
    lo = _number(path, f"{where} from", spec["from"])
    hi = _number(path, f"{where} to", spec["to"])
    steps = spec.get("steps")
    if runs == "grid":
        if steps is None:
            raise SweepError(f"{path}: {where}: missing 'steps' (a grid needs the number of "
                             f"values)")
        steps = _number(path, f"{where} steps", steps, integer=True)
        if not 1 <= steps <= MAX_RUNS:
            raise SweepError(f"{path}: {where} steps: expected 1..{MAX_RUNS}, got {steps}")
    elif steps is not None:
        steps = _number(path, f"{where} steps", steps, integer=True)
    integer = isinstance(spec["from"], int) and isinstance(spec["to"], int)
    return Axis(key, section, name, index, lo=float(lo), hi=float(hi), steps=steps,
                integer=integer)


def _cases(path: str, spec, runs: str) -> tuple:
    """[[cases]] of runs = "cases": each a table of a `name` and mission keys set together."""
    if runs != "cases":
        if spec is not None:
            raise SweepError(f"{path}: [[cases]]: only for runs = \"cases\"")
        return ()
    if not isinstance(spec, list) or not spec:
        raise SweepError(f"{path}: [[cases]]: runs = \"cases\" needs at least one [[cases]] "
                         f"table (a name and the mission keys it sets)")
    out, names = [], set()
    for i, c in enumerate(spec):
        if not isinstance(c, dict):
            raise SweepError(f"{path}: [[cases]] #{i + 1}: expected a table, got {c!r}")
        name = c.get("name")
        if not isinstance(name, str) or not name or name in names:
            raise SweepError(f"{path}: [[cases]] #{i + 1}: expected a unique non-empty name, "
                             f"got {name!r}")
        names.add(name)
        changes = {k: v for k, v in c.items() if k != "name"}
        for k, v in changes.items():
            _split(k, path)
            if v is None:
                raise SweepError(f"{path}: [[cases]] {name!r}: {k!r}: expected a value")
        out.append((name, changes))
    return tuple(out)


def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file (module doc); SweepError (one line) on any problem."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SweepError(f"{p}: sweep file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise SweepError(f"{p}: cannot read the sweep file: {e}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SweepError(f"{p}: not valid TOML: {e}") from None
    for k in data:
        if k not in TOP_KEYS:
            raise SweepError(f"{p}: unknown key {k!r}; expected one of {', '.join(TOP_KEYS)}")
    if "base" not in data or not isinstance(data["base"], str):
        raise SweepError(f"{p}: base: expected the base mission file (a string), "
                         f"got {data.get('base')!r}")
    base = p.parent / data["base"]
    if not base.is_file():
        packaged = _packaged(data["base"])
        if not packaged.is_file():
            raise SweepError(f"{p}: base: mission file {data['base']!r} not found (next to the "
                             f"sweep file or among the packaged missions)")
        base = packaged
    from aerotool.mission.model import MissionError, load_mission

    try:
        base_m = load_mission(base)
    except MissionError as e:
        raise SweepError(f"{p}: base: {e}") from None
    runs = data.get("runs", "grid")
    if runs not in ("grid", "random", "cases"):
        raise SweepError(f"{p}: runs: expected \"grid\", \"random\" or \"cases\", got "
                         f"{runs!r}")
    samples = data.get("samples")
    if runs == "random":
        if samples is None:
            raise SweepError(f"{p}: samples: runs = \"random\" needs the number of points")
        samples = _number(p, "samples", samples, integer=True)
        if not 1 <= samples <= MAX_RUNS:
            raise SweepError(f"{p}: samples: expected 1..{MAX_RUNS}, got {samples}")
    elif samples is not None:
        raise SweepError(f"{p}: samples: only for runs = \"random\" (a grid's size is its axes')")
    lhs_seed = _number(p, "seed", data.get("seed", 0), integer=True)
    seeds = data.get("seeds", [base_m.sensors.seed])
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        if not 1 <= seeds <= MAX_RUNS:
            raise SweepError(f"{p}: seeds: expected a count 1..{MAX_RUNS} or a list, got {seeds}")
        seeds = list(range(1, seeds + 1))
    if not isinstance(seeds, list) or not seeds:
        raise SweepError(f"{p}: seeds: expected a non-empty list of integers >= 0 or a count, "
                         f"got {seeds!r}")
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, int) or s < 0 or s > 2**31 - 1:
            raise SweepError(f"{p}: seeds: expected integers 0..2^31-1, got {s!r}")
    if len(set(seeds)) != len(seeds):
        raise SweepError(f"{p}: seeds: expected distinct seeds, got {seeds}")
    limit = _number(p, "time_limit_s", data.get("time_limit_s", DEFAULT_TIME_LIMIT_S))
    if not limit > 0:
        raise SweepError(f"{p}: time_limit_s: expected seconds > 0, got {limit!r}")
    cases = _cases(str(p), data.get("cases"), runs)
    axes_t = data.get("axes", {} if runs == "cases" else None)
    if not isinstance(axes_t, dict) or (not axes_t and runs != "cases"):
        raise SweepError(f"{p}: [axes]: expected a table of at least one swept mission key")
    axes = tuple(_axis(str(p), k, v, "grid" if runs == "cases" else runs)
                 for k, v in axes_t.items())
    for k in axes_t:
        if any(k in c for _, c in cases):
            raise SweepError(f"{p}: [axes] {k!r}: also set by a case; keep it in one place")
    fixed = data.get("set", {})
    if not isinstance(fixed, dict):
        raise SweepError(f"{p}: [set]: expected a table of mission keys and values")
    for k in fixed:
        _split(k, str(p))
        if k in axes_t:
            raise SweepError(f"{p}: [set] {k!r}: also an axis; keep it in one place")
        if any(k in c for _, c in cases):
            raise SweepError(f"{p}: [set] {k!r}: also set by a case; keep it in one place")
    name = data.get("name", p.stem)
    if not isinstance(name, str) or not name:
        raise SweepError(f"{p}: name: expected a non-empty string, got {name!r}")
    sw = Sweep(str(p), text, name, str(base), base_m.text, runs, samples, lhs_seed,
               tuple(seeds), axes, dict(fixed), float(limit), cases)
    n = (samples if runs == "random" else math.prod(len(a.grid_values()) for a in axes)
         * (len(cases) if runs == "cases" else 1))
    if n * len(seeds) > MAX_RUNS:
        raise SweepError(f"{p}: [axes]: {n * len(seeds)} runs; expected at most {MAX_RUNS}")
    return sw
