"""Link faults: the seeded model (wire.faults) on simulated time, and the plant endpoint that
puts it on the plant <-> offboard link, flown through the real processes (`aerotool fly`)."""

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from paper_loop import paper_loop_text
from aerotool.wire.faults import LinkFaults, LinkShell
from aerotool.runlog.log import read_log


@dataclass
class Cfg:
    loss_fraction: float = 0.0
    latency_s: float = 0.0
    jitter_s: float = 0.0
    duplicate_fraction: float = 0.0
    reorder_fraction: float = 0.0
    seed: int = 7


def run(cfg, n=20000, period_us=4000, stream="up"):
    lf = LinkFaults(cfg, stream)
    got = []
    for k in range(n):
        t = k * period_us
        lf.send(t, k.to_bytes(4, "little"))
        for d in lf.due(t):
            got.append((t, int.from_bytes(d, "little")))
    for d in lf.due(10**15):
        got.append((10**15, int.from_bytes(d, "little")))
    return lf, got


def test_perfect_link_delivers_everything_at_once_in_order():
    lf, got = run(Cfg(), n=1000)
    assert not lf.active
    assert [k for _, k in got] == list(range(1000))
    assert all(t == k * 4000 for t, k in got)


def test_loss_fraction_is_honoured_and_seeded():
    lf, got = run(Cfg(loss_fraction=0.2))
    assert abs(lf.stats["lost"] / 20000 - 0.2) < 0.015
    assert len(got) == 20000 - lf.stats["lost"]
    _, again = run(Cfg(loss_fraction=0.2))
    assert again == got                                     # same seed, same fate
    _, other = run(Cfg(loss_fraction=0.2, seed=8))
    assert other != got


def test_latency_and_jitter_bound_the_delivery_time():
    lf, got = run(Cfg(latency_s=0.02, jitter_s=0.01))
    delays = [t - k * 4000 for t, k in got if t < 10**15]   # not the final flush
    # delivered at the first step at or after send + latency + U(0, jitter): within one period
    assert min(delays) >= 20000 and max(delays) <= 30000 + 4000
    assert len(set(delays)) > 2


def test_duplicates_and_reorders_happen_at_their_rates():
    lf, got = run(Cfg(duplicate_fraction=0.05, reorder_fraction=0.05))
    ks = [k for _, k in got]
    assert abs(lf.stats["duplicated"] / 20000 - 0.05) < 0.01
    assert abs(lf.stats["reordered"] / 20000 - 0.05) < 0.01
    assert len(ks) - len(set(ks)) == lf.stats["duplicated"]
    swaps = sum(1 for a, b in zip(ks, ks[1:]) if b < a)
    assert swaps >= lf.stats["reordered"] * 0.9
    assert set(ks) == set(range(20000))                    # nothing lost without loss


def test_directions_have_independent_streams():
    _, up = run(Cfg(loss_fraction=0.3), stream="up")
    _, down = run(Cfg(loss_fraction=0.3), stream="down")
    assert up != down


def test_the_shell_awaits_new_samples_files_answers_at_delivery_and_defers_commands():
    """LinkShell (the endpoint's and the in-process runner's rules) under PX4's loop, 6 ms each
    way, 10 ms periods: the sample sent at 0 arrives at 6 ms and is awaited; its answer leaves
    then and arrives at 12 ms, inside the next period: its setpoint acts then, its command
    waits for the period after; an older sample delivered later is not awaited."""
    sh = LinkShell(Cfg(latency_s=0.006), intra_period=True)
    assert sh.active and sh.window(0, 10_000, True, 0) == (0, 9_999)
    assert sh.window(0, 10_000, False, 1_234) == (1_234, 1_234)        # real time: now
    sh.send_down(0, "bundle 0", 0)
    assert sh.deliver_down(9_999, True) == [(6_000, ("bundle 0", 0))]
    assert sh.awaiting == {0} and sh.delivered_at == {0: 6_000}
    assert sh.file_up(0, (None, ["sp", "cmd"]), [0], True)               # the last awaited
    assert not sh.awaiting
    assert sh.deliver_up(0, 10_000, lambda it: it == "sp") == []
    assert sh.deliver_up(10_000, 10_000, lambda it: it == "sp") == [
        (12_000, None, ["sp", "cmd"], ["sp"])]
    assert sh.deliver_up(20_000, 10_000, lambda it: it == "sp") == [
        (20_000, None, ["cmd"], ["cmd"])]
    sh.send_down(20_000, "bundle 20", 20_000)
    sh.send_down(20_000, "bundle 10 (late)", 10_000)
    assert [d for _t, (d, _o) in sh.deliver_down(29_999, True)] == ["bundle 20",
                                                                     "bundle 10 (late)"]
    assert sh.awaiting == {20}
    paper = LinkShell(Cfg(latency_s=0.006), intra_period=False)        # at the control steps
    assert paper.window(10_000, 4_000, True, 10_000) == (10_000, 10_000)


# ---------------------------------------------------------------- through the real processes

CLI = [sys.executable, "-m", "aerotool.cli"]
WALL = Path(__file__).resolve().parents[2] / "mission" / "wall.toml"
CRASH_EVENTS = ("collision", "hard_landing")


def _mission(tmp_path, name, link: str, edit=lambda text: text) -> Path:
    """The default mission (wall.toml has no [link] section) with a [link] section added."""
    # these tests fly the paper's rate loop (delivery resolved to its control steps); PX4's loop
    # with latency inside the period: tests/sitl_plant/test_latency.py, docs/px4_control.md section 4
    text = paper_loop_text(edit(WALL.read_text())).replace('name = "wall"', f'name = "{name}"')
    p = tmp_path / f"{name}.toml"
    p.write_text(text + "\n[link]\n" + link + "\n")
    return p


def _fly(tmp_path, mission, log_name):
    log = tmp_path / log_name
    r = subprocess.run(CLI + ["fly", str(mission), "--log", str(log), "--quiet"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode in (0, 1), r.stderr
    assert "Traceback" not in r.stderr
    return r, log


def _events(log):
    return [(m.t_ns, m.message["name"], m.message["message"])
            for m in read_log(log, topics=["/events"])]


def _counters(log, topic):
    return [m.message for m in read_log(log, topics=[topic])][-1]


@pytest.fixture(scope="module")
def lossy(tmp_path_factory):
    """The default mission with 20 % loss and 20 ms latency each way."""
    tmp = tmp_path_factory.mktemp("lossy")
    m = _mission(tmp, "lossy", "loss_fraction = 0.2\nlatency_s = 0.02")
    return [_fly(tmp, m, "lossy.mcap")]


def _completes_or_holds_safely(r, log):
    """The issue's bar: the run completes, or it aborts into Hold without a crash; either way
    the log says which (the outcome event) and why (its text)."""
    ev = _events(log)
    outcome = [t for _, n, t in ev if n == "outcome"]
    assert len(outcome) == 1
    assert not any(n in CRASH_EVENTS for _, n, _ in ev), ev
    if outcome[0] == "completed":
        assert r.returncode == 0
    else:
        assert r.returncode == 1 and outcome[0].startswith("aborted: ")
        t_abort = next(t for t, n, _ in ev if n == "outcome")
        assert any(n == "mode" and "Hold" in x and t >= t_abort for t, n, x in ev)
    return outcome[0]


@pytest.mark.flight
def test_without_latency_compensation_the_same_link_ends_in_a_safe_hold(tmp_path):
    """The paper's laws fed 40 ms old samples: the internal dynamics grow in contact, the
    monitor aborts at 45 deg and the Hold recovers (at the old 70 deg it hard-landed)."""
    m = _mission(tmp_path, "lossy_raw", "loss_fraction = 0.2\nlatency_s = 0.02",
                 lambda t: t.replace("[controller]\n",
                                     "[controller]\nlatency_compensation = false\n"))
    r, log = _fly(tmp_path, m, "raw.mcap")
    outcome = _completes_or_holds_safely(r, log)
    assert outcome.startswith("aborted: internal dynamics")
    truth = [m.message for m in read_log(log, topics=["/truth"])]
    assert sum(x * x for x in truth[-1]["velocity_ned_m_s"]) ** 0.5 < 1.0


@pytest.mark.flight
def test_default_mission_with_20_percent_loss_and_20_ms_latency_completes_or_holds_safely(lossy):
    r, log = lossy[0]
    assert _completes_or_holds_safely(r, log) == "completed"     # with the compensation
    ev = _events(log)
    names = [n for _, n, _ in ev]
    assert "link_faults" in names                    # the log says the link was faulty, how
    text = next(t for _, n, t in ev if n == "link_faults")
    assert "loss 20%" in text and "latency 20 ms" in text
    # both directions really were faulty, at the asked rate
    c = _counters(log, "/plant/counters")
    for d in ("up", "down"):
        assert c[f"link_{d}_sent"] > 2000      # 100 Hz for > 25 s
        assert 0.17 < c[f"link_{d}_lost"] / c[f"link_{d}_sent"] < 0.23
    oc = _counters(log, "/offboard/counters")
    assert oc["timesync_answers"] > 50               # the latency was measured (4 Hz) ...
    rv = subprocess.run(CLI + ["review", str(log), "--json"], capture_output=True, text=True,
                        timeout=120)
    lk = json.loads(rv.stdout)["link"]
    assert 17 < lk["up"]["lost_pct"] < 23 and 17 < lk["down"]["lost_pct"] < 23
    assert lk["compensated_ms"] == 40.0


def test_latency_compensation_sees_the_round_trip(lossy):
    """... as 40 ms (both ways): the controller's own times run 40 ms ahead of the samples."""
    _, log = lossy[0]
    st = [(m.t_ns, m.message["t_s"]) for m in read_log(log, topics=["/offboard/status"])]
    leads = sorted(round(t_s * 1e6 - t_ns / 1e3) for t_ns, t_s in st[len(st) // 2:])
    assert leads[len(leads) // 2] == 40_000


@pytest.mark.flight
def test_lockstep_with_every_link_fault_is_deterministic(tmp_path):
    """Loss, latency, jitter (reordering by itself: up to 2.5 periods), duplicates and swaps:
    flown twice, the same /truth; the run completes without a lockstep fallback."""
    m = _mission(tmp_path, "allfaults", "loss_fraction = 0.1\nlatency_s = 0.01\n"
                 "jitter_s = 0.01\nduplicate_fraction = 0.05\nreorder_fraction = 0.05",
                 lambda t: t.replace("force_duration_s = 12.0", "force_duration_s = 4.0"))
    # the two runs side by side (lockstep: the same /truth whatever the load; half the time)
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(2) as pool:
        runs = list(pool.map(lambda k: _fly(tmp_path, m, f"all{k}.mcap"), range(2)))
    for r, log in runs:
        assert _completes_or_holds_safely(r, log) == "completed"
    truths = [[(x.t_ns, x.message) for x in read_log(log, topics=["/truth"])] for _, log in runs]
    assert len(truths[0]) > 2000                  # 100 Hz for > 25 s
    assert truths[0] == truths[1]
    c = _counters(runs[0][1], "/plant/counters")
    assert c["lockstep_fallbacks"] == 0
    assert c["link_up_duplicated"] > 50 and c["link_down_reordered"] > 50
    assert _counters(runs[0][1], "/offboard/counters")["stale_telemetry"] > 100


@pytest.mark.flight
def test_an_abort_over_a_lossy_link_reaches_hold_and_the_log_says_why(tmp_path):
    """An approach that cannot make it in time (0.3 m in 0.5 s) aborts in free flight; the
    abort's Hold request must cross a link losing 30 % each way; the vehicle then holds."""
    m = _mission(tmp_path, "nowall", "loss_fraction = 0.3\nlatency_s = 0.02",
                 lambda t: t.replace("[task]\n", "[task]\napproach_timeout_s = 0.5\n"))
    r, log = _fly(tmp_path, m, "nowall.mcap")
    assert r.returncode == 1
    ev = _events(log)
    outcome = [t for _, n, t in ev if n == "outcome"]
    assert len(outcome) == 1 and "no contact within approach_timeout_s" in outcome[0]
    # `aerotool fly` says it in one line (not once per process)
    assert [ln for ln in r.stderr.splitlines()                 # (the feasibility pass's
            if ln.strip() and ": warning: " not in ln          # warnings and notes come
            and ": note: " not in ln] == [                     # before flying)
        f"aerotool fly: mission {outcome[0]}"]
    t_abort = next(t for t, n, _ in ev if n == "outcome")
    holds = [t for t, n, x in ev if n == "mode" and "Hold" in x and t >= t_abort]
    assert holds, ev
    assert not any(n in CRASH_EVENTS for _, n, _ in ev)
    truth = [m.message for m in read_log(log, topics=["/truth"])]
    t_end = truth[-1]["t_s"]
    assert t_end * 1e9 - holds[0] >= 1.5e9                # the log goes on in Hold ...
    v = truth[-1]["velocity_ned_m_s"]
    assert sum(x * x for x in v) ** 0.5 < 0.5             # ... and the vehicle is holding


@pytest.mark.flight
def test_real_time_with_link_faults(tmp_path):
    """The same faults on the wall clock (`aerotool fly --realtime`): delivery on the plant's
    simulated time still, the latency measured and compensated, the run safe."""
    m = _mission(tmp_path, "lossy_rt", "loss_fraction = 0.2\nlatency_s = 0.02",
                 lambda t: t.replace("force_duration_s = 12.0", "force_duration_s = 2.0"))
    log = tmp_path / "rt.mcap"
    r = subprocess.run(CLI + ["fly", str(m), "--log", str(log), "--quiet", "--realtime",
                              "--speed", "4"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300)
    assert "Traceback" not in r.stderr
    _completes_or_holds_safely(r, log)
    c = _counters(log, "/plant/counters")
    assert 0.15 < c["link_down_lost"] / c["link_down_sent"] < 0.25
    rv = json.loads(subprocess.run(CLI + ["review", str(log), "--json"], capture_output=True,
                                   text=True, timeout=120).stdout)
    # 20 ms each way, plus up to two 4 ms periods of the controller's own time at speed 4 on a
    # loaded machine (real time: the wall clock is in it)
    assert rv["link"]["compensated_ms"] in (40.0, 44.0, 48.0)
