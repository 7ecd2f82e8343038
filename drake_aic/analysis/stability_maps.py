"""Stability maps drawn: the spectral radius ρ of :func:`drake_aic.analysis.stability.stability_map`'s
rows as heatmaps over two grid axes, with the |λ| = 1 contour (``drake-aic stability
--out`` and the report of ``drake-aic reproduce stability``)."""

import itertools
import os

import numpy as np


def _axis_scale(values) -> str:
    v = np.asarray(values, float)
    return "log" if np.all(v > 0) and v.max() / v.min() > 20 else "linear"


LABELS = {
    "aic.tau_inv": "τ⁻¹",
    "aic.sigma_mu_inv": "Σ_μ⁻¹",
    "aic.sigma_mu_prime_inv": "Σ_μ'⁻¹",
    "aic.sigma_o_inv": "Σ_o⁻¹",
    "aic.sigma_o_prime_inv": "Σ_o'⁻¹",
    "aic.kappa_mu": "κ_μ (1/s)",
    "aic.kappa_a": "κ_a (1/s)",
    "uaic.kp": "u-AIC K_p (N·m/rad)",
    "uaic.kd": "u-AIC K_d (N·m·s/rad)",
    "mrac.alpha1": "MRAC α1",
    "mrac.alpha2": "MRAC α2",
}


def radius_grid(rows, x_key, y_key, fixed=None):
    """(x values, y values, ρ as a len(y) × len(x) array) from rows (others fixed)."""
    fixed = fixed or {}
    rows = [r for r in rows if all(r[k] == v for k, v in fixed.items())]
    xs = sorted({r[x_key] for r in rows})
    ys = sorted({r[y_key] for r in rows})
    rho = np.full((len(ys), len(xs)), np.nan)
    for r in rows:
        rho[ys.index(r[y_key]), xs.index(r[x_key])] = r["spectral_radius"]
    return np.array(xs), np.array(ys), rho


def _edges(values, scale):
    """Cell edges around grid values: midpoints (geometric on a log axis), ends mirrored."""
    v = np.log(values) if scale == "log" else np.asarray(values, float)
    if len(v) == 1:
        mid = np.array([v[0] - 0.5, v[0] + 0.5])
    else:
        inner = 0.5 * (v[1:] + v[:-1])
        mid = np.concatenate([[2 * v[0] - inner[0]], inner, [2 * v[-1] - inner[-1]]])
    return np.exp(mid) if scale == "log" else mid


def plot_map(ax, xs, ys, rho, x_key, y_key):
    """ρ over (x, y) with the |λ| = 1 contour; returns the colour mesh. The colours span
    1 ± the 90th percentile of |ρ − 1| (points beyond take the end colours), so one far
    outlier does not wash out the region around 1."""
    from matplotlib.colors import TwoSlopeNorm
    from matplotlib.ticker import FuncFormatter, NullFormatter

    for key, v in ((x_key, xs), (y_key, ys)):
        if not np.all(np.isfinite(v)):
            raise ValueError(f"--grid: {key} has non-finite values {v.tolist()}; a map axis needs finite values")
    span = max(float(np.nanpercentile(np.abs(rho - 1.0), 90)), 1e-6)
    norm = TwoSlopeNorm(vcenter=1.0, vmin=1.0 - span, vmax=1.0 + span)
    x_scale, y_scale = _axis_scale(xs), _axis_scale(ys)
    mesh = ax.pcolormesh(_edges(xs, x_scale), _edges(ys, y_scale), rho, cmap="RdBu_r", norm=norm, shading="flat")
    if np.nanmin(rho) < 1.0 < np.nanmax(rho) and len(xs) > 1 and len(ys) > 1:
        ax.contour(xs, ys, rho, levels=[1.0], colors="k", linewidths=1.5)
    ax.set_xscale(x_scale)
    ax.set_yscale(y_scale)
    for axis, scale in ((ax.xaxis, x_scale), (ax.yaxis, y_scale)):
        if scale == "log":
            axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            axis.set_minor_formatter(NullFormatter())
    ax.set_xlabel(LABELS.get(x_key, x_key))
    ax.set_ylabel(LABELS.get(y_key, y_key))
    return mesh


def colorbar(fig, mesh, ax):
    """The map's colour bar, with plain tick labels (no offset)."""
    from matplotlib.ticker import FuncFormatter

    bar = fig.colorbar(mesh, ax=ax, extend="both", label="spectral radius ρ of one 1 ms step")
    bar.ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.5g}"))
    return bar


def write_maps(rows, grid: dict, out_dir: str, title: str = "") -> list[str]:
    """A heatmap of ρ over the first two grid axes for each combination of the others."""
    from drake_aic.experiments.figures import plt, save

    keys = list(grid)
    if len(keys) < 2:
        return []
    x_key, y_key, others = keys[0], keys[1], keys[2:]
    written = []
    for combo in itertools.product(*(grid[k] for k in others)):
        fixed = dict(zip(others, combo))
        xs, ys, rho = radius_grid(rows, x_key, y_key, fixed)
        fig, ax = plt.subplots(figsize=(6, 4.5))
        mesh = plot_map(ax, xs, ys, rho, x_key, y_key)
        colorbar(fig, mesh, ax)
        suffix = "".join(f"_{k}={v:g}" for k, v in fixed.items())
        ax.set_title((title + " " + ", ".join(f"{k} = {v:g}" for k, v in fixed.items())).strip() or None, fontsize=9)
        path = os.path.join(out_dir, f"stability_{x_key.split('.')[-1]}_{y_key.split('.')[-1]}{suffix}.png")
        save(fig, path)
        written.append(path)
    return written
