"""The ranked hotspot table of the report: ``hotspots.csv`` and its image, in the run's units.

Columns (:data:`HOTSPOT_CSV_COLUMNS`, SI names; with ``package.units: us`` the columns
with a unit suffix are converted and renamed by :func:`hydrorisk_gis.ops.agency_tables.to_unit_system`:
``station_from_m`` → ``station_from_ft``, ``area_m2`` → ``area_ft2``).  ``peak_x`` and
``peak_y`` are CRS coordinates and stay as they are.
"""

from __future__ import annotations

import math
from pathlib import Path

from hydrorisk_gis.report.common import new_figure, save_png
from hydrorisk_gis.report.units import ReportUnits

HOTSPOT_CSV_COLUMNS = ("rank", "hotspot_id", "mechanism", "area_m2", "n_cells", "hr_film_peak", "hr_film_mean",
                       "peak_hr", "mean_hr", "hr_wet_grip_mean", "hr_dry_mean", "rain_class", "vehicle_class",
                       "road_id", "lane_index", "direction", "station_from_m", "station_to_m", "min_pm_g", "peak_x",
                       "peak_y")
#: Columns written with 3 decimals (mm of a CRS coordinate, a station or an area); SI and US names.
_FIXED_DECIMALS = ("peak_x", "peak_y", "station_from_m", "station_to_m", "area_m2", "station_from_ft",
                   "station_to_ft", "area_ft2")


def hotspot_table(hotspots, units: ReportUnits | None = None):
    """The ranked hotspot table (pandas DataFrame, the columns of ``hotspots.csv``) in *units*."""
    import pandas as pd

    from hydrorisk_gis.ops.agency_tables import to_unit_system, us_name

    units = units or ReportUnits("si")
    if hotspots is None or len(hotspots) == 0:
        names = [(us_name(c) or (c,))[0] if units.us else c for c in HOTSPOT_CSV_COLUMNS]
        return pd.DataFrame(columns=names)
    table = pd.DataFrame(hotspots.drop(columns="geometry"))
    present = [c for c in HOTSPOT_CSV_COLUMNS if c in table.columns]
    table = table[present].sort_values("rank").reset_index(drop=True)
    return to_unit_system(table, units.system, keep=("peak_x", "peak_y"))


def write_hotspot_csv(table, path: Path) -> Path:
    """Write *table* as CSV atomically: coordinates, stations and areas to 3 decimals, other floats to 6 digits."""
    from hydrorisk_gis.io.atomic import atomic_output

    table = table.copy()
    for column in table.columns:
        if column in _FIXED_DECIMALS:
            table[column] = table[column].astype(float).round(3)
        elif table[column].dtype.kind == "f":
            table[column] = [float(f"{v:.6g}") for v in table[column]]
    with atomic_output(path) as tmp:
        table.to_csv(tmp, index=False)
    return path


def figure_hotspot_table(table, path: Path, *, max_rows: int = 15, on: str = "film",
                         units: ReportUnits | None = None) -> Path:
    """The top hotspots as a table image (*on*: the part they were built on and ranked by; *table* in *units*)."""
    import pandas as pd

    units = units or ReportUnits("si")
    length = units.length_unit
    shown = table.head(max_rows)
    fig = new_figure(12.5, 0.9 + 0.3 * max(1, len(shown)))
    ax = fig.add_subplot()
    ax.axis("off")
    if len(shown) == 0:
        ax.text(0.5, 0.5, "no hotspot above the threshold", ha="center", va="center")
        return save_png(fig, path)
    headers = ["rank", "mechanism", f"area ({units.area_unit})", "peak film H_R", "mean film H_R", "peak H_R",
               "mean H_R", "rain class", "vehicle class", "road", "lane", f"station ({length})", "min PM (g)"]
    area_col = "area_ft2" if units.us else "area_m2"
    st_from, st_to = f"station_from_{length}", f"station_to_{length}"

    def fmt(v, spec):
        return "" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)

    def text(r, key):
        return "" if pd.isna(r.get(key)) else str(r.get(key))

    rows = []
    for _, r in shown.iterrows():
        rows.append([str(int(r["rank"])), text(r, "mechanism"), fmt(float(r[area_col]), ".2f"),
                     fmt(float(r.get("hr_film_peak", float("nan"))), ".3g"),
                     fmt(float(r.get("hr_film_mean", float("nan"))), ".3g"), fmt(float(r["peak_hr"]), ".3g"),
                     fmt(float(r["mean_hr"]), ".3g"), text(r, "rain_class"), text(r, "vehicle_class"),
                     text(r, "road_id"), "" if pd.isna(r.get("lane_index")) else str(int(r.get("lane_index"))),
                     f"{fmt(float(r.get(st_from, float('nan'))), '.1f')}–"
                     f"{fmt(float(r.get(st_to, float('nan'))), '.1f')}",
                     fmt(float(r.get("min_pm_g", float("nan"))), ".2f")])
    tab = ax.table(cellText=rows, colLabels=headers, loc="center", cellLoc="center")
    tab.auto_set_font_size(False)
    tab.set_fontsize(8)
    tab.scale(1.0, 1.25)
    key = "the film part of H_R (hydroplaning)" if on == "film" else "peak H_R"
    ax.set_title(f"Hotspots ranked by {key} (probability per pass); top {len(shown)} of {len(table)}",
                 fontsize=10)
    return save_png(fig, path)
