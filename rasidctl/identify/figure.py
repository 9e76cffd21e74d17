"""``rasidctl identify --plot``: measured against predicted, in time and in frequency.

Left: one second of the held-out experiment, each output measured (grey)
with the identified model's prediction and the nominal model's. Right: the
frequency response from the PD target to the encoder and to the tip
accelerometer, each estimated the same way (H1: cross over auto spectrum,
``scipy.signal.csd`` / ``welch``, 2 s segments) from the measurements and
from the two models' simulations of the same experiment — so the models are
judged by the estimator that judges the data.
"""

from __future__ import annotations

import numpy as np
import scipy.signal

from rasidctl.identify.data import Experiment
from rasidctl.identify.fit import Residuals, theta_of
from rasidctl.output.plots import pyplot, save_figure


def _h1(u: np.ndarray, y: np.ndarray, rate: float) -> tuple[np.ndarray, np.ndarray]:
    ok = np.isfinite(u) & np.isfinite(y)
    u, y = u[ok] - np.mean(u[ok]), y[ok] - np.mean(y[ok])
    nper = int(min(2 * rate, u.size))
    f, puy = scipy.signal.csd(u, y, fs=rate, nperseg=nper)
    _, puu = scipy.signal.welch(u, fs=rate, nperseg=nper)
    return f, puy / np.maximum(puu, 1e-300)


def identification_figure(ident, estimation: Experiment, validation: Experiment, path, start: int = 0):
    """Draw the figure to ``path`` (a :mod:`rasidctl.output.plots` format)."""
    plt = pyplot()
    rate = 1.0 / validation.drive.period
    predictions = {}
    for label, plant, nuisance in (("identified", ident.fit.plant, ident.fit.nuisance),
                                   ("nominal", ident.nominal, {})):
        residuals = Residuals(validation, plant)
        theta = theta_of(plant, nuisance)
        predictions[label] = residuals.predict(theta)
    fig = plt.figure(figsize=(12, 8))
    grid = fig.add_gridspec(4, 2)
    n = len(validation)
    first = max(start, min(n - int(rate), start + (n - start) // 2))
    window = slice(first, min(n, first + int(rate)))
    t = np.arange(n) / rate
    measured = {"encoder": validation.encoder, "force": validation.force_mean, "accel": validation.accel}
    units = {"encoder": ("base x1 [mm]", 1e3), "force": ("mean force [N]", 1.0), "accel": ("tip accel [m/s²]", 1.0),
             "camera": ("tip x2 [mm]", 1e3)}
    for row, channel in enumerate(("encoder", "force", "accel", "camera")):
        ax = fig.add_subplot(grid[row, 0])
        label, scale = units[channel]
        if channel == "camera":
            keep = (validation.camera_index >= window.start) & (validation.camera_index < window.stop)
            ct = validation.camera_index[keep] / rate
            ax.plot(ct, validation.camera_tip[keep] * scale, "o", color="0.5", ms=3, label="measured")
            for name, style in (("identified", "C0"), ("nominal", "C3--")):
                ax.plot(ct, predictions[name]["camera"][keep] * scale, style, lw=1, label=name)
        else:
            ax.plot(t[window], measured[channel][window] * scale, color="0.6", lw=1.5, label="measured")
            for name, style in (("identified", "C0"), ("nominal", "C3--")):
                ax.plot(t[window], predictions[name][channel][window] * scale, style, lw=1, label=name)
        ax.set_ylabel(label)
        if row == 0:
            ax.set_title(f"held out: {validation.source[-60:]}", fontsize=9)
            ax.legend(fontsize=8, loc="upper right")
    ax.set_xlabel("t [s]")
    target = validation.target
    for row, (channel, title) in enumerate((("encoder", "target → base x1"), ("accel", "target → tip accel"))):
        mag = fig.add_subplot(grid[2 * row, 1])
        pha = fig.add_subplot(grid[2 * row + 1, 1])
        f, h = _h1(target, measured[channel], rate)
        band = (f >= 0.5) & (f <= 60.0)
        mag.semilogy(f[band], np.abs(h[band]), color="0.5", lw=1.5, label="measured")
        pha.plot(f[band], np.degrees(np.angle(h[band])), color="0.5", lw=1.5)
        for name, style in (("identified", "C0"), ("nominal", "C3--")):
            _, hm = _h1(target, predictions[name][channel], rate)
            mag.semilogy(f[band], np.abs(hm[band]), style, lw=1, label=name)
            pha.plot(f[band], np.degrees(np.angle(hm[band])), style, lw=1)
        mag.set_title(title, fontsize=9)
        mag.set_ylabel("|H|" + (" [m/m]" if channel == "encoder" else " [m/s² per m]"))
        pha.set_ylabel("phase [°]")
        if row == 0:
            mag.legend(fontsize=8)
    pha.set_xlabel("f [Hz]")
    fig.suptitle(f"rasidctl identify: clamped beam {ident.clamped_hz():.2f} Hz", fontsize=11)
    fig.tight_layout()
    return save_figure(fig, path)
