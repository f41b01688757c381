"""PNG figures of measured against identified output, like the paper's Figs. 12 and 13."""

from __future__ import annotations

import os

from sysid.identify import CONFIGS
from sysid.result import AxisResult


def _plt():
    import matplotlib  # start-up time

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # start-up time

    return plt


def plot_axis(result: AxisResult, out_dir: str) -> list[str]:
    """One PNG per session whose signals were kept (``keep_signals``): measured output, the H(z) simulation,
    the constrained fit; input below."""
    plt = _plt()
    os.makedirs(out_dir, exist_ok=True)
    axis = result.axis
    cfg = CONFIGS[axis]
    form = result.record["constrained"]["form"]
    paths = []
    for s in result.sessions:
        sig = s.signals
        if sig is None:
            continue
        t = sig.t_s - sig.t_s[0]
        scale = cfg.output_scale
        fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5), gridspec_kw={"height_ratios": [3, 1]})
        ax1.plot(t, sig.y * scale, ".", ms=2, color="0.5", label="measured")
        ax1.plot(t, sig.y_arx * scale, "-", lw=1, color="tab:orange",
                 label=f"H(z), ARX: RMS {s.rms_error_arx:.3g} {cfg.output_unit}")
        ax1.plot(t, sig.y_fit * scale, "-", lw=1.2, color="tab:blue",
                 label=f"{form}: RMS {s.rms_error:.3g} {cfg.output_unit}")
        ax1.set_ylabel(f"{axis} [{cfg.output_unit}]")
        ax1.legend(loc="upper right", fontsize=8)
        ax1.set_title(f"{axis} identification, session {s.index}: fit {s.fit_percent:.1f} %")
        ax2.plot(t, sig.u, "-", lw=0.8, color="k")
        ax2.set_ylabel(f"input [{cfg.input_unit}]")
        ax2.set_xlabel("time [s]")
        fig.tight_layout()
        path = os.path.join(out_dir, f"identify_{axis}_session{s.index:02d}.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def plot_applied(applied: dict, out_dir: str) -> list[str]:
    """Fig. 13: single-axis models applied to a run with several inputs."""
    plt = _plt()
    os.makedirs(out_dir, exist_ok=True)
    axes = list(applied)
    fig, axs = plt.subplots(len(axes), 1, sharex=True, figsize=(8, 2.6 * len(axes)), squeeze=False)
    for ax, name in zip(axs[:, 0], axes, strict=True):
        r = applied[name]
        cfg = CONFIGS[name]
        t = r["_t"] - r["_t"][0]
        ax.plot(t, r["_y"] * cfg.output_scale, ".", ms=2, color="0.5", label="measured")
        label = (f"single-axis model: RMS {r['rms_error']:.3g} {cfg.output_unit}" if r["rms_error"] is not None
                 else "single-axis model: unstable, not simulated")
        ax.plot(t, r["_y_sim"] * cfg.output_scale, "-", color="tab:blue", label=label)
        ax.set_ylabel(f"{name} [{cfg.output_unit}]")
        ax.legend(loc="upper right", fontsize=8)
    axs[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    path = os.path.join(out_dir, "apply_" + "_".join(axes) + ".png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]
