"""The seeded link-fault model (wirelog.faults), on simulated time."""

from dataclasses import dataclass

import pytest

from wirelog.faults import LinkFaults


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
