"""Statistics and figures of a Monte-Carlo batch (birotor.stats, montecarlo_figures)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from birotor.report.montecarlo_figures import save_envelope, save_histograms
from birotor.stats import (
    bootstrap_quantile,
    quantile_key,
    summarize,
    summary_markdown,
    wilson_interval,
)

# ---------------------------------------------------------------- Wilson


def test_wilson_known_values():
    low, high = wilson_interval(8, 10)
    assert low == pytest.approx(0.4902, abs=1e-4)
    assert high == pytest.approx(0.9433, abs=1e-4)
    # the 99 % interval is wider
    l99, h99 = wilson_interval(8, 10, level=0.99)
    assert l99 < low and h99 > high


def test_wilson_edges():
    low, high = wilson_interval(0, 10)
    assert low == 0.0 and 0.0 < high < 1.0
    low, high = wilson_interval(10, 10)
    assert high == 1.0 and 0.0 < low < 1.0
    assert wilson_interval(np.int64(3), np.int64(7)) == wilson_interval(3, 7)
    assert all(math.isnan(b) for b in wilson_interval(0, 0))


@given(n=st.integers(1, 10**6), data=st.data(), level=st.floats(0.5, 0.999))
@settings(max_examples=200, deadline=None)
def test_wilson_contains_proportion(n, data, level):
    k = data.draw(st.integers(0, n))
    low, high = wilson_interval(k, n, level)
    assert 0.0 <= low <= k / n <= high <= 1.0


@pytest.mark.parametrize("k, n, level", [(-1, 10, 0.95), (11, 10, 0.95), (1, -1, 0.95), (2.0, 10, 0.95),
                                         (1, 10.5, 0.95), (1, 10, 1.0), (1, 10, 0.0), (True, 2, 0.95)])
def test_wilson_invalid(k, n, level):
    with pytest.raises(ValueError):
        wilson_interval(k, n, level)


# ---------------------------------------------------------------- bootstrap


def test_bootstrap_deterministic_and_contains_estimate():
    x = np.random.default_rng(1).lognormal(size=300)
    a = bootstrap_quantile(x, 0.9, seed=7)
    assert a == bootstrap_quantile(x, 0.9, seed=7)
    assert a != bootstrap_quantile(x, 0.9, seed=8)
    assert set(a) == {"estimate", "low", "high", "n"}
    assert a["n"] == 300
    assert a["estimate"] == np.quantile(x, 0.9)
    assert a["low"] <= a["estimate"] <= a["high"]
    assert a["low"] < a["high"]


def test_bootstrap_ignores_non_finite():
    x = np.random.default_rng(2).normal(size=100)
    dirty = np.concatenate([x[:40], [np.nan, np.inf, -np.inf], x[40:], [np.nan]])
    assert bootstrap_quantile(dirty, 0.5, seed=3) == bootstrap_quantile(x, 0.5, seed=3)
    assert bootstrap_quantile(dirty, 0.5)["n"] == 100


def test_bootstrap_small_samples():
    one = bootstrap_quantile([np.nan, 2.5], 0.5)
    assert one["estimate"] == 2.5 and one["n"] == 1
    assert math.isnan(one["low"]) and math.isnan(one["high"])
    none = bootstrap_quantile([np.nan], 0.5)
    assert none["n"] == 0 and all(math.isnan(none[k]) for k in ("estimate", "low", "high"))
    with pytest.raises(ValueError):
        bootstrap_quantile([1.0, 2.0], 1.5)
    with pytest.raises(ValueError):
        bootstrap_quantile([1.0, 2.0], 0.5, n_boot=0)


def test_bootstrap_large_sample_in_blocks():
    # n = 100000 goes through several index blocks; still deterministic and sensible
    x = np.random.default_rng(4).normal(size=100_000)
    a = bootstrap_quantile(x, 0.5, n_boot=100, seed=1)
    assert a == bootstrap_quantile(x, 0.5, n_boot=100, seed=1)
    assert a["low"] <= a["estimate"] <= a["high"] and a["high"] - a["low"] < 0.05


def test_bootstrap_coverage():
    inside = 0
    for s in range(100):
        x = np.random.default_rng(1000 + s).normal(size=200)
        b = bootstrap_quantile(x, 0.5, n_boot=500, seed=s)
        inside += b["low"] <= 0.0 <= b["high"]
    assert inside >= 85


# ---------------------------------------------------------------- summary


def _batch():
    status = np.array(["ok"] * 6 + ["saturated"] * 2 + ["diverged", "nan", "fault", "invalid"])
    rng = np.random.default_rng(5)
    rms = np.concatenate([rng.uniform(0.01, 0.02, 8), [1e3, np.nan, 5e2, np.nan]])
    effort = np.concatenate([rng.uniform(1.0, 2.0, 8), [50.0, 60.0, 70.0, 80.0]])
    effort[3] = np.nan  # a successful run with a missing value
    return {"status": status, "rms_error": rms, "effort": effort}


def test_summarize_counts_and_success():
    cols = _batch()
    s = summarize(cols, ["rms_error", "effort"], seed=3)
    assert s["n_runs"] == 12
    assert s["counts"] == {"ok": 6, "saturated": 2, "nan": 1, "diverged": 1, "fault": 1, "invalid": 1}
    assert list(s["counts"]) == ["ok", "saturated", "nan", "diverged", "fault", "invalid"]
    sc = s["success"]
    assert (sc["k"], sc["n"], sc["level"]) == (8, 11, 0.95)  # the invalid draw is no flight
    assert sc["rate"] == pytest.approx(8 / 11)
    assert (sc["low"], sc["high"]) == wilson_interval(8, 11)
    json.dumps(s)  # JSON-friendly (NaN allowed)


def test_summarize_metrics_over_successful_runs_only():
    cols = _batch()
    s = summarize(cols, ["rms_error", "effort"], seed=3)
    ok = np.isin(cols["status"], ["ok", "saturated"])
    m = s["metrics"]["rms_error"]
    assert m["n"] == 8
    assert m["mean"] == pytest.approx(cols["rms_error"][ok].mean())
    assert m["std"] == pytest.approx(cols["rms_error"][ok].std(ddof=1))
    assert set(m["quantiles"]) == {"q05", "q50", "q95"}
    assert m["quantiles"]["q95"]["high"] < 0.03  # the failed runs' 1e3, 5e2 are not in it
    e = s["metrics"]["effort"]
    good = cols["effort"][ok]
    assert e["n"] == 7
    assert e["mean"] == pytest.approx(np.nanmean(good))
    assert e["quantiles"]["q50"]["estimate"] == pytest.approx(np.nanmedian(good))


def test_summarize_seeds_per_metric():
    cols = _batch()
    both = summarize(cols, ["rms_error", "effort"], seed=3)
    alone = summarize(cols, ["effort"], seed=3)
    assert both["metrics"]["effort"] == alone["metrics"]["effort"]
    assert summarize(cols, ["effort"], seed=3) == alone
    assert summarize(cols, ["effort"], seed=4)["metrics"]["effort"] != alone["metrics"]["effort"]


def test_summarize_edge_cases():
    s = summarize({"status": np.array(["nan", "diverged"]), "x": np.array([1.0, 2.0])}, ["x"])
    assert s["success"]["k"] == 0 and s["success"]["low"] == 0.0
    assert s["metrics"]["x"]["n"] == 0 and math.isnan(s["metrics"]["x"]["mean"])
    empty = summarize({"status": np.array([], dtype=str)}, [])
    assert empty["n_runs"] == 0 and empty["counts"] == {} and math.isnan(empty["success"]["rate"])
    with pytest.raises(ValueError):
        summarize({"status": np.array(["ok"]), "x": np.array([1.0, 2.0])}, ["x"])
    with pytest.raises(ValueError):
        summarize({"status": np.array(["ok"])}, ["missing"])
    assert quantile_key(0.025) == "q2.5" and quantile_key(0.5) == "q50"


def test_summary_markdown():
    s = summarize(_batch(), ["rms_error", "effort"], seed=0)
    md = summary_markdown(s, "Monte Carlo: circle, CBFL")
    assert md.startswith("# Monte Carlo: circle, CBFL")
    for key in ("rate", "low", "high"):
        assert f"{s['success'][key]:.4g}" in md
    for name in ("rms_error", "effort"):
        assert f"| {name} |" in md
    for status in s["counts"]:
        assert f"| {status} |" in md
    assert "median" in md and "5 %" in md and "95 %" in md


# ---------------------------------------------------------------- figures


def test_histograms_written(tmp_path):
    cols = _batch()
    cols["wide"] = np.logspace(-3, 2, 12)  # positive, more than two decades: log x
    cols["empty"] = np.full(12, np.nan)
    paths = save_histograms(cols, ["rms_error", "effort", "wide", "empty"], tmp_path / "fig", "test")
    assert [p.name for p in paths] == ["mc-histograms.png", "mc-histograms.svg"]
    assert all(p.is_file() and p.stat().st_size > 0 for p in paths)


def test_envelope_written(tmp_path):
    t = np.linspace(0.0, 5.0, 101)
    rng = np.random.default_rng(6)
    errors = np.abs(rng.normal(size=(30, t.size))) * np.exp(-t)
    errors[3, 60:] = np.nan  # a run that ended
    paths = save_envelope(t, errors, tmp_path, "test")
    assert [p.name for p in paths] == ["mc-envelope.png", "mc-envelope.svg"]
    assert all(p.is_file() for p in paths)


def test_envelope_no_runs(tmp_path):
    t = np.linspace(0.0, 1.0, 11)
    assert save_envelope(t, np.empty((0, t.size)), tmp_path / "none", "test") == []
    assert not (tmp_path / "none").exists()
    with pytest.raises(ValueError):
        save_envelope(t, np.zeros((2, 5)), tmp_path, "test")


# ---------------------------------------------------------------- paired differences


def test_paired_bootstrap_agrees_with_scipys_paired_percentile_bootstrap():
    """The paired bootstrap of the median difference against scipy.stats.bootstrap (paired,
    percentile) on the same pairs: the estimates are equal, the intervals agree to the
    Monte-Carlo error of 20000 resamples."""
    from scipy import stats as sps

    from birotor.stats import paired_bootstrap

    rng = np.random.default_rng(3)
    a = rng.lognormal(0.0, 0.5, 400)
    b = a * rng.lognormal(-0.1, 0.2, 400)  # b is about 10 % lower, paired with a
    ours = paired_bootstrap(a, b, "median", n_boot=20000, seed=1)
    ref = sps.bootstrap((a, b), lambda x, y, axis=-1: np.median(x - y, axis=axis), paired=True,
                        n_resamples=20000, method="percentile", random_state=2)
    assert ours["estimate"] == pytest.approx(float(np.median(a - b)), rel=1e-12)
    ci = ref.confidence_interval
    width = ci.high - ci.low
    assert ours["low"] == pytest.approx(ci.low, abs=0.05 * width)
    assert ours["high"] == pytest.approx(ci.high, abs=0.05 * width)
    assert ours["excludes_zero"] and ours["n"] == 400


def test_paired_bootstrap_of_success_is_the_rate_difference_and_drops_unpaired():
    from birotor.stats import paired_bootstrap

    a = np.array([1, 1, 1, 0, 1, 1, 1, 1, np.nan, 1], float)
    b = np.array([1, 0, 1, 0, 1, 1, 0, 1, 1, np.nan], float)
    r = paired_bootstrap(a, b, "mean", n_boot=500, seed=0)
    assert r["n"] == 8 and r["estimate"] == pytest.approx(2 / 8)
    assert r["low"] <= r["estimate"] <= r["high"]
    assert paired_bootstrap(a, b, "mean", n_boot=500, seed=0) == r  # deterministic
    same = paired_bootstrap(np.ones(50), np.ones(50), "mean", n_boot=200)
    assert same["estimate"] == 0 and same["low"] == same["high"] == 0 and not same["excludes_zero"]
    one = paired_bootstrap([1.0], [2.0])
    assert one["estimate"] == -1.0 and math.isnan(one["low"])
    with pytest.raises(ValueError, match="same length"):
        paired_bootstrap([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="statistic"):
        paired_bootstrap([1.0], [1.0], "mode")


def test_mcnemar_exact_agrees_with_scipys_binomial_test():
    from scipy import stats as sps

    from birotor.stats import mcnemar_exact

    for b, c in ((0, 0), (3, 0), (10, 4), (4, 10), (25, 40), (1, 1), (0, 12)):
        ref = 1.0 if b + c == 0 else sps.binomtest(b, b + c, 0.5).pvalue
        assert mcnemar_exact(b, c) == pytest.approx(ref, rel=1e-12), (b, c)
    with pytest.raises(ValueError):
        mcnemar_exact(-1, 2)
