"""PNG figures (matplotlib Agg): a_K against time as in the paper's Fig. 6, and the sensitivity study."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from pzdrig.control.simulate import SimResult  # noqa: E402


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def acc_k_time_plot(runs: dict[str, SimResult], t0_s: float, t1_s: float, title: str = "") -> bytes:
    """a_K(t) of each run over [t0_s, t1_s] (Fig. 6 style); returns PNG bytes."""
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for label, r in runs.items():
        sel = (r.time_s >= t0_s) & (r.time_s <= t1_s)
        ax.plot(r.time_s[sel], r.acc_k_m_s2[sel], label=label, lw=1.2)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("acceleration at K, a_K (m/s²)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right")
    fig.tight_layout()
    return _png(fig)


def sensitivity_plot(study: dict) -> bytes:
    """Exposure time (h, log) against each varied parameter, passive and controlled."""
    names = list(study)
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.4), sharey=True)
    for ax, name in zip(np.atleast_1d(axes), names, strict=True):
        rows = study[name]
        x = [row["value"] for row in rows]
        ax.semilogy(x, [row["exposure_passive_h"] for row in rows], "o-", label="passive")
        ax.semilogy(x, [row["exposure_controlled_h"] for row in rows], "s-", label="controlled")
        ax.axhline(9.0, color="k", ls=":", lw=1)
        ax.axhline(0.1, color="k", ls="--", lw=1)
        ax.axvline(rows[0]["nominal"], color="grey", lw=0.8)
        ax.set_xlabel(name)
        ax.grid(True, which="both", alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("reduced-comfort exposure (h)")
    np.atleast_1d(axes)[0].legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    return _png(fig)
