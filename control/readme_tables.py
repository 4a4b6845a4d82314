"""Every figure table of control/README.md (and those the top-level README.md repeats), computed from the code.

    python -m pzdrig.control.readme_tables            # print the tables
    python -m pzdrig.control.readme_tables --check    # exit 1 (with a diff) when the README differs
    python -m pzdrig.control.readme_tables --write    # rewrite the README's generated regions
    python -m pzdrig.control.readme_tables --figures  # also redraw control/docs/*.png

The tables live between ``<!-- generated: NAME -->`` / ``<!-- end generated -->`` lines
(``control.readme_regions``). The identified models are fitted here from
``sample_logs/characterisation-sim`` exactly as ``pzdrig identify sample_logs/characterisation-sim
--model M`` does (seed 0, no holdout, input lag as identify decides). Cost: about 30–60 s (three
fits of ~5 s once compiled, 6 runs of the PZD physics, 70 short ideal runs).
"""

from __future__ import annotations

import argparse
import difflib
import sys
from collections.abc import Callable
from pathlib import Path

from pzdrig.control import closed_loop_check as clc
from pzdrig.control.damper import DamperInLoop, damper_from_controller_model, ideal_damper, sim_pzd_damper
from pzdrig.control.metrics import compute_metrics
from pzdrig.control.readme_regions import find_regions, replace_regions
from pzdrig.control.reproduction import sensitivity
from pzdrig.control.scenarios import get_scenario
from pzdrig.control.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "control" / "README.md"
TOP_README = ROOT / "README.md"  # repeats some of README's regions (a subset), checked and written with it
SAMPLE_RUN = ROOT / "sample_logs" / "characterisation-sim"
IDENTIFIED_MODELS = ("tanh", "viscous", "bouc-wen")
EXPOSURE_MAX_H, EXPOSURE_MIN_H = 24.0, 1.0 / 60.0


class TableContext:
    """Fitted exports and run metrics, each computed once. Damper keys: None (the law's own damper:
    ideal), ``ideal`` (750–45 000 N s/m), ``ideal-export`` (the tanh export's c range), ``reference``
    (reference viscous sim-PZD, 3 ms lag), ``model:M``, ``sim-pzd:M`` / ``sim-pzd:reference``."""

    def __init__(self, sample_run: Path = SAMPLE_RUN) -> None:
        self.sample_run = sample_run
        self._dampers: dict[str, DamperInLoop] = {}
        self.documents: dict[str, dict] = {}
        self._metrics: dict[tuple, dict] = {}

    def export(self, model: str) -> DamperInLoop:
        key = f"model:{model}"
        if key not in self._dampers:
            from pzdrig.identify.export import controller_model_from_dict
            from pzdrig.identify.jobs import run_identification

            doc = run_identification(
                [str(self.sample_run)], model, seed=0, make_plots=False
            ).controller_export
            self.documents[model] = doc
            self._dampers[key] = damper_from_controller_model(
                controller_model_from_dict(doc), f"identified {model}"
            )
        return self._dampers[key]

    def damper(self, key: str | None) -> DamperInLoop | None:
        if key is None or key.startswith("model:"):
            return None if key is None else self.export(key[6:])
        if key not in self._dampers:
            if key == "ideal":
                d = ideal_damper()
            elif key == "ideal-export":
                e = self.export("tanh")
                d = ideal_damper(e.c_min_n_s_m, e.c_max_n_s_m)
            elif key == "reference":
                from pzdrig.control.reference_model import sim_pzd_reference_model

                d = damper_from_controller_model(sim_pzd_reference_model(), "reference-sim-pzd")
            elif key.startswith("sim-pzd:"):
                m = key[8:]
                d = sim_pzd_damper(self.damper("reference" if m == "reference" else f"model:{m}"))
            else:
                raise KeyError(f"unknown damper key {key!r}")
            self._dampers[key] = d
        return self._dampers[key]

    def metrics(self, scenario: str, damper: str | None, law: str = "controlled") -> dict:
        """compute_metrics of ``scenario`` with its ``controlled`` or ``passive`` law and ``damper``."""
        key = (scenario, damper, law)
        if key not in self._metrics:
            sc = get_scenario(scenario)
            spec = sc.passive if law == "passive" else sc.controlled
            run = simulate(sc.params, sc.road_input(), spec, self.damper(damper))
            self._metrics[key] = compute_metrics(run, sc.settle_s)
        return self._metrics[key]

    def gap_rows(self, model: str, law: str) -> list[dict]:
        rows = []
        for name in clc.DEFAULT_SCENARIOS:
            sc = get_scenario(name)
            model_key = "reference" if model == "reference" else f"model:{model}"
            rows.append(
                clc.gap_row(
                    name,
                    sc.passive if law == "passive" else sc.controlled,
                    sc.duration_s,
                    sc.settle_s,
                    self.damper(model_key).name,
                    self.metrics(name, None, "passive"),
                    self.metrics(name, model_key, law),
                    self.metrics(name, f"sim-pzd:{model}", law),
                )
            )
        return rows


def fmt_h(x: float | None) -> str:
    """Exposure (h): 3 significant digits, '24' at the table's limit, '0.017*' clipped at 1 min."""
    if x is None:
        return "—"
    if x >= EXPOSURE_MAX_H - 1e-9:
        return "24"
    return "0.017*" if x <= EXPOSURE_MIN_H + 1e-9 else f"{x:.3g}"


def fmt(x: float | None, digits: int = 3) -> str:
    return "—" if x is None else f"{x:.{digits}g}"


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def seed_fig6_result(ctx: TableContext) -> str:
    p, c = ctx.metrics("seed-fig6", None, "passive"), ctx.metrics("seed-fig6", "ideal")

    def exposure(m: dict) -> str:
        x = m["exposure_reduced_comfort_h"]
        if x >= EXPOSURE_MAX_H - 1e-9:
            return "**24 h (table limit)**"
        return f"**{x:.3g} h = {60 * x:.1f} min**" if x < 1.0 else f"**{x:.3g} h**"

    def mm(m: dict) -> str:
        return " / ".join(f"{1e3 * t:.1f}" for t in m["travel_rms_m"]) + " mm"

    rows = [
        ["a_K r.m.s.", *(f"{fmt(m['acc_k_rms_m_s2'])} m/s²" for m in (p, c))],
        ["a_K Wk r.m.s.", *(f"{fmt(m['acc_k_wk_rms_m_s2'])} m/s²" for m in (p, c))],
        ["1985-weighted r.m.s.", *(f"{fmt(m['acc_k_w1985_rms_m_s2'])} m/s²" for m in (p, c))],
        ["**reduced-comfort exposure**", exposure(p), exposure(c)],
        ["wheel-force indicator W", fmt(p["wheel_force_indicator_w"]), fmt(c["wheel_force_indicator_w"])],
        ["travel r.m.s. leg 1 / 2", mm(p), mm(c)],
    ]
    return _table(["", "passive", "controlled (α = 1)"], rows)


_SENSITIVITY_LABELS: dict[str, tuple[str, Callable[[float], str]]] = {
    "pitch_inertia_kg_m2": ("I_y (kg·m²)", lambda v: f"{v:g}"),
    "wavelength_m": ("L (m)", lambda v: f"{v:g}"),
    "zeta0_m": ("ζ0 (mm)", lambda v: f"{1e3 * v:g}"),
    "c_passive_n_s_m": ("passive c (N·s/m)", lambda v: f"{v:g}"),
    "direction": (
        "travel direction",
        lambda v: (
            "+1 (paper's β_2 sign: leg 2 meets the road first)" if v > 0 else "−1 (reversed: leg 1 first)"
        ),
    ),
}


def sensitivity_tables(_ctx: TableContext) -> str:
    study = sensitivity()
    out = []
    for name, (label, show) in _SENSITIVITY_LABELS.items():
        rows = study[name]

        def bold(r: dict, s: str) -> str:
            return f"**{s}**" if r["value"] == r["nominal"] else s

        header = [label] + [bold(r, show(r["value"])) for r in rows]
        body = [
            ["passive"] + [bold(r, fmt_h(r["exposure_passive_h"])) for r in rows],
            ["controlled"] + [bold(r, fmt_h(r["exposure_controlled_h"])) for r in rows],
        ]
        out.append(_table(header, body))
    return "\n".join(out)


def _cells(m: dict) -> list[str]:
    if not m["stable"] or m["exposure_reduced_comfort_h"] is None:
        return ["diverges (flagged)", "—"]
    return [fmt_h(m["exposure_reduced_comfort_h"]), fmt(m["acc_k_wk_rms_m_s2"])]


_LOOP_ROWS = {
    "identified-in-loop": [
        ("passive c = 2500", None, "passive"),
        ("ideal (c range of the tanh export)", "ideal-export", "controlled"),
        ("reference viscous sim-PZD, 3 ms lag", "reference", "controlled"),
        ("identified `tanh`", "model:tanh", "controlled"),
        ("identified `viscous` (c(U) and offset f0(U))", "model:viscous", "controlled"),
        ("identified `bouc-wen`", "model:bouc-wen", "controlled"),
    ],
    "sim-pzd-in-loop": [
        ("passive c = 2500", None, "passive"),
        ("ideal (c range of the tanh export)", "ideal-export", "controlled"),
        ("identified `tanh` (model in the loop)", "model:tanh", "controlled"),
        ("**sim PZD physics, tanh export's map**", "sim-pzd:tanh", "controlled"),
        ("sim PZD physics, reference map", "sim-pzd:reference", "controlled"),
    ],
}
_LOOP_SCENARIOS = {
    "identified-in-loop": ("iso8608-c", "seed-fig6"),
    "sim-pzd-in-loop": ("seed-fig6", "iso8608-c"),
}


def loop_table(ctx: TableContext, region: str) -> str:
    scenarios = _LOOP_SCENARIOS[region]
    header = ["damper in the loop"] + [h for s in scenarios for h in (f"{s} exposure (h)", "Wk (m/s²)")]
    rows = [
        [label] + [c for s in scenarios for c in _cells(ctx.metrics(s, key, law))]
        for label, key, law in _LOOP_ROWS[region]
    ]
    return _table(header, rows)


def comfort_gain_table(ctx: TableContext) -> str:
    header = ["damper in the loop (comfort law)"] + [
        h for s in ("iso8608-c", "seed-fig6") for h in (f"{s} exposure ×", "Wk gain (dB)")
    ]
    rows = []
    for label, key, law in _LOOP_ROWS["identified-in-loop"][1:] + _LOOP_ROWS["sim-pzd-in-loop"][3:]:
        cells = [label.strip("*")]
        for s in ("iso8608-c", "seed-fig6"):
            p, m = ctx.metrics(s, None, "passive"), ctx.metrics(s, key, law)
            x, xp = m["exposure_reduced_comfort_h"], p["exposure_reduced_comfort_h"]
            wk, wkp = m["acc_k_wk_rms_m_s2"], p["acc_k_wk_rms_m_s2"]
            ok = m["stable"] and x is not None and wk
            cells += [f"{x / xp:.3g}" if ok else "—", f"{-clc.gap_db(wk, wkp):+.1f}" if ok else "—"]
        rows.append(cells)
    return _table(header, rows)


#: parameter groups of an export shown in the summary: (label, parameter names, unit)
_SUMMARY_GROUPS = (
    ("c(U) (N·s/m)", ("c", "c0")),
    ("stiffness k(U) (N/m)", ("k", "k0")),
    ("offset f0(U) (N)", ("f0",)),
)


def _whole(x: float) -> str:
    """A force-like value to the unit, thousands separated by a space ('0' below 0.5)."""
    return "0" if abs(x) < 0.5 else f"{x:,.0f}".replace(",", " ")


def export_summary(ctx: TableContext) -> str:
    """Per identified export: input lag and the range over the input of its c, stiffness and offset."""
    rows = []
    for model in IDENTIFIED_MODELS:
        ctx.export(model)
        doc = ctx.documents[model]
        groups: dict[str, list[float]] = {}
        for par in doc.get("model", {}).get("parameters", []):
            groups.setdefault(par["name"].split("[")[0], []).append(float(par["value"]))
        cells = [f"`{model}`", fmt(float(doc["input_lag_s"]))]
        for _label, names in _SUMMARY_GROUPS:
            vals = [v for n in names for v in groups.get(n, [])]
            cells.append(f"{_whole(min(vals))} … {_whole(max(vals))}" if vals else "—")
        rows.append(cells)
    return _table(["export", "input lag (s)"] + [g[0] for g in _SUMMARY_GROUPS], rows)


def gap_table(ctx: TableContext, model: str, law: str) -> str:
    return clc.closed_loop_markdown(ctx.gap_rows(model, law))


TABLES: dict[str, Callable[[TableContext], str]] = {
    "seed-fig6-result": seed_fig6_result,
    "sensitivity": sensitivity_tables,
    "export-summary": export_summary,
    "identified-in-loop": lambda ctx: loop_table(ctx, "identified-in-loop"),
    "comfort-gain": comfort_gain_table,
    "sim-pzd-in-loop": lambda ctx: loop_table(ctx, "sim-pzd-in-loop"),
    "closed-loop-gap-tanh": lambda ctx: gap_table(ctx, "tanh", "controlled"),
    "closed-loop-gap-reference-passive": lambda ctx: gap_table(ctx, "reference", "passive"),
}


def render_all(ctx: TableContext | None = None, names: list[str] | None = None) -> dict[str, str]:
    """Name -> Markdown of every table (or of ``names``)."""
    ctx = ctx or TableContext()
    return {n: TABLES[n](ctx) for n in (names or TABLES)}


def stale_regions(readme: Path = README, tables: dict[str, str] | None = None) -> dict[str, str]:
    """Region name -> unified diff (README -> code) of every region that differs; empty when current."""
    current = find_regions(readme.read_text())
    tables = tables if tables is not None else render_all()
    replace_regions(readme.read_text(), tables)  # raises when the region sets differ
    return {
        n: "".join(
            difflib.unified_diff(current[n].splitlines(True), t.splitlines(True), f"README:{n}", f"code:{n}")
        )
        for n, t in tables.items()
        if current[n] != t
    }


def regions_of(readme: Path, tables: dict[str, str]) -> dict[str, str]:
    """The tables of the regions ``readme`` holds (all of them for README, a subset for TOP_README)."""
    return {n: tables[n] for n in find_regions(readme.read_text())}


def write_figures(docs_dir: Path = README.parent / "docs", ctx: TableContext | None = None) -> list[Path]:
    """Redraw the README's figures (PNG; not checked: the bytes depend on matplotlib's version)."""
    from pzdrig.control.plots import sensitivity_plot
    from pzdrig.control.validation import validate

    ctx = ctx or TableContext()
    fig6 = get_scenario("seed-fig6")
    figures = {
        "seed-fig6-acc_k_time.png": validate(fig6, None, plots="bytes")["plots"]["acc_k_time"],
        "seed-fig6-dampers-acc_k_time.png": validate(fig6, ctx.export("tanh"), plots="bytes", sim_pzd=True)[
            "plots"
        ]["acc_k_time"],
        "seed-fig6-sensitivity.png": sensitivity_plot(sensitivity()),
    }
    docs_dir.mkdir(parents=True, exist_ok=True)
    for name, png in figures.items():
        (docs_dir / name).write_bytes(png)
    return [docs_dir / n for n in figures]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m pzdrig.control.readme_tables", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--readme", type=Path, default=README)
    g = ap.add_mutually_exclusive_group()
    g.add_argument(
        "--check", action="store_true", help="exit 1 with a diff when the README's tables are stale"
    )
    g.add_argument("--write", action="store_true", help="rewrite the README's generated regions")
    ap.add_argument("--figures", action="store_true", help="also redraw the PNG figures in control/docs/")
    args = ap.parse_args(argv)
    ctx = TableContext()
    tables = render_all(ctx)
    if args.figures:
        for path in write_figures(ctx=ctx):
            print(f"wrote {path}")
    extra = [TOP_README] if args.readme == README and TOP_README.is_file() else []
    if args.write:
        args.readme.write_text(replace_regions(args.readme.read_text(), tables))
        print(f"wrote {len(tables)} generated regions into {args.readme}")
        for path in extra:
            path.write_text(replace_regions(path.read_text(), regions_of(path, tables)))
            print(f"wrote {len(regions_of(path, tables))} generated regions into {path}")
        return 0
    if args.check:
        stale = stale_regions(args.readme, tables)
        for path in extra:
            stale |= {f"{path.name}:{n}": d for n, d in stale_regions(path, regions_of(path, tables)).items()}
        for diff in stale.values():
            sys.stdout.write(diff)
        print(
            f"{len(stale)} generated regions stale: {sorted(stale)}"
            if stale
            else "README current"
        )
        return 1 if stale else 0
    for name, text in tables.items():
        print(f"<!-- generated: {name} -->\n{text}<!-- end generated -->\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
