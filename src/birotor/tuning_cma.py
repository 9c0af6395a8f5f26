"""``birotor tune --method cmaes``: a robust tuning by CMA-ES (:mod:`birotor.robust`) into a
folder: ``gains.toml`` (usable as ``--config``), ``history.csv`` (one row a generation), a
convergence figure, ``heldout.json`` (the start and the tuned gains on held-out draws, with the
success rate's Wilson interval), ``comparison.md`` and ``run.json``; ``state.pickle`` after every
generation, from which ``--resume`` goes on.

The flight is configured as for ``birotor simulate`` (``--config``, the flags, ``--set``: plant,
actuators, sensors, wind); ``--uncertainty FILE.toml`` gives the draws (none: every draw is the
nominal vehicle, with its own noise and turbulence streams).  Everything is checked before
anything is compiled.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path
from typing import Any

from birotor.config import ConfigError
from birotor.progress import Progress
from birotor.tuning import (
    TUNE_OUTPUTS,
    _evaluate,
    _setup,
    command_line,
    dry_run,
    gains_toml,
    parse_horizons,
    tuning_record,
)

#: What a CMA-ES tuning writes besides the gradient tuning's outputs.
CMA_OUTPUTS = ("heldout.json", "state.pickle")
#: Defaults of the search (``--population``, ``--draws``, ``--generations``).
POPULATION, DRAWS, GENERATIONS = 16, 16, 40


def _settings(args: argparse.Namespace) -> dict[str, Any]:
    from birotor.robust import SIGMA0, check_search

    p = POPULATION if args.population is None else args.population
    d = DRAWS if args.draws is None else args.draws
    g = GENERATIONS if args.generations is None else args.generations
    sigma = SIGMA0 if args.sigma is None else args.sigma
    check_search(p, d, g, sigma)
    heldout = p * d if args.heldout is None else args.heldout
    return {"population": p, "draws": d, "generations": g, "sigma0": sigma, "heldout": heldout}


def run_cmaes(args: argparse.Namespace, argv: list[str]) -> int:
    """Run the CMA-ES tuning of ``args`` into ``args.out``; the exit code is 0, or 1 when the
    tuned gains do not complete the nominal flight."""
    from birotor import outdir
    from birotor.actuators import actuator_model
    from birotor.config import check_path
    from birotor.montecarlo import NONE, load_uncertainty
    from birotor.montecarlo.runner import AUTO_FAST_TRIG_CHUNK
    from birotor.robust import generation_horizons
    from birotor.tune import GainSpace, Objective, load_objective, stage_config

    t_start = time.perf_counter()
    st = _setup(args)
    spec = st["spec"]
    objective = load_objective(args.objective) if args.objective is not None else Objective()
    space = GainSpace(spec.controller)  # refuses a controller it cannot keep stable
    schedule = parse_horizons(args.horizons, spec.sim.duration, spec.sim.dt)
    for h, _ in schedule:  # each stage is a flight: a whole number of control periods
        stage_config(spec.sim, h)
    unc = NONE
    if args.uncertainty is not None:
        unc = load_uncertainty(check_path(args.uncertainty, "--uncertainty"), spec.vehicle,
                               actuator_model(spec.the_plant))
    cma = _settings(args)
    horizons = generation_horizons(schedule, cma["generations"])
    if not st["trig_set"] and cma["population"] * cma["draws"] >= AUTO_FAST_TRIG_CHUNK:
        import dataclasses

        # a generation is a batch: the vectorised trig path, as a study chooses it (recorded)
        spec = dataclasses.replace(spec, sim=dataclasses.replace(spec.sim, trig="fast"))
    settings = {"method": "cmaes", **cma, "uncertainty": args.uncertainty,
                "schedule": [{"horizon": h, "fraction": f} for h, f in schedule]}
    record = tuning_record(argv, spec, objective, settings, space.columns())
    if dry_run(args, st["notes"], record):
        return 0
    out = outdir.prepare(args.out)
    with outdir.locked(out, "tune"):
        state = out / "state.pickle"
        if args.resume and not state.is_file():
            raise ConfigError(f"--resume: {outdir.label(out)} holds no tuning state (state.pickle) to "
                              "go on from; run without --resume")
        # an interrupted tuning leaves no earlier result that looks like its own; its state stays
        outdir.begin(out, "tune", TUNE_OUTPUTS + (CMA_OUTPUTS[:1] if args.resume else CMA_OUTPUTS))
        code = _tune_into(out, args, argv, spec, objective, unc, cma, schedule, horizons, record, t_start)
        outdir.finish(out, "tune")
    return code


def _tune_into(out: Path, args: argparse.Namespace, argv: list[str], spec: Any, objective: Any, unc: Any,
               cma: dict[str, Any], schedule: Any, horizons: tuple[float, ...], record: dict[str, Any],
               t_start: float) -> int:
    import dataclasses

    from birotor import outdir
    from birotor.cache import enable_compile_cache
    from birotor.controllers import gains_to_dict
    from birotor.experiment import dump_json, versions
    from birotor.files import atomic_write_text
    from birotor.robust import tune_cmaes
    from birotor.sim import float64

    enable_compile_cache()
    g_total = cma["generations"]
    with float64(), Progress(g_total, not args.quiet, unit=" generations") as bar:
        first: list[int] = []  # the first generation this process flies (a resumed tuning skips some)

        def show(gen: Any, state: Any) -> None:
            if not first:
                first.append(gen.index)
            done = gen.index + 1
            # time left by flown seconds: a generation of 50 s flights costs five of 10 s
            rate = bar.elapsed / sum(horizons[first[0]:done])
            bar.update(done, f"horizon {gen.horizon:g} s, best {gen.best_cost:.5g} (ever "
                       f"{state.best_cost:.5g}), success {100 * gen.success:.0f} %, "
                       f"{rate * sum(horizons[done:]):.0f} s left")
            if done < g_total and horizons[done] != gen.horizon:  # a new flight length: a new program
                bar.step(f"compiling the {horizons[done]:g} s flight of generation {done + 1}")

        n_flights = cma["population"] * cma["draws"]
        bar.step(f"compiling the {horizons[0]:g} s flight of {cma['population']} x {cma['draws']} = "
                 f"{n_flights} runs (a minute or more; the first generation waits for it)")
        res = tune_cmaes(spec, unc, objective, cma["population"], cma["draws"], g_total, cma["sigma0"],
                         schedule, out / "state.pickle", args.resume, show,
                         settings={"method": "cmaes", "heldout": cma["heldout"]})
    tune_s = time.perf_counter() - t_start
    if not args.quiet:
        print(f"birotor: flying the {cma['heldout']} held-out draws with the start and the tuned gains",
              file=sys.stderr)
    with float64():
        held = heldout(spec, unc, objective, {"start": spec.controller, "tuned": res.controller},
                       cma["heldout"])
        before, after = _evaluate(spec, spec.controller), _evaluate(spec, res.controller)
    tuned = gains_to_dict(res.controller.gains)
    h_t, h_s = held["tuned"], held["start"]
    header = [f"birotor tune --method cmaes: {spec.controller_name} on {spec.trajectory.kind}, "
              f"{g_total} generations of {cma['population']} x {cma['draws']}, seed {spec.seed}",
              f"command: {command_line(argv)}",
              f"held-out draws ({cma['heldout']}): completed {h_s['k']}/{h_s['n']} (start) -> "
              f"{h_t['k']}/{h_t['n']}, mean cost {h_s['mean_cost']:.6g} -> {h_t['mean_cost']:.6g}",
              "fly it: birotor simulate --config gains.toml (with the same trajectory and vehicle)"]
    atomic_write_text(out / "gains.toml", gains_toml(spec.controller_name, tuned, header))
    _write_history(out / "history.csv", res)
    atomic_write_text(out / "heldout.json", dump_json(held))
    _write_comparison(out, spec, before, after, held)
    _figure(out / "convergence.png", res, spec)
    status = "ok" if after["status"] in ("ok", "saturated") else "failed"
    record["config_start"] = record["config"]
    record["config"] = dataclasses.replace(spec, controller=res.controller).to_dict()
    record.update({"status": status, "versions": versions(),
                   "result": {"gains": tuned, "best_cost": res.state.best_cost, "heldout": held,
                              "before": before, "after": after},
                   "timing": {"tune_s": tune_s, "total_s": time.perf_counter() - t_start}})
    atomic_write_text(out / "run.json", dump_json(record))
    if not args.quiet:
        print(f"{spec.controller_name} on {spec.trajectory.kind}: held-out completed "
              f"{h_s['k']}/{h_s['n']} -> {h_t['k']}/{h_t['n']} (95 % interval "
              f"{100 * h_t['low']:.1f}-{100 * h_t['high']:.1f} %); "
              f"nominal int e^2 {before['int_e_sq']:.4g} -> {after['int_e_sq']:.4g}, {after['status']}; "
              f"{tune_s:.0f} s; {outdir.label(out / 'gains.toml')}")
    return 0 if status == "ok" else 1


def heldout(spec: Any, unc: Any, objective: Any, controllers: dict[str, Any], n: int) -> dict[str, Any]:
    """Each controller on ``n`` held-out draws (full flights; a batch of ``n`` each, which with
    the default ``n = population x draws`` is the generations' compiled batch): completed ``k``
    of the valid draws with the 95 % Wilson interval, the mean cost and the median of
    ``int e^2`` over the completed flights."""
    import numpy as np

    from birotor.robust import fly_candidates, heldout_draws
    from birotor.stats import wilson_interval

    ds = heldout_draws(spec, unc, n)
    out: dict[str, Any] = {"draws": int(ds.valid.sum()), "seed": ds.seed}
    for name, ctrl in controllers.items():
        costs, done, res = fly_candidates(spec, [ctrl], ds, spec.sim.duration, objective)
        ok = done[0][ds.valid]
        e2 = np.asarray(res.metrics["int_e_sq"], dtype=float)[ds.valid][ok]
        k, m = int(ok.sum()), int(ok.size)
        low, high = wilson_interval(k, m)
        out[name] = {"k": k, "n": m, "rate": k / m if m else float("nan"), "low": low, "high": high,
                     "mean_cost": float(np.mean(costs[0][ds.valid])) if m else float("nan"),
                     "median_int_e_sq": float(np.median(e2)) if k else float("nan")}
    return out


def _write_history(path: Path, res: Any) -> None:
    import numpy as np

    from birotor.files import atomic_path

    theta0 = res.space.initial()
    keys = ["generation", "horizon", "best_cost", "median_cost", "success", "sigma", "seconds"]
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(keys + [f"mean_{c}" for c in res.space.columns()])
        for g in res.state.history:
            finite = g.costs[np.isfinite(g.costs)]
            theta, i = {}, 0
            for k, v in theta0.items():
                theta[k] = g.mean[i:i + np.atleast_1d(v).size]
                i += np.atleast_1d(v).size
            w.writerow([g.index, repr(g.horizon), repr(g.best_cost),
                        repr(float(np.median(finite))) if finite.size else "inf", repr(g.success),
                        repr(g.sigma), repr(g.seconds)] + [repr(float(x)) for x in res.space.flat(theta)])


def _write_comparison(out: Path, spec: Any, before: dict, after: dict, held: dict) -> None:
    from birotor.files import atomic_write_text

    hs, ht = held["start"], held["tuned"]
    rows = [("held-out draws completed", f"{hs['k']}/{hs['n']}", f"{ht['k']}/{ht['n']}"),
            ("held-out 95 % interval", f"{100 * hs['low']:.1f}-{100 * hs['high']:.1f} %",
             f"{100 * ht['low']:.1f}-{100 * ht['high']:.1f} %"),
            ("held-out mean cost", f"{hs['mean_cost']:.5g}", f"{ht['mean_cost']:.5g}"),
            ("held-out median int e^2 (m^2 s)", f"{hs['median_int_e_sq']:.5g}",
             f"{ht['median_int_e_sq']:.5g}"),
            ("nominal int e^2 (m^2 s)", f"{before['int_e_sq']:.5g}", f"{after['int_e_sq']:.5g}"),
            ("nominal status", before["status"], after["status"])]
    md = [f"# {spec.controller_name} on {spec.trajectory.kind}, {spec.sim.duration:g} s: start and "
          "robust-tuned gains", "", "| quantity | start | tuned |", "|---|---|---|"]
    md += [f"| {q} | {a} | {b} |" for q, a, b in rows]
    atomic_write_text(out / "comparison.md", "\n".join(md) + "\n")
    atomic_write_text(out / "comparison.csv", "quantity,start,tuned\n"
                      + "".join(f'"{q}","{a}","{b}"\n' for q, a, b in rows))


def _figure(path: Path, res: Any, spec: Any) -> None:
    import numpy as np

    from birotor.figures import plt, save

    h = res.state.history
    g = np.array([x.index for x in h])
    best = np.array([x.best_cost for x in h])
    med = np.array([float(np.median(x.costs[np.isfinite(x.costs)])) if np.isfinite(x.costs).any()
                    else np.nan for x in h])
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True, layout="constrained")
    for hz in sorted(set(x.horizon for x in h)):
        m = np.array([x.horizon == hz for x in h])
        a.semilogy(g[m], best[m], ".-", ms=4, label=f"best, horizon {hz:g} s")
        a.semilogy(g[m], med[m], ":", lw=1, color=a.lines[-1].get_color())
    a.set_ylabel("mean cost over the draws")
    a.legend(fontsize=8)
    a.set_title(f"birotor tune --method cmaes: {spec.controller_name} on {spec.trajectory.kind} "
                "(dotted: the generation's median)", fontsize=9)
    b.plot(g, [100 * x.success for x in h], ".-", ms=4)
    b.set_ylabel("flights completed [%]")
    b.set_xlabel("generation")
    b.set_ylim(-2, 102)
    from matplotlib.ticker import MaxNLocator

    b.xaxis.set_major_locator(MaxNLocator(integer=True))  # generations are whole
    save(fig, path.parent, path.stem, formats=("png",))


__all__ = ["CMA_OUTPUTS", "DRAWS", "GENERATIONS", "POPULATION", "heldout", "run_cmaes"]
