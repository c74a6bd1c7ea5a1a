"""Parameter sweeps: a table of config combinations, each run through the pipeline, and their summary.

A sweep is a tab-separated table `config/sweeps/NAME.tsv`.  Its header names config keys as dotted
paths (`design.umax`, `design.dt`, `trials.count`, ...); every row below it is one combination of
values.  An optional `config/sweeps/NAME.yaml` holds settings shared by every combination (a config
fragment, merged over the workflow's config like a second --configfile).  Lines starting with `#`
and blank lines are skipped.

Each combination's config is the workflow's config, then NAME.yaml, then the row, with
`trials.backend: sim`: a sweep simulates its trials.  It is checked at load like the config itself
(the JSON schema and rest2rest.config's relations), so a bad table stops the workflow before anything
runs, with one line naming the file, the row (and its line) and the column.

The workflow expands the table with snakemake.utils.Paramspace (`frame` below): each combination's
directory is named `ID~VALUE_ID~VALUE...`, ID the shortest tail of the key's path that no other
key shares (`umax`, `dt`, `model_error_k`), and holds the artefacts of LAYOUT.  `rest2rest
sweep-summary` gathers them into one 'sweep_summary' artefact, `plot-sweep` draws its figures and
`sweep-report` writes the sweep's page.
"""

from __future__ import annotations

import copy
import csv
import html
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from . import artefacts, yamlio
from .config import replace_choices, validate_config
from .errors import Rest2restError
from .design.spec import VARIANTS
from .plant import UNITS as PLANT_UNITS
from .plant import display_order
from .statistics import COMPARED

# Keys a sweep cannot vary: the identification is shared by every combination, a sweep's trials are
# simulated (their rig settings unused), and a sweep runs neither the sensitivity map nor the Pareto study.
FIXED = ("identification", "trials.backend", "trials.rig", "robustness.map", "design.minimax.pareto")
BACKEND = "sim"
ID_SEP = "_"  # joins the tail of a key's path into its ID (model_error_k)

# A combination's artefacts, relative to its directory (the workflow writes them there).
LAYOUT = {
    "plant": "plant.parquet",  # only with design.plant: nominal
    "design": "design/{variant}.parquet",
    "trials": "trials/{variant}.parquet",
    "stats": "stats/{variant}/{table}.parquet",
    "comparison": "stats/comparison.parquet",
    "paper": "stats/paper.parquet",
    "curves": "robustness/curves.parquet",
    "insensitivity": "robustness/insensitivity.parquet",
}
KIND = "sweep_summary"


# --------------------------------------------------------------------------- the sweep table


def _scalar_type(node: dict) -> str | None:
    """number, integer or string for a schema node of a scalar, else None."""
    if node.get("type") in ("number", "integer", "string"):
        return node["type"]
    if "enum" in node and all(isinstance(v, str) for v in node["enum"]):
        return "string"
    return None


def _fixed(key: str) -> bool:
    return any(key == f or key.startswith(f + ".") for f in FIXED)


def sweep_keys(schema: dict) -> dict[str, str]:
    """Every config key a sweep can vary (dotted path -> number, integer or string), in schema order."""
    found: dict[str, str] = {}

    def walk(node: dict, prefix: str) -> None:
        for name, sub in node.get("properties", {}).items():
            key = prefix + name
            if _fixed(key):
                continue
            if "properties" in sub:
                walk(sub, key + ".")
            elif (kind := _scalar_type(sub)) is not None:
                found[key] = kind

    walk(schema, "")
    return found


def _schema_node(schema: dict, key: str) -> dict | None:
    """The schema of a dotted key (also of an entry of a mapping with free keys, such as the minimax box)."""
    node = schema
    for name in key.split("."):
        props = node.get("properties", {})
        if name in props:
            node = props[name]
        elif isinstance(node.get("additionalProperties"), dict):
            node = node["additionalProperties"]
        else:
            return None
    return node


def key_type(schema: dict, key: str) -> str | None:
    """The scalar type of a dotted key, or None if it is not a key a sweep can vary."""
    if _fixed(key) or not key:
        return None
    node = _schema_node(schema, key)
    return None if node is None else _scalar_type(node)


def short_names(keys, known) -> dict[str, str]:
    """Each key's ID: the shortest tail of its path (joined by _) that no other key of keys or known has."""
    everyone = set(known) | set(keys)
    ids = {}
    for key in keys:
        parts = key.split(".")
        for n in range(1, len(parts) + 1):
            tail = parts[-n:]
            if not any(other != key and other.split(".")[-n:] == tail for other in everyone):
                break
        ids[key] = ID_SEP.join(tail)
    return ids


_INTEGER = re.compile(r"[+-]?\d+")


def parse_value(text: str, kind: str):
    """A cell as the key's type; a one-line reason if it is not one."""
    if text == "":
        raise ValueError("empty cell")
    if kind == "integer":
        if not _INTEGER.fullmatch(text):
            raise ValueError(f"{text!r} is not an integer")
        return int(text)
    if kind == "number":
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"{text!r} is not a number") from None
        if not math.isfinite(value):
            raise ValueError(f"{text!r} is not a finite number")
        return value
    if re.search(r"[\s/~{}\x00-\x1f\x7f]", text):
        raise ValueError(f"{text!r} cannot be part of a directory name (no blank, /, ~, braces or control character)")
    return text


# A sweep's name is a path component of every file it makes, and Snakemake reads braces in a path
# as a wildcard: names with braces, a backslash or a control character cannot work.
_BAD_NAME = re.compile(r"[{}\\\x00-\x1f\x7f]")


def check_name(path: Path) -> str:
    """The sweep's name (the table's file name without .tsv), refused in one line when it cannot
    be a directory and wildcard value; any other character ($, quotes, blanks, non-ASCII) is quoted."""
    if _BAD_NAME.search(path.stem):
        raise Rest2restError(f"{path}: a sweep's name cannot hold braces, a backslash or a control character "
                             "(it names the sweep's directories); rename the file")
    return path.stem


def _merge(base: dict, over: dict) -> dict:
    """base with over merged in, mapping by mapping (as a second --configfile is), except that a
    mapping of choices (rest2rest.config.REPLACED) is replaced whole."""
    return replace_choices(_merged(base, over), over)


def _merged(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merged(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _set(config: dict, key: str, value) -> None:
    *parents, last = key.split(".")
    node = config
    for name in parents:
        node = node.setdefault(name, {})
    node[last] = value


def _config_key(message: str) -> str:
    """The dotted key an error of validate_config names ("config: design.umax: ...")."""
    return message.removeprefix("config: ").split(":")[0].strip()


@dataclass(frozen=True)
class Sweep:
    """A checked sweep: its name (the file's stem), the table's keys (dotted, in column order) and
    their IDs, every row's typed values and every combination's full config."""

    name: str
    path: Path
    keys: tuple[str, ...]
    ids: tuple[str, ...]
    rows: tuple[tuple, ...]
    configs: tuple[dict, ...]

    @property
    def frame(self) -> pd.DataFrame:
        """The table for snakemake.utils.Paramspace: one column per key, named by its ID."""
        return pd.DataFrame([dict(zip(self.ids, row)) for row in self.rows], columns=list(self.ids))

    def parameters(self, i: int) -> dict:
        """Row i as {dotted key: value}."""
        return dict(zip(self.keys, self.rows[i]))


def _table_lines(path: Path) -> list[tuple[int, list[str]]]:
    """(line number, cells) of every line that is neither blank nor a comment."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise Rest2restError(f"{path}: cannot be read ({exc})") from None
    lines = []
    for number, line in enumerate(text.splitlines(), 1):
        if line.strip() and not line.lstrip().startswith("#"):
            cells = next(csv.reader([line], delimiter="\t", quoting=csv.QUOTE_NONE))
            lines.append((number, [c.strip() for c in cells]))
    return lines


def _settings(path: Path, config: dict, schema_path) -> dict:
    """The workflow's config with the sweep's shared settings (NAME.yaml beside the table) merged in,
    and simulated trials."""
    settings = path.with_suffix(".yaml")
    if not settings.exists():
        return _merge(config, {"trials": {"backend": BACKEND}})
    try:
        text = settings.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise Rest2restError(f"{settings}: cannot be read ({exc})") from None
    over = yamlio.load(text, str(settings)) or {}  # the config's reader: 1e-3 a number, a key twice an error
    if not isinstance(over, dict):
        raise Rest2restError(f"{settings}: must be a mapping of config keys, got {type(over).__name__}")
    merged = _merge(config, over)
    if not isinstance(merged.get("trials"), dict):
        raise Rest2restError(f"{settings}: trials: must be a mapping of the trials keys, got {merged.get('trials')!r}")
    merged["trials"]["backend"] = BACKEND
    try:
        validate_config(merged, schema_path)
    except Rest2restError as exc:
        raise Rest2restError(f"{settings}: {exc}") from None
    return merged


def load_sweep(path, config: dict, schema_path) -> Sweep:
    """The sweep of table `path` over the workflow's config, every combination checked.

    Refuses (one line: file, row and its line, column) an unknown or repeated column, a cell of the
    wrong type, a row with more or fewer cells than the header, a combination given twice, and a
    combination the config's checks refuse."""
    path = Path(path)
    name = check_name(path)
    schema = yamlio.load(Path(schema_path).read_text(), str(schema_path))
    base = _settings(path, config, schema_path)
    lines = _table_lines(path)
    if not lines:
        raise Rest2restError(f"{path}: no header (a tab-separated table of config keys, e.g. design.umax)")
    header_line, keys = lines[0]
    known = sweep_keys(schema)
    types = {}
    for c, key in enumerate(keys, 1):
        where = f"{path}:{header_line}: column {c}"
        if key in types:
            raise Rest2restError(f"{where} ({key}): given twice")
        kind = key_type(schema, key)
        if kind is None:
            near = [k for k in known if k.split(".")[-1] == key.split(".")[-1]]
            hint = f"did you mean {' or '.join(near)}?" if near else (
                "a column is a config key as a dotted path, e.g. design.umax")
            why = (" (fixed for the whole sweep)" if _fixed(key) else
                   f" (a list or mapping: set it in {path.with_suffix('.yaml').name})" if _schema_node(schema, key) else "")
            raise Rest2restError(f"{where}: unknown column {key!r}{why}; {hint}")
        types[key] = kind
    if len(lines) == 1:
        raise Rest2restError(f"{path}: no combinations under the header")
    ids = short_names(keys, known)
    rows, configs, seen = [], [], {}
    for r, (number, cells) in enumerate(lines[1:], 1):
        where = f"{path}: row {r} (line {number})"
        if len(cells) != len(keys):
            column = keys[len(cells)] if len(cells) < len(keys) else f"{len(cells)} (none in the header)"
            raise Rest2restError(f"{where}, column {column}: {len(cells)} cells, the header has {len(keys)}")
        values = []
        for key, cell in zip(keys, cells):
            try:
                values.append(parse_value(cell, types[key]))
            except ValueError as exc:
                raise Rest2restError(f"{where}, column {key}: {exc} ({types[key]} expected)") from None
        row = tuple(values)
        if row in seen:
            raise Rest2restError(f"{where}, columns {', '.join(keys)}: the same combination as row {seen[row]}")
        seen[row] = r
        combination = copy.deepcopy(base)
        for key, value in zip(keys, row):
            _set(combination, key, value)
        try:
            validate_config(combination, schema_path)
        except Rest2restError as exc:
            what = str(exc).removeprefix("config: ")
            named = _config_key(str(exc))
            column = next((k for k in keys if named == k or named.startswith(k + ".") or k.startswith(named + ".")),
                          None)
            if column == named:  # the message names the column's key: say it once
                what = what.removeprefix(f"{named}:").strip()
            columns = f"column {column}" if column else f"columns {', '.join(keys)}"
            raise Rest2restError(f"{where}, {columns}: {what}") from None
        rows.append(row)
        configs.append(combination)
    return Sweep(name=name, path=path, keys=tuple(keys), ids=tuple(ids[k] for k in keys), rows=tuple(rows),
                 configs=tuple(configs))


def load_sweeps(directory, config: dict, schema_path) -> list[Sweep]:
    """Every sweep table (*.tsv) of directory, by name; none if the directory does not exist."""
    return [load_sweep(p, config, schema_path) for p in sorted(Path(directory).glob("*.tsv"))]


def parameter_args(parameters: dict) -> list[str]:
    """A combination's parameters as the KEY=VALUE words of `sweep-summary --combination` (JSON values)."""
    return [f"{key}={json.dumps(value)}" for key, value in parameters.items()]


def parse_parameter(word: str) -> tuple[str, object]:
    """KEY=VALUE with VALUE in JSON (a bare word is taken as a string)."""
    key, sep, text = word.partition("=")
    if not sep or not key:
        raise Rest2restError(f"--combination: {word!r} is not KEY=VALUE")
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        value = text
    return key, value


# --------------------------------------------------------------------------- the summary


def _read_combination(directory: Path):
    """A combination's artefacts, checked to belong together: the insensitivity widths, each of
    their designs and its trial statistics, and the comparison when it was run; and the files read."""
    read: dict[str, Path] = {}

    def artefact(what: str, kind: str, **names) -> artefacts.Artefact:
        path = directory / LAYOUT[what].format(**names)
        read[LAYOUT[what].format(**names)] = path
        return artefacts.read(path, kind)

    widths = artefact("insensitivity", "insensitivity")
    designs = []
    for variant in dict.fromkeys(widths.frame["design"]):
        design = artefact("design", "design", variant=variant)
        if artefacts.file_hash(read[LAYOUT["design"].format(variant=variant)]) != widths.provenance["inputs"].get(
                f"design:{variant}"):
            raise Rest2restError(f"{directory}: the insensitivity widths were not computed from its {variant} design")
        stats = artefact("stats", "trial_stats", variant=variant, table="trials")
        if stats.provenance["inputs"].get("design") != widths.provenance["inputs"][f"design:{variant}"]:
            raise Rest2restError(f"{directory}: the {variant} trial statistics are of another design")
        designs.append((variant, design, stats))
    comparison = None
    if (directory / LAYOUT["comparison"]).exists():
        comparison = artefact("comparison", "comparison")
    return designs, widths, comparison, read


def combination_rows(name: str, parameters: dict, directory: Path) -> tuple[list[dict], dict[str, Path], dict]:
    """The summary rows of one combination (one per design), the files read and the widths' settings."""
    designs, widths, comparison, read = _read_combination(directory)
    w = widths.frame.set_index(["design", "parameter"])
    cmp = {}
    if comparison is not None:  # one figure per quantity (and what it is measured on, where the table says)
        named_by = [c for c in ("quantity", "measured_on") if c in comparison.frame.columns]
        for _, r in comparison.frame.iterrows():
            figure = "_".join(re.sub(r"\W+", "_", str(r[c])).strip("_") for c in named_by)
            cmp[f"cmp_{figure}_pct"] = float(r["relative_pct"])
            cmp[f"cmp_{figure}_ci_low_pct"] = float(r["relative_ci_low"])
            cmp[f"cmp_{figure}_ci_high_pct"] = float(r["relative_ci_high"])
    rows = []
    for variant, design, stats in designs:
        t = stats.frame
        row = {"combination": name, **parameters, "design": variant, "N": int(design.meta["N"]),
               "tf": float(design.meta["tf"]), "status": str(design.meta["status"]), "trials": int(len(t))}
        for quantity, column, stat, _unit, _what in COMPARED:
            row[quantity] = float(stat(t[column].to_numpy(dtype=float)[None, :])[0])
        row["err1_min_pct"], row["err1_max_pct"] = float(t["err1_pct"].min()), float(t["err1_pct"].max())
        row["not_at_rest"] = int(t["time_to_rest"].isna().sum())
        for parameter in dict.fromkeys(widths.frame["parameter"]):
            low, high = (float(w.loc[(variant, parameter), side]) for side in ("width_low", "width_high"))
            row[f"{parameter}_width_low"], row[f"{parameter}_width_high"] = low, high
            row[f"{parameter}_width"] = 0.0 if math.isnan(low) else high - low
        rows.append({**row, **cmp})
    settings = {k: widths.meta[k] for k in ("grid", "tolerance")}
    return rows, {f"{name}/{rel}": p for rel, p in read.items()}, settings


def summary_table(sweep: str, combinations: list[tuple[Path, dict]]) -> tuple[pd.DataFrame, dict, dict]:
    """The summary of a sweep's combinations (directory, parameters): its table, metadata and inputs."""
    if not combinations:
        raise Rest2restError("--combination: a sweep summary needs at least one combination")
    keys = list(combinations[0][1])
    rows, inputs, settings = [], {}, []
    names = [Path(d).name for d, _ in combinations]
    if len(set(names)) != len(names):
        raise Rest2restError(f"--combination: {sorted(n for n in names if names.count(n) > 1)[0]} given twice")
    for directory, parameters in combinations:
        if list(parameters) != keys:
            raise Rest2restError(f"--combination {directory}: parameters {', '.join(parameters)}; the first "
                                 f"combination has {', '.join(keys)}")
        found, read, s = combination_rows(Path(directory).name, parameters, Path(directory))
        if settings and s["grid"]["parameters"] != settings[0]["grid"]["parameters"]:
            raise Rest2restError(f"--combination {directory}: sensitivity curves of {', '.join(s['grid']['parameters'])}, "
                                 f"the first combination's are of {', '.join(settings[0]['grid']['parameters'])}")
        settings.append(s)
        rows.extend(found)
        inputs.update(read)
    frame = pd.DataFrame(rows)
    frame.insert(0, "sweep", sweep)
    # The sensitivity grid and tolerances, or None where combinations differ in them (swept keys).
    shared = {k: settings[0][k] if all(s[k] == settings[0][k] for s in settings) else None for k in ("grid", "tolerance")}
    meta = {"sweep": sweep, "keys": keys, "combinations": len(combinations),
            "designs": list(dict.fromkeys(frame["design"])), "parameters": settings[0]["grid"]["parameters"], **shared}
    return frame, meta, inputs


def run_summary(sweep: str, combinations: list[tuple[Path, dict]], out) -> pd.DataFrame:
    """`rest2rest sweep-summary`: write the sweep_summary artefact of the combinations."""
    frame, meta, inputs = summary_table(sweep, combinations)
    config = {"sweep": {"name": sweep, "combinations": [{"combination": Path(d).name, **p} for d, p in combinations]}}
    artefacts.write(out, KIND, frame, meta, artefacts.provenance(config, inputs))
    return frame


# --------------------------------------------------------------------------- figures

MARKERS = "os^vD<>"  # one per value of the keys that tell a design's lines apart
# Units of the swept keys outside plant: (whose units plant.UNITS holds), by the key's last part.
KEY_UNITS = {"umax": "N m", "dt": "s", "xf": "rad", "epsilon": "N m, rad/s", "max_tf": "s", "settle": "s",
             "friction_drift": "relative", "ripple_amplitude": "relative", "clock_scale": "relative",
             "clock_jitter": "s", "span": "relative"}


def _axes_columns(summary: artefacts.Artefact) -> tuple[str | None, list[str]]:
    """The x axis (the first numeric key with more than one value) and the keys that tell lines apart."""
    f, keys = summary.frame, summary.meta["keys"]
    varying = [k for k in keys if f[k].nunique() > 1]
    numeric = [k for k in varying if pd.api.types.is_numeric_dtype(f[k])]
    x = numeric[0] if numeric else None
    return x, [k for k in varying if k != x]


def key_unit(key: str) -> str:
    """The unit of a swept config key, by its last part ('' where it has none, e.g. a count)."""
    name = key.split(".")[-1]
    if key.startswith(("trials.spread.model_error.", "design.minimax.box.")):
        return "relative"
    return PLANT_UNITS.get(name, "") if key.startswith("plant.") else KEY_UNITS.get(name, "")


def key_label(key: str, short: bool = False) -> str:
    """A swept key for axes and headers, with its unit: design.umax (N m), or umax (N m) if short."""
    unit = key_unit(key)
    name = key.split(".")[-1] if short else key
    return f"{name} ({unit})" if unit and unit != "relative" else name


def _series(frame: pd.DataFrame, by: list[str]):
    """(label, rows) per value combination of the columns `by`, in order of appearance."""
    if not by:
        yield "", frame
        return
    for values, g in frame.groupby(by, sort=False):
        values = values if isinstance(values, tuple) else (values,)
        yield ", ".join(f"{k.split('.')[-1]} = {v:g}{' ' + key_unit(k) if key_unit(k) not in ('', 'relative') else ''}"
                        if isinstance(v, float) else f"{k.split('.')[-1]} = {v}" for k, v in zip(by, values)), g


def _designs(summary: artefacts.Artefact) -> list[str]:
    """The sweep's designs in the order of design.spec.VARIANTS (the paper's pair first)."""
    return sorted(summary.meta["designs"], key=lambda v: (VARIANTS.index(v) if v in VARIANTS else len(VARIANTS), v))


def tf_figure(summary: artefacts.Artefact):
    """tf of every design against the sweep's first varying key (Umax), one line per value of the
    other varying keys (dt), one panel per design (three to a row); each panel's title says how far
    apart its lines are, since they may lie on top of one another."""
    from .figures import STYLE, plt

    f = summary.frame
    x, by = _axes_columns(summary)
    designs = _designs(summary)
    ncols = min(3, len(designs))
    nrows = math.ceil(len(designs) / ncols)
    styles = ["-", "--", ":", "-."]
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(nrows, ncols, figsize=(3.4 * ncols + 0.4, 2.6 * nrows + 0.8), sharex=True,
                                 sharey=True, squeeze=False, layout="constrained")
        for ax in axes.flat[len(designs):]:
            ax.set_visible(False)
        for ax, design in zip(axes.flat, designs):
            g = f[f["design"] == design]
            for i, (label, s) in enumerate(_series(g, by)):
                xs = s[x] if x else np.arange(len(s))
                ax.plot(xs, s["tf"], marker=MARKERS[i % len(MARKERS)], ms=7 - 1.5 * (i % 3), mfc="none", lw=1.2,
                        ls=styles[i % len(styles)], label=label or None)
            spread = (g.groupby(x)["tf"].agg(lambda t: t.max() - t.min()).max() if x and by else 0.0)
            ax.set_title(f"{design}" + (f": lines within {1e3 * spread:.1f} ms" if by else ""), loc="left")
        for ax in axes[-1]:
            ax.set_xlabel(key_label(x) if x else "combination")
        for ax in axes[:, 0]:
            ax.set_ylabel("tf (s)")
        handles, labels = axes[0, 0].get_legend_handles_labels()
        if labels:
            fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 6))
    return fig


def tradeoff_figure(summary: artefacts.Artefact):
    """The time-robustness trade-off: per design and combination, tf against the trials' spread of
    disk 1's steady-state error, and against the insensitivity width of each parameter (0: the
    design misses the tolerances without model error); colour: the design, marker: the keys other
    than the first varying one (dt)."""
    from .figures import COLOURS, STYLE, plt

    f = summary.frame
    _, by = _axes_columns(summary)
    parameters = display_order(summary.meta["parameters"])
    panels = [("steady_state_error_spread", 1.0, "spread of disk 1's error across the trials (pp of xf)")]
    panels += [(f"{p}_width", 100.0, f"insensitivity width in {p} (% error)") for p in parameters]
    ncols = min(3, len(panels))
    nrows = math.ceil(len(panels) / ncols)
    series = [label for label, _ in _series(f, by)]
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(nrows, ncols, figsize=(3.6 * ncols, 3.0 * nrows), sharex=True, squeeze=False)
        for ax in axes.flat[len(panels):]:
            ax.set_visible(False)
        for ax, (column, scale, label) in zip(axes.flat, panels):
            for design in _designs(summary):
                g = f[f["design"] == design]
                for label_s, s in _series(g, by):
                    ax.plot(s["tf"], scale * s[column], ls="none", marker=MARKERS[series.index(label_s) % len(MARKERS)],
                            ms=4, alpha=0.8, color=COLOURS.get(design, "k"))
            ax.set_ylabel(label, fontsize=8)
            ax.set_xlabel("tf (s)")
        handles = [plt.Line2D([], [], ls="none", marker="o", color=COLOURS.get(d, "k"), label=d)
                   for d in _designs(summary)]
        handles += [plt.Line2D([], [], ls="none", marker=MARKERS[i % len(MARKERS)], color="0.4", label=label)
                    for i, label in enumerate(series) if label]
        fig.suptitle("One point per combination and design", x=0.02, ha="left", fontsize=9)
        fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 9), fontsize=8)
        fig.tight_layout(rect=(0, 0.07, 1, 0.96))
    return fig


def run_plots(summary_path, tf_out, tradeoff_out) -> None:
    """`rest2rest plot-sweep`: the tf and trade-off figures of a sweep summary."""
    from .figures import save

    summary = artefacts.read(summary_path, KIND)
    with artefacts.together():  # both or neither, on two paths
        save(tf_figure(summary), tf_out)
        save(tradeoff_figure(summary), tradeoff_out)


# --------------------------------------------------------------------------- the sweep's page

CAPTIONS = {
    "tf": "Final time tf of every design against the first swept key, one line per value of the other swept keys.",
    "tradeoff": ("What robustness costs in time: tf against the spread of disk 1's error across the trials and "
                 "against each insensitivity width, one point per combination and design."),
}
# The Designs table: summary column -> header with unit, and the scale from the summary's unit.
PAGE_COLUMNS = {"N": ("N", 1.0), "tf": ("tf, s", 1.0),
                "steady_state_error_spread": ("spread of disk 1's error across the trials, pp of xf", 1.0),
                "max_spring_torque": ("peak spring torque, mean of the trials', N m", 1.0),
                "residual_vibration": ("disk 2 residual vibration, mean of the trials', mrad", 1e3),
                "not_at_rest": ("trials not at rest", 1.0)}
# The comparison's figures (statistics.COMPARED) and what they are measured on, as short headers.
CMP_NAMES = {"steady_state_error_spread": "steady-state error spread", "max_spring_torque": "peak spring torque",
             "residual_energy": "energy at tf", "residual_vibration": "residual vibration"}
CMP_BASES = {"encoder": "encoders", "true_states": "true states"}


def _e(value) -> str:
    return html.escape(str(value))


def _cmp_header(column: str) -> str:
    """cmp_max_spring_torque_encoder_pct -> 'peak spring torque, encoders'."""
    figure = column.removeprefix("cmp_").removesuffix("_pct")
    for quantity, name in CMP_NAMES.items():
        if figure.startswith(quantity):
            basis = figure[len(quantity):].strip("_")
            return f"{name}, {CMP_BASES.get(basis, basis)}" if basis else name
    return figure


def _designs_table(f: pd.DataFrame, keys: list[str], parameters: list[str]) -> pd.DataFrame:
    """The summary's main columns with headers and units; widths in % of error, not fractions."""
    rank = {v: i for i, v in enumerate(VARIANTS)}  # each combination's designs, the paper's pair first
    f = f.assign(_c=pd.factorize(f["combination"])[0], _d=f["design"].map(lambda v: rank.get(v, len(rank))))
    f = f.sort_values(["_c", "_d"], kind="stable")
    table = {"design": f["design"], **{key_label(k, short=True): f[k] for k in keys}}
    table.update({label: scale * f[c] if scale != 1.0 else f[c] for c, (label, scale) in PAGE_COLUMNS.items()
                  if c in f.columns})
    table.update({f"insensitivity width in {p}, % error": 100.0 * f[f"{p}_width"] for p in parameters})
    return pd.DataFrame(table)


def _comparison_table(f: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """Per combination, each compared figure's relative difference and its 95 % CI, % of nonrobust."""
    rows = f.drop_duplicates("combination")
    table = {key_label(k, short=True): rows[k] for k in keys}
    for c in (c for c in f.columns if c.startswith("cmp_") and c.endswith("_pct") and "_ci_" not in c):
        low, high = c.removesuffix("_pct") + "_ci_low_pct", c.removesuffix("_pct") + "_ci_high_pct"
        table[f"{_cmp_header(c)}, % [95 % CI]"] = [f"{v:+.1f} [{lo:+.1f}, {hi:+.1f}]"
                                                   for v, lo, hi in zip(rows[c], rows[low], rows[high])]
    return pd.DataFrame(table)


def render_page(summary_path, figure_paths) -> str:
    """The sweep's page: its combinations, the summary's main columns, the figures (embedded) and the
    inputs (collapsed)."""
    from .report import STYLE, figure_html, html_table

    summary = artefacts.read(summary_path, KIND)
    f, m = summary.frame, summary.meta
    keys = m["keys"]
    body = [f"<h1>rest2rest sweep {_e(m['sweep'])}</h1>",
            f"<p>{m['combinations']} combinations of {_e(', '.join(key_label(k) for k in keys))}, each run through "
            f"design, simulated trials, statistics and sensitivity curves; designs {_e(', '.join(m['designs']))}. "
            f"The whole table is <code>{_e(summary_path)}</code>.</p>"]
    body.append("<h2>Combinations</h2>" + html_table(
        f.drop_duplicates("combination")[["combination", *keys]].rename(columns={k: key_label(k) for k in keys})))
    body.append("<h2>Figures</h2>")
    for path in map(Path, figure_paths):
        if path.suffix != ".png" or not path.is_file():
            raise Rest2restError(f"{path}: not a .png figure file")
        body.append(figure_html(path, CAPTIONS.get(path.stem, path.stem)))
    tol = m["tolerance"]
    within = (f"within {tol['position_pct']:g} % of xf and {1e3 * tol['energy']:g} mJ" if tol else
              "within each combination's tolerances (robustness.tolerance)")
    body.append(f"<h2>Designs</h2><p>One row per combination and design. Insensitivity widths: the widest interval "
                f"of relative error in each parameter {within}, in % of the parameter (0: missed without model "
                "error).</p>" + html_table(_designs_table(f, keys, display_order(m["parameters"]))))
    if any(c.startswith("cmp_") for c in f.columns):
        body.append("<h2>Robust minus nonrobust</h2><p>Relative difference, % of nonrobust, per combination, with its "
                    "bootstrap 95 % CI; encoders: what a rig would measure, true states: the simulator's.</p>"
                    + html_table(_comparison_table(f, keys)))
    inputs = pd.DataFrame(sorted(summary.provenance["inputs"].items()), columns=["input", "sha256"])
    body.append(f"<h2>Provenance</h2><p>rest2rest {_e(summary.provenance['package_version'])}; summary sha256 "
                f"{artefacts.file_hash(summary_path)}</p><details><summary>The sha256 of each of the "
                f"{len(inputs)} inputs of the summary</summary>" + html_table(inputs) + "</details>")
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>rest2rest sweep "
            f"{_e(m['sweep'])}</title>{STYLE}</head><body>{''.join(body)}</body></html>\n")


def write_page(summary_path, figure_paths, out) -> None:
    """`rest2rest sweep-report`: render and write the sweep's page atomically."""
    page = render_page(summary_path, figure_paths)
    with artefacts.atomic_path(out) as tmp:
        Path(tmp).write_text(page, encoding="utf-8")
