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
