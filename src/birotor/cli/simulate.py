"""``birotor simulate``: one closed-loop flight, written to an output folder.

Precedence, lowest to highest: the defaults, the ``--config`` file (TOML, or a ``run.json`` whose
``config`` block repeats a run), the explicit flags (``--vehicle``, ``--controller``,
``--plant``, ``--trajectory``, ``--waypoints``, ``--duration``, ``--dt``, ``--substeps``, ``--log-every``,
``--seed``), then ``--set`` overrides.  A flag always beats the file.
"""

from __future__ import annotations

import argparse
import sys


def cmd_simulate(args: argparse.Namespace, argv: list[str]) -> int:
    from birotor.cache import enable_compile_cache
    from birotor.config import check_path, parse_set
    from birotor.experiment import (
        flag_sections,
        load_config_file,
        merge,
        prepare_out,
        resolve,
        run,
        write_outputs,
    )

    if args.out is None and not args.dry_run:
        from birotor.config import ConfigError

        raise ConfigError("--out DIR is required (or --dry-run to only check the configuration)")
    if args.out is not None:
        check_path(args.out, "--out")
    sections: dict = load_config_file(check_path(args.config, "--config")) if args.config is not None else {}
    sections, notes = flag_sections(args, sections)
    sections = merge(sections, parse_set(args.set))
    flags = [f for f, v in (("--vehicle", args.vehicle), ("--plant", args.plant),
                            ("--controller", args.controller),
                            ("--trajectory", args.trajectory), ("--waypoints", args.waypoints),
                            ("--duration", args.duration), ("--dt", args.dt),
                            ("--substeps", args.substeps), ("--log-every", args.log_every),
                            ("--seed", args.seed)) if v is not None]
    # where a value came from: the file, the flags given, --set (each merged over the one before)
    source = " + ".join(([str(args.config)] if args.config is not None else []) + flags
                        + (["--set"] if args.set else [])) or "defaults"
    spec = resolve(sections, source=source)
    for n in notes:
        print(f"birotor: note: {n}", file=sys.stderr)
    if args.dry_run:
        from birotor.experiment import dump_json

        print(dump_json(spec.to_dict()), end="")
        return 0
    prepare_out(args.out)
    enable_compile_cache()
    res, timing = run(spec)
    out = write_outputs(args.out, spec, res, timing, argv, fmt=args.format)
    st = res.status_enum()
    if not args.quiet or st.failed:
        m = res.metrics
        end = float(res.end_time)
        how = f"{st}: {res.reason()}" if st.failed else f"{st} at t={end:g} s ({res.reason()})"
        plant = "" if spec.the_plant.name == "paper" else f" ({spec.the_plant.name} plant)"
        print(f"{spec.controller_name} on {spec.trajectory.kind}{plant}: {how}; "
              f"int_e_sq={float(m['int_e_sq']):.6g}, final error {float(m['final_position_error']):.3g} m "
              f"-> {out}",
              file=sys.stderr if st.failed else sys.stdout)
    return 1 if st.failed else 0
