"""Every figure the reproduction draws (Fig. 7 and 10-19 of the paper, ``birotor.figures``) has no
defect (``figures.defects``: labels cut or overlapping, legend entries with nothing to see, hidden
lines, units in parentheses), on flights at the paper's scale: 50 s, a 10 m circle at 3 m or 10 m,
one controller that stops within a second with a spike in its inputs, as backstepping does.

The flights are synthetic (no simulation: this file runs in about a second per figure); the whole
reproduction's figures, flown, are checked in the slow ``test_reproduce.py::test_table4_files`` and
wherever a test writes a figure (``BIROTOR_CHECK_FIGURES=1`` in ``conftest.py``).
"""

from __future__ import annotations

import numpy as np
import pytest

from birotor import figures as F
from birotor.sim import Result, Status


def _flight(height: float, stop: float | None, spike: float, seed: int, t_end: float = 50.0) -> Result:
    """A run tracking the circle ``10 m`` about the origin at ``height`` from a start at the
    origin: the error decays with a 2 s time constant (with a small wobble); the inputs start
    with a spike of ``spike`` N and settle at hover; it stops at ``stop`` (loop unsolved)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, t_end, 0.02)
    w = 2 * np.pi / 25.0
    ref = np.stack([10 * np.cos(w * t), 10 * np.sin(w * t), np.full_like(t, height), np.zeros_like(t)], -1)
    decay = np.exp(-t / 2.0)[:, None]
    pos = ref[:, :3] * (1 - decay) + 0.05 * np.sin(3 * t)[:, None] * decay
    pos = pos + 1e-3 * rng.standard_normal((t.size, 3))
    state = np.zeros((t.size, 12))
    state[:, [0, 2, 4]] = pos
    state[:, [1, 3, 5]] = np.gradient(pos, t, axis=0)
    gain = 1.0 + 0.15 * seed  # each run its own attitude transient
    state[:, 6] = 0.3 * gain * decay[:, 0] * np.sin(2 * t)
    state[:, 8] = -0.2 * gain * decay[:, 0] * np.cos(2 * t)
    state[:, 10] = 0.05 * gain * decay[:, 0] * np.sin(t)
    hover = np.array([13.1, 52.5, 0.0, 0.0])
    inputs = hover + np.array([spike, 4 * spike, -gain, 10.0 * gain]) * np.exp(-t / 0.3)[:, None]
    tilt = 0.2444 + 0.1 * gain * decay[:, 0] * np.sin(t)
    act = np.stack([np.full_like(t, 438.0), np.full_like(t, 438.0), tilt, tilt], -1)
    valid = np.ones(t.size, bool) if stop is None else t <= stop
    status = Status.OK if stop is None else Status.LOOP_UNSOLVED
    end = t_end if stop is None else float(t[valid][-1])
    err = np.linalg.norm(pos - ref[:, :3], axis=1)
    z4 = np.zeros(4)
    return Result(t=t, state=state, ref=ref, inputs=inputs, actuators=act, actual=act, info={}, valid=valid,
                  position_error=err, final_state=state[valid][-1], status=np.asarray(int(status)),
                  end_time=np.asarray(end), saturated_steps=np.asarray(0), clipped_steps=z4.astype(int),
                  unallocated_rms=z4, unallocated_max=z4, metrics={}, reasons=np.asarray("synthetic"))


def _runs(height: float) -> dict[str, Result]:
    return {"cbfl": _flight(height, None, 30.0, 0), "bs": _flight(height, 0.31, 150.0, 1),
            "fl": _flight(height, 0.65, 40.0, 2), "bs (bounded)": _flight(height, None, 150.0, 3),
            "fl (bounded)": _flight(height, None, 60.0, 4)}


@pytest.mark.parametrize(("item", "height"), [("fig7", 3.0), ("fig10", 10.0), ("fig11", 10.0),
                                              ("fig12", 10.0), ("fig13", 10.0), ("fig14", 10.0)])
def test_reproduction_figures_have_no_defects(item, height):
    from birotor.report.reproduce import FIGURES

    _, kind, title = FIGURES[item]
    runs = _runs(height) if item != "fig7" else {"cbfl": _flight(height, None, 30.0, 0)}
    fig = F.KINDS[kind](runs, title)
    try:
        assert F.defects(fig) == []
    finally:
        F.plt.close(fig)


def test_fig13_inputs_fit_cbfl_and_name_what_they_clip():
    """The input figure's y axes are fitted to the CBFL curves; the runs whose spikes leave that
    range are named above the panel with their peak; the time axis gives the first 10 s most of
    the width."""
    runs = _runs(10.0)
    fig = F.fig_inputs(runs, "Fig. 13")
    try:
        ax = fig.axes[0]
        lo, hi = ax.get_ylim()
        cbfl = runs["cbfl"].inputs[:, 0]
        assert lo <= cbfl.min() and cbfl.max() <= hi < runs["bs"].inputs[:, 0].max()
        note = ax.get_title(loc="right")
        assert note.startswith("clipped, peak:") and "BS 163 N at 0.00 s" in note
        assert ax.get_xscale() == "function"
        x0, x1 = ax.transData.transform([(0.0, lo), (10.0, lo)])[:, 0]
        x50 = ax.transData.transform([(50.0, lo)])[0, 0]
        assert (x1 - x0) / (x50 - x0) == pytest.approx(F.ZOOM_SHARE, abs=0.02)
    finally:
        F.plt.close(fig)
