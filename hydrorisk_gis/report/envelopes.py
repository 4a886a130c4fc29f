"""Seed Fig. 2 (H_P against PM, Eq. 8) and Fig. 5 (performance envelopes and PM at the worst cells, Eq. 5).

Both take α and β from the run (:class:`hydrorisk_gis.report.params.RunParameters`,
fleet.json checked against potential.tif and risk.json), never from a default of their
own, and return the data they drew, so that a test can check the curves without
reading pixels.

The worst-cell file (``work/worst_cells.json``, written by the risk stage) is::

    {"scenario": "cornering",
     "cells": [{"rank": 1, "x": 500025.1, "y": 4000002.1, "hydroplaning_risk": 0.2,
                "vehicle_class": "car_bald", "alpha": 0.3, "beta": -4.0,
                "required_a_brk_g": 0.0, "required_a_y_g": 0.16,
                "envelopes": [{"rain_class": "dry", "wft_mm": 0.0,
                               "semi_axis_brk_g": 0.91, "semi_axis_y_g": 0.92,
                               "pm_g": 0.75 (optional), "h_p": 0.01 (optional)}, ...]}, ...]}

``semi_axis_brk_g`` = μ_x + tan θs and ``semi_axis_y_g`` = μ_y + tan θb (DESIGN §6).
Missing ``pm_g`` / ``h_p`` are computed here (Eq. 5 exact distance, Eq. 8) with the
cell's α and β, or those of its vehicle class in the run's fleet.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hydrorisk_gis.errors import DataFileError
from hydrorisk_gis.report.common import new_figure, save_png
from hydrorisk_gis.report.units import ReportUnits

#: The seed paper's own example curve (its Fig. 2: α = 0.2 g, β = −5 /g), drawn for reference
#: when no fleet class has it.  A reference line, not a default of any class.
SEED_EXAMPLE_ALPHA_G, SEED_EXAMPLE_BETA_1_G = 0.2, -5.0


def figure_hp_vs_pm(vehicles, path: Path) -> tuple[Path, dict]:
    """Seed Fig. 2: H_P(PM) for each fleet class (Eq. 8), its α marked (H_P = ½).

    Parameters
    ----------
    vehicles : list of :class:`~hydrorisk_gis.report.params.VehicleClass`
        The run's fleet (name, share, α in g, β in 1/g).
    path : Path
        PNG to write.

    Returns
    -------
    path, data
        *data* = ``{"curves": [{"name", "share", "alpha_g", "beta_1_g", "pm_g", "h_p"}], "seed_reference": bool}``
        (``pm_g``, ``h_p``: the arrays drawn).
    """
    from hydrorisk_gis.kernels.potential import hydroplaning_potential

    fig = new_figure(7.0, 4.2)
    ax = fig.add_subplot()
    pm = np.linspace(1e-4, 1.0, 600)
    curves = []
    for v in vehicles:
        alpha, beta = float(v.alpha_g), float(v.beta_1_g)
        hp = hydroplaning_potential(pm, alpha=alpha, beta=beta)
        line, = ax.plot(pm, hp, lw=2, label=f"{v.name} (share {float(v.share):.2f}; "
                                             f"α = {alpha:g} g, β = {beta:g} /g)")
        ax.plot([alpha], [0.5], "o", mfc="white", mec=line.get_color(), ms=7)
        curves.append({"name": v.name, "share": float(v.share), "alpha_g": alpha, "beta_1_g": beta,
                       "pm_g": pm, "h_p": np.asarray(hp)})
    seed = not any(c["alpha_g"] == SEED_EXAMPLE_ALPHA_G and c["beta_1_g"] == SEED_EXAMPLE_BETA_1_G for c in curves)
    if seed:
        ax.plot(pm, hydroplaning_potential(pm, alpha=SEED_EXAMPLE_ALPHA_G, beta=SEED_EXAMPLE_BETA_1_G), ls="--",
                lw=1.2, color="0.45", label="seed's example (α = 0.2 g, β = −5 /g)")
    ax.set_xlabel("performance margin PM (g)")
    ax.set_ylabel("hydroplaning potential H_P (probability)")
    ax.set_xlim(0, 1)
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.set_title("H_P vs PM for the fleet classes (Eq. 8; circle: PM = α, H_P = ½)")
    ax.legend(fontsize=8, loc="upper right")
    return save_png(fig, path), {"curves": curves, "seed_reference": seed}


def closest_point_on_ellipse(x: float, y: float, a: float, b: float, samples: int = 7200) -> tuple[float, float]:
    """Nearest point of the ellipse (x/a)² + (y/b)² = 1 to (x, y), by dense sampling (drawing only)."""
    t = np.linspace(0.0, 2.0 * np.pi, samples, endpoint=False)
    px, py = a * np.cos(t), b * np.sin(t)
    i = int(np.argmin((px - x) ** 2 + (py - y) ** 2))
    return float(px[i]), float(py[i])


def cell_alpha_beta(cell: dict, vehicles=None) -> tuple[float, float]:
    """(α, β) of a worst cell: its own ``alpha`` / ``beta``, else those of its ``vehicle_class`` in *vehicles*.

    *vehicles* is the run's fleet (a list of VehicleClass) or None.  Neither: one-line
    :class:`DataFileError` (the report has no α of its own).
    """
    if cell.get("alpha") is not None and cell.get("beta") is not None:
        return float(cell["alpha"]), float(cell["beta"])
    name = cell.get("vehicle_class")
    for v in vehicles or []:
        if v.name == name:
            return float(v.alpha_g), float(v.beta_1_g)
    raise DataFileError(f"worst cell #{cell.get('rank', '?')} has no alpha / beta and its vehicle class "
                        f"{name!r} is not in the run's fleet.json, so its H_P cannot be computed; rerun "
                        "`hydrorisk risk` (it writes worst_cells.json with pm_g, h_p, alpha and beta)")


def envelope_margins(cell: dict, vehicles=None) -> list[dict]:
    """PM (Eq. 5, exact) and H_P (Eq. 8) of every envelope of a worst cell, filled in where absent.

    Each envelope may carry its own required point (``required_a_y_g``,
    ``required_a_brk_g``: drivers slow in rain, so the lateral demand differs per rain
    class); the cell's required point is used otherwise.  H_P is computed with
    :func:`cell_alpha_beta` only where the file has none.  Returned envelopes carry
    ``x_g``, ``y_g`` (the required point used), ``pm_g`` and ``h_p``.
    """
    from hydrorisk_gis.kernels.margin import distance_to_ellipse
    from hydrorisk_gis.kernels.potential import hydroplaning_potential

    out = []
    for env in cell["envelopes"]:
        x = abs(float(env.get("required_a_brk_g", cell.get("required_a_brk_g", 0.0))))
        y = abs(float(env.get("required_a_y_g", cell.get("required_a_y_g", 0.0))))
        a, b = float(env["semi_axis_brk_g"]), float(env["semi_axis_y_g"])
        pm = env.get("pm_g")
        pm = float(distance_to_ellipse(x, y, semi_axis_x=a, semi_axis_y=b)) if pm is None else float(pm)
        hp = env.get("h_p")
        if hp is None:
            alpha, beta = cell_alpha_beta(cell, vehicles)
            hp = float(hydroplaning_potential(pm, alpha=alpha, beta=beta))
        out.append(dict(env, x_g=x, y_g=y, pm_g=pm, h_p=float(hp)))
    return out


def figure_pe_pm(worst: dict | None, path: Path, *, vehicles=None, units: ReportUnits | None = None,
                 max_cells: int = 3) -> tuple[Path, dict]:
    """Seed Fig. 5: PE ellipses per WFT class, the required point and its PM, at the worst cells.

    Returns the path and ``{"cells": [{"rank", "vehicle_class", "envelopes": [...]}]}``
    (the envelopes of :func:`envelope_margins`, each with its legend ``label``).  WFT in
    the legend in *units*.
    """
    from matplotlib import colormaps

    units = units or ReportUnits("si")
    cells = (worst or {}).get("cells", [])[:max_cells]
    fig = new_figure(max(6.0, 4.8 * max(1, len(cells))), 5.2)
    data: dict = {"cells": []}
    if not cells:
        ax = fig.add_subplot()
        ax.axis("off")
        ax.text(0.5, 0.5, "no worst-cell file: the risk stage wrote no work/worst_cells.json",
                ha="center", va="center")
        return save_png(fig, path), data
    axes = fig.subplots(1, len(cells), squeeze=False)[0]
    for ax, cell in zip(axes, cells):
        envelopes = envelope_margins(cell, vehicles)
        data["cells"].append({"rank": cell.get("rank"), "vehicle_class": cell.get("vehicle_class"),
                              "envelopes": envelopes})
        colours = colormaps["viridis_r"](np.linspace(0.1, 0.95, len(envelopes)))
        t = np.linspace(0, 2 * np.pi, 721)
        top = 0.1
        points = {(round(e["x_g"], 6), round(e["y_g"], 6)) for e in envelopes}
        for env, colour in zip(envelopes, colours):
            a, b = max(float(env["semi_axis_brk_g"]), 0.0), max(float(env["semi_axis_y_g"]), 0.0)
            x, y = env["x_g"], env["y_g"]
            top = max(top, a, b, x, y)
            wft = float(env.get("wft_mm", float("nan")))
            wft_text = f"{float(units.depth(wft)):.3f} in" if units.us else f"{wft:.1f} mm"
            label = (f"{env.get('rain_class', '?')}: WFT {wft_text}, "
                     f"PM {env['pm_g']:.2f} g, H_P {env['h_p']:.2f}")
            env["label"] = label
            ax.plot(a * np.cos(t), b * np.sin(t), color=colour, lw=2, label=label)
            if a > 0 and b > 0:
                px, py = closest_point_on_ellipse(x, y, a, b)
                ax.plot([x, px], [y, py], "--", color=colour, lw=1.2)
            if len(points) > 1:  # the demand differs per rain class (speed factor): one cross each
                ax.plot([x], [y], "x", color=colour, ms=9, mew=2.2)
        if len(points) == 1:
            x, y = next(iter(points))
            ax.plot([x], [y], "x", color="crimson", ms=11, mew=2.5, label="required (A_brk, A_y)")
        else:
            ax.plot([], [], "x", color="0.3", ms=9, mew=2.2, label="required (A_brk, A_y) per rain class")
        ax.axhline(0, color="0.6", lw=0.6)
        ax.axvline(0, color="0.6", lw=0.6)
        lim = 1.08 * top
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.set_xlabel("braking acceleration A_brk (g)")
        ax.set_ylabel("lateral acceleration A_y (g)")
        ax.set_title(f"#{cell.get('rank', '?')} at ({float(cell.get('x', float('nan'))):.1f}, "
                     f"{float(cell.get('y', float('nan'))):.1f}); {cell.get('vehicle_class', '?')}; "
                     f"H_R {float(cell.get('hydroplaning_risk', float('nan'))):.3g}", fontsize=8)
        ax.legend(fontsize=6.5, loc="lower left")
        ax.grid(alpha=0.25)
    fig.suptitle(f"PE and PM at the worst cells (Eq. 5), scenario {(worst or {}).get('scenario', '?')}")
    return save_png(fig, path), data
