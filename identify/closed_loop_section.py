"""The identification report's closed-loop section: ``control.closed_loop_check`` of the export, i.e.
``pzdrig simulate --damper MODEL.json`` beside ``--sim-pzd`` (the simulated PZD's own physics commanded
through the export's c -> U map), side by side: reduced-comfort exposure, Wk r.m.s. and r.m.s. of a_K.

It applies to an export whose input is a voltage within the PZD's range (the simulated PZD's
``VOLTAGE_MIN_V``..``VOLTAGE_MAX_V``); otherwise (e.g. an MR damper in amperes) the section is a note.
For an export of the simulated PZD the second column is the truth; for another voltage-driven damper
it is only the simulated PZD's physics under that map. Cost: about 1 s per 25 s simulated (the PZD
physics at 50 sub-steps per 1 ms) + 0.1 s per scenario for the model: ~4 s for the two default
scenarios (25 s + 60 s); ``duration_s`` shortens each scenario.
"""

from __future__ import annotations

import time

from pzdrig.rig.sim.records import VOLTAGE_MAX_V, VOLTAGE_MIN_V

SCENARIOS = ("seed-fig6", "iso8608-c")
LAW = "comfort"
RANGE_TOLERANCE_V = 0.5


def input_range(export: dict) -> tuple[float, float] | None:
    """(min, max) of the export's input: ``input.min/max``, else ``validity.input``; None if unknown."""
    inp = export.get("input") or {}
    if inp.get("min") is not None and inp.get("max") is not None:
        return float(inp["min"]), float(inp["max"])
    val = (export.get("validity") or {}).get("input")
    return (float(val[0]), float(val[1])) if val and len(val) == 2 else None


def not_applicable_reason(export: dict) -> str | None:
    """Why the check does not apply to ``export`` (None: it applies)."""
    inp = export.get("input") or {}
    unit = str(inp.get("unit", ""))
    if unit.strip().lower() != "v":
        return (f"the export's input '{inp.get('name', 'input')}' is in '{unit}', not a voltage: the simulated "
                "PZD physics (stack voltage) cannot be commanded through its map (e.g. an MR damper in amperes)")
    span = input_range(export)
    if span is None:
        return "the export does not state its input range"
    lo, hi = span
    if lo < VOLTAGE_MIN_V - RANGE_TOLERANCE_V or hi > VOLTAGE_MAX_V + RANGE_TOLERANCE_V:
        return (f"the export's input range {lo:g}..{hi:g} V leaves the PZD's {VOLTAGE_MIN_V:g}..{VOLTAGE_MAX_V:g} V")
    return None


def closed_loop_section(export: dict, enabled: bool = True, duration_s: float | None = None) -> dict:
    """{"applies", "note", "scenarios", "law", "rows" (closed_loop_check's), "check" (closed_loop_json's
    document or None), "time_s" (wall time of the check), "simulated_s" (s simulated per damper)}."""
    out: dict = {"applies": False, "note": None, "scenarios": list(SCENARIOS), "law": LAW, "rows": [],
                 "check": None, "time_s": 0.0, "simulated_s": 0.0, "duration_s": duration_s}
    if not enabled:
        out["note"] = "skipped (--no-closed-loop)"
        return out
    reason = not_applicable_reason(export)
    if reason is not None:
        out["note"] = f"does not apply: {reason}"
        return out
    from pzdrig.control.closed_loop_check import closed_loop_check, closed_loop_json

    t0 = time.perf_counter()
    try:
        rows = closed_loop_check(export, scenarios=SCENARIOS, law=LAW, duration_s=duration_s)
    except Exception as exc:  # noqa: BLE001 - the check is an addition: its failure is reported, not fatal
        out.update({"note": f"failed: {type(exc).__name__}: {exc}", "time_s": time.perf_counter() - t0})
        return out
    out.update({"applies": True, "rows": rows, "check": closed_loop_json(rows), "time_s": time.perf_counter() - t0,
                "simulated_s": float(sum(r["duration_s"] for r in rows)),
                "note": "model in the loop (pzdrig simulate --damper MODEL.json) vs the simulated PZD's physics "
                        "through the same c -> U map (--sim-pzd); for an export of the simulated PZD the latter "
                        "is the truth"})
    return out


def _fmt(value: float | None, digits: int = 3) -> str:
    return "diverged" if value is None else f"{value:.{digits}g}"


def section_lines(section: dict) -> list[str]:
    """The report's ``[[Closed loop]]`` lines: one row per scenario, the two runs side by side."""
    lines = [f"[[Closed loop]] ({section['law']} law; " + ", ".join(section["scenarios"]) + ")"]
    if not section["applies"]:
        return lines + [f"    {section['note']}"]
    lines.append(f"    {section['note']}")
    head = (f"    {'scenario':<11} {'':<9} {'exposure h':>10} {'Wk rms m/s2':>12} {'a_K rms m/s2':>12} {'stable':>6}")
    lines.append(head)
    for r in section["rows"]:
        for label, key in (("--damper", "model"), ("--sim-pzd", "sim_pzd")):
            lines.append(f"    {r['scenario'] if key == 'model' else '':<11} {label:<9} "
                         f"{_fmt(r[f'{key}_exposure_h']):>10} {_fmt(r[f'{key}_acc_k_wk_rms_m_s2']):>12} "
                         f"{_fmt(r[f'{key}_acc_k_rms_m_s2']):>12} {str(bool(r[f'{key}_stable'])):>6}")
        gap = "-" if r["gap_wk_db"] is None else f"{r['gap_wk_db']:+.2f} dB"
        ratio = "-" if r["exposure_ratio"] is None else f"x{r['exposure_ratio']:.3g}"
        lines.append(f"    {'':<11} gap Wk {gap}, exposure ratio (model / sim PZD) {ratio}; passive exposure "
                     f"{_fmt(r['passive_exposure_h'])} h")
    lines.append(f"    check time {section['time_s']:.1f} s for {section['simulated_s']:g} s simulated per damper")
    return lines
