"""Property-based tests over generated mission files (hypothesis).

Every valid file loads; every file with one invalid value is refused with one line that names the
file, the section and the key and says what was expected; from the command line that is exit 2 and
no traceback.
"""

import dataclasses
import io
import json
import math
from contextlib import redirect_stderr, redirect_stdout

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from aerotool.cli import main as cli_main
from aerotool.mission import model
from aerotool.mission.model import MissionError, parse_mission

SECTIONS = {name: cls for name, cls in model._SECTIONS.items()}
# fields that take part in cross-field rules; valid files keep them at their defaults
CROSS = {("plant", "physics_rate_hz"), ("plant", "control_rate_hz"), ("plant", "start"),
         ("plant", "start_position_ned_m"), ("controller", "force_b_n_s_m"),
         ("controller", "force_ki_1_s"), ("controller", "contact_on_n"),
         ("controller", "contact_off_n"), ("tool", "tip_offset_frd_m"), ("surface", "normal_ned"),
         ("task", "trajectory"), ("task", "trajectory_waypoints_q"), ("vehicle", "mass_kg"),
         ("vehicle", "landing_gear_height_m"), ("task", "phases"),
         ("simulator", "imu_rate_hz"), ("simulator", "mag_rate_hz"),
         ("simulator", "baro_rate_hz"), ("simulator", "gps_rate_hz"),
         ("simulator", "state_rate_hz"), ("simulator", "mocap_rate_hz")}


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(v)


def toml_text(doc: dict) -> str:
    out = []
    for sec, kv in doc.items():
        out.append(f"[{sec}]")
        out.extend(f"{k} = {toml_value(v)}" for k, v in kv.items())
    return "\n".join(out) + "\n"


def _bounds(meta):
    lo, hi = meta["lo"], meta["hi"]
    lo = -1e6 if lo is None else lo
    hi = 1e6 if hi is None else hi
    return lo, hi


def valid_value(f: dataclasses.Field):
    meta, d = f.metadata, f.default
    if isinstance(d, bool):
        return st.booleans()
    if isinstance(d, int):
        lo, hi = _bounds(meta)
        return st.integers(int(math.ceil(lo)) + (1 if meta["lo_open"] else 0),
                           int(math.floor(min(hi, 10**6))))
    if isinstance(d, float):
        lo, hi = _bounds(meta)
        return st.floats(lo, hi, exclude_min=meta["lo_open"], exclude_max=meta["hi_open"],
                         allow_nan=False, allow_infinity=False)
    if isinstance(d, str):
        if meta["choices"]:
            return st.sampled_from(meta["choices"])
        if f.name == "signing_key_file":
            return st.just("")
        if f.name == "name":          # names the log file: a plain file-name part
            return st.from_regex(r"[A-Za-z0-9_][A-Za-z0-9 ._-]{0,30}", fullmatch=True)
        return st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126,
                                              exclude_characters='"\\'), max_size=20)
    if isinstance(d, tuple) and meta["length"]:
        lo, hi = _bounds(meta)
        x = st.floats(lo, hi, exclude_min=meta["lo_open"], exclude_max=meta["hi_open"],
                      allow_nan=False, allow_infinity=False)
        return st.lists(x, min_size=meta["length"], max_size=meta["length"])
    return None


def _fields(sec):
    return [f for f in dataclasses.fields(SECTIONS[sec])
            if (sec, f.name) not in CROSS and valid_value(f) is not None]


@st.composite
def valid_doc(draw):
    doc = {}
    for sec in draw(st.lists(st.sampled_from(sorted(SECTIONS)), unique=True, max_size=6)):
        fields = _fields(sec)
        if not fields:
            doc[sec] = {}
            continue
        chosen = draw(st.lists(st.sampled_from(fields), unique_by=lambda f: f.name,
                               max_size=min(4, len(fields))))
        doc[sec] = {f.name: draw(valid_value(f)) for f in chosen}
    return doc


def invalid_value(f: dataclasses.Field):
    """Values of the wrong type, length, range or choice for field f."""
    meta, d = f.metadata, f.default
    bad = [st.just([1, 2, 3, 4, 5]) if not isinstance(d, tuple) else st.just("text")]
    if isinstance(d, (int, float)) and not isinstance(d, bool):
        bad.append(st.just("3"))
        bad.append(st.just(True))
        if meta["lo"] is not None:
            bad.append(st.just(meta["lo"] - 1.0 if isinstance(d, float) else int(meta["lo"]) - 1))
        if meta["hi"] is not None:
            bad.append(st.just(meta["hi"] + 1.0 if isinstance(d, float) else int(meta["hi"]) + 1))
        if isinstance(d, float):
            bad.append(st.sampled_from([math.nan, math.inf, 1e308, -1e7]))
        if isinstance(d, int):
            bad.append(st.just(2.5))
    if isinstance(d, str):
        bad.append(st.just(12))
        bad.append(st.just("x" * (model.MAX_STRING_CHARS + 1)))
        if f.name == "name":
            bad.append(st.sampled_from(["../escaped", "a/b", "..", ".hidden", "", "a\\b",
                                        "tab\there", "n" * (model.MAX_NAME_CHARS + 1)]))
        if meta["choices"]:
            bad.append(st.just("definitely-not-a-choice"))
    if isinstance(d, tuple) and meta["length"]:
        bad.append(st.just([0.0] * (meta["length"] + 1)))
        bad.append(st.just(["x"] * meta["length"]))
        bad.append(st.just([1e308] * meta["length"]))
    return st.one_of(bad)


@st.composite
def invalid_doc(draw):
    """A valid document with one mistake; returns (doc, section, key or None)."""
    doc = draw(valid_doc())
    kind = draw(st.sampled_from(["value", "unknown_key", "unknown_section"]))
    if kind == "unknown_section":
        doc["bogus_section"] = {"x": 1}
        return doc, "bogus_section", None
    sec = draw(st.sampled_from(sorted(SECTIONS)))
    doc.setdefault(sec, {})
    if kind == "unknown_key":
        key = draw(st.sampled_from(["colour", "mass", "speedd", "max_thrust"]))
        doc[sec][key] = 1.0
        return doc, sec, key
    f = draw(st.sampled_from([f for f in dataclasses.fields(SECTIONS[sec])
                              if f.name != "trajectory_waypoints_q"]))
    doc[sec][f.name] = draw(invalid_value(f))
    return doc, sec, f.name


SETTINGS = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(valid_doc())
def test_every_valid_mission_loads(doc):
    m = parse_mission(toml_text(doc), "gen.toml")
    for sec, kv in doc.items():
        section = getattr(m, "meta" if sec == "mission" else sec)
        for k, v in kv.items():
            got = getattr(section, k)
            assert (list(got) if isinstance(got, tuple) else got) == v


@SETTINGS
@given(invalid_doc())
def test_every_invalid_mission_is_one_line_naming_file_and_key(case):
    doc, sec, key = case
    with pytest.raises(MissionError) as e:
        parse_mission(toml_text(doc), "gen.toml")
    msg = str(e.value)
    assert msg.startswith("gen.toml: ")
    assert "\n" not in msg
    assert f"[{sec}]" in msg
    if key is not None:
        assert key in msg
    assert "expected" in msg


@settings(max_examples=25, deadline=None)
@given(invalid_doc())
def test_the_command_line_turns_them_into_exit_2_without_traceback(tmp_path_factory, case):
    doc, sec, key = case
    path = tmp_path_factory.mktemp("m") / "bad.toml"
    path.write_text(toml_text(doc))
    err, out = io.StringIO(), io.StringIO()
    with redirect_stderr(err), redirect_stdout(out):
        code = cli_main(["check", str(path)])
    assert code == 2
    lines = err.getvalue().strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and "Traceback" not in err.getvalue()
    assert out.getvalue() == ""
