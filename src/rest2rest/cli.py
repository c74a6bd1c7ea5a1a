"""The rest2rest command: one subcommand per pipeline stage, each with --help.

Every command is one section below: `_NAME_args(parser)` declares its options (and sets its
description) right above `_NAME(args)`, its handler; COMMANDS at the end lists them in pipeline
order.  The parsers are built lazily: the top-level parser knows only the names and one-line helps,
and only the chosen command's argument function runs, so `rest2rest --help` imports neither numpy
nor pandas.  Defaults are read from the dataclasses (or functions) the options fill, never repeated.
"""

from __future__ import annotations

import argparse
import copy
import os
import signal
import sys

from .errors import Rest2restError

PLANT_HELP = "PLANT.yaml (keys J1, J2, k, fc, fs, beta; SI) or a plant .parquet"


def _field_defaults(cls) -> dict:
    """The default of every field of dataclass cls that has one (default factories called), by name."""
    from dataclasses import MISSING, fields

    return {f.name: f.default if f.default is not MISSING else f.default_factory()
            for f in fields(cls) if f.default is not MISSING or f.default_factory is not MISSING}


def _parameter_default(fn, name: str):
    """The default of parameter `name` of function fn."""
    import inspect

    return inspect.signature(fn).parameters[name].default


# plant ------------------------------------------------------------------------------------------

def _plant_args(p: argparse.ArgumentParser) -> None:
    from .plant import PARAMETERS, UNITS

    p.description = "Write a 'plant' artefact (one row per parameter) from nominal values."
    for name in PARAMETERS:
        p.add_argument(f"--{name}", type=float, required=True, help=f"{name} ({UNITS[name]})")
    p.add_argument("--out", required=True, help="output .parquet")


def _plant(args) -> None:
    from . import artefacts
    from .plant import PARAMETERS, Plant
    from .plant_io import plant_frame

    plant = Plant(**{p: getattr(args, p) for p in PARAMETERS})
    prov = artefacts.provenance({"plant": plant.as_dict()}, {})
    artefacts.write(args.out, "plant", plant_frame(plant), {"source": "nominal"}, prov)


# excite -----------------------------------------------------------------------------------------

def _excite_args(p: argparse.ArgumentParser) -> None:
    p.description = ("Write the torque profiles an operator runs on the rig to identify it, one CSV "
                     "(time_s, torque_Nm; hold each value for one sample of 5 ms) per profile.")
    p.add_argument("--out", required=True, help="output directory")


def _excite(args) -> None:
    from .identification.excitation import write_excitation

    paths = write_excitation(args.out)
    print(f"{len(paths)} torque profiles in {args.out}")


# synth-logs -------------------------------------------------------------------------------------

def _synth_logs_args(p: argparse.ArgumentParser) -> None:
    from .identification.excitation import Imperfections

    d = Imperfections()
    p.description = ("Run every excitation profile on the exact simulator with a true plant and rig "
                     "imperfections (friction ripple and drift, torque offset, quantised and wrapping encoder "
                     "counters) and write the encoder logs, one CSV per profile (data/README.md).")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--plant", help="true plant: PLANT.yaml or a plant .parquet; default Table 1 with beta 0.001")
    p.add_argument("--seed", type=int, default=2010,
                   help="seed of the ripple phases and counter starts (>= 0); default %(default)s")
    p.add_argument("--ripple-amplitude", type=float, default=d.ripple,
                   help="relative friction ripple; default %(default)g")
    p.add_argument("--ripple-sectors", type=int, default=d.sectors,
                   help="ripple sectors per revolution; default %(default)s")
    p.add_argument("--friction-drift", type=float, default=d.drift,
                   help="relative change of fc, fs over the session; default %(default)g")
    p.add_argument("--torque-offset", type=float, default=d.offset,
                   help="torque offset u0 of the amplifier, N m; default %(default)g")
    p.add_argument("--counts-per-rev", type=int, default=d.counts_per_rev,
                   help="encoder counts per revolution; default %(default)s")


def _synth_logs(args) -> None:
    from .identification.excitation import Imperfections, write_synthetic_logs
    from .plant import TABLE1
    from .plant_io import load_plant

    truth = load_plant(args.plant) if args.plant else TABLE1
    imp = Imperfections(ripple=args.ripple_amplitude, sectors=args.ripple_sectors, drift=args.friction_drift,
                        offset=args.torque_offset, counts_per_rev=args.counts_per_rev)
    if args.seed < 0:
        raise Rest2restError(f"--seed: must be >= 0, got {args.seed}")
    paths = write_synthetic_logs(args.out, truth, imp, args.seed)
    print(f"{len(paths)} encoder logs in {args.out}")


# identify ---------------------------------------------------------------------------------------

def _identify_args(p: argparse.ArgumentParser) -> None:
    from .encoder import COUNTS_PER_REV

    p.description = ("Validate the encoder logs and estimate J1, J2, k, fc, fs and beta with standard "
                     "errors and 95 % intervals (output error through the exact simulator, fs from breakaway); "
                     "write a 'plant' artefact that design and trials accept as --plant.")
    p.add_argument("--logs", nargs="+", required=True, help="log files and/or directories of *.csv logs")
    p.add_argument("--counts-per-rev", type=int, default=COUNTS_PER_REV,
                   help="encoder counts per revolution; default %(default)s")
    p.add_argument("--out", required=True, help="output .parquet")


def _identify(args) -> None:
    from .identification.estimator import run_identify

    result = run_identify(args.logs, args.counts_per_rev, args.out)
    for name, value in result.estimate.items():
        low, high = result.ci[name]
        print(f"{name} = {value:.5g} (95 % CI {low:.5g} .. {high:.5g})")


# plot-identification ----------------------------------------------------------------------------

def _plot_identification_args(p: argparse.ArgumentParser) -> None:
    p.description = "Simulate every log on the identified plant and plot the encoder residuals (counts)."
    p.add_argument("--plant", required=True, help="the identified plant .parquet")
    p.add_argument("--logs", nargs="+", required=True, help="the logs it was identified from (files or directories)")
    p.add_argument("--out", required=True, help="output image (.png)")


def _plot_identification(args) -> None:
    from .figures import identification_residuals, save
    from .identification.estimator import fit_residuals

    save(identification_residuals(fit_residuals(args.plant, args.logs)), args.out)


# design -----------------------------------------------------------------------------------------

def _design_args(p: argparse.ArgumentParser) -> None:
    from .design.spec import OBJECTIVES, VARIANTS, DesignSpec

    d = _field_defaults(DesignSpec)
    p.description = ("Find the smallest N at period dt for which the LP of docs/method.md is feasible, pick the "
                     "profile by the secondary objective, and write a 'design' artefact; for a baseline (rigid, "
                     "zv, zvd) the rigid-body pulse, input-shaped for zv and zvd.")
    p.add_argument("--plant", required=True, help=PLANT_HELP)
    p.add_argument("--variant", required=True, choices=VARIANTS,
                   help="nonrobust: the paper's minimum-time LP; robust: with zero terminal sensitivity to k (or "
                   "--robust-to); minimax: the least worst terminal error over the scenario plants of --box, at "
                   "--tf-factor times nonrobust's N; rigid: the rigid-body pulse; zv, zvd: that pulse "
                   "input-shaped for the flexible mode")
    p.add_argument("--dt", type=float, required=True, help="sample (hold) period, s")
    p.add_argument("--umax", type=float, required=True,
                   help="largest motor torque Umax, N m (must exceed fs + epsilon)")
    p.add_argument("--xf", type=float, required=True, help="target rotation, rad")
    p.add_argument("--epsilon", type=float, default=d["epsilon"],
                   help="margin of breakaway u(1) >= fs + eps (N m) and no reversal w1 >= eps (rad/s); "
                   "default %(default)g")
    p.add_argument("--objective", choices=OBJECTIVES, default=d["objective"],
                   help="secondary objective at the minimal N: maximise min w1, or minimise max |k (th1 - th2)|; "
                   "default %(default)s")
    p.add_argument("--max-tf", type=float, default=d["max_tf"],
                   help="horizon cap, s: no feasible design up to it is an error; default %(default)g")
    p.add_argument("--robust-to", nargs="+", default=list(d["robust_to"]), metavar="P",
                   help="robust: the parameters (of k, J1, J2) whose terminal sensitivity it zeroes; default %(default)s")
    _minimax_args(p)
    p.add_argument("--out", required=True, help="output .parquet")


def _minimax_args(p: argparse.ArgumentParser) -> None:
    """The minimax design's box, scenarios and time factor (design --variant minimax, pareto)."""
    from .design.minimax import BOX_PARAMETERS, SCENARIOS, Minimax

    m = _field_defaults(Minimax)
    p.add_argument("--box", nargs="+", default=[f"{k}={v:g}" for k, v in sorted(m["box"].items())], metavar="NAME=ERR",
                   help=f"minimax: largest relative error of each boxed parameter (of {', '.join(BOX_PARAMETERS)}; fs "
                   "scales with fc); default %(default)s")
    p.add_argument("--scenarios", choices=SCENARIOS, default=m["scenarios"],
                   help="minimax: the box's vertices and the nominal, or a grid; default %(default)s")
    p.add_argument("--scenario-points", type=int, default=m["points"],
                   help="minimax: grid points per boxed parameter (odd; at most 81 scenarios in all); default %(default)s")
    p.add_argument("--tf-factor", type=float, default=m["tf_factor"],
                   help="minimax: N = ceil(factor x the nonrobust design's minimal N), >= 1; default %(default)g")


def _minimax(args):
    """The Minimax of the parsed --box, --scenarios, --scenario-points, --tf-factor."""
    from .design.minimax import Minimax

    box = {}
    for item in args.box:
        name, sep, value = item.partition("=")
        if name in box:
            raise Rest2restError(f"--box: {name} given twice")
        try:
            box[name] = float(value) if sep else None
        except ValueError:
            raise Rest2restError(f"--box: {name}: not a number: {value!r}") from None
        if not sep:
            raise Rest2restError(f"--box: expected NAME=ERR, got {item!r}")
    return Minimax(box=box, scenarios=args.scenarios, points=args.scenario_points, tf_factor=args.tf_factor)


def _design(args) -> None:
    from dataclasses import asdict

    from . import artefacts
    from .design.lp import design, design_table
    from .design.spec import LP_VARIANTS, MINIMAX, DesignSpec
    from .design.terminal import check_terminal
    from .plant_io import load_plant

    if args.variant not in LP_VARIANTS:
        _refuse_unused(args, ("objective",), f"an option of the LPs ({', '.join(LP_VARIANTS)}) only, not of {args.variant}")
    if args.variant != "robust":
        _refuse_unused(args, ("robust_to",), f"an option of robust only, not of {args.variant}")
    if args.variant != MINIMAX:
        _refuse_unused(args, ("box", "scenarios", "scenario_points", "tf_factor"), f"options of minimax only, not of {args.variant}")
    plant = load_plant(args.plant)
    spec = DesignSpec(variant=args.variant, dt=args.dt, umax=args.umax, xf=args.xf, epsilon=args.epsilon,
                      objective=args.objective, max_tf=args.max_tf, robust_to=tuple(args.robust_to))
    minimax = _minimax(args) if spec.variant == MINIMAX else None
    result = design(plant, spec, minimax)
    check_terminal(result)
    frame, meta = design_table(result)
    config = {"design": spec.settings()} | ({"minimax": asdict(minimax)} if minimax else {})
    prov = artefacts.provenance(config, {"plant": args.plant})
    artefacts.write(args.out, "design", frame, meta, prov)
    print(f"{spec.variant}: N = {result.N}, tf = {result.tf:.4f} s, status {result.status}")


# plot-profiles ----------------------------------------------------------------------------------

def _plot_profiles_args(p: argparse.ArgumentParser) -> None:
    p.description = "Plot the input profiles of design artefacts, one panel each."
    p.add_argument("--designs", nargs="+", required=True, help="design .parquet artefacts")
    p.add_argument("--out", required=True, help="output image (.png)")


def _plot_profiles(args) -> None:
    from .figures import input_profiles, save
    from .trials.batch import read_design

    save(input_profiles([read_design(path) for path in args.designs]), args.out)


# inspect ----------------------------------------------------------------------------------------

def _inspect_args(p: argparse.ArgumentParser) -> None:
    p.description = "Print kind, schema version, provenance and scalar metadata of any rest2rest artefact."
    p.add_argument("file", help="an artefact .parquet")


def _inspect(args) -> None:
    import json

    from . import artefacts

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


# simulate ---------------------------------------------------------------------------------------

def _simulate_args(p: argparse.ArgumentParser) -> None:
    p.description = ("Simulate a design's input profile on a plant (no noise, from rest) with the exact "
                     "event-driven simulator, through a settle window, and write a 'simulation' artefact.")
    p.add_argument("--plant", required=True, help=PLANT_HELP)
    p.add_argument("--profile", required=True, help="a design .parquet (its u and dt are used)")
    p.add_argument("--settle", type=float, required=True, help="seconds simulated after the profile ends (>= 0)")
    p.add_argument("--out", required=True, help="output .parquet")


def _simulate(args) -> None:
    from .trials.sim import run_simulation

    frame = run_simulation(args.plant, args.profile, args.settle, args.out)
    print(f"simulated {len(frame)} samples: th1 = {frame['th1'].iloc[-1]:.4f} rad at t = {frame['t'].iloc[-1]:.3f} s")


# sensitivity ------------------------------------------------------------------------------------

def _stage_correction_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--correction", nargs="*", default=[], metavar="KEY=VALUE",
                   help="measure each grid point's corrected trial (the keys of trials --correction; exact simulator, "
                   "quantised encoders, no other spread) instead of the design open loop; moves=0, the default, "
                   "is open loop")


def _sensitivity_args(p: argparse.ArgumentParser) -> None:
    from .robustness import CURVE_PARAMETERS, Grid, Tolerance
    from .trials.batch import SETTLE

    g, t = _field_defaults(Grid), _field_defaults(Tolerance)
    p.description = ("Simulate each design on the model plant with one parameter (with --grid: two at once) scaled "
                     "by (1 + e), e on a uniform grid over [-span, +span] (fs scales with fc), and write the "
                     "final errors, residual energies, sticks and reversals per grid point, with each design's "
                     "insensitivity widths (docs/method.md).")
    p.add_argument("--plant", required=True, help="the model plant the designs were made on: " + PLANT_HELP)
    p.add_argument("--designs", nargs="+", required=True, help="design .parquet artefacts (one per variant)")
    p.add_argument("--parameters", nargs="+", default=list(CURVE_PARAMETERS),
                   help="parameters of the curves (of J1, J2, k, fc, fs, beta); default %(default)s")
    p.add_argument("--span", type=float, default=g["span"], help="largest relative error, in (0, 1); default %(default)g")
    p.add_argument("--points", type=int, default=g["points"],
                   help="grid points, odd, 3 to 999 (a map holds points^2 plants); default %(default)s")
    p.add_argument("--settle", type=float, default=SETTLE, help="seconds simulated after each profile; default %(default)g")
    p.add_argument("--tolerance-pct", type=float, default=t["position_pct"],
                   help="insensitivity: largest |final error| of disk 1, %% of xf; default %(default)g")
    p.add_argument("--tolerance-energy", type=float, default=t["energy"],
                   help="insensitivity: largest residual vibration energy, J; default %(default)g")
    p.add_argument("--grid", nargs=2, metavar=("P", "Q"),
                   help="the map over two parameters at once (the same grid on each) instead of the curves")
    p.add_argument("--out", required=True, help="output .parquet: the curves, or with --grid the map")
    p.add_argument("--insensitivity", help="curves only: also write the insensitivity widths to this .parquet")
    _stage_correction_arg(p)


def _sensitivity(args) -> None:
    from .robustness import Grid, Tolerance, run_sensitivity

    parameters = tuple(args.grid) if args.grid else tuple(args.parameters)
    grid = Grid(parameters=parameters, span=args.span, points=args.points)
    tol = Tolerance(position_pct=args.tolerance_pct, energy=args.tolerance_energy)
    result = run_sensitivity(args.plant, args.designs, grid, args.settle, tol, args.out, pair=args.grid is not None,
                             insensitivity_out=args.insensitivity, correction=_correction(args.correction))
    print(f"{len(result)} grid points of {args.out}" if args.grid else result.to_string(index=False))


# pareto -----------------------------------------------------------------------------------------

def _pareto_args(p: argparse.ArgumentParser) -> None:
    from .design.spec import DesignSpec
    from .trials.batch import SETTLE

    d = _field_defaults(DesignSpec)
    p.description = ("The time-robustness trade-off of the minimax design: per tf factor, its LP bound and the worst "
                     "final error and residual vibration energy the exact simulator measures on a dense grid over "
                     "the box; the given designs (e.g. nonrobust, robust) measured on the same grid.")
    p.add_argument("--plant", required=True, help="the model plant: " + PLANT_HELP)
    p.add_argument("--dt", type=float, required=True, help="sample (hold) period, s")
    p.add_argument("--umax", type=float, required=True, help="largest motor torque Umax, N m")
    p.add_argument("--xf", type=float, required=True, help="target rotation, rad")
    p.add_argument("--epsilon", type=float, default=d["epsilon"], help="constraint margin (N m, rad/s); default %(default)g")
    p.add_argument("--max-tf", type=float, default=d["max_tf"], help="horizon cap, s; default %(default)g")
    _minimax_args(p)
    p.add_argument("--factors", type=float, nargs="+", required=True, help="the tf factors (>= 1) to design at")
    p.add_argument("--check-points", type=int, default=9,
                   help="grid points per boxed parameter of the check (at most 10^6 plants in all); default %(default)s")
    p.add_argument("--settle", type=float, default=SETTLE, help="seconds simulated after each profile; default %(default)g")
    p.add_argument("--designs", nargs="*", default=[], help="design .parquet artefacts measured alike (made on --plant)")
    _stage_correction_arg(p)
    p.add_argument("--out", required=True, help="output .parquet")


def _pareto(args) -> None:
    from .design.spec import DesignSpec
    from .robustness import run_pareto

    spec = DesignSpec(variant="minimax", dt=args.dt, umax=args.umax, xf=args.xf, epsilon=args.epsilon, max_tf=args.max_tf)
    table = run_pareto(args.plant, spec, _minimax(args), args.factors, args.check_points, args.settle, args.designs,
                       args.out, _correction(args.correction))
    print(table.to_string(index=False))


# corrections ------------------------------------------------------------------------------------

def _corrections_args(p: argparse.ArgumentParser) -> None:
    from .trials.batch import SETTLE

    p.description = ("What measurement buys: a design's worst final error of disk 1 on a grid of the box of k and fc "
                     "errors (fs scaled), open loop and with 1 .. MOVES corrections (the trial of --correction, exact "
                     "simulator, quantised encoders, no other spread), against the total time to disk 1's last stick; "
                     "the open-loop floor tf^2 dfc / (2 Jt) in the metadata.")
    p.add_argument("--plant", required=True, help="the model plant the design used: " + PLANT_HELP)
    p.add_argument("--design", required=True, help="a design .parquet")
    p.add_argument("--box", nargs="+", default=["fc=0.05", "k=0.1"], metavar="NAME=ERR",
                   help="largest relative error of k and of fc; default %(default)s")
    p.add_argument("--points", type=int, default=9, help="grid points per parameter (2 .. 101); default %(default)s")
    p.add_argument("--settle", type=float, default=SETTLE, help="seconds after each move; default %(default)g")
    p.add_argument("--correction", nargs="*", default=["moves=2"], metavar="KEY=VALUE",
                   help="the corrected trial, as trials --correction (moves >= 1); default %(default)s")
    p.add_argument("--out", required=True, help="output .parquet")


def _corrections(args) -> None:
    from .corrections import run_corrections

    box = {}
    for item in args.box:
        name, sep, value = item.partition("=")
        try:
            box[name] = float(value)
        except ValueError:
            raise Rest2restError(f"--box: expected NAME=ERR with ERR a number, got {item!r}") from None
        if not sep or not 0 < box[name] < 1:
            raise Rest2restError(f"--box: {name}: a relative error in (0, 1), got {value!r}")
    if isinstance(args.points, bool) or not 2 <= args.points <= 101:
        raise Rest2restError(f"--points: must be an integer in [2, 101], got {args.points}")
    table = run_corrections(args.plant, args.design, _correction(args.correction), box, args.points, args.settle,
                            args.out)
    worst = table.groupby("corrections").agg(worst=("th1_err_pct", lambda x: x.abs().max()), time=("total_time", "max"))
    for m, row in worst.iterrows():
        print(f"{m} correction(s): worst |final error| {row.worst:.2f} % of xf, total time up to {row.time:.3f} s")


def _plot_corrections_args(p: argparse.ArgumentParser) -> None:
    p.description = ("Plot the worst final error of disk 1 against the total time, open loop and with each number "
                     "of corrections, of one or more corrections grids, with each design's open-loop floor.")
    p.add_argument("--corrections", nargs="+", required=True, help="corrections .parquet artefacts (one per design)")
    p.add_argument("--out", required=True, help="output .png")


def _plot_corrections(args) -> None:
    from . import artefacts, figures

    grids = [artefacts.read(path, "corrections") for path in args.corrections]
    figures.save(figures.corrections(grids), args.out)


# plot-sensitivity -------------------------------------------------------------------------------

def _plot_sensitivity_args(p: argparse.ArgumentParser) -> None:
    p.description = ("Plot the sensitivity curves of the designs (--curves), the two-parameter map (--map) and/or the "
                     "minimax design's time-robustness trade-off (--pareto), each given one figure; several in one "
                     "process share its start-up.")
    p.add_argument("--curves", help="a sensitivity curves .parquet")
    p.add_argument("--map", help="a sensitivity map .parquet")
    p.add_argument("--pareto", help="a pareto .parquet")
    p.add_argument("--out", nargs="+", required=True,
                   help="output image (.png) of each source given, in the order curves, map, pareto")


# plot-sensitivity's sources: option -> (artefact kind, figure function name in rest2rest.figures).
_SENSITIVITY_SOURCES = {"curves": ("sensitivity_curves", "sensitivity_curves"),
                        "map": ("sensitivity_map", "sensitivity_map"), "pareto": ("pareto", "pareto")}


def _plot_sensitivity(args) -> None:
    sources = [name for name in _SENSITIVITY_SOURCES if getattr(args, name) is not None]
    if not sources:
        raise Rest2restError("give at least one of --curves, --map, --pareto")
    if len(args.out) != len(sources):
        raise Rest2restError(f"--out: {len(args.out)} image(s) for {len(sources)} source(s) "
                             f"({', '.join('--' + s for s in sources)}): one each, in that order")
    from . import figures
    from .robustness import read_table

    tables = [read_table(getattr(args, name), _SENSITIVITY_SOURCES[name][0]) for name in sources]  # all read first
    for name, table, out in zip(sources, tables, args.out):
        figures.save(getattr(figures, _SENSITIVITY_SOURCES[name][1])(table), out)


# trials -----------------------------------------------------------------------------------------

def _trials_args(p: argparse.ArgumentParser) -> None:
    from dataclasses import fields

    from .trials.batch import SETTLE
    from .trials.correction import Correction
    from .trials.rig import RigSettings
    from .trials.spread import Spread

    d = Spread()
    rig_keys = "\n".join(_typed(f.name, f.default) for f in fields(RigSettings))
    p.description = (
        "Run COUNT trials of a design profile and write a 'trials' artefact, one row per (trial, sample). "
        "With --backend sim each trial runs on its own drawn 'true' plant, friction ripple and sample clock, "
        "and positions are quantised as the encoders report them. Defaults of the spread options are those "
        "of config/config.yaml. With --backend rig the trials run on the test bed over the serial port of "
        "--rig port=URL; every finished trial is journalled under --journal, a fault ends the run with the "
        "motor off, and the next run resumes at the failed trial. The artefact is written once all COUNT "
        "trials are done.")
    p.add_argument("--backend", required=True, choices=("sim", "rig"), help="sim: the simulator; rig: the test bed")
    p.add_argument("--plant", required=True, help="the model plant the design used: PLANT.yaml or a plant .parquet")
    p.add_argument("--profile", required=True, help="a design .parquet")
    p.add_argument("--count", type=int, required=True, help="number of trials (>= 1)")
    p.add_argument("--seed", type=int, help="seed of the spread draws (>= 0); sim only, required there")
    p.add_argument("--settle", type=float, default=SETTLE, help="seconds after the profile ends; default %(default)g")
    p.add_argument("--model-error", nargs="*", default=[], metavar="NAME=STD",
                   help="relative std of true J1, J2, k, fc, fs, beta about the model; default "
                   + " ".join(f"{k}={v:g}" for k, v in d.model_error.items()))
    p.add_argument("--friction-drift", type=float, default=d.friction_drift,
                   help="relative change of fc, fs from first to last trial; default %(default)g")
    p.add_argument("--ripple-amplitude", type=float, default=d.ripple_amplitude,
                   help="relative once-per-revolution friction ripple; default %(default)g")
    p.add_argument("--ripple-sectors", type=int, default=d.ripple_sectors,
                   help="constant-friction sectors per revolution; default %(default)s")
    p.add_argument("--encoder-counts", type=int, default=d.encoder_counts,
                   help="encoder counts per revolution; default %(default)s")
    p.add_argument("--clock-scale", type=float, default=d.clock_scale,
                   help="relative std of the true sample period; default %(default)g")
    p.add_argument("--clock-jitter", type=float, default=d.clock_jitter,
                   help="std of each hold edge's latency, s; default %(default)g")
    p.add_argument("--correction", nargs="*", default=[], metavar="KEY=VALUE",
                   help="the trial with corrections (both backends), the keys of config trials.correction with stop's "
                   "flattened: " + ", ".join(f"{f.name} (default {f.default})" for f in fields(Correction))
                   + "; moves=0 is the open-loop trial")
    p.add_argument("--rig", nargs="*", default=[], metavar="KEY=VALUE",
                   help="rig only: the link, torque calibration and fault limits, as the keys of config "
                   "trials.rig with those of torque flattened (ano_amps, ano_codes, ano_zero, ...) and "
                   "counts_per_rev. config/README.md's trials.rig table explains each key and its unit; "
                   "port is required, the others default to:\n" + rig_keys)
    p.add_argument("--journal", help="rig only: directory of the per-trial journal and raw encoder logs "
                   "(results/trials/rig/raw in the workflow)")
    p.add_argument("--out", required=True, help="output .parquet")


def _typed(name: str, default) -> str:
    """A --rig key as typed: KEY=DEFAULT (a tuple as comma-separated numbers); KEY alone if required."""
    from dataclasses import MISSING

    if default is MISSING:
        return f"{name}=URL (required)"
    if default is None:
        return f"{name}: not set (the controller's own)"
    return f"{name}=" + (",".join(map(str, default)) if isinstance(default, tuple) else f"{default}")


def _model_error(items: list[str]) -> dict[str, float]:
    from .pairs import parse_pairs
    from .trials.spread import Spread

    errors = dict(Spread().model_error)
    return errors | parse_pairs(items, "--model-error", dict.fromkeys(errors, float), form="NAME=STD")


# The options of trials --backend sim only (the drawn spread).
SIM_ONLY = ("seed", "model_error", "friction_drift", "ripple_amplitude", "ripple_sectors", "encoder_counts",
            "clock_scale", "clock_jitter")


def _correction(items: list[str]):
    """--correction KEY=VALUE pairs as a Correction (numbers parsed, names as given)."""
    from dataclasses import fields

    from .pairs import parse_pairs
    from .trials.correction import Correction

    convert = {"str": str, "int": int, "float": float}
    return Correction(**parse_pairs(items, "--correction", {f.name: convert[f.type] for f in fields(Correction)}))


def _trials(args) -> None:
    from .trials.sim import run_trials
    from .trials.spread import Spread

    if args.backend == "rig":
        _refuse_unused(args, SIM_ONLY, "options of --backend sim only")
        return _rig_trials(args)
    _refuse_unused(args, ("rig", "journal"), "options of --backend rig only")
    if args.seed is None:
        raise Rest2restError("--seed: required with --backend sim")
    spread = Spread(model_error=_model_error(args.model_error), friction_drift=args.friction_drift,
                    ripple_amplitude=args.ripple_amplitude, ripple_sectors=args.ripple_sectors,
                    encoder_counts=args.encoder_counts, clock_scale=args.clock_scale, clock_jitter=args.clock_jitter)
    frame = run_trials(args.plant, args.profile, args.settle, spread, args.count, args.seed, args.out,
                       _correction(args.correction))
    final = frame.groupby("trial")["th1"].last()
    print(f"{args.count} trials: final th1 (encoder) {final.min():.4f} .. {final.max():.4f} rad")


def _check_directory(path: str, option: str) -> None:
    """Refuse a directory to be written that cannot be: it, or its nearest existing parent, is not a
    directory or is not writable."""
    from pathlib import Path

    for q in (Path(path), *Path(path).parents):
        if q.exists():
            if not q.is_dir():
                raise Rest2restError(f"{option}: {q}: not a directory")
            if not os.access(q, os.W_OK | os.X_OK):
                raise Rest2restError(f"{option}: {q}: no permission to write")
            return


def _rig_trials(args) -> None:
    from .trials.rig import RigSettings, run_rig_trials

    if args.journal is None:
        raise Rest2restError("--journal: required with --backend rig")
    _check_directory(args.journal, "--journal")  # before the port opens and the link is probed
    frame = run_rig_trials(args.plant, args.profile, args.settle, args.count, RigSettings.from_pairs(args.rig),
                           args.out, args.journal, correction=_correction(args.correction))
    final = frame.groupby("trial")["th1"].last()
    print(f"{args.count} rig trials: final th1 (encoder) {final.min():.4f} .. {final.max():.4f} rad, "
          f"{int(frame['late'].sum())} late tick(s)")


# rig-emulator -----------------------------------------------------------------------------------

def _rig_emulator_args(p: argparse.ArgumentParser) -> None:
    from .trials.emulator import add_arguments

    p.description = ("Emulate the MicroMo MVP 2001 controller and the two-disk rig behind it, backed by the "
                     "exact simulator with the trial-spread model of the config, so the rig backend can run "
                     "without hardware. Prints the device path (pty) or socket:// URL to use as trials.rig.port.")
    add_arguments(p)


def _rig_emulator(args) -> None:
    from .trials.emulator import run

    run(args)


# statistics -------------------------------------------------------------------------------------

def _statistics_args(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Compute the statistics of a 'trials' artefact (sim or rig) against its design and write four "
        "artefacts to OUT_DIR: positions.parquet (box-plot statistics of each disk's position per sample "
        "time), outliers.parquet, trials.parquet (one row per trial) and spring.parquet (max and mean "
        "|spring torque| per sample time). Uses only the encoder positions th1, th2.")
    p.add_argument("--trials", required=True, help="a trials .parquet")
    p.add_argument("--design", required=True, help="the design .parquet the batch ran (xf, tf, dt, nominal plant)")
    p.add_argument("--rest-band", type=float, default=0.02,
                   help="rad: a disk is at rest once it stays this close to its steady state; default %(default)g")
    p.add_argument("--out-dir", required=True, help="output directory")


def _statistics(args) -> None:
    from pathlib import Path

    from .statistics import TABLES, not_at_rest, run_statistics

    out = {name: Path(args.out_dir) / f"{name}.parquet" for name in TABLES}
    table = run_statistics(args.trials, args.design, args.rest_band, out)
    print(f"{len(table)} trials: err1 {table['err1_pct'].min():+.1f} .. {table['err1_pct'].max():+.1f} % of xf; "
          f"not at rest within the record: {not_at_rest(table) or 'none'}")


# compare ----------------------------------------------------------------------------------------

def _compare_args(p: argparse.ArgumentParser) -> None:
    p.description = ("From the trial statistics of both variants, write the comparison (robust minus "
                     "nonrobust, bootstrap 95 % CIs) and the paper-claims table.")
    p.add_argument("--stats", nargs="+", required=True, help="trial statistics .parquet of each variant")
    p.add_argument("--samples", type=int, default=10_000, help="bootstrap resamples (>= 100); default %(default)s")
    p.add_argument("--seed", type=int, default=2010, help="seed of the bootstrap; default %(default)s")
    p.add_argument("--out", required=True, help="output comparison .parquet")
    p.add_argument("--paper", required=True, help="output paper-claims .parquet")


def _compare(args) -> None:
    from .statistics import run_comparison

    comparison, paper = run_comparison(args.stats, args.samples, args.seed, args.out, args.paper)
    print(comparison.drop(columns="definition").to_string(index=False))
    print(f"paper claims holding: {int(paper['holds'].sum())} of {len(paper)}")


# plot-extremes ----------------------------------------------------------------------------------

def _plot_extremes_args(p: argparse.ArgumentParser) -> None:
    p.description = "Plot, per variant and disk, the trials with the largest and smallest steady-state error."
    p.add_argument("--trials", nargs="+", required=True, help="trials .parquet of each variant")
    p.add_argument("--stats", nargs="+", required=True, help="their trial statistics .parquet")
    p.add_argument("--out", required=True, help="output image (.png)")


def _plot_extremes(args) -> None:
    from . import artefacts
    from .figures import extreme_trials, save

    batches = [artefacts.read(path, "trials", ["trial", "t", "th1", "th2"]) for path in args.trials]
    stats = [artefacts.read(path, "trial_stats", ["trial", "err1_pct", "err2_pct"]) for path in args.stats]
    made_from = {s.provenance["inputs"].get("trials") for s in stats}
    for path, batch in zip(args.trials, batches):
        if artefacts.file_hash(path) not in made_from:
            raise Rest2restError(f"{path}: none of the trial statistics given was computed from this batch")
    save(extreme_trials(batches, stats), args.out)


# plot-positions ---------------------------------------------------------------------------------

def _plot_positions_args(p: argparse.ArgumentParser) -> None:
    p.description = ("Box plots of each disk's position across the trials over time: the first 0.2 s, the whole "
                     "record and the steady state from just before tf, in three panels; one figure per batch "
                     "(several in one process share its start-up).")
    p.add_argument("--positions", nargs="+", required=True, help="position statistics .parquet of each batch")
    p.add_argument("--outliers", nargs="+", required=True, help="outliers .parquet of the same batches, in order")
    p.add_argument("--out", nargs="+", required=True, help="output image (.png) of each batch, in order")


# The columns figures.positions draws.
_POSITION_COLUMNS = ["disk", "t", "q1", "median", "q3", "whisker_low", "whisker_high", "mean", "min", "max"]


def _plot_positions(args) -> None:
    from . import artefacts
    from .figures import positions, save

    if not len(args.positions) == len(args.outliers) == len(args.out):
        raise Rest2restError(f"{len(args.positions)} --positions, {len(args.outliers)} --outliers and {len(args.out)} "
                             "--out: one of each per batch")
    pairs = []
    for stats_path, outliers_path in zip(args.positions, args.outliers):  # every input checked before any figure
        stats = artefacts.read(stats_path, "position_stats", _POSITION_COLUMNS)
        outliers = artefacts.read(outliers_path, "outliers", ["disk", "t", "th"])
        if stats.provenance["inputs"] != outliers.provenance["inputs"]:
            raise Rest2restError(f"{outliers_path}: the outliers of another batch than {stats_path}")
        pairs.append((stats, outliers))
    for (stats, outliers), out in zip(pairs, args.out):
        save(positions(stats, outliers), out)


# plot-spring ------------------------------------------------------------------------------------

def _plot_spring_args(p: argparse.ArgumentParser) -> None:
    p.description = "Max and mean |spring torque| across the trials over time, design tf marked."
    p.add_argument("--spring", nargs="+", required=True, help="spring statistics .parquet of each variant")
    p.add_argument("--out", required=True, help="output image (.png)")


def _plot_spring(args) -> None:
    from . import artefacts
    from .figures import save, spring_torque

    save(spring_torque([artefacts.read(path, "spring_stats", ["t", "max", "mean"]) for path in args.spring]), args.out)


# report -----------------------------------------------------------------------------------------

def _report_args(p: argparse.ArgumentParser) -> None:
    p.description = ("Write one self-contained HTML page (figures embedded) with the run's provenance, the "
                     "designs' key numbers, the statistics, the paper-vs-this-run table and the figures.")
    p.add_argument("--artefacts", nargs="+", required=True, help="every artefact of the run (.parquet)")
    p.add_argument("--figures", nargs="+", required=True, help="the figures (.png)")
    p.add_argument("--sweeps", nargs="*", default=[], help="sweep pages (reports/sweep_*.html) to link")
    p.add_argument("--out", required=True, help="output .html")


def _report(args) -> None:
    from .report import write_report

    write_report(args.artefacts, args.figures, args.out, sweeps=args.sweeps)


# sweep-summary ----------------------------------------------------------------------------------

def _sweep_summary_args(p: argparse.ArgumentParser) -> None:
    p.description = ("Gather the combinations of a parameter sweep (each a directory of design, trial statistics, "
                     "comparison and sensitivity artefacts, laid out as rest2rest.sweeps.LAYOUT) into one "
                     "'sweep_summary' artefact: per combination and design its parameters, N, tf, the trials' "
                     "figures, the robust-vs-nonrobust comparison and the insensitivity widths.")
    p.add_argument("--sweep", required=True, help="the sweep's name (its table's file name without .tsv)")
    p.add_argument("--combination", nargs="+", action="append", required=True, metavar=("DIR", "KEY=VALUE"),
                   help="a combination's directory and its parameters (dotted config keys, JSON values), "
                   "e.g. --combination results/sweeps/s/umax~0.4 design.umax=0.4; once per combination")
    p.add_argument("--out", required=True, help="output .parquet")


def _sweep_summary(args) -> None:
    from pathlib import Path

    from .sweeps import parse_parameter, run_summary

    combinations = [(Path(directory), dict(map(parse_parameter, words))) for directory, *words in args.combination]
    frame = run_summary(args.sweep, combinations, args.out)
    print(f"{args.sweep}: {len(combinations)} combinations, {len(frame)} designs in {args.out}")


# plot-sweep -------------------------------------------------------------------------------------

def _plot_sweep_args(p: argparse.ArgumentParser) -> None:
    p.description = ("Plot a sweep summary: tf of every design against the swept keys, and the time-robustness "
                     "trade-off (tf against the trials' spread and the insensitivity widths).")
    p.add_argument("--summary", required=True, help="a sweep_summary .parquet")
    p.add_argument("--tf", required=True, help="output image of tf (.png)")
    p.add_argument("--tradeoff", required=True, help="output image of the trade-off (.png)")


def _plot_sweep(args) -> None:
    from .sweeps import run_plots

    run_plots(args.summary, args.tf, args.tradeoff)


# sweep-report -----------------------------------------------------------------------------------

def _sweep_report_args(p: argparse.ArgumentParser) -> None:
    p.description = "Write a sweep's self-contained HTML page: its combinations, the summary's main figures, the plots."
    p.add_argument("--summary", required=True, help="a sweep_summary .parquet")
    p.add_argument("--figures", nargs="+", required=True, help="its figures (.png)")
    p.add_argument("--out", required=True, help="output .html")


def _sweep_report(args) -> None:
    from .sweeps import write_page

    write_page(args.summary, args.figures, args.out)


# bench: one sub-benchmark each, named after what it measures ------------------------------------

def _bench_args(p: argparse.ArgumentParser) -> None:
    p.description = ("Benchmarks, each measured against a baseline in the same run and written as a markdown "
                     "table (with a .csv copy beside it).")
    _add_commands(p, BENCHMARKS, dest="benchmark", metavar="BENCHMARK", help="what to measure")


def _bench_design_args(p: argparse.ArgumentParser) -> None:
    from .bench.design import design_benchmark

    p.description = ("Time the full min-time search of both variants, ours against the condensed LP with "
                     "scipy linprog and plain bisection, and write a markdown table (and .csv).")
    dts, fine_dts = (_parameter_default(design_benchmark, name) for name in ("dts", "fine_dts"))
    p.add_argument("--dt", type=float, nargs="+", default=list(dts),
                   help=f"periods run by both, s; default {' '.join(map(str, dts))}")
    p.add_argument("--fine-dt", type=float, nargs="*", default=list(fine_dts),
                   help=f"periods run by ours only, s; default {' '.join(map(str, fine_dts)) or 'none'}")
    p.add_argument("--out", default="reports/benchmarks/design.md", help="output markdown file; default %(default)s")


def _bench_design(args) -> None:
    from .bench.design import design_benchmark, write_design_benchmark

    table = design_benchmark(dts=tuple(args.dt), fine_dts=tuple(args.fine_dt))
    write_design_benchmark(table, args.out)
    print(table.to_string(index=False))


def _bench_sim_args(p: argparse.ArgumentParser) -> None:
    from .bench.sim import simulation_benchmark

    p.description = ("Time a batch of trials (trial-spread model + batched exact simulator) of a design "
                     "against the single-trial simulate() loop on a subset, and write a markdown table (and .csv).")
    p.add_argument("--design", default="results/design/nonrobust.parquet",
                   help="design .parquet whose profile is run; default %(default)s")
    p.add_argument("--trials", type=int, default=_parameter_default(simulation_benchmark, "n_trials"),
                   help="trials in the batch; default %(default)s")
    p.add_argument("--baseline-trials", type=int, default=_parameter_default(simulation_benchmark, "n_baseline"),
                   help="trials run one by one; default %(default)s")
    p.add_argument("--out", default="reports/benchmarks/simulation.md",
                   help="output markdown file; default %(default)s")


def _bench_sim(args) -> None:
    from .bench.sim import simulation_benchmark, write_simulation_benchmark

    table = simulation_benchmark(args.design, n_trials=args.trials, n_baseline=args.baseline_trials)
    write_simulation_benchmark(table, args.out)
    print(table.to_string(index=False))


def _bench_rig_args(p: argparse.ArgumentParser) -> None:
    from .bench.rig import rig_benchmark

    p.description = ("Run TRIALS real-time trials of a design through `rest2rest rig-emulator` on a pty (its "
                     "own process) with stock scheduling and under SCHED_FIFO, CPU hogs beside; write tick lateness, "
                     "reply round trips, the RS-232 wire time they are compared with and the emulator's cost per "
                     "tick; then probe an emulated 19200 baud link with a 33 ms reply delay (encoders through the "
                     "controller, then from a counter) and write what the bandwidth budget says.")
    p.add_argument("--design", required=True, help="a design .parquet")
    p.add_argument("--config", default="config/config.yaml", help="workflow config; default %(default)s")
    p.add_argument("--trials", type=int, default=_parameter_default(rig_benchmark, "trials"),
                   help="trials per timing case; default %(default)s")
    p.add_argument("--hogs", type=int, default=_parameter_default(rig_benchmark, "hogs"),
                   help="CPU-bound processes run beside the timing cases; default %(default)s")
    p.add_argument("--probe-rounds", type=int, default=_parameter_default(rig_benchmark, "probe_rounds"),
                   help="rounds of POS, EP and ST round trips of each link probe; default %(default)s")
    p.add_argument("--out", required=True, help="output .md (a .csv copy beside it)")


def _bench_rig(args) -> None:
    from .bench.rig import rig_benchmark, write_rig_benchmark

    table = rig_benchmark(args.design, args.config, args.trials, args.hogs, args.probe_rounds)
    write_rig_benchmark(table, args.out)
    print(table.to_string(index=False))


def _bench_identification_args(p: argparse.ArgumentParser) -> None:
    p.description = ("Identify synthetic logs of random truths (+-30 % around Table 1) and write the errors "
                     "and the coverage of the 95 % intervals as markdown (and .csv).")
    p.add_argument("--truths", type=int, default=20, help="number of random truths; default %(default)s")
    p.add_argument("--seed", type=int, default=2010, help="seed of the truths; default %(default)s")
    p.add_argument("--out", default="reports/benchmarks/identification.md",
                   help="output markdown file; default %(default)s")


def _bench_identification(args) -> None:
    from .bench.identification import study_summary, validation_study, write_study

    table = validation_study(args.truths, args.seed)
    write_study(table, args.out)
    print(study_summary(table).to_string(index=False))


def _bench_logs_args(p: argparse.ArgumentParser) -> None:
    from .bench.logs import logs_benchmark

    sizes = _parameter_default(logs_benchmark, "sizes")
    p.description = ("Time `rest2rest identify` and the reading of a long log, and measure their peak memory (each "
                     "a child process, its peak resident set), on synthetic pulse logs of each size beside the four breakaway "
                     "logs, and on the shipped logs; write a markdown table (and .csv) with the time per line "
                     "relative to the first size.")
    p.add_argument("--lines", type=int, nargs="+", default=list(sizes),
                   help=f"lines of the long pulse log, one run each; default {' '.join(map(str, sizes))}")
    p.add_argument("--seed", type=int, default=_parameter_default(logs_benchmark, "seed"),
                   help="seed of the synthetic logs; default %(default)s")
    p.add_argument("--kinds", nargs="+", default=list(_parameter_default(logs_benchmark, "kinds")),
                   help="synthetic pulse logs: spread (pulses over the whole log), rest (a few pulse cycles "
                   "between stretches at rest); default " + " ".join(_parameter_default(logs_benchmark, "kinds")))
    p.add_argument("--shipped", default=_parameter_default(logs_benchmark, "shipped"),
                   help="directory of the logs of the first row (the shipped logs); '' for none; default %(default)s")
    p.add_argument("--workdir", help="directory kept with the generated logs; default a temporary one, removed")
    p.add_argument("--out", default="reports/benchmarks/logs.md", help="output markdown file; default %(default)s")


def _bench_logs(args) -> None:
    from .bench.logs import logs_benchmark, write_logs_benchmark

    table = logs_benchmark(tuple(args.lines), args.seed, args.workdir, tuple(args.kinds), args.shipped or None)
    write_logs_benchmark(table, args.out)
    print(table.to_string(index=False))


def _bench_startup_args(p: argparse.ArgumentParser) -> None:
    from .bench.startup import startup_benchmark

    p.description = ("Time the start-up of `python -m rest2rest --help`, `--version`, a small design run, "
                     "`import rest2rest.config` (what every Snakemake start adds) and `snakemake -n` on the "
                     "shipped config, each a fresh process, against the bare interpreter, an import of numpy "
                     "(and pandas) and `snakemake --version` in the same run; write the medians, their ratio to "
                     "the bare interpreter and their excess over each row's baseline.")
    p.add_argument("--runs", type=int, default=_parameter_default(startup_benchmark, "runs"),
                   help="timed runs of each command (after one untimed warm-up), the median reported; "
                   "default %(default)s")
    p.add_argument("--root", default=_parameter_default(startup_benchmark, "root"),
                   help="the checkout whose workflow files the dry run copies; default %(default)s")
    p.add_argument("--out", default="reports/benchmarks/startup.md", help="output markdown file; default %(default)s")


def _bench_startup(args) -> None:
    from .bench.startup import startup_benchmark, write_startup_benchmark

    table = startup_benchmark(runs=args.runs, root=args.root)
    write_startup_benchmark(table, args.out)
    print(table.to_string(index=False))


def _bench_workflow_args(p: argparse.ArgumentParser) -> None:
    from .bench.workflow import PACKAGE_REVISION, workflow_benchmark

    defaults = {name: _parameter_default(workflow_benchmark, name) for name in ("root", "baseline", "runs", "cores")}
    p.description = ("Time the default `snakemake --cores` run from a fresh copy of the workflow files, against a "
                     "git revision's workflow files and package (the package before the whole run's cuts) and, "
                     "with --baseline, the workflow files of another revision, run the same way in the same run; "
                     "every side's outputs must be byte-identical.")
    p.add_argument("--root", default=defaults["root"], help="the checkout whose workflow is timed; default %(default)s")
    p.add_argument("--baseline", default=defaults["baseline"],
                   help="git revision of root whose workflow files are a side on the installed package, e.g. "
                   "60e595c (one job per figure; its config predates trials.correction.wait, so its outputs differ "
                   "and the comparison is refused); default none")
    p.add_argument("--package", default=PACKAGE_REVISION,
                   help="git revision of root whose workflow files and src/ package are a side ('' for none); "
                   "default %(default)s")
    p.add_argument("--runs", type=int, default=defaults["runs"], help="runs of each side, the median reported; "
                   "default %(default)s")
    p.add_argument("--cores", type=int, default=defaults["cores"], help="snakemake --cores; default %(default)s")
    p.add_argument("--out", default="reports/benchmarks/workflow.md", help="output markdown file; default %(default)s")


def _bench_workflow(args) -> None:
    from .bench.workflow import workflow_benchmark, write_workflow_benchmark

    table = workflow_benchmark(args.root, args.baseline or None, args.runs, args.cores, args.package or None)
    write_workflow_benchmark(table, args.out)
    print(table.to_string(index=False))


def _bench_process_args(p: argparse.ArgumentParser) -> None:
    from .bench.process import process_benchmark

    defaults = {name: _parameter_default(process_benchmark, name) for name in ("runs", "lp_dt", "fine_dt", "baseline_dt")}
    p.description = ("Time whole `rest2rest design` processes at fine dt, each against its baseline as a process in "
                     "the same run: both LP variants against the paper's dense search, robust at a finer dt against "
                     "the bare interpreter, each shaped baseline against its former 20-substep validation.")
    p.add_argument("--runs", type=int, default=defaults["runs"], help="timed runs of each case, the median reported; "
                   "default %(default)s")
    p.add_argument("--lp-dt", type=float, default=defaults["lp_dt"],
                   help="period of the LP variants against the dense search, s; default %(default)s")
    p.add_argument("--fine-dt", type=float, default=defaults["fine_dt"], help="period of robust alone, s; "
                   "default %(default)s")
    p.add_argument("--baseline-dt", type=float, default=defaults["baseline_dt"],
                   help="period of the shaped baselines, s; default %(default)s")
    p.add_argument("--out", default="reports/benchmarks/process.md", help="output markdown file; default %(default)s")


def _bench_process(args) -> None:
    from .bench.process import process_benchmark, write_process_benchmark

    table = process_benchmark(runs=args.runs, lp_dt=args.lp_dt, fine_dt=args.fine_dt, baseline_dt=args.baseline_dt)
    write_process_benchmark(table, args.out)
    print(table.to_string(index=False))


def _bench_minimax_args(p: argparse.ArgumentParser) -> None:
    from .bench.minimax import minimax_benchmark

    dts = _parameter_default(minimax_benchmark, "dts")
    p.description = ("Size and solve time of the minimax scenario LP for 5, 9 and 17 scenarios at the nonrobust "
                     "minimal N, against the nonrobust LP at that N, and write a markdown table (and .csv).")
    p.add_argument("--dt", type=float, nargs="+", default=list(dts), help=f"periods, s; default {' '.join(map(str, dts))}")
    p.add_argument("--out", default="reports/benchmarks/minimax.md", help="output markdown file; default %(default)s")


def _bench_minimax(args) -> None:
    from .bench.minimax import minimax_benchmark, write_minimax_benchmark

    table = minimax_benchmark(dts=tuple(args.dt))
    write_minimax_benchmark(table, args.out)
    print(table.to_string(index=False))


def _bench_robustness_args(p: argparse.ArgumentParser) -> None:
    from .bench.robustness import robustness_benchmark

    p.description = ("Time the k x fc sensitivity map of a design (every grid point one trial, one batch) "
                     "against simulate() once per point on a subset, and write a markdown table (and .csv).")
    p.add_argument("--design", default="results/design/nonrobust.parquet", help="a design .parquet; default %(default)s")
    p.add_argument("--points", type=int, default=_parameter_default(robustness_benchmark, "points"),
                   help="grid points per axis; default %(default)s")
    p.add_argument("--baseline-points", type=int, default=_parameter_default(robustness_benchmark, "baseline_points"),
                   help="grid points simulated one by one; default %(default)s")
    p.add_argument("--out", default="reports/benchmarks/robustness.md", help="output markdown file; default %(default)s")


def _bench_robustness(args) -> None:
    from .bench.robustness import robustness_benchmark, write_robustness_benchmark

    table = robustness_benchmark(args.design, points=args.points, baseline_points=args.baseline_points)
    write_robustness_benchmark(table, args.out)
    print(table.to_string(index=False))


def _bench_correction_args(p: argparse.ArgumentParser) -> None:
    from .bench.correction import correction_benchmark, online_step_benchmark

    p.description = ("Time the correction LP (minimum-time search from a stuck, ringing state and the velocity-"
                     "margin LP) for the first correction of each plant on a grid of the default box, against the "
                     "first move's design from rest; and the whole online step of the rig path (window fit, fc, "
                     "next move) on a --step-points grid against fc by one simulation per halving; write the "
                     "median and max (markdown and .csv).")
    p.add_argument("--points", type=int, default=_parameter_default(correction_benchmark, "points"),
                   help="grid points per axis (k, fc); default %(default)s")
    p.add_argument("--step-points", type=int, default=_parameter_default(online_step_benchmark, "points"),
                   help="grid points per axis of the online step's rows; default %(default)s")
    p.add_argument("--out", default="reports/benchmarks/correction.md", help="output markdown file; default %(default)s")


def _bench_correction(args) -> None:
    import pandas as pd

    from .bench.correction import correction_benchmark, online_step_benchmark, write_correction_benchmark

    table = pd.concat([correction_benchmark(points=args.points), online_step_benchmark(points=args.step_points)],
                      ignore_index=True)
    write_correction_benchmark(table, args.out)
    print(table.to_string(index=False))


# the command table ------------------------------------------------------------------------------

class Command:
    """A subcommand: its name, the one-line help of the command list, the function that declares its
    options on its parser, and its handler (None for a group of subcommands such as bench)."""

    __slots__ = ("name", "help", "arguments", "run")

    def __init__(self, name: str, help: str, arguments, run=None) -> None:
        self.name, self.help, self.arguments, self.run = name, help, arguments, run


# In pipeline order; `rest2rest --help` lists them so.
COMMANDS = (
    Command("plant", "write a plant-parameter artefact from given values", _plant_args, _plant),
    Command("excite", "write the identification torque profiles (data/README.md)", _excite_args, _excite),
    Command("synth-logs", "simulate encoder logs of the excitation profiles (seeded)", _synth_logs_args, _synth_logs),
    Command("identify", "identify J1, J2, k, fc, fs, beta from encoder logs", _identify_args, _identify),
    Command("plot-identification", "figure of the identification's fit residuals",
            _plot_identification_args, _plot_identification),
    Command("design", "minimum-time design of one variant (LP or baseline)", _design_args, _design),
    Command("plot-profiles", "figure of the LP input profiles (paper Fig. 4)", _plot_profiles_args, _plot_profiles),
    Command("inspect", "print kind, schema version, provenance and scalar metadata", _inspect_args, _inspect),
    Command("simulate", "one exact stick-slip simulation of a design profile", _simulate_args, _simulate),
    Command("sensitivity", "each design's outcome under model error: curves, maps, insensitivity",
            _sensitivity_args, _sensitivity),
    Command("plot-sensitivity", "figures of the sensitivity curves and map", _plot_sensitivity_args, _plot_sensitivity),
    Command("pareto", "the minimax design's time-robustness trade-off over its box", _pareto_args, _pareto),
    Command("corrections", "a design's worst final error over the box with 0, 1, ... corrections", _corrections_args,
            _corrections),
    Command("plot-corrections", "the figure of the corrections grids", _plot_corrections_args, _plot_corrections),
    Command("trials", "a batch of trials of one design (sim: the trial-spread model; rig: the test bed)",
            _trials_args, _trials),
    Command("rig-emulator", "serve an emulated motion controller and rig on a pty or TCP port",
            _rig_emulator_args, _rig_emulator),
    Command("statistics", "statistics of one trial batch (box stats, per trial, spring torque)",
            _statistics_args, _statistics),
    Command("compare", "robust vs nonrobust with bootstrap CIs, and the paper's claims", _compare_args, _compare),
    Command("plot-extremes", "figure of the extreme trials of each disk (paper Figs. 5-6)",
            _plot_extremes_args, _plot_extremes),
    Command("plot-positions", "box plots of each disk's position over time (paper Figs. 7-8)",
            _plot_positions_args, _plot_positions),
    Command("plot-spring", "max and mean spring torque over time (paper Figs. 9-10)", _plot_spring_args, _plot_spring),
    Command("report", "the run's report: one self-contained HTML page", _report_args, _report),
    Command("sweep-summary", "gather a parameter sweep's combinations into one summary", _sweep_summary_args,
            _sweep_summary),
    Command("plot-sweep", "figures of a sweep: tf and the time-robustness trade-off", _plot_sweep_args, _plot_sweep),
    Command("sweep-report", "a sweep's page: one self-contained HTML page", _sweep_report_args, _sweep_report),
    Command("bench", "benchmarks: design, process, sim, rig, identification, logs, minimax, robustness, startup, "
            "correction, workflow",
            _bench_args),
)

BENCHMARKS = (
    Command("design", "the min-time LP search against the paper's dense baseline", _bench_design_args, _bench_design),
    Command("process", "whole design processes at fine dt against their baselines", _bench_process_args,
            _bench_process),
    Command("sim", "the batched simulator's trial throughput", _bench_sim_args, _bench_sim),
    Command("rig", "the rig loop's timing through the emulator on a pty", _bench_rig_args, _bench_rig),
    Command("identification", "accuracy and interval coverage of the identification",
            _bench_identification_args, _bench_identification),
    Command("logs", "the identification's time and peak memory on long logs", _bench_logs_args, _bench_logs),
    Command("minimax", "the minimax LP's size and solve time against the nonrobust LP", _bench_minimax_args,
            _bench_minimax),
    Command("robustness", "the sensitivity map against one simulation per point", _bench_robustness_args,
            _bench_robustness),
    Command("startup", "start-up of the CLI, the config check and a dry run against the bare interpreter",
            _bench_startup_args, _bench_startup),
    Command("correction", "the correction LP's online solve time against a design from rest", _bench_correction_args,
            _bench_correction),
    Command("workflow", "the whole default Snakemake run against the one-job-per-figure workflow",
            _bench_workflow_args, _bench_workflow),
)


class _Formatter(argparse.HelpFormatter):
    """Help as a user types it: a list default as its words (default k, not ['k']); a help text's
    own line breaks kept (a list of keys one per line), each line wrapped on its own."""

    def _expand_help(self, action) -> str:
        if isinstance(action.default, (list, tuple)):
            action = copy.copy(action)
            action.default = " ".join(map(str, action.default)) or "none"
        return super()._expand_help(action)

    def _split_lines(self, text: str, width: int) -> list[str]:
        lines = []
        for part in text.split("\n"):
            lines += super()._split_lines(part, width)
        return lines


class _Parser(argparse.ArgumentParser):
    """A parser whose usage errors are one line, like every other error of the package."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class _LazyParser(_Parser):
    """A subcommand's parser whose options are declared only when it parses (or on declare()), so a
    command's argument function, and what it imports, runs only when that command is chosen."""

    def __init__(self, *args, command: Command | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._command = command

    def declare(self) -> None:
        """Declare the command's options (once); a leaf command also records its handler and prog."""
        command, self._command = self._command, None
        if command is None:
            return
        command.arguments(self)
        if command.run is not None:
            self.set_defaults(run=command.run, prog=self.prog)

    def parse_known_args(self, args=None, namespace=None):
        self.declare()
        namespace, extras = super().parse_known_args(args, namespace)
        # The options given a value other than their default, for _refuse_unused.
        namespace.changed = getattr(namespace, "changed", set()) | {
            a.dest for a in self._actions if a.option_strings and getattr(namespace, a.dest, a.default) != a.default}
        return namespace, extras


def _refuse_unused(args, dests: tuple[str, ...], why: str) -> None:
    """Refuse options given where they do nothing (another design variant's, the other backend's),
    so that a typo is not a silent no-op."""
    unused = [f"--{d.replace('_', '-')}" for d in dests if d in args.changed]
    if unused:
        raise Rest2restError(f"{', '.join(unused)}: {why}")


def _add_commands(parser: argparse.ArgumentParser, table, dest: str, metavar: str, help: str,
                  only: str | None = None) -> None:
    """One lazily built subparser of `parser` per Command of `table`, in table order; only the one named
    `only` if that names one (argparse translates each parser's help texts as it makes it: some 0.5 ms a
    parser, the other 25 of them a tenth of a design job's start)."""
    sub = parser.add_subparsers(dest=dest, required=True, metavar=metavar, help=help, parser_class=_LazyParser)
    chosen = [command for command in table if command.name == only]
    for command in chosen or table:
        sub.add_parser(command.name, help=command.help, command=command)


class _Version(argparse.Action):
    """--version: print the package's version (rest2rest.__version__) and exit."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None) -> None:
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        from . import __version__

        print(f"{parser.prog} {__version__}")
        parser.exit()


def build_parser(complete: bool = False, only: str | None = None) -> argparse.ArgumentParser:
    """The rest2rest parser; its subcommands' options are declared when parsed, or all now if complete.
    With `only` naming a command (the first word of the command line), that command's parser alone:
    any other first word (an option, a typo) gets them all, for the usage and the list of choices."""
    parser = _Parser(
        prog="rest2rest",
        description="Rest-to-rest motion of a two-mass torsional oscillator with friction: "
        "LP pulse designs and their artefacts. SI units throughout (rad, s, N m).",
    )
    parser.add_argument("--version", action=_Version, help="print the version of rest2rest and exit")
    _add_commands(parser, COMMANDS, dest="command", metavar="COMMAND", help="the pipeline stage to run", only=only)
    if complete:
        _declare_all(parser)
    return parser


def _declare_all(parser: argparse.ArgumentParser) -> None:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                sub.declare()
                _declare_all(sub)


class _Terminated(KeyboardInterrupt):
    """SIGTERM as an exception, so that a write in progress removes its temporary file."""


def _terminate(signum, frame) -> None:
    raise _Terminated()


def main(argv: list[str] | None = None) -> int:
    """Run one command; a Rest2restError, Ctrl-C or SIGTERM ends it with one line on stderr
    (exit 2, 130 or 143), and no partial file (the writes clean up as the exception passes).
    SIGPIPE stays ignored (Python's default): a link that drops mid-trial is then an error the rig
    path handles (motor off, attempt journalled), not a silent death of the process."""
    # One BLAS thread unless the user sets one: every matrix here is small, and the workflow runs
    # jobs on all cores already, so OpenBLAS's threads only contend with them (a 5 x 5 expm ran
    # 100 times slower on a loaded 2-core machine).  Set before numpy loads: the commands import it.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    previous = signal.signal(signal.SIGTERM, _terminate)
    prog = "rest2rest"
    try:
        argv = sys.argv[1:] if argv is None else argv
        args = build_parser(only=argv[0] if argv else None).parse_args(argv)
        prog = args.prog
        args.run(args)
    except Rest2restError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except _Terminated:
        print(f"{prog}: terminated", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # stdout closed early (`rest2rest inspect F | head`): end quietly, as SIGPIPE would
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # the exit's flush has nowhere to fail
        return 141
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0


if __name__ == "__main__":
    sys.exit(main())
