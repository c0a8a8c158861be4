"""The delay line: exact release times, order, loss rate, determinism, counts; LinkConfig validation."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from services.common.bus import LinkConfig
from services.common.config import ConfigError
from services.common.delay import DelayLine, line_capacity, loss_draw

MS = 1_000_000


def test_release_is_arrival_plus_delay_exactly():
    line = DelayLine(LinkConfig(delay_ms=50.0))
    for i, t in enumerate([0, 3, 1_000_000, 1_000_001]):
        assert line.push(t, i)
    assert line.next_release_ns() == 50 * MS
    assert line.pop_due(50 * MS - 1) == []
    assert line.pop_due(50 * MS) == [0]
    assert line.next_release_ns() == 50 * MS + 3
    assert line.pop_due(51 * MS) == [1, 2]
    assert line.next_release_ns() == 51 * MS + 1
    assert line.pop_due(51 * MS + 1) == [3]
    assert line.next_release_ns() is None and len(line) == 0


def test_release_times_exact_with_timed_pop():
    line = DelayLine(LinkConfig(delay_ms=0.5))
    arrivals = [10, 20, 20, 1_000]
    for t in arrivals:
        line.push(t, t)
    got = line.pop_due_timed(10**9)
    assert [r for r, _ in got] == [t + 500_000 for t in arrivals]
    assert [x for _, x in got] == arrivals


def test_zero_delay_releases_at_arrival_through_the_same_path():
    line = DelayLine(LinkConfig())
    assert line.push(123, "a")
    assert line.next_release_ns() == 123
    assert line.pop_due(122) == []
    assert line.pop_due(123) == ["a"]


def test_release_is_arrival_plus_delay_plus_the_drawn_jitter_exactly():
    """release = max(recv + delay + j, previous release), j the line's seeded uniform draw, to the ns."""
    cfg = LinkConfig(delay_ms=20.0, jitter_ms=5.0, seed=11)
    line = DelayLine(cfg)
    arrivals = [int(t) for t in np.cumsum(np.random.default_rng(0).integers(0, 3 * MS, 3000))]
    for i, t in enumerate(arrivals):
        assert line.push(t, i)
    draws = np.rint(np.random.default_rng(11).uniform(-5 * MS, 5 * MS, 3 * 1024)).astype(np.int64)
    expected, last = [], None
    for t, j in zip(arrivals, draws):
        release = t + 20 * MS + int(j)
        last = release if last is None else max(release, last)
        expected.append(last)
    got = line.pop_due_timed(10**15)
    assert [r for r, _ in got] == expected and [x for _, x in got] == list(range(3000))


def test_jitter_is_uniform_around_the_delay_when_samples_are_sparse():
    from scipy import stats
    line = DelayLine(LinkConfig(delay_ms=20.0, jitter_ms=5.0, seed=3))
    arrivals = np.arange(4000) * 100 * MS  # 10 Hz: spacing >> jitter band, nothing is held back
    for i, t in enumerate(arrivals):
        line.push(int(t), i)
    got = line.pop_due_timed(10**15)
    d = (np.array([r for r, _ in got]) - arrivals) / MS
    assert d.min() >= 15.0 and d.max() <= 25.0
    assert abs(np.median(d) - 20.0) < 0.3
    assert stats.kstest(d, stats.uniform(15.0, 10.0).cdf).pvalue > 0.001


def test_jitter_at_1khz_stays_in_band_and_never_reorders():
    line = DelayLine(LinkConfig(delay_ms=20.0, jitter_ms=5.0, seed=3), capacity=5000)  # nothing is popped
    arrivals = np.arange(5000) * MS
    for i, t in enumerate(arrivals):
        line.push(int(t), i)
    got = line.pop_due_timed(10**15)
    releases = np.array([r for r, _ in got])
    assert [x for _, x in got] == list(range(5000))  # order preserved
    assert np.all(np.diff(releases) >= 0)
    d = releases - arrivals
    # holding a sample behind a later-drawn one only moves it up, and never past delay + jitter
    assert d.min() >= 15 * MS and d.max() <= 25 * MS
    assert np.median(d) > 20 * MS


def test_holding_back_a_late_sample_delays_the_next():
    line = DelayLine(LinkConfig(delay_ms=10.0, jitter_ms=10.0, seed=1))
    releases = []
    for i in range(2000):
        line.push(i * 100_000, i)  # 10 kHz: jitter band >> spacing, so holds happen
        releases.append(line.last_release_ns)
    assert all(b >= a for a, b in zip(releases, releases[1:]))
    assert len(set(releases)) < len(releases)  # some were held back to the previous release


@pytest.mark.parametrize("p", [0.01, 0.1, 0.5])
def test_loss_rate_is_close_to_p(p):
    # the draw is a hash of (seed, key, publisher, seq), here seq = push index: over 20000 seqs its
    # share below p must look like independent Bernoulli(p) trials
    n = 20000
    line = DelayLine(LinkConfig(delay_ms=1.0, loss=p, seed=7), capacity=n)  # nothing is popped
    kept = sum(line.push(i * MS, i) for i in range(n))
    sigma = (p * (1 - p) / n) ** 0.5
    assert abs((n - kept) / n - p) < 4 * sigma
    c = line.counts()
    assert c["pushed"] == n and c["dropped"] == n - kept and c["pending"] == kept and c["released"] == 0
    assert len(line.pop_due(10**15)) == kept
    assert line.counts()["released"] == kept and line.counts()["pending"] == 0


def test_every_line_of_a_link_loses_the_same_samples_whatever_its_jitter_generator():
    cfg = LinkConfig(delay_ms=20.0, jitter_ms=5.0, loss=0.2, seed=4)
    lines = [DelayLine(cfg, np.random.default_rng(i), key="feedback/slave/feedback", capacity=5000) for i in range(3)]
    kept = [[line.push(i * MS, i, "slave", i) for i in range(5000)] for line in lines]
    assert kept[0] == kept[1] == kept[2] and 800 < kept[0].count(False) < 1200
    # the decision is loss_draw's, so another process computes the same
    assert kept[0] == [loss_draw(4, "feedback/slave/feedback", "slave", i) >= 0.2 for i in range(5000)]
    # jitter stays per line
    assert lines[0].last_release_ns != lines[1].last_release_ns or lines[1].last_release_ns != lines[2].last_release_ns
    # another link, publisher or seed loses other samples
    for key, pub, seed in (("video/slave/feedback", "slave", 4), ("feedback/slave/feedback", "slave2", 4),
                           ("feedback/slave/feedback", "slave", 5)):
        line = DelayLine(LinkConfig(delay_ms=20.0, loss=0.2, seed=seed), key=key, capacity=5000)
        assert [line.push(i * MS, i, pub, i) for i in range(5000)] != kept[0]


def test_loss_draw_is_uniform():
    from scipy import stats
    u = [loss_draw(0, "command/master/command", "master", i) for i in range(5000)]
    assert 0.0 <= min(u) and max(u) < 1.0
    assert stats.kstest(u, "uniform").pvalue > 0.001


def test_no_loss_when_loss_is_zero():
    line = DelayLine(LinkConfig(delay_ms=1.0, jitter_ms=1.0, seed=2))
    assert all(line.push(i, i) for i in range(3000))


def _run(cfg, n=3000):
    line = DelayLine(cfg)
    kept = [line.push(i * MS, i) for i in range(n)]
    return kept, line.pop_due_timed(10**15)


def test_determinism_for_a_seed_and_difference_across_seeds():
    cfg = LinkConfig(delay_ms=30.0, jitter_ms=10.0, loss=0.2, seed=11)
    assert _run(cfg) == _run(cfg)
    assert _run(cfg) != _run(LinkConfig(delay_ms=30.0, jitter_ms=10.0, loss=0.2, seed=12))


def test_explicit_generator_is_used():
    cfg = LinkConfig(delay_ms=5.0, jitter_ms=5.0, loss=0.3, seed=0)
    a = DelayLine(cfg, np.random.default_rng(99))
    b = DelayLine(cfg, np.random.default_rng(99))
    c = DelayLine(cfg)
    ra = [a.push(i * MS, i) and a.last_release_ns for i in range(500)]
    rb = [b.push(i * MS, i) and b.last_release_ns for i in range(500)]
    rc = [c.push(i * MS, i) and c.last_release_ns for i in range(500)]
    assert ra == rb and ra != rc


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 10**9), min_size=1, max_size=200),
       st.floats(0, 100), st.floats(0, 1), st.integers(0, 2**32))
def test_fifo_and_bounds_for_any_arrivals(arrivals, delay_ms, jitter_frac, seed):
    arrivals = sorted(arrivals)
    cfg = LinkConfig(delay_ms=delay_ms, jitter_ms=delay_ms * jitter_frac, seed=seed)
    line = DelayLine(cfg)
    for i, t in enumerate(arrivals):
        assert line.push(t, i)
    got = line.pop_due_timed(10**15)
    assert [x for _, x in got] == list(range(len(arrivals)))
    for (r, i) in got:
        assert r >= arrivals[i]  # never before its arrival


def test_link_config_validation_names_the_parameter():
    for kwargs, name in [({"delay_ms": -1.0}, "delay_ms"), ({"delay_ms": float("nan")}, "delay_ms"),
                         ({"jitter_ms": -0.1}, "jitter_ms"), ({"delay_ms": 1.0, "jitter_ms": 2.0}, "jitter_ms"),
                         ({"loss": 1.0}, "loss"), ({"loss": -0.1}, "loss"), ({"seed": -1}, "seed"),
                         ({"seed": 1.5}, "seed"), ({"seed": True}, "seed")]:
        with pytest.raises(ConfigError) as info:
            LinkConfig(**kwargs)
        assert info.value.parameter == name
    LinkConfig(delay_ms=200.0, jitter_ms=200.0, loss=0.999, seed=2**40)


def test_a_line_holds_its_links_delay_and_jitter_plus_a_stall_at_twice_the_fastest_rate_and_refuses_more():
    """The bound (delay.line_capacity): 2 x 1 kHz x (delay + jitter + 2 s); a sample beyond it is
    refused (None), counted, and changes nothing of what the line holds; the link's loss is decided
    first (a lost sample is lost, not refused). Popping makes room again."""
    assert [line_capacity(LinkConfig(delay_ms=d, jitter_ms=j)) for d, j in ((0, 0), (100, 0), (500, 0), (100, 20))] \
        == [4000, 4200, 5000, 4240]
    line = DelayLine(LinkConfig(delay_ms=100.0))
    assert line.capacity == 4200
    # a 1 kHz stream through a 100 ms link, popped as it comes due: it holds ~100, never near the bound
    for i in range(3000):
        assert line.push(i * MS, i) is True
        line.pop_due(i * MS)
    assert len(line) == 100 and line.peak == 101 and line.full == 0
    # a burst beyond the bound (a small one here): the first 50 queued, the rest refused
    line = DelayLine(LinkConfig(delay_ms=100.0), capacity=50)
    results = [line.push(i * 100_000, i) for i in range(80)]
    assert results == [True] * 50 + [None] * 30
    assert line.counts() == {"pushed": 80, "dropped": 0, "full": 30, "released": 0, "pending": 50, "capacity": 50,
                             "peak": 50}
    assert line.pop_due(10**12) == list(range(50))  # the first 50, in order, at their release
    assert line.push(10**12, "again") is True
    lossy = DelayLine(LinkConfig(delay_ms=1.0, loss=0.5, seed=1), capacity=1)
    got = [lossy.push(i * MS, i, "m", i) for i in range(40)]
    assert got.count(True) == 1 and got.count(False) == lossy.dropped > 0 and got.count(None) == lossy.full > 0
    with pytest.raises(ConfigError, match="capacity"):
        DelayLine(LinkConfig(), capacity=0)
