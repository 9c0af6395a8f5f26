"""What ``birotor reproduce`` can reproduce: the paper's scenarios, figures and Table 4.

A catalogue only (no simulation, no plotting), imported by both :mod:`birotor.report.reproduce`
and :mod:`birotor.report.html`.
"""

from __future__ import annotations

from typing import Any

CONTROLLERS = ("cbfl", "bs", "fl")
#: The command limits of the "bounded" variant (not in the paper; see docs/controllers.md).
BOUNDED = {"max_tilt_cmd": 0.5, "min_thrust": 0.2}

#: scenario -> (trajectory sections, controllers, description)
SCENARIOS: dict[str, tuple[dict[str, Any], tuple[str, ...], str]] = {
    "cosim": ({"kind": "circle", "height": 3.0}, ("cbfl",), "circle of eq. (89), 10 m radius at 3 m"),
    "circle": ({"kind": "circle"}, CONTROLLERS, "circle of eq. (90), 10 m radius at 10 m"),
    "paraboloid": ({"kind": "paraboloid"}, CONTROLLERS, "paraboloid-hyperbolic path of eq. (91)"),
}

#: item -> (scenario, figure kind, title)
FIGURES: dict[str, tuple[str, str, str]] = {
    "fig7": ("cosim", "path3d", "Fig. 7 - Circular trajectory tracking, eq. (89), CBFL"),
    "fig10": ("circle", "path3d", "Fig. 10 - Circular trajectory tracking, eq. (90)"),
    "fig11": ("circle", "euler", "Fig. 11 - Euler angles, circle of eq. (90)"),
    "fig12": ("circle", "errors", "Fig. 12 - Position errors e = x - x_r, circle of eq. (90)"),
    "fig13": ("circle", "inputs", "Fig. 13 - Control inputs, circle of eq. (90)"),
    "fig14": ("circle", "tilts", "Fig. 14 - Tilt angles, circle of eq. (90)"),
    "fig15": ("paraboloid", "path3d", "Fig. 15 - Paraboloid-hyperbolic trajectory, eq. (91)"),
    "fig16": ("paraboloid", "errors", "Fig. 16 - Position errors e = x - x_r, eq. (91)"),
    "fig17": ("paraboloid", "euler", "Fig. 17 - Euler angles, eq. (91)"),
    "fig18": ("paraboloid", "inputs", "Fig. 18 - Control inputs, eq. (91)"),
    "fig19": ("paraboloid", "tilts", "Fig. 19 - Tilt angles, eq. (91)"),
}
ITEMS: dict[str, str] = {
    **{k: v[2] for k, v in FIGURES.items()},
    "table4": "Table 4 - integrals over the eq. (91) flight, ours beside the paper's "
              "(also with bounded commands)",
    "validation": "Section 5.1-5.2 - the model validated as the paper did with ADAMS: co-simulation "
                  "of eq. (89) on the paper's model, an exact rigid body and MuJoCo, and an open-loop "
                  "study of where eq. (9) stops holding",
    "animation": "Animation of CBFL on the circle of eq. (90) (MP4, embedded in the report)",
    "tuned": "Each controller at its best: FL, BS and CBFL tuned on the same objective (birotor "
             "tune) on eq. (90) and (91), beside the paper's gains and the bounded variant",
    "exact": "The verdict on the exact physics: every controller variant (paper's gains, bounded, "
             "exact inversion, LQR, tuned) on eq. (89)-(91) on the exact rigid body, 50 s, from the "
             "level start and from the hover trim",
    "exact-paper": "The same matrix as 'exact' on the paper's model (eq. 29), both starts, for "
                   "comparison (opt-in: --only exact-paper)",
    "exact-mujoco": "The same matrix as 'exact' on MuJoCo, 10 s of eq. (89), both starts",
    "compare": "The verdict over uncertainty: every controller of eq. (91) on the same 1000 "
               "held-out draws of the example uncertainty with actuator lags, wind, turbulence and "
               "sensor noise on the exact rigid body, MuJoCo confirming 50 of them (birotor compare; "
               "the shipped results, --recompute flies them again)",
}
#: Items left out of a plain ``birotor reproduce`` (run them with ``--only``): the variant matrix
#: on the paper's model repeats, on the model the controllers invert, what ``exact`` flies on the
#: rigid body, for comparison (about 8.5 minutes on 2 cores).
OPT_IN: tuple[str, ...] = ("exact-paper",)
#: The run the animation shows, and how: (scenario, controller, frames per second, speed).
ANIMATION = ("circle", "cbfl", 20.0, 5.0)
