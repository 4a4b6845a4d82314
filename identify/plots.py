"""Plots (matplotlib, Agg, no pyplot state): measured against predicted loops, and c_eq(U)."""

from __future__ import annotations

import io
import math

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from pzdrig.identify.preprocess import PreparedTest


def _png(fig: Figure) -> bytes:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    return buf.getvalue()


def loops_png(tests: list[PreparedTest], predicted: list[np.ndarray], title: str, kind: str = "fx",
              held_out: set[str] | None = None) -> bytes:
    """Grid of last-steady-cycle loops, force against displacement (kind 'fx') or velocity ('fv');
    tests named in ``held_out`` are marked in their panel title."""
    n = len(tests)
    cols = min(5, n)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(3.2 * cols, 2.6 * rows))
    for i, (test, pred) in enumerate(zip(tests, predicted, strict=True)):
        ax = fig.add_subplot(rows, cols, i + 1)
        sl = test.cycle_slice(test.steady[-1])
        xs = test.displacement_m[sl] * 1e3 if kind == "fx" else test.velocity_m_s[sl] * 1e3
        ax.plot(xs, test.force_n[sl], "k-", lw=1.2, label="measured")
        ax.plot(xs, pred[sl], "r--", lw=1.0, label="predicted")
        ax.set_title(test.name + (" (held out)" if held_out and test.name in held_out else ""), fontsize=8)
        ax.tick_params(labelsize=7)
        if i % cols == 0:
            ax.set_ylabel("force [N]", fontsize=8)
        if i >= n - cols:
            ax.set_xlabel("displacement [mm]" if kind == "fx" else "velocity [mm/s]", fontsize=8)
        if i == 0:
            ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _png(fig)


def c_eq_png(table: list[dict], input_label: str) -> bytes:
    """Measured (dots) and model (lines) c_eq against the input, one series per tested condition."""
    fig = Figure(figsize=(6, 4))
    ax = fig.add_subplot(1, 1, 1)
    def cond(r: dict) -> tuple[float, float]:
        amp = r.get("nominal_amplitude_m") or r["amplitude_m"]
        freq = r.get("nominal_frequency_hz") or r["frequency_hz"]
        return round(amp, 5), round(freq, 3)

    conds = sorted({cond(r) for r in table}, key=lambda c: c[0] * c[1])
    for j, (amp, freq) in enumerate(conds):
        rows = sorted((r for r in table if cond(r) == (amp, freq)), key=lambda r: r["input"])
        u = [r["input"] for r in rows]
        color = f"C{j % 10}"
        held = " (held out)" if any(r.get("held_out") for r in rows) else ""
        ax.plot(u, [r["c_eq_measured_n_s_per_m"] for r in rows], "o", color=color,
                label=f"{amp * 1e3:.3g} mm, {freq:.3g} Hz{held}")
        ax.plot(u, [r["c_eq_model_n_s_per_m"] for r in rows], "-", color=color)
    ax.set_xlabel(input_label)
    ax.set_ylabel("c_eq [N s/m]")
    ax.set_title("equivalent damping: measured (dots), model (lines)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _png(fig)
