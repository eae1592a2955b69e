"""Plots of a run (matplotlib, Agg backend): force and contact mode, tracking error, torques."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hqp_hybrid.sim.scenario import PHASES, RunLog


def plot_run(log: RunLog, path: str | Path, *, title: str | None = None, dpi: int = 110) -> Path:
    """Write a PNG with three panels: measured f_n against f_d (drawn in contact mode) with the
    contact-mode timeline and the phases marked; the tangential tracking error and the tool
    centre's φ in contact mode (mm); each joint's |τ| as a fraction of its limit (1 = on it).

    Returns:
        ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    t = log.t
    fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    ax = axes[0]
    ax.plot(t, log.f_n, lw=1.0, label="measured $f_n$")
    ax.plot(t, np.where(log.contact, log.f_d, np.nan), "k--", lw=1.0, label="desired $f_d$")
    top = max(1.0, float(np.nanmax(log.f_n)) if len(t) else 1.0, float(np.max(log.f_d, initial=0)))
    ax.fill_between(
        t,
        0,
        top * 1.05,
        where=log.contact,
        color="tab:green",
        alpha=0.12,
        step="post",
        label="contact mode",
    )
    ax.set_ylabel("normal force (N)")
    ax.set_ylim(min(-0.5, float(np.nanmin(log.f_n, initial=0))), top * 1.1)
    ax.legend(loc="upper right", fontsize=8)
    for i, name in enumerate(PHASES):
        mask = log.phase == i
        if mask.any():
            t0 = t[mask][0]
            for a in axes:
                a.axvline(t0, color="0.6", lw=0.6, ls=":")
            ax.text(
                t0,
                top * (1.06 if i % 2 == 0 else 0.98),
                f" {name}",
                fontsize=7,
                color="0.3",
                va="bottom",
            )

    ax = axes[1]  # in contact mode only: in free space φ is the approach height, centimetres
    ax.plot(t, np.where(log.contact, 1e3 * log.e_t, np.nan), lw=1.0, label="tangential")
    ax.plot(
        t,
        np.where(log.contact, 1e3 * log.e_n, np.nan),
        lw=0.8,
        alpha=0.7,
        label="tool-centre φ (penetration < 0)",
    )
    ax.set_ylabel("error in contact (mm)")
    ax.legend(loc="upper right", fontsize=8)

    ax = axes[2]
    ratio = np.abs(log.tau) / log.torque_limits
    for j in range(ratio.shape[1]):
        ax.plot(t, ratio[:, j], lw=0.8, label=f"joint {j + 1}")
    ax.axhline(1.0, color="r", lw=1.0, ls="--", label="limit")
    ax.set_ylabel("|τ| / limit")
    ax.set_xlabel("time (s)")
    ax.legend(loc="upper right", fontsize=7, ncol=4)
    m = log.metrics()
    summary = (
        f"force RMS {m.force_rms:.3f} N, tangential RMS {m.tangential_rms_mm:.3f} mm, "
        f"touchdown peak {m.touchdown_peak:.1f} N, {m.torque_violation_steps} torque violations"
    )
    fig.suptitle((title + "\n" if title else "") + summary, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
