"""The self-contained reproduction report: one HTML page, figures embedded, no network needed."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Any

from birotor.report.items import FIGURES, ITEMS
from birotor.report.table4 import (
    CONTROLLER_ORDER,
    CONTROLLER_TITLES,
    PAPER_TABLE4,
    _fmt,
    completed,
    ex_bound_text,
    status_note,
)

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.8em}
table{border-collapse:collapse;font-size:.85em;margin:.8em 0}
th,td{border:1px solid #bbb;padding:.3em .5em;text-align:right}th{background:#f0f0f0}
td:first-child,th:first-child{text-align:left}
.fail{color:#a00}.ok{color:#070}figure{margin:1.5em 0}figcaption{font-size:.9em;color:#444}
img{max-width:100%;border:1px solid #eee}pre{background:#f7f7f7;padding:.6em;overflow-x:auto;
font-size:.8em}details{margin:.4em 0}code{background:#f3f3f3;padding:0 .2em}
"""


def _esc(x: Any) -> str:
    """``x`` as text safe inside an element or a quoted attribute (quotes escaped too)."""
    return html.escape(str(x), quote=True)


def _num(x: Any, fmt: str) -> str:
    """A number formatted with ``fmt``, or the escaped text of whatever else ``x`` is."""
    try:
        return format(float(x), fmt)
    except (TypeError, ValueError):
        return _esc(x)


def _table4_html(rows: list[dict[str, Any]]) -> str:
    head = "<tr><th rowspan=2>Integral</th>" + "".join(
        f"<th colspan=4>{_esc(CONTROLLER_TITLES[c])}</th>" for c in CONTROLLER_ORDER) + "</tr>"
    head += "<tr>" + "<th>ours</th><th>ours (bounded)</th><th>paper</th><th>diff</th>" * 3 + "</tr>"
    body = []
    for r in rows:
        cells = [f"<td>{_esc(r['label'])}</td>"]
        for c in CONTROLLER_ORDER:
            for v in ("strict", "bounded"):
                val = r.get(f"{c}_{v}")
                note = status_note(r, c, v)
                cls = "" if completed(r, c, v) else ' class="fail"'
                cells.append(f"<td{cls}>{'—' if val is None else _esc(_fmt(val) + note)}</td>")
            cells.append(f"<td>{_esc(_fmt(r[f'{c}_paper']))}</td>")
            rel = r.get(f"{c}_rel")
            cells.append(f"<td>{'—' if rel is None else _esc(f'{100 * rel:+.1f} %')}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table>{head}{''.join(body)}</table>"


def _runs_html(summary: dict[str, Any]) -> str:
    rows = []
    for k, r in summary["runs"].items():
        cls = "fail" if r["failed"] else "ok"
        m = r["metrics"]
        rows.append(
            f"<tr><td>{_esc(k)}</td><td class={cls}>{_esc(r['status'])}</td>"
            f"<td>{_num(r['end_time'], '.3f')}</td><td>{_esc(r['saturated_steps'])}</td>"
            f"<td>{_esc(_fmt(m['int_e_sq']))}</td><td>{_num(m['final_position_error'], '.4g')}</td>"
            f"<td>{_esc(r['reason'])}</td></tr>")
    return ("<table><tr><th>run (scenario-variant-controller)</th><th>status</th><th>end time [s]"
            "</th><th>saturated steps</th><th>∫e² dt</th><th>final error [m]</th><th>reason</th>"
            "</tr>" + "".join(rows) + "</table>")


def compare_discussion(c: dict[str, Any]) -> list[str]:
    """The conclusions of the verdict over uncertainty (``birotor compare``), per path, from its
    rows: the best entrant with its interval, which entrants complete 99 % of the draws, the
    differences that are real, and the nominal error of the best robust entrant against the best
    nominal-tuned one."""
    par = []
    for path in dict.fromkeys(r["path"] for r in c["rows"]):
        rows = [r for r in c["rows"] if r["path"] == path]
        ref = next(r for r in rows if r["reference"])
        pct = lambda x: f"{100 * x:.1f} %"
        high = [r["entrant"] for r in rows if r["success"] >= 0.99]
        worse = [r["entrant"] for r in rows if not r["reference"] and r["success_diff_high"] < 0]
        txt = (f"<b>Which controller flies it ({_esc(path)})?</b> On the exact rigid body with actuator "
               f"lags, wind, turbulence and noise, over {ref['flown']} held-out draws of the example "
               f"uncertainty, {_esc(ref['entrant'])} completes the most: {ref['completed']}/{ref['flown']} "
               f"({pct(ref['success'])}, 95 % Wilson interval {pct(ref['success_low'])}-"
               f"{pct(ref['success_high'])}), median ∫e² {_num(ref['int_e_sq_q50'], '.4g')} m² s. ")
        txt += (f"At least 99 % of the draws: {_esc(', '.join(high))}. " if high else
                "No entrant completes 99 % of the draws. ")
        if worse:
            txt += (f"Completing fewer, by a paired difference whose 95 % interval excludes 0: "
                    f"{_esc(', '.join(worse))}. ")
        flies = lambda r, kind: r["entrant"].endswith(kind) and r["nominal_status"] in ("ok", "saturated")
        robust = [r for r in rows if flies(r, " robust")]
        tuned = [r for r in rows if flies(r, " tuned")]
        if robust and tuned:
            br = max(robust, key=lambda r: (r["success_low"], -r["int_e_sq_q50"]))
            bt = min(tuned, key=lambda r: r["nominal_int_e_sq"])
            ratio = br["nominal_int_e_sq"] / bt["nominal_int_e_sq"]
            txt += (f"On the nominal vehicle (ideal actuators and sensors, still air) {_esc(br['entrant'])} "
                    f"has ∫e² {_num(br['nominal_int_e_sq'], '.4g')} m² s, {100 * (ratio - 1):+.0f} % against "
                    f"the best nominal-tuned entrant ({_esc(bt['entrant'])}, "
                    f"{_num(bt['nominal_int_e_sq'], '.4g')} m² s).")
        par.append(txt)
    return par


def discussion(summary: dict[str, Any], rows: list[dict[str, Any]] | None) -> list[str]:
    """Paragraphs (HTML) of the honest discussion, with the numbers of this run."""
    runs = summary["runs"]
    par: list[str] = []
    if rows is not None:
        rel = {r["metric"]: r.get("cbfl_rel") for r in rows}
        ours_ex = next(r["cbfl_strict"] for r in rows if r["metric"] == "int_ex_sq")
        good = [k for k in ("int_u1_sq", "int_u2_sq", "int_ey_sq", "int_ez_sq")
                if rel.get(k) is not None]
        txt = ", ".join(f"{k.replace('int_', '∫').replace('_sq', '²')} {100 * rel[k]:+.1f} %"
                        for k in good)
        cfg = summary["configs"].get("paraboloid-strict-cbfl", {}).get("controller", {})
        kp, kd = cfg.get("kp", [2.0])[0], cfg.get("kd", [2.0])[0]
        J, sentence = ex_bound_text(kp, kd, -1.25)
        par.append(
            "<b>CBFL against Table 4.</b> With the printed gains, our CBFL integrals of u1², u2², "
            f"e_y² and e_z² differ from the paper's by {_esc(txt)}. Our ∫e_x² dt is "
            f"{_esc(_fmt(ours_ex))} against the paper's {PAPER_TABLE4['int_ex_sq']['cbfl']}: "
            f"{_esc(sentence)} Our value sits above that linear figure ({J:.3f}) because the "
            "vehicle starts level and must first pitch to its hover attitude, and the forward "
            "thrust u1 that pitches it also pushes it along x. The paper's entry is not reachable "
            "with its own x gains (docs/errata.md, E12).")
    strict_fail = [k for k, r in runs.items() if "-strict-" in k and r["failed"]]
    if strict_fail:
        lst = ", ".join(f"{k} ({runs[k]['status']} at {runs[k]['end_time']:.2f} s)"
                        for k in strict_fail)
        par.append(
            "<b>Backstepping and feedback linearization with the paper's gains do not complete "
            f"the flights in our model:</b> {_esc(lst)}. In both, the outer loop asks for more "
            "than the vehicle can give within a second of the start: from 10 m of initial error "
            "the demanded vertical force u_z heads for zero and below (the vehicle would have to "
            "pull itself down) or the roll and pitch commands run towards 90°, and the algebraic "
            "loop of eq. (62)-(64), (55) and (85) in u1 has no solution within its tolerance "
            "(status loop_unsolved: no thrust u1 is consistent with the commands it implies) or "
            "eq. (53)-(55) have none (singular). Backstepping's Table 2 gains make the altitude "
            "loop (poles -3 ± 1j) exactly as fast as the pitch loop (poles -3 ± 1j), so the "
            "cascade has no separation of time scales; "
            "CBFL's inner loop (poles -5.5 ± 0.87j) is about twice as fast as BS's. The paper "
            "reports all three completing and does not say how it handled such demands.")
    bounded = {k: r for k, r in runs.items() if "-bounded-" in k}
    if bounded:
        lst = "; ".join(f"{k.split('-')[-1]} on the {k.split('-')[0]}: {r['status']}, ∫e² = "
                        f"{_fmt(r['metrics']['int_e_sq'])}, final error "
                        f"{r['metrics']['final_position_error']:.3g} m" for k, r in bounded.items())
        par.append(
            "<b>With bounded commands</b> (roll/pitch commands limited to 0.5 rad and a thrust floor "
            f"u_z ≥ 0.2 m g, which the paper does not have): {_esc(lst)}. These runs "
            "are saturated by construction during the first seconds; they show the ranking the "
            "controllers reach when their demands are kept realisable.")
    done = {k.split("-")[-1]: r for k, r in runs.items() if k.startswith("paraboloid-strict-")
            and not r["failed"]}
    if len(done) > 1:
        best = min(done, key=lambda c: done[c]["metrics"]["int_e_sq"])
        par.append(f"<b>Which controller is best?</b> Among the completed eq. (91) runs with the paper's "
                   f"gains, {_esc(CONTROLLER_TITLES.get(best, best))} has the smallest ∫e² dt.")
    elif len(done) == 1:
        only = next(iter(done))
        par.append("<b>Which controller is best?</b> With the paper's gains only "
                   f"{_esc(CONTROLLER_TITLES.get(only, only))} completes eq. (91) in our model, so the "
                   "paper's claim that CBFL beats the other two cannot be checked on equal terms; "
                   "the bounded variant above compares them where all three complete.")
    if "compare" in summary:
        par += compare_discussion(summary["compare"])
    par.append(
        "<b>Where the model differs from the printed equations.</b> We integrate the equations of "
        "motion derived from Euler's equation with the full inertia of eq. (8) and the rotor momentum; "
        "several printed signs disagree with that derivation (eq. 1, 21, 23, 29, 39, 46, 47) and eq. (33) "
        "has a dimensional slip; each departure is listed in docs/errata.md with the test that shows it. "
        "Friction coefficients are zero (the paper gives none). The ADAMS co-simulation is not "
        "reproduced: Fig. 7 shows our model alone on the eq. (89) circle. The algebraic loop between "
        "eq. (62)-(64) and eq. (85) is solved exactly at every step (Newton), and the commanded "
        "angles' derivatives are neglected, as eq. (83)-(88) print them; the feedback-linearization "
        "gains are ours (the paper gives none: docs/controllers.md).")
    return par


def _figure(png: Path, alt: str, caption: str) -> str:
    data = base64.b64encode(png.read_bytes()).decode("ascii")
    return (f'<figure><img alt="{_esc(alt)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{_esc(caption)}</figcaption></figure>")


def _validation_html(v: dict[str, Any], folder: Path) -> str:
    """The validation section (``birotor validate``'s summary and figures from ``folder``)."""
    parts = ["<h2 id=validation>Validation: the model against an exact rigid body and MuJoCo</h2>",
             "<p>The paper validated its model by co-simulating CBFL with an ADAMS multibody model "
             "(section 5.1-5.2, eq. 89, Fig. 7-9). Here the same scenario flies against three plants: "
             "the paper's model (eq. 29, which takes Euler rates for body rates, eq. 9), an exact rigid "
             "body (unit quaternion, body rates) and MuJoCo (a model generated from the vehicle, "
             "rotors spinning as bodies). Details: <code>docs/validation.md</code>.</p>"]
    for case, c in v["cases"].items():
        parts.append(f"<h3>Co-simulation of eq. (89): {_esc(c['vehicle'])}, from the "
                     f"{_esc(c.get('start', 'rest-level'))} start</h3><table><tr><th>plant"
                     "</th><th>status</th><th>ended at (s)</th><th>RMS error (m)</th><th>final error (m)"
                     "</th><th>reason</th></tr>")
        for p, r in c["runs"].items():
            cls = "fail" if r["status"] not in ("ok", "saturated") else "ok"
            parts.append(f"<tr><td>{_esc(p)}</td><td class={cls}>{_esc(r['status'])}</td>"
                         f"<td>{_num(r['end_time_s'], '.3f')}</td>"
                         f"<td>{_num(r['rms_position_error_m'], '.4g')}</td>"
                         f"<td>{_num(r.get('final_position_error_m', ''), '.3g')}</td>"
                         f"<td style='text-align:left'>{_esc(r['reason'])}</td></tr>")
        parts.append("</table><table><tr><th>pair</th><th>over (s)</th><th>position max (m)</th>"
                     "<th>position RMS (m)</th><th>φ max (rad)</th><th>θ max (rad)</th>"
                     "<th>ψ max (rad)</th></tr>")
        for a in c["agreement"]:
            parts.append(f"<tr><td>{_esc(a['pair'])}</td><td>{_num(a['common_time_s'], '.3f')}</td>"
                         + "".join(f"<td>{_num(a[k], '.3g')}</td>" for k in (
                             "position_max_m", "position_rms_m", "phi_max_rad", "theta_max_rad",
                             "psi_max_rad")) + "</tr>")
        parts.append("</table>")
        png = folder / "figures" / f"{case}-euler.png"
        if png.is_file():
            parts.append(_figure(png, f"Euler angles, {case}", f"Co-simulation of eq. (89), CBFL, "
                                 f"{c['vehicle']}: Euler angles on the three plants (file "
                                 f"validation/figures/{case}-euler.png; paths and errors beside it)."))
    ol = v.get("open_loop", {})
    lim, rate = ol.get("paper_model_limit", {}), ol.get("paper_model_limit_rate_rad_s", {})
    if lim:
        parts.append(f"<h3>Open loop: where eq. (9) stops holding</h3><p>The same inputs from hover "
                     f"({_num(ol.get('duration_s'), 'g')} s) on the three plants, for manoeuvres of "
                     f"growing amplitude. The paper's model passes 1 cm at amplitude "
                     f"{_num(lim.get('position'), '.3g')} (Euler rates up to "
                     f"{_num(rate.get('position'), '.3g')} "
                     f"rad/s) and 1° at amplitude {_num(lim.get('angle'), '.3g')} (rates up to "
                     f"{_num(rate.get('angle'), '.3g')} rad/s); the exact rigid body and MuJoCo agree to "
                     "about 1e-6 m.</p>")
        png = folder / "figures" / "open-loop.png"
        if png.is_file():
            parts.append(_figure(png, "open-loop study", "Largest position and Euler-angle difference "
                                 "between the plants against the amplitude of the manoeuvre (file "
                                 "validation/figures/open-loop.png)."))
    return "".join(parts)


def _tuned_html(t: dict[str, Any]) -> str:
    """The fair comparison: every controller tuned on the same objective (birotor tune)."""
    from birotor.report.tuned import QUANTITIES, VARIANT_TITLES

    head = ("<tr><th>path</th><th>controller</th><th>gains</th><th>status</th>"
            + "".join(f"<th>{_esc(lab)}</th>" for _, lab in QUANTITIES)
            + "<th>drawn vehicles: completed; ∫e² 5-50-95 %</th></tr>")
    body = []
    for r in t["rows"]:
        cls = "" if r["completed"] else ' class="fail"'
        status = r["status"] if r["completed"] else f"{r['status']} at {r['end_time']:.3g} s"
        sp = (f"{r['spread_completed']}/{r['spread_runs']}; {_fmt(r['spread_int_e_sq_q05'])} - "
              f"{_fmt(r['spread_int_e_sq_q50'])} - {_fmt(r['spread_int_e_sq_q95'])}"
              if "spread_runs" in r else "")
        body.append(f"<tr><td>{_esc(r['scenario'])}</td><td>{_esc(r['controller'])}</td>"
                    f"<td>{_esc(VARIANT_TITLES[r['variant']])}</td><td{cls}>{_esc(status)}</td>"
                    + "".join(f"<td>{_esc(_fmt(r[k]))}</td>" for k, _ in QUANTITIES)
                    + f"<td>{_esc(sp)}</td></tr>")
    src = ("tuned again by this run (--retune)" if t["gains"] == "retuned" else
           "shipped with birotor (birotor/data/tuned), made by the commands below")
    cmds = "".join(f"<li><code>{_esc(' '.join(c))}</code></li>" for c in t["commands"].values())
    verdict = "".join(f"<p>{_esc(v)}</p>" for v in t["verdict"])
    return ("<h2 id=tuned>Each controller at its best</h2><p>FL, BS and CBFL each tuned by "
            "<code>birotor tune</code> on the same objective (the Table 4 integrals per second with "
            "penalties for a demanded thrust near zero; docs/tuning.md), from the paper's gains and "
            "initial state, on the Table 1 vehicle without limits, flown here as the paper's "
            f"controllers are (no thrust floor). Gains: {_esc(src)}. The last column flies the tuned "
            "gains on 20 vehicles drawn from the example uncertainty file (mass 3 %, thrust and drag "
            f"coefficients, rotor height).</p>{verdict}<table>{head}{''.join(body)}</table>"
            f"<ul>{cmds}</ul>")


def _exact_html(e: dict[str, Any]) -> str:
    """The verdict on the exact physics: every variant on each plant, from both starts."""
    from birotor.report.exact import PLANT_TITLES, QUANTITIES, SCENARIO_TITLES, status_text

    plants = e["plants"]
    where = "; ".join(f"{_esc(PLANT_TITLES.get(p, p))} (<code>{_esc(p)}</code>): "
                      f"{_esc(', '.join(SCENARIO_TITLES.get(s, s) for s in v['scenarios']))}, "
                      f"{_num(v['duration'], 'g')} s" for p, v in plants.items())
    variants = "; ".join(f"<code>{_esc(n)}</code> = {_esc(v['controller'])}"
                         + (f" {_esc(json.dumps(v['options'], sort_keys=True))}" if v["options"] else "")
                         + (" with the shipped tuned gains" if v["tuned"] else "")
                         for n, v in e["variants"].items())
    parts = ["<h2 id=exact>The verdict on the exact physics</h2>",
             "<p>Everything above flies the paper's model (eq. 29, plant <code>paper</code>) from the "
             "paper's level start. Here every controller variant flies the same paths on each plant "
             f"named, from the level start (<code>rest-level</code>) and from the hover trim at the "
             f"origin (<code>trim</code>; Table 1's vehicle hovers pitched by −14.0°, so the level "
             f"start is not an equilibrium of it): {where}. Each number holds on the plant its table "
             f"names. Variants: {variants}. The loop residual is the largest |Φ(u1) − u1| of the "
             "algebraic loop over every valid step (the controller's <code>loop_tol</code> is 1e-9 N; "
             f"rows above it: {_esc(e['loop_residual_violations'])}). Files: exact.md, exact.csv.</p>"]
    parts += [f"<p>{_esc(v)}</p>" for v in e["verdict"]]
    for plant in dict.fromkeys(r["plant"] for r in e["rows"]):
        rows = [r for r in e["rows"] if r["plant"] == plant]
        parts.append(f"<h3>On {_esc(PLANT_TITLES.get(plant, plant))} (<code>{_esc(plant)}</code>)</h3>"
                     "<table><tr><th>path</th><th>variant</th><th>start</th><th>status</th>"
                     + "".join(f"<th>{_esc(lab)}</th>" for _, lab in QUANTITIES)
                     + "<th>max loop residual (N)</th><th>reason</th></tr>")
        for r in rows:
            cls = "" if r["completed"] else ' class="fail"'
            parts.append(f"<tr><td>{_esc(SCENARIO_TITLES.get(r['scenario'], r['scenario']))}</td>"
                         f"<td>{_esc(r['variant'])}</td><td>{_esc(r['start'])}</td>"
                         f"<td{cls}>{_esc(status_text(r))}</td>"
                         + "".join(f"<td>{_esc(_fmt(r[k]))}</td>" for k, _ in QUANTITIES)
                         + f"<td>{_num(r['max_loop_residual'], '.2g')}</td><td style='text-align:left'>"
                         f"{'' if r['completed'] else _esc(r['reason'])}</td></tr>")
        parts.append("</table>")
    return "".join(parts)


def _compare_html(c: dict[str, Any], out: Path) -> str:
    """The verdict over uncertainty (``birotor compare``): per path, each entrant's success with
    its Wilson interval, its median int e^2, its nominal flight and the paired differences against
    the path's reference; the two figures."""
    t = c.get("timing", {})
    parts = ["<h2 id=compare>The verdict over uncertainty</h2>",
             f"<p>{_esc(c['title'])}. Every entrant of a path flies the same held-out draws (vehicles of "
             "the example uncertainty file, actuator numbers, noise and turbulence streams), from a seed "
             "that tuning never draws from. Success: completed the 50 s flight, with the 95 % Wilson "
             "interval; int e²: over the completed runs, median with its 95 % bootstrap interval; "
             "Δ: paired differences against the path's reference (the highest Wilson lower bound), with "
             "95 % paired-bootstrap intervals, <b>bold</b> where the interval excludes 0. Nominal: the "
             "nominal vehicle on the same plant, ideal actuators and sensors, still air. "
             f"Results: {_esc(c['source'])}; command <code>{_esc(c['command'])}</code>"
             + (f", {_num(t.get('total_s', float('nan')) / 60, '.0f')} min" if t.get("total_s") else "")
             + ". Files: compare/verdict.md, compare/verdict.csv.</p>"]
    paths = dict.fromkeys(r["path"] for r in c["rows"])
    for path in paths:
        rows = [r for r in c["rows"] if r["path"] == path]
        parts.append(f"<h3>{_esc(path)}</h3><table><tr><th>entrant</th><th>completed</th><th>success "
                     "(95 % CI)</th><th>median int e² (m² s)</th><th>nominal int e²</th><th>Δ success "
                     "(pp)</th><th>Δ int e² (median)</th></tr>")
        for r in rows:
            pct = lambda x: _num(100 * x, ".1f")
            ds = ("reference" if r["reference"] else
                  f"{100 * r['success_diff']:+.1f} [{100 * r['success_diff_low']:+.1f}, "
                  f"{100 * r['success_diff_high']:+.1f}]")
            de = ("reference" if r["reference"] else f"{r['int_e_sq_diff']:+.4g} "
                  f"[{r['int_e_sq_diff_low']:+.4g}, {r['int_e_sq_diff_high']:+.4g}]")
            real = lambda lo, hi: lo == lo and hi == hi and (lo > 0 or hi < 0)
            if not r["reference"] and real(r["success_diff_low"], r["success_diff_high"]):
                ds = f"<b>{ds}</b>"
            if not r["reference"] and real(r["int_e_sq_diff_low"], r["int_e_sq_diff_high"]):
                de = f"<b>{de}</b>"
            cls = "fail" if r["completed"] < r["flown"] else "ok"
            nom = (_num(r["nominal_int_e_sq"], ".4g") if r["nominal_status"] in ("ok", "saturated")
                   else _esc(r["nominal_status"]))
            parts.append(f"<tr><td>{_esc(r['entrant'])}</td><td class={cls}>{r['completed']}/"
                         f"{r['flown']}</td><td>{pct(r['success'])} ({pct(r['success_low'])}-"
                         f"{pct(r['success_high'])})</td><td>{_num(r['int_e_sq_q50'], '.4g')} "
                         f"[{_num(r['int_e_sq_q50_low'], '.4g')}, {_num(r['int_e_sq_q50_high'], '.4g')}]"
                         f"</td><td>{nom}</td><td>{ds}</td><td>{de}</td></tr>")
        parts.append("</table>")
    for name, caption in (
            ("success", "Success rate of every entrant with its 95 % Wilson interval, per path"),
            ("paired", "Paired differences against each path's reference, with 95 % paired-bootstrap "
                       "intervals")):
        png = out / c["folder"] / f"{name}.png"
        if png.is_file():
            parts.append(_figure(png, name, f"{caption} (file compare/{name}.png)."))
    return "".join(parts)


def _animation_html(a: dict[str, Any], out: Path) -> str:
    data = base64.b64encode((out / a["file"]).read_bytes()).decode("ascii")
    return ("<h2 id=animation>Animation</h2><p>CBFL on the circle of eq. (90), run "
            f"<code>{_esc(a['run'])}</code>, {a['frames']} frames at {_num(a['fps'], 'g')} fps, "
            f"{_num(a['speed'], 'g')}× real time (<code>birotor animate</code>; file "
            f"{_esc(a['file'])}).</p><video controls muted loop playsinline style='max-width:100%' "
            f"src=\"data:video/mp4;base64,{data}\"></video>")


def write_report(path: Path, summary: dict[str, Any], rows: list[dict[str, Any]] | None,
                 fig_files: dict[str, list[Path]], results: dict[Any, Any]) -> Path:
    """Write the report page; figures are embedded as base64 PNG (no external URL)."""
    parts = [f"<!DOCTYPE html><html lang=en><head><meta charset=utf-8><title>birotor: "
             f"reproduction of 'Lyapunov-Based Tracking Control of a Bi-Rotor'</title>"
             f"<style>{CSS}</style></head><body>",
             "<h1>Reproduction of <i>Lyapunov-Based Tracking Control of a Bi-Rotor</i></h1>",
             f"<p>Generated by <code>birotor reproduce</code> in {_num(summary['elapsed_s'], '.0f')} s. "
             "Items: "
             f"{_esc(', '.join(summary['items']))}. The reproduction of the paper (Table 4, the figures, the "
             "tuned gains) flies the paper's model (eq. 29, plant <code>paper</code>): every such run "
             "starts at rest, level, at the origin and flies 50 s at 1 kHz on the Table 1 vehicle, with "
             "the paper's gains (Table 2, 3) unless it says otherwise, in still air and "
             "without friction, rotor drag or body drag, as the paper does (it gives none of them; "
             "<code>docs/wind.md</code> §1a adds the drags on the exact plants). The verdict on the "
             "exact physics (the rigid body and MuJoCo, from the level start and the hover trim) is in "
             "its own section, each number on the plant it names.</p>"]
    parts.append("<h2>Discussion</h2>" + "".join(f"<p>{p}</p>" for p in discussion(summary, rows)))
    if rows is not None:
        parts.append("<h2>Table 4</h2><p>Integrals over the paraboloid-hyperbolic flight of eq. (91). "
                     "<i>ours</i>: the paper's gains, no limits; <i>bounded</i>: the same gains with "
                     "roll/pitch commands within 0.5 rad and u_z ≥ 0.2 m g; <i>diff</i>: (ours − paper)/"
                     "paper for runs that completed.</p>" + _table4_html(rows))
    if "tuned" in summary:
        parts.append(_tuned_html(summary["tuned"]))
    if "exact" in summary:
        parts.append(_exact_html(summary["exact"]))
    if "compare" in summary:
        parts.append(_compare_html(summary["compare"], path.parent))
    parts.append("<h2>Runs</h2>" + _runs_html(summary))
    if "validation" in summary:
        parts.append(_validation_html(summary["validation"], path.parent / "validation"))
    if "animation" in summary:
        parts.append(_animation_html(summary["animation"], path.parent))
    if fig_files:
        from birotor.figures import FIGURE_NOTES

        parts.append("<h2>Figures</h2>")
        for it, files in fig_files.items():
            png = next(p for p in files if p.suffix == ".png")
            data = base64.b64encode(png.read_bytes()).decode("ascii")
            title = FIGURES[it][2] if it in FIGURES else ITEMS.get(it, it).rstrip(".")
            note = FIGURE_NOTES.get(FIGURES[it][1], "") if it in FIGURES else ""
            names = ", ".join(f"{p.parent.name}/{p.name}" for p in files)
            parts.append(f'<figure id="{_esc(it)}"><img alt="{_esc(ITEMS.get(it, it))}" '
                         f'src="data:image/png;base64,{data}"><figcaption>{_esc(title)}. '
                         f"{_esc(note)} (files: {_esc(names)})</figcaption></figure>")
    parts.append("<h2>Resolved configurations and versions</h2>")
    parts.append(f"<pre>{_esc(json.dumps(summary['versions'], indent=2))}</pre>")
    for k, cfg in summary["configs"].items():
        parts.append(f"<details><summary>{_esc(k)}</summary><pre>"
                     f"{_esc(json.dumps(cfg, indent=2, default=str))}</pre></details>")
    parts.append("</body></html>\n")
    from birotor.files import atomic_write_text

    return atomic_write_text(path, "".join(parts))
