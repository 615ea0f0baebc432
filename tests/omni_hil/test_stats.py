import numpy as np
import pytest

from omni_hil.runtime.stats import LatencyStats


def test_percentiles_match_numpy_to_the_bin():
    rng = np.random.default_rng(1)
    values_us = np.concatenate([rng.gamma(4.0, 60.0, 20_000), rng.uniform(2_000, 50_000, 200)])
    st = LatencyStats()
    for v in values_us:
        st.add_ns(int(v * 1000))
    s = st.summary()
    assert s["count"] == len(values_us)
    assert s["p50"] == pytest.approx(np.percentile(values_us, 50), abs=1.5)       # 1 µs bins there
    assert s["p99"] == pytest.approx(np.percentile(values_us, 99), abs=101)       # 10-100 µs bins above 2 ms
    assert s["max"] == pytest.approx(values_us.max(), abs=0.001)


def test_empty_and_overflow():
    st = LatencyStats()
    assert np.isnan(st.summary()["p50"])
    st.add_ns(10 * 1_000_000_000)  # 10 s: beyond the last tier
    assert st.summary()["p50"] == pytest.approx(10e6)


def test_every_rank_lands_in_the_bin_numpy_finds():
    """The two-level walk against a cumsum over the bins, at every percentile, with samples
    in every tier and on block edges."""
    rng = np.random.default_rng(3)
    st = LatencyStats()
    values_ns = np.concatenate([rng.integers(0, 2_000_000, 3000), rng.integers(2_000_000, 250_000_000, 500),
                                np.arange(0, 5_000_000, 100_000)])
    for v in values_ns:
        st.add_ns(int(v))
    edges, counts = st.histogram()
    cum = np.cumsum(np.append(counts, st.count - counts.sum()))
    for p in np.linspace(0.1, 100.0, 300):
        k = max(1, int(np.ceil(st.count * p / 100.0)))
        i = int(np.searchsorted(cum, k))
        want = float(edges[i]) if i < len(edges) else st.max_ns / 1000.0
        assert st.percentile_us(p) == want, p
