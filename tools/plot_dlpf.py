"""Plot the MPU-6050 DLPF designs against the datasheet and print the comparison table.

    .venv/bin/python tools/plot_dlpf.py [--out docs/img/dlpf.png]

Draws magnitude (dB) and group delay against frequency for DLPF_CFG 0..6 (7 is 0), accel
and gyro, with the datasheet -3 dB bandwidths (circles on the -3 dB line) and delays
(crosses at the left edge) marked, saves the figure, and prints the markdown table used in
docs/dlpf.md (design vs datasheet: bandwidth, delay, ENBW, damping, integer delay, peak).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402
from scipy import signal  # noqa: E402

from sim_core.chip.dlpf import (  # noqa: E402
    DigitalFilter,
    Sensor,
    dlpf_datasheet,
    dlpf_design,
    dlpf_prototype,
    noise_bandwidth_hz,
)

SENSORS: tuple[Sensor, ...] = ("accel", "gyro")
CFGS = range(7)
F_MIN_HZ = 0.1


def _response(filt: DigitalFilter, f_hz: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                                      NDArray[np.float64]]:
    """Magnitude in dB and group delay in ms at ``f_hz`` (per-section group delays summed)."""
    _, h = signal.sosfreqz(filt.sos, worN=f_hz, fs=filt.fs_hz)
    gd = np.zeros_like(f_hz)
    for row in filt.sos:
        _, g = signal.group_delay((row[:3], row[3:]), w=f_hz, fs=filt.fs_hz)
        gd += g
    return 20.0 * np.log10(np.maximum(np.abs(h), 1e-12)), gd / filt.fs_hz * 1e3


def plot(out: Path) -> None:
    fig, axes = plt.subplots(2, 2, figsize=(13, 8.5), sharex="col")
    colors = plt.get_cmap("viridis")(np.linspace(0.0, 0.9, len(CFGS)))
    for col, sensor in enumerate(SENSORS):
        ax_m, ax_d = axes[0, col], axes[1, col]
        for cfg, color in zip(CFGS, colors, strict=True):
            filt = dlpf_design(cfg, sensor)
            spec = dlpf_datasheet(cfg, sensor)
            f = np.logspace(math.log10(F_MIN_HZ), math.log10(0.98 * filt.fs_hz / 2), 1500)
            mag_db, gd_ms = _response(filt, f)
            label = f"CFG {cfg} ({filt.fs_hz / 1000:g} kHz)" + (" = CFG 7" if cfg == 0 else "")
            ax_m.semilogx(f, mag_db, color=color, label=label)
            ax_d.loglog(f, gd_ms, color=color)
            ax_m.plot(spec.bandwidth_hz, -3.0, "o", color=color, mfc="none", ms=8)
            if spec.delay_s > 0.0:
                ax_d.plot(F_MIN_HZ * 1.15, spec.delay_s * 1e3, "x", color=color, ms=9, mew=2)
            else:
                ax_d.annotate("datasheet 0 ms: unreachable,\ndesign 0.47 ms (first order)",
                              xy=(F_MIN_HZ * 1.15, gd_ms[0]), xytext=(F_MIN_HZ * 1.5, 0.25),
                              fontsize=8, color=color,
                              arrowprops={"arrowstyle": "->", "color": color})
        ax_m.axhline(-3.0, color="0.6", lw=0.8, ls="--")
        ax_m.set_ylim(-40.0, 10.0)
        ax_m.set_ylabel("magnitude, dB")
        ax_m.set_title(f"{sensor}: magnitude (o = datasheet -3 dB bandwidth)")
        ax_m.grid(True, which="both", alpha=0.3)
        ax_m.legend(fontsize=8, loc="lower left")
        ax_d.set_ylim(0.2, 100.0)
        ax_d.set_xlabel("frequency, Hz")
        ax_d.set_ylabel("group delay, ms")
        ax_d.set_title(f"{sensor}: group delay (x = datasheet delay)")
        ax_d.grid(True, which="both", alpha=0.3)
    fig.suptitle("MPU-6050 DLPF model: bilinear 2nd-order section (tuned damping) "
                 "+ integer delay, at the internal rate")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def table() -> str:
    """Markdown table: design vs datasheet for every CFG and both sensors."""
    lines = [
        "| sensor | CFG | fs kHz | BW datasheet / design Hz | delay datasheet / design ms "
        "| ENBW Hz | ENBW/BW | zeta | D samples | peak dB |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for sensor in SENSORS:
        for cfg in CFGS:
            filt = dlpf_design(cfg, sensor)
            spec = dlpf_datasheet(cfg, sensor)
            proto = dlpf_prototype(cfg, sensor)
            enbw = noise_bandwidth_hz(filt)
            _, h = signal.sosfreqz(filt.sos, worN=2**15, fs=filt.fs_hz)
            peak_db = max(0.0, 20.0 * math.log10(float(np.max(np.abs(h)))))
            zeta = "inf (1st order)" if math.isinf(proto.zeta) else f"{proto.zeta:.3f}"
            lines.append(
                f"| {sensor} | {cfg}{' (=7)' if cfg == 0 else ''} | {filt.fs_hz / 1000:g} "
                f"| {spec.bandwidth_hz:g} / {filt.bandwidth_hz:.2f} "
                f"| {spec.delay_s * 1e3:g} / {filt.group_delay_s * 1e3:.3f} "
                f"| {enbw:.1f} | {enbw / filt.bandwidth_hz:.2f} | {zeta} "
                f"| {proto.delay_samples} | {peak_db:.2f} |"
            )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/img/dlpf.png"))
    args = parser.parse_args()
    plot(args.out)
    print(f"saved {args.out}\n")
    print(table())


if __name__ == "__main__":
    main()
