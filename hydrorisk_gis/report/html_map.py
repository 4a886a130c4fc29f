"""The interactive HTML map of the report (``report/map.html``): segments and hotspots on Leaflet.

Built with folium (Leaflet.js).  Layers:

* **segments** — one line per 10 m section per lane and direction (the ``segments``
  layer of risk.gpkg joined to its ``segments_table`` by ``segment_id``), coloured by
  the film part of H_R (``hr_film_p95``, the field and classes of the QGIS segments
  style); a popup per section with the road id, direction, lane, mileposts (in the
  network's own unit, when the network has them) and stations, H_R and its dry /
  wet-grip / film parts, rank, speed and the largest WFT per rain class, in the run's
  units (``package.units``: the agency table's columns, km/h or mph, mm or in, m or ft);
* **hotspots** — polygons filled in the colour of their mechanism, with a popup
  (rank, mechanism, peak and mean H_R and film part, area, road, lane, stations,
  dominant rain and vehicle class).

No base map is fetched when the file is written, and none is needed to read it: the
map opens on a plain background; OpenStreetMap tiles are an optional layer (unticked)
that the browser loads when the reader ticks it.  The page itself loads Leaflet's
scripts from their CDN, as every folium map does.  Element ids are numbered in order,
so the same run writes the same file.

On a large network the map holds the ``max_segments`` best-ranked sections
(``report.map_max_segments``); the title says how many of how many.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from hydrorisk_gis.errors import DataFileError
from hydrorisk_gis.report.common import MECHANISM_LABELS, mechanism_colours
from hydrorisk_gis.report.units import ReportUnits

#: Field the segments are coloured by (as the QGIS segments style, io.qgis_styles).
SEGMENT_COLOUR_FIELD = "hr_film_p95"
#: Background of the map where no base layer is shown.
BACKGROUND = "#f2f2ee"
OSM_LAYER_NAME = "OpenStreetMap (optional, loaded by the browser)"


def ramp_colour(value: float, ramp) -> str | None:
    """Colour of *value* in the classes of *ramp* (lower bound inclusive; the top class includes its end)."""
    if value is None or not math.isfinite(float(value)):
        return None
    breaks = ramp.breaks
    i = int(np.searchsorted(breaks, float(value), side="right")) - 1
    return ramp.colors[min(max(i, 0), len(ramp.colors) - 1)]


def _fmt(value) -> str:
    """A popup value: numbers to 4 significant digits, NaN / None as an empty string."""
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(float(value)):
            return ""
        v = float(value)
        return str(int(v)) if v.is_integer() and abs(v) < 1e15 else f"{v:.4g}"
    return str(value)


def _label(column: str, units: ReportUnits) -> str:
    """Popup label of a table column, with its unit."""
    named = {"road_id": "road", "direction": "direction (+1 digitised, −1 against)", "lane_index": "lane",
             "rank": "rank", "segment_id": "segment id", "hotspot_id": "hotspot id", "mechanism": "mechanism",
             "hr_mean": "H_R mean (per pass)", "hr_max": "H_R max (per pass)", "hr_dry_mean": "H_R dry part, mean",
             "hr_wet_grip_mean": "H_R wet-grip part, mean", "hr_film_mean": "H_R film part, mean",
             "hr_film_p95": "H_R film part, p95", "hr_film_max": "H_R film part, max",
             "exposures_per_year": "exposures per year", "film_exposures_per_year": "film exposures per year",
             "min_pm_g": "min PM (g)", "peak_hr": "H_R peak (per pass)", "mean_hr": "H_R mean (per pass)",
             "hr_film_peak": "H_R film part, peak", "rain_class": "rain class (dominant)",
             "vehicle_class": "vehicle class (dominant)", "cause": "cause"}
    if column in named:
        return named[column]
    length, depth = units.length_unit, units.depth_unit
    for prefix, text in (("station_from_", "station from"), ("station_to_", "station to"),
                         ("milepost_from_", "milepost from"), ("milepost_to_", "milepost to")):
        if column.startswith(prefix):
            return f"{text} ({column[len(prefix):]})"
    if column.startswith("speed_"):
        return f"speed ({units.speed_unit})"
    if column.startswith("wft_max_") and column.endswith(f"_{depth}"):
        return f"max WFT, {column[len('wft_max_'):-len(depth) - 1]} ({depth})"
    if column.startswith("area_"):
        return f"area ({units.area_unit})"
    return column.replace("_", " ") + (f" ({length})" if column.endswith(f"_{length}") else "")


def _segment_fields(columns, units: ReportUnits) -> list[str]:
    lead = ["road_id", "direction", "lane_index"]
    lead += [c for c in columns if c.startswith("milepost_from_") or c.startswith("milepost_to_")]
    lead += [f"station_from_{units.length_unit}", f"station_to_{units.length_unit}", "rank", "hr_mean",
             "hr_dry_mean", "hr_wet_grip_mean", "hr_film_mean", "hr_film_p95", "hr_max", "mechanism"]
    lead += [c for c in columns if c.startswith("speed_")]
    lead += [c for c in columns if c.startswith("wft_max_")]
    lead += ["min_pm_g", "exposures_per_year", "film_exposures_per_year", "segment_id"]
    return [c for c in dict.fromkeys(lead) if c in columns]


def _hotspot_fields(columns, units: ReportUnits) -> list[str]:
    lead = ["rank", "mechanism", "hr_film_peak", "hr_film_mean", "peak_hr", "mean_hr", f"area_{'ft2' if units.us else 'm2'}",
            "road_id", "direction", "lane_index"]
    lead += [c for c in columns if c.startswith("milepost_")]
    lead += [f"station_from_{units.length_unit}", f"station_to_{units.length_unit}", "rain_class", "vehicle_class",
             "min_pm_g", "hotspot_id"]
    return [c for c in dict.fromkeys(lead) if c in columns]


def _joined(gpkg: Path, layer: str, table: str, key: str):
    """The *layer* geometries joined to the agency *table* (in the run's units) by *key*, in WGS 84."""
    import geopandas as gpd
    import pyogrio

    try:
        shapes = pyogrio.read_dataframe(gpkg, layer=layer, columns=[key])
        rows = pyogrio.read_dataframe(gpkg, layer=table)
    except (pyogrio.errors.DataSourceError, pyogrio.errors.DataLayerError) as exc:
        reason = str(exc).split(";")[0]
        raise DataFileError(f"risk GeoPackage '{gpkg}' has no readable '{layer}' or '{table}' layer ({reason}); "
                            "rerun `hydrorisk package` (it writes both)") from None
    if key not in rows.columns:
        raise DataFileError(f"table '{table}' of '{gpkg}' has no column {key}; rerun `hydrorisk package`")
    rows = rows.drop(columns=[c for c in ("geometry",) if c in rows.columns])
    merged = shapes.merge(rows, on=key, how="inner", validate="one_to_one")
    merged = gpd.GeoDataFrame(merged, geometry="geometry", crs=shapes.crs)
    if merged.crs is not None and len(merged):
        merged = merged.to_crs(4326)
    return merged


def _features(frame, fields: list[str], style: dict) -> dict:
    """A GeoJSON FeatureCollection with *fields* as formatted strings and a ``_style`` per feature."""
    from shapely.geometry import mapping

    features = []
    # column by column (a row of a frame with geometries holds objects: the same values, without a Series a row)
    columns = {f: frame[f].to_numpy(dtype=object) for f in fields}
    for i, geom in enumerate(frame.geometry):
        if geom is None or geom.is_empty:
            continue
        props = {f: _fmt(columns[f][i]) for f in fields}
        props["_style"] = style[i]
        features.append({"type": "Feature", "geometry": mapping(geom), "properties": props})
    return {"type": "FeatureCollection", "features": features}


def _legend_html(units: ReportUnits, title: str) -> str:
    from hydrorisk_gis.io.qgis_styles import risk_ramp

    ramp = risk_ramp()
    rows = "".join(f'<div><span style="background:{c};width:18px;height:6px;display:inline-block;'
                   f'margin-right:4px"></span>{ramp.label(i)}</div>' for i, c in enumerate(ramp.colors))
    colours = mechanism_colours()
    mech = "".join(f'<div><span style="background:{colours[m]};opacity:0.6;width:18px;height:10px;'
                   f'display:inline-block;margin-right:4px;border:1px solid {colours[m]}"></span>'
                   f'{MECHANISM_LABELS[m]}</div>' for m in ("film", "wet_grip", "dry"))
    return (f'<div id="hydrorisk-legend" style="position:fixed;bottom:20px;left:10px;z-index:9999;'
            f'background:white;padding:6px 8px;border:1px solid #999;font:11px sans-serif;max-width:260px">'
            f'<b>{title}</b><br>segments: film part of H_R ({SEGMENT_COLOUR_FIELD}, per pass){rows}'
            f'<br>hotspots by mechanism{mech}<div style="margin-top:4px">units: {units.system.upper()} '
            f'({units.length_unit}, {units.depth_unit}, {units.speed_unit})</div></div>')


def _number_ids(root) -> None:
    """Give every element of the folium tree an id numbered in tree order (a reproducible file)."""
    counter = 0
    stack = [root]
    while stack:
        element = stack.pop(0)
        element._id = f"{counter:032x}"
        counter += 1
        stack.extend(element._children.values())


def build_html_map(gpkg: str | Path, path: str | Path, *, units: ReportUnits, region: str = "",
                   max_segments: int | None = None) -> tuple[Path, dict]:
    """Write the interactive map of *gpkg*'s segments and hotspots to *path* (HTML).

    Parameters
    ----------
    gpkg : path-like
        risk.gpkg (``segments``, ``segments_table``, ``hotspots``, ``hotspots_table``).
    path : path-like
        ``results/<region>/report/map.html``.
    units : ReportUnits
        The run's units (those of the agency tables the popups show).
    region : str
        Region name for the title.
    max_segments : int, optional
        Keep the best-ranked sections only (rank 1 = highest risk) when there are more.

    Returns
    -------
    path, data
        *data*: ``{"segments": n drawn, "segments_total", "hotspots", "segment_fields",
        "hotspot_fields", "segment_features", "hotspot_features"}`` (the GeoJSON written).
    """
    import folium

    from hydrorisk_gis.io.atomic import atomic_output
    from hydrorisk_gis.io.qgis_styles import risk_ramp

    gpkg, path = Path(gpkg), Path(path)
    segments = _joined(gpkg, "segments", "segments_table", "segment_id")
    hotspots = _joined(gpkg, "hotspots", "hotspots_table", "hotspot_id")
    total = int(len(segments))
    if max_segments is not None and total > int(max_segments):
        segments = segments.sort_values("rank", kind="stable").head(int(max_segments))
    segments = segments.sort_values("rank", ascending=False, kind="stable")  # the worst drawn last, on top
    hotspots = hotspots.sort_values("rank", ascending=False, kind="stable")
    ramp = risk_ramp()
    colours = mechanism_colours()
    seg_fields = _segment_fields(list(segments.columns), units)
    hot_fields = _hotspot_fields(list(hotspots.columns), units)
    seg_style = [{"color": ramp_colour(v, ramp) or "#808080", "weight": 4, "opacity": 0.9}
                 for v in segments.get(SEGMENT_COLOUR_FIELD, [np.nan] * len(segments))]
    hot_style = [{"color": colours.get(m, "#000000"), "fillColor": colours.get(m, "#000000"), "weight": 2,
                  "fillOpacity": 0.45} for m in hotspots.get("mechanism", [None] * len(hotspots))]
    seg_json = _features(segments, seg_fields, seg_style)
    hot_json = _features(hotspots, hot_fields, hot_style)

    frames = [f for f in (segments, hotspots) if len(f)]
    if frames:
        bounds = np.array([f.total_bounds for f in frames])
        west, south = bounds[:, 0].min(), bounds[:, 1].min()
        east, north = bounds[:, 2].max(), bounds[:, 3].max()
    else:
        west = south = east = north = 0.0
    fmap = folium.Map(location=[(south + north) / 2, (west + east) / 2], zoom_start=15, tiles=None,
                      control_scale=True, prefer_canvas=True)
    folium.TileLayer("OpenStreetMap", name=OSM_LAYER_NAME, overlay=True, show=False, control=True).add_to(fmap)
    shown = f"{len(segments)} of {total}" if len(segments) < total else f"{total}"
    title = f"hydrorisk-gis {region}".strip() + f": {shown} segments, {len(hotspots)} hotspots"

    def style(feature):
        return feature["properties"]["_style"]

    if seg_json["features"]:
        folium.GeoJson(seg_json, name=f"segments ({shown}; film part of H_R)", style_function=style,
                       popup=folium.GeoJsonPopup(fields=seg_fields, aliases=[_label(f, units) for f in seg_fields],
                                                 localize=False, labels=True),
                       tooltip=folium.GeoJsonTooltip(fields=[f for f in ("road_id", "lane_index", "rank")
                                                             if f in seg_fields],
                                                     aliases=["road", "lane", "rank"][:3])).add_to(fmap)
    if hot_json["features"]:
        folium.GeoJson(hot_json, name=f"hotspots ({len(hotspots)})", style_function=style,
                       popup=folium.GeoJsonPopup(fields=hot_fields, aliases=[_label(f, units) for f in hot_fields],
                                                 localize=False, labels=True)).add_to(fmap)
    folium.LayerControl(collapsed=False).add_to(fmap)
    if frames:
        fmap.fit_bounds([[south, west], [north, east]])
    root = fmap.get_root()
    root.header.add_child(folium.Element(f"<style>.leaflet-container {{ background: {BACKGROUND}; }}</style>"))
    root.html.add_child(folium.Element(_legend_html(units, title)))
    _number_ids(root)
    html = root.render()
    with atomic_output(path) as tmp:
        Path(tmp).write_text(html, encoding="utf-8")
    return path, {"segments": len(seg_json["features"]), "segments_total": total,
                  "hotspots": len(hot_json["features"]), "segment_fields": seg_fields, "hotspot_fields": hot_fields,
                  "segment_features": seg_json, "hotspot_features": hot_json, "title": title}


def geojson_in_html(html: str) -> list[dict]:
    """The GeoJSON FeatureCollections embedded in a folium page, in page order (for checking a written map)."""
    import re

    decoder = json.JSONDecoder()
    return [decoder.raw_decode(html, m.end() - 1)[0] for m in re.finditer(r"geo_json_\w+_add\(\{", html)]
