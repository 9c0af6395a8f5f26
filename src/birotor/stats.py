"""Statistics of a batch of runs (a Monte-Carlo study, a robust tuning's held-out draws): the
success rate with a Wilson interval, bootstrap confidence intervals of quantiles, a
JSON-friendly summary and its markdown rendering (numpy only, and the seed check of
:mod:`birotor.noise`).

A run *succeeds* when it completed: its status is ``"ok"`` or ``"saturated"``
(:data:`SUCCESS`); the statuses ``"nan"``, ``"diverged"``, ``"singular"``, ``"fault"`` and
``"loop_unsolved"`` are
failures; ``"invalid"`` (a draw that is no vehicle) is not a flight and is left out of the rate.
The metrics are summarised over the successful runs only.
Everything is deterministic given ``seed``.
"""

from __future__ import annotations

import hashlib
import math
import numbers
import statistics
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from birotor.noise import check_seed

#: Statuses of a run, in the order the summaries list them (others found in the data follow).
STATUSES = ("ok", "saturated", "nan", "diverged", "singular", "fault", "loop_unsolved", "invalid")
#: Statuses of a run that completed (a success).
SUCCESS = frozenset({"ok", "saturated"})
#: Confidence level of every interval of :func:`summarize`.
LEVEL = 0.95
#: Budget for the (block, n) index and value arrays of :func:`bootstrap_quantile` [bytes].
_BLOCK_BYTES = 32 * 2**20


def _check_level(level: float) -> float:
    level = float(level)
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must lie in (0, 1), got {level!r}")
    return level


def _z(level: float) -> float:
    """The two-sided normal quantile ``z = Phi^-1((1 + level) / 2)``."""
    return statistics.NormalDist().inv_cdf((1.0 + _check_level(level)) / 2.0)


def _as_count(v: Any, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        raise ValueError(f"{name} must be an integer, got {v!r}")
    return int(v)


def wilson_interval(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of the binomial proportion ``k / n``.

    With ``z = Phi^-1((1 + level) / 2)`` (the standard normal quantile), the interval is
    ``centre ± half`` with

        centre = (k + z²/2) / (n + z²),
        half   = z sqrt(k (n - k) / n + z²/4) / (n + z²).

    Unlike the normal (Wald) interval it stays inside [0, 1] and is not empty at ``k = 0`` or
    ``k = n``; its lower bound is exactly 0 when ``k = 0`` and its upper bound exactly 1 when
    ``k = n`` (set so, free of rounding).

    Parameters
    ----------
    k : int
        Number of successes, ``0 <= k <= n``.
    n : int
        Number of trials, ``n >= 0``.
    level : float
        Confidence level in (0, 1).

    Returns
    -------
    (low, high) : tuple of float
        The bounds; ``(nan, nan)`` when ``n == 0``.

    Raises
    ------
    ValueError
        ``k`` or ``n`` not an integer, not ``0 <= k <= n``, or ``level`` outside (0, 1).
    """
    k, n = _as_count(k, "k"), _as_count(n, "n")
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    z = _z(level)
    if n == 0:
        return (math.nan, math.nan)
    z2 = z * z
    centre = (k + z2 / 2.0) / (n + z2)
    half = z * math.sqrt(k * (n - k) / n + z2 / 4.0) / (n + z2)
    p = k / n
    low = 0.0 if k == 0 else min(max(centre - half, 0.0), p)
    high = 1.0 if k == n else max(min(centre + half, 1.0), p)
    return (low, high)


def _replicates(v: np.ndarray, stat: Any, n_boot: int, seed: int) -> np.ndarray:
    """``n_boot`` bootstrap replicates ``stat(resamples)`` of the sample ``v`` (``stat`` maps a
    ``(block, n)`` array of resamples to ``(block,)``): ``np.random.default_rng(seed)``'s
    indices drawn in blocks of rows of about :data:`_BLOCK_BYTES`."""
    n = int(v.size)
    rng = np.random.default_rng(seed)
    rows = max(1, _BLOCK_BYTES // (8 * n))
    reps = np.empty(n_boot)
    for start in range(0, n_boot, rows):
        stop = min(start + rows, n_boot)
        idx = rng.integers(0, n, size=(stop - start, n))
        reps[start:stop] = stat(v[idx])
    return reps


def bootstrap_quantile(x: Any, q: float, n_boot: int = 1000, level: float = 0.95,
                       seed: int = 0) -> dict:
    """Quantile of a sample with a percentile-bootstrap confidence interval.

    The estimate is ``np.quantile(x, q)`` (linear interpolation) over the finite values of
    ``x``.  The interval is the percentile bootstrap: ``n_boot`` resamples of those values with
    replacement, the same quantile of each, and the ``(1 - level)/2`` and ``(1 + level)/2``
    quantiles of these ``n_boot`` replicates.  The resamples are drawn with
    ``np.random.default_rng(seed)`` in blocks of rows (an ``(block, n)`` index array, about
    32 MiB each), so memory stays bounded (below ~150 MB even for ``n = 100000``) and the result
    depends only on ``(x, q, n_boot, level, seed)``.

    Parameters
    ----------
    x : array_like
        The sample (flattened); NaN and infinite values are ignored.
    q : float
        The quantile, in [0, 1].
    n_boot : int
        Number of bootstrap resamples, at least 1.
    level : float
        Confidence level of the interval, in (0, 1).
    seed : int
        Seed of the resampling (:func:`birotor.noise.check_seed`).

    Returns
    -------
    dict
        ``estimate``, ``low``, ``high`` (floats) and ``n`` (the number of finite values used).
        With fewer than 2 finite values ``low`` and ``high`` are NaN and ``estimate`` is the
        single value (or NaN when there is none).
    """
    q = float(q)
    if not 0.0 <= q <= 1.0:
        raise ValueError(f"q must lie in [0, 1], got {q!r}")
    n_boot = _as_count(n_boot, "n_boot")
    if n_boot < 1:
        raise ValueError(f"n_boot must be at least 1, got {n_boot}")
    level = _check_level(level)
    seed = check_seed(seed)
    v = np.asarray(x, dtype=float).ravel()
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        return {"estimate": math.nan, "low": math.nan, "high": math.nan, "n": 0}
    estimate = float(np.quantile(v, q, method="linear"))
    if n < 2:
        return {"estimate": estimate, "low": math.nan, "high": math.nan, "n": n}
    reps = _replicates(v, lambda x: np.quantile(x, q, axis=1, method="linear"), n_boot, seed)
    low, high = np.quantile(reps, [(1.0 - level) / 2.0, (1.0 + level) / 2.0], method="linear")
    return {"estimate": estimate, "low": float(low), "high": float(high), "n": n}


def paired_bootstrap(a: Any, b: Any, statistic: str = "median", n_boot: int = 2000,
                     level: float = 0.95, seed: int = 0) -> dict:
    """A statistic of the paired differences ``d_i = a_i - b_i`` with a percentile-bootstrap
    interval that resamples the *pairs* (the draws flown by both).

    ``statistic`` is ``"median"`` (of ``d``) or ``"mean"`` (of ``d``; for 0/1 outcomes, the
    difference of two success rates on the same draws).  Pairs with a non-finite member are
    left out.  The resamples are ``np.random.default_rng(seed)``'s, in blocks of rows as in
    :func:`bootstrap_quantile`; the result depends only on the inputs.

    Returns
    -------
    dict
        ``estimate``, ``low``, ``high``, ``n`` (the pairs used), ``level``, ``statistic``, and
        ``excludes_zero``: whether the interval lies wholly on one side of 0 (the difference is
        real at that level).  Below 2 pairs the interval is NaN.
    """
    if statistic not in ("median", "mean"):
        raise ValueError(f"statistic must be 'median' or 'mean', got {statistic!r}")
    n_boot = _as_count(n_boot, "n_boot")
    if n_boot < 1:
        raise ValueError(f"n_boot must be at least 1, got {n_boot}")
    level = _check_level(level)
    seed = check_seed(seed)
    a, b = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    if a.shape != b.shape:
        raise ValueError(f"paired samples must have the same length, got {a.size} and {b.size}")
    d = (a - b)[np.isfinite(a) & np.isfinite(b)]
    n = int(d.size)
    f = np.median if statistic == "median" else np.mean
    out = {"estimate": float(f(d)) if n else math.nan, "low": math.nan, "high": math.nan, "n": n,
           "level": level, "statistic": statistic, "excludes_zero": False}
    if n < 2:
        return out
    reps = _replicates(d, lambda x: f(x, axis=1), n_boot, seed)
    low, high = np.quantile(reps, [(1.0 - level) / 2.0, (1.0 + level) / 2.0], method="linear")
    out.update(low=float(low), high=float(high), excludes_zero=bool(low > 0 or high < 0))
    return out


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar test of paired successes: ``b`` draws completed by the first
    controller only, ``c`` by the second only.  Under the null (either is as likely to win a
    discordant draw) ``b ~ Binomial(b + c, 1/2)``; the p-value is ``min(1, 2 P(X <= min(b,
    c)))`` (1 with no discordant draw)."""
    b, c = _as_count(b, "b"), _as_count(c, "c")
    if b < 0 or c < 0:
        raise ValueError(f"counts must be >= 0, got {b}, {c}")
    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return float(min(1.0, 2.0 * tail))


def quantile_key(q: float) -> str:
    """Key of a quantile in :func:`summarize`: 0.05 -> ``"q05"``, 0.5 -> ``"q50"``,
    0.025 -> ``"q2.5"``."""
    pct = round(float(q) * 100.0, 6)
    return f"q{int(pct):02d}" if pct == int(pct) else f"q{pct:g}"


def _name_key(name: str) -> int:
    """A stable integer of a metric name (independent of the order of the metrics)."""
    return int.from_bytes(hashlib.sha256(name.encode("utf-8")).digest()[:8], "little")


def _sub_seed(seed: int, name: str, q: float) -> int:
    """Seed of the bootstrap of one (metric, quantile): ``SeedSequence([seed, name, q])``."""
    ss = np.random.SeedSequence([seed, _name_key(name), round(float(q) * 1e9)])
    return int(ss.generate_state(1, dtype=np.uint64)[0])


def _statuses(columns: Mapping[str, Any]) -> np.ndarray:
    if "status" not in columns:
        raise ValueError("columns need a 'status' column")
    st = np.asarray(columns["status"])
    if st.ndim != 1:
        raise ValueError(f"the 'status' column must be 1-D, got shape {st.shape}")
    if st.dtype.kind == "S":
        st = np.char.decode(st, "utf-8")
    return st.astype(str)


def success_mask(columns: Mapping[str, Any]) -> np.ndarray:
    """Boolean mask of the successful runs (status in :data:`SUCCESS`)."""
    return np.isin(_statuses(columns), sorted(SUCCESS))


def summarize(columns: dict[str, np.ndarray], metrics: list[str], seed: int = 0,
              quantiles: Sequence[float] = (0.05, 0.5, 0.95)) -> dict:
    """Summary of a Monte-Carlo batch, JSON-friendly (plain floats, ints, lists; NaN allowed).

    The success rate counts the runs that completed (status ``"ok"`` or ``"saturated"``) among
    the runs flown (every status but ``"invalid"``: a draw that is no vehicle is not a flight),
    with its Wilson interval (:func:`wilson_interval`, level :data:`LEVEL`).  **The metrics are
    computed over the successful runs only**, and over their finite values: a failed run's
    metric (NaN, or the value where it stopped) says nothing about the metric of a flight.

    Parameters
    ----------
    columns : dict of str to ndarray
        ``"status"`` (one string per run: ``"ok"``, ``"saturated"``, ``"nan"``, ``"diverged"``,
        ``"singular"``, ``"fault"`` or ``"invalid"``; others are counted, as failures) and one
        float array per metric, all of the same length.
    metrics : list of str
        The metric columns to summarise.
    seed : int
        Seed of the bootstraps (:func:`birotor.noise.check_seed`).  Each (metric, quantile) is
        resampled with its own seed ``SeedSequence([seed, hash(metric), q])``, so adding or
        reordering metrics or quantiles does not change the others.
    quantiles : sequence of float
        The quantiles to estimate, each with a bootstrap interval (:func:`bootstrap_quantile`).

    Returns
    -------
    dict
        ``n_runs``; ``counts`` (status -> number of runs, every status present in the data,
        in the order of :data:`STATUSES`); ``success``: ``{k, n, rate, low, high, level}``;
        ``metrics``: metric -> ``{mean, std, n, quantiles}`` where ``std`` is the sample
        standard deviation (``ddof=1``; NaN below 2 values), ``n`` the number of finite values
        among the successful runs and ``quantiles`` maps :func:`quantile_key` (``"q05"``,
        ``"q50"``, ``"q95"``) to the :func:`bootstrap_quantile` dict.
    """
    seed = check_seed(seed)
    st = _statuses(columns)
    n_runs = int(st.size)
    names, cnt = np.unique(st, return_counts=True)
    found = {str(s): int(c) for s, c in zip(names, cnt, strict=True)}
    order = [s for s in STATUSES if s in found] + sorted(s for s in found if s not in STATUSES)
    counts = {s: found[s] for s in order}
    ok = np.isin(st, sorted(SUCCESS))
    k = int(ok.sum())
    n_flown = int(np.count_nonzero(st != "invalid"))  # an invalid draw is not a flight
    low, high = wilson_interval(k, n_flown, LEVEL)
    success = {"k": k, "n": n_flown, "rate": k / n_flown if n_flown else math.nan,
               "low": low, "high": high, "level": LEVEL}
    out_metrics: dict[str, Any] = {}
    for name in metrics:
        if name not in columns:
            raise ValueError(f"no column {name!r} for the metric (columns: {sorted(columns)})")
        col = np.asarray(columns[name], dtype=float)
        if col.shape != st.shape:
            raise ValueError(f"column {name!r} has shape {col.shape}, 'status' has {st.shape}")
        v = col[ok]
        v = v[np.isfinite(v)]
        qs = {quantile_key(q): bootstrap_quantile(v, q, level=LEVEL, seed=_sub_seed(seed, name, q))
              for q in quantiles}
        out_metrics[name] = {
            "mean": float(v.mean()) if v.size else math.nan,
            "std": float(v.std(ddof=1)) if v.size >= 2 else math.nan,
            "n": int(v.size),
            "quantiles": qs,
        }
    return {"n_runs": n_runs, "counts": counts, "success": success, "metrics": out_metrics}


def _fmt(v: Any) -> str:
    v = float(v)
    return "n/a" if math.isnan(v) else f"{v:.4g}"


def _with_ci(d: Mapping[str, Any]) -> str:
    s = _fmt(d["estimate"])
    if not (math.isnan(float(d["low"])) or math.isnan(float(d["high"]))):
        s += f" [{_fmt(d['low'])}, {_fmt(d['high'])}]"
    return s


def _quantile_label(key: str) -> str:
    return "median" if key == "q50" else f"{key[1:].lstrip('0') or '0'} %"


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def summary_markdown(summary: dict, title: str) -> str:
    """A short markdown report of :func:`summarize`'s result.

    The title, the success rate with its Wilson interval, a table of the runs by status and a
    table of the metrics (over the successful runs): median with its bootstrap interval, the
    other quantiles (5 % and 95 % by default) with theirs, and the mean.  Values are formatted
    ``%.4g``; ``n/a`` stands for a value that could not be computed.
    """
    s = summary["success"]
    pct = round(100 * float(s["level"]), 6)
    lines = [f"# {title}", "",
             f"**Success rate:** {_fmt(s['rate'])} ({s['k']} of {s['n']} runs flown completed: status ok "
             f"or saturated; {pct:g} % Wilson interval [{_fmt(s['low'])}, {_fmt(s['high'])}])", "",
             "| status | runs |", "|---|---:|"]
    lines += [f"| {_cell(str(name))} | {c} |" for name, c in summary["counts"].items()]
    lines.append(f"| **total** | {summary['n_runs']} |")
    metrics = summary["metrics"]
    if metrics:
        keys = list(next(iter(metrics.values()))["quantiles"])
        keys = [q for q in keys if q == "q50"] + [q for q in keys if q != "q50"]
        head = ["metric", "n"] + [f"{_quantile_label(q)} [{pct:g} % CI]" for q in keys] + ["mean"]
        lines += ["", f"Metrics over the successful runs (bootstrap {pct:g} % intervals of the quantiles):",
                  "", "| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
        for name, m in metrics.items():
            cells = [_cell(name), str(m["n"])] + [_with_ci(m["quantiles"][q]) for q in keys]
            cells.append(_fmt(m["mean"]))
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
