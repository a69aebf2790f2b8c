"""The conformance plot (matplotlib): |Δ| against ± r per axis over time. Imported only where a plot is made."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from flightsamp.logs.conformance import AXES, Conformance  # noqa: E402


def conformance_plot(c: Conformance, path) -> None:
    """|Δ| against r per axis over time, saved to ``path`` (PNG, headless)."""
    fig, axs = plt.subplots(3, 1, sharex=True, figsize=(9, 7))
    for i, ax in enumerate(axs):
        ax.plot(c.time_s, c.deviation_m[:, i], lw=1, label=f"Δ{AXES[i]} ({c.measured} − nominal)")
        ax.fill_between(c.time_s, -c.radius_m[:, i], c.radius_m[:, i], alpha=0.25, label=f"± r_{AXES[i]}")
        ax.set_ylabel("m")
        ax.legend(loc="upper right", fontsize=8)
        ax.set_title(f"{AXES[i]}: {100 * c.share_inside[AXES[i]]:.1f} % inside", fontsize=9)
    axs[-1].set_xlabel("t [s]")
    fig.suptitle(f"{c.flight}: {100 * c.share_inside_all:.1f} % inside on all axes, worst |Δ|/r {c.worst_ratio:.2f}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
