"""What a Monte-Carlo study writes beside ``runs.parquet``: ``summary.json``, ``summary.md``,
the figures and ``run.json`` (the resolved study, seed, versions, status, timing)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

from birotor.experiment import dump_json, versions
from birotor.files import atomic_path, atomic_write_text
from birotor.montecarlo.runner import Study
from birotor.report.montecarlo_figures import save_envelope, save_histograms
from birotor.stats import summarize, summary_markdown


def _response_lines(cols: dict[str, np.ndarray]) -> str:
    """What "completed" hides, over the completed runs: how many oscillate at the end (the last
    30 % of the flight, :func:`birotor.metrics.response_metrics`) and how many never settle."""
    from birotor.stats import success_mask

    if "oscillating" not in cols:
        return ""
    ok = success_mask(cols)
    osc = np.asarray(cols["oscillating"], dtype=float)[ok]
    known = np.isfinite(osc)
    if not known.any():
        return ""
    k, n = int((osc[known] > 0).sum()), int(known.sum())
    settle = np.asarray(cols["settling_time_s"], dtype=float)[ok][known]
    line = (f"\n**Response of the completed runs:** {k} of {n} oscillate at the end (the last 30 % "
            f"of the flight; `oscillating` in runs.parquet)")
    if k:
        amp = np.asarray(cols["oscillation_amplitude_m"], dtype=float)[ok][known][osc[known] > 0]
        per = np.asarray(cols["oscillation_period_s"], dtype=float)[ok][known][osc[known] > 0]
        line += (f", median amplitude {np.median(amp):.3g} m"
                 + (f", median period {np.nanmedian(per):.3g} s" if np.isfinite(per).any() else ""))
    line += f"; {int(np.isnan(settle).sum())} never settle within their band (`settling_time_s` NaN).\n"
    return line


def write_report(out: Path, study: Study, result: dict[str, Any], argv: list[str] | None,
                 elapsed_s: float, where: str, metrics: tuple[str, ...],
                 defaults: dict[str, Any] | None = None) -> dict[str, Any]:
    """Write the summary, figures and ``run.json`` of a finished study; returns the summary.
    ``defaults``: what the study chose where its user chose nothing
    (:meth:`birotor.montecarlo.runner.Plan.to_dict`), recorded in ``run.json``."""
    cols, series = result["columns"], result["series"]
    spec = study.spec
    summary = summarize(cols, list(metrics), seed=study.seed)
    title = (f"Monte-Carlo: {spec.controller_name} on {spec.trajectory.kind}, {study.n} runs, "
             f"{spec.the_plant.name} plant, seed {study.seed}; {spec.wind.describe()}")
    unc = ", ".join(study.uncertainty.names) or "none (every run nominal)"
    md = summary_markdown(summary, title) + _response_lines(cols)
    v = spec.vehicle
    drag = (f"rotor drag {v.rotor_drag:g} s/m, body drag ({v.body_drag_x:g}, {v.body_drag_y:g}, "
            f"{v.body_drag_z:g}) N s^2/m^2" if v.has_drag else "no rotor or body drag")
    md += (f"\nUncertain parameters: {unc}. The air: {spec.wind.describe()} (the nominal vehicle: "
           f"friction gamma = ({v.gamma_x:g}, {v.gamma_y:g}, {v.gamma_z:g}) N s/m, {drag}). "
           "Metrics over the runs that completed; quantiles with 95 % percentile-bootstrap "
           "intervals; the success rate with its 95 % Wilson interval.\n")
    figs = save_histograms(cols, list(metrics), out, title)
    kept = series["run"]
    which = f"{len(kept)} kept runs" + (f" ({kept[0]}-{kept[-1]})" if len(kept) else "")
    figs += save_envelope(series["t"], series["error"], out, f"Position error of {which}: median and 5-95 %; "
                          f"{spec.wind.describe()}")
    summary = {**summary, "figures": [p.name for p in figs]}
    atomic_write_text(out / "summary.json", dump_json(summary))
    atomic_write_text(out / "summary.md", md)
    counts = summary["counts"]
    run_info = {
        "config": study.to_dict(), "seed": study.seed, "versions": versions(),
        "status": "completed", "counts": counts,
        "timing": {**result["timing"], "total_s": elapsed_s, "where": where},
        "argv": argv if argv is not None else sys.argv,
    }
    if defaults is not None:
        run_info["defaults"] = defaults
    atomic_write_text(out / "run.json", dump_json(run_info))
    with atomic_path(out / "series.npz") as tmp, open(tmp, "wb") as f:
        np.savez(f, **series)
    return summary


__all__ = ["write_report"]
