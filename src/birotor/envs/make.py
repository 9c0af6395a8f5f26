"""Building an environment from the same files as ``birotor simulate`` (a run config, an
uncertainty file, an objective file) and the options of :class:`~birotor.envs.core.EnvOptions`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from birotor.config import ConfigError, shorten
from birotor.envs.core import EnvOptions, FunctionalEnv, load_options

#: Vehicles drawn from an uncertainty file when ``draws`` is not given.
DEFAULT_DRAWS = 256
#: The hover task's defaults (a config's own ``[sim] duration`` and hover point win).
HOVER_DURATION = 10.0


def _sections(config: Any, source: str) -> dict[str, Any]:
    from birotor.experiment import load_config_file

    if config is None:
        return {}
    if isinstance(config, (str, Path)):
        return load_config_file(config)
    if isinstance(config, dict):
        return {k: (dict(v) if isinstance(v, dict) else v) for k, v in config.items()}
    raise ConfigError(f"{source}: config must be a run config file or a mapping of sections, got "
                      f"{shorten(config)}")


def task_sections(sections: dict[str, Any], opts: EnvOptions, source: str) -> dict[str, Any]:
    """The run config of the task: for ``hover``, a hover reference (the config's own, if its
    ``[trajectory]`` is one; otherwise the default hover point), the hover trim at that point
    as the start and a duration of :data:`HOVER_DURATION` unless ``[sim] duration`` is given."""
    if opts.task != "hover":
        return sections
    out = dict(sections)
    traj = dict(out.get("trajectory", {}))
    if traj.get("kind", "hover") != "hover":
        raise ConfigError(f"{source}: task = 'hover' flies a hover reference, but the config's "
                          f"[trajectory] is kind = {traj.get('kind')!r}; remove [trajectory] or use "
                          "task = 'track'")
    traj["kind"] = "hover"
    out["trajectory"] = traj
    from birotor.references import make_reference

    ref = make_reference("hover", {k: v for k, v in traj.items() if k != "kind"}, f"{source} [trajectory]")
    init = dict(out.get("initial", {}))
    if init and init.get("start", "trim") != "trim":
        raise ConfigError(f"{source}: task = 'hover' starts at the hover trim; remove [initial] or set "
                          "start = 'trim'")
    out["initial"] = {"start": "trim", "x": ref.x, "y": ref.y, "z": ref.z}
    sim = dict(out.get("sim", {}))
    sim.setdefault("duration", HOVER_DURATION)
    out["sim"] = sim
    return out


def make_functional(config: Any = None, *, uncertainty: str | Path | None = None,
                    objective: Any = None, seed: int = 0, source: str = "environment",
                    **options: Any) -> FunctionalEnv:
    """A :class:`~birotor.envs.core.FunctionalEnv`.

    Parameters
    ----------
    config : a run config file (as ``birotor simulate --config``) or its sections as a mapping;
        ``None``: the defaults (CBFL on eq. (91), the paper's plant).  Its ``[controller]`` is the
        base controller of ``action = "residual"``.
    uncertainty : an uncertainty file (as ``birotor montecarlo --uncertainty``): ``draws``
        vehicles (default :data:`DEFAULT_DRAWS`) are drawn from it under ``seed``, one per reset
        at random.  ``None``: the nominal vehicle.
    objective : the reward's weights, an objective file (as ``birotor tune --objective``) or a
        :class:`birotor.tune.Objective`; ``None``: the defaults.
    seed : the run's seed (the draws; the episodes' own randomness comes from the reset key).
    **options : :class:`~birotor.envs.core.EnvOptions` (``task``, ``action``, ``hold``, ...).
    """
    from birotor.experiment import resolve
    from birotor.tune import Objective, load_objective

    if "draws" in options and uncertainty is None:
        raise ConfigError(f"{source}: 'draws' = {shorten(options['draws'])} without an uncertainty file "
                          "to draw from: give uncertainty = FILE, or leave draws out")
    if uncertainty is not None:
        options.setdefault("draws", DEFAULT_DRAWS)
    opts = load_options(options, source)
    if uncertainty is not None and opts.draws < 1:
        raise ConfigError(f"{source}: 'draws' must be at least 1 with an uncertainty file, got {opts.draws}")
    sections = task_sections(_sections(config, source), opts, source)
    spec = resolve(sections, seed=seed, source=source)
    if objective is None:
        obj = Objective()
    elif isinstance(objective, Objective):
        obj = objective
    elif isinstance(objective, (str, Path)):
        obj = load_objective(objective)
    else:
        raise ConfigError(f"{source}: objective must be an objective file or a birotor.tune.Objective, "
                          f"got {shorten(objective)}")
    draws = None
    if uncertainty is not None:
        from birotor.actuators import actuator_model
        from birotor.montecarlo.uncertainty import load_uncertainty
        from birotor.robust import draw_set

        unc = load_uncertainty(uncertainty, spec.vehicle, actuator_model(spec.the_plant))
        draws = draw_set(spec, unc, spec.seed, range(opts.draws))
    return FunctionalEnv(spec, opts, obj, draws)


__all__ = ["DEFAULT_DRAWS", "HOVER_DURATION", "make_functional", "task_sections"]
