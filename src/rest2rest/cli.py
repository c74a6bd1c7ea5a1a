"""The rest2rest command: one subcommand per pipeline stage, each with --help."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from dataclasses import asdict

from . import artefacts
from .errors import Rest2restError


def _plant(args) -> None:
    from .config import plant_frame
    from .plant import PARAMETERS, Plant

    plant = Plant(**{p: getattr(args, p) for p in PARAMETERS})
    prov = artefacts.provenance({"plant": plant.as_dict()}, {})
    artefacts.write(args.out, "plant", plant_frame(plant), {"source": "nominal"}, prov)


def _design(args) -> None:
    from . import design as lp
    from .config import load_plant

    plant = load_plant(args.plant)
    spec = lp.DesignSpec(args.variant, args.dt, args.umax, args.xf, args.epsilon, args.objective, args.max_tf)
    result = lp.design(plant, spec)
    frame, meta = lp.design_table(result)
    prov = artefacts.provenance({"design": asdict(spec)}, {"plant": args.plant})
    artefacts.write(args.out, "design", frame, meta, prov)
    print(f"{spec.variant}: N = {result.N}, tf = {result.tf:.4f} s, status {result.status}")


def _inspect(args) -> None:
    art = artefacts.read(args.file)
    print(f"kind: {art.kind}")
    print(f"schema_version: {art.schema_version}")
    print(f"rows: {len(art.frame)}  columns: {', '.join(art.frame.columns)}")
    print("provenance:")
    print(json.dumps(art.provenance, indent=2, sort_keys=True))
    print("metadata:")
    scalars = {k: v for k, v in art.meta.items() if not isinstance(v, (list, dict))}
    for key, value in sorted(scalars.items()):
        print(f"  {key}: {value}")


def _plot_profiles(args) -> None:
    from .figures import input_profiles, save

    save(input_profiles([artefacts.read(path, "design") for path in args.designs]), args.out)


def _bench(args) -> None:
    from .bench import design_benchmark, write_design_benchmark

    table = design_benchmark(dts=tuple(args.dt), fine_dts=tuple(args.fine_dt))
    write_design_benchmark(table, args.out)
    print(table.to_string(index=False))


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rest2rest",
        description="Rest-to-rest motion of a two-mass torsional oscillator with friction: "
        "LP pulse designs and their artefacts. SI units throughout (rad, s, N m).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("plant", help="write a plant-parameter artefact from given values",
                       description="Write a 'plant' artefact (one row per parameter) from nominal values.")
    for name, unit in (("J1", "kg m^2"), ("J2", "kg m^2"), ("k", "N m/rad"), ("fc", "N m"), ("fs", "N m"),
                       ("beta", "N m s/rad")):
        p.add_argument(f"--{name}", type=float, required=True, help=f"{name} ({unit})")
    p.add_argument("--out", required=True, help="output .parquet")
    p.set_defaults(run=_plant)

    p = sub.add_parser("design", help="minimum-time LP design of one variant",
                       description="Find the smallest N at period dt for which the LP of method.md is "
                       "feasible, pick the profile by the secondary objective, and write a 'design' artefact.")
    p.add_argument("--plant", required=True, help="PLANT.yaml (keys J1, J2, k, fc, fs, beta; SI) or a plant .parquet")
    p.add_argument("--variant", required=True, choices=("nonrobust", "robust"))
    p.add_argument("--dt", type=float, required=True, help="sample (hold) period, s")
    p.add_argument("--umax", type=float, required=True, help="largest motor torque Umax, N m (must exceed fs + epsilon)")
    p.add_argument("--xf", type=float, required=True, help="target rotation, rad")
    p.add_argument("--epsilon", type=float, default=1e-3,
                   help="margin of breakaway u(1) >= fs + eps (N m) and no reversal w1 >= eps (rad/s); default 1e-3")
    p.add_argument("--objective", choices=("velocity_margin", "spring_torque"), default="velocity_margin",
                   help="secondary objective at the minimal N: maximise min w1, or minimise max |k (th1 - th2)|")
    p.add_argument("--max-tf", type=float, default=5.0, help="horizon cap, s: no feasible design up to it is an error")
    p.add_argument("--out", required=True, help="output .parquet")
    p.set_defaults(run=_design)

    p = sub.add_parser("inspect", help="print kind, schema version, provenance and scalar metadata",
                       description="Print kind, schema version, provenance and scalar metadata of any rest2rest artefact.")
    p.add_argument("file", help="an artefact .parquet")
    p.set_defaults(run=_inspect)

    p = sub.add_parser("plot-profiles", help="figure of the LP input profiles (paper Fig. 4)",
                       description="Plot the input profiles of design artefacts, one panel each.")
    p.add_argument("--designs", nargs="+", required=True, help="design .parquet artefacts")
    p.add_argument("--out", required=True, help="output image (.png or .svg)")
    p.set_defaults(run=_plot_profiles)

    p = sub.add_parser("bench", help="benchmark the min-time LP search against the paper's dense baseline",
                       description="Time the full min-time search of both variants, ours against the condensed "
                       "LP with scipy linprog and plain bisection, and write a markdown table (and .csv).")
    p.add_argument("--dt", type=float, nargs="+", default=[0.005, 0.001, 0.0005], help="periods run by both, s")
    p.add_argument("--fine-dt", type=float, nargs="*", default=[0.0001], help="periods run by ours only, s")
    p.add_argument("--out", default="reports/benchmarks/design.md", help="output markdown file")
    p.set_defaults(run=_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # `rest2rest inspect F | head` ends quietly
    args = _parser().parse_args(argv)
    try:
        args.run(args)
    except Rest2restError as exc:
        print(f"rest2rest {args.command}: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
