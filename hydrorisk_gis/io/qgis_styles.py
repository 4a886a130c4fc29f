"""QGIS styles (QML) for the risk layers, written as XML without PyQGIS.

The QML written here is the ``<qgis>`` document QGIS 3.22 saves with
*Layer Properties ▸ Style ▸ Save Style* (checked against QGIS 3.22.16 by the
real-client test ``tests/test_qgis_client.py``): a ``graduatedSymbol`` renderer for
the segments, a ``categorizedSymbol`` renderer for the hotspots (by mechanism) and a
``singlebandpseudocolor`` raster renderer (colour-ramp shader) for rasters.  Every
class label carries its unit (``H_R (probability per pass)``, ``WFT (mm)``,
``PM (g)``) so the legend reads without the documentation.

The class breaks are fixed, physically meaningful values (not data quantiles), so
the same colour means the same risk in every run and region:

* H_R and each of its parts — 0, 1e-5, 3e-5, 1e-4, 3e-4, 0.001, 0.003, 0.01,
  0.03, 0.1, 0.3, 1 (a 1-3-10 log sequence of probabilities per pass; the film part
  of H_R is bounded by the probability of rain that makes a film on the cell — 0.002-0.02
  per pass where only heavy rain does, up to ≈ 0.07 in the demo's ruts — and falls far
  below that off the ruts, so the classes reach four decades below the old 0.001 floor);
* WFT — 0, 0.5, 1, 2, 4, 6, 10 mm (the seed's Fig. 5 uses 2, 4, 6 mm);
* PM — −1, 0, 0.1, 0.2, 0.3, 0.5, 1 g (α = 0.2 g is the seed's PM at H_P = ½);
* mechanism — ``film`` (hydroplaning), ``wet_grip``, ``dry`` (DESIGN §5), in
  colours that stand apart from the yellow-to-red H_R classes underneath.
"""

from __future__ import annotations

from dataclasses import dataclass
from xml.sax.saxutils import escape, quoteattr

QGIS_VERSION = "3.22.16-Białowieża"


@dataclass(frozen=True)
class ClassRamp:
    """Breaks, colours and legend text of one quantity.

    Attributes
    ----------
    quantity : str
        Legend title, with the unit (e.g. ``"H_R (probability per pass)"``).
    unit_suffix : str
        Unit appended to the class labels (e.g. ``" mm"``).
    breaks : tuple of float
        Class boundaries, increasing (n + 1 values for n classes).
    colors : tuple of str
        ``#rrggbb`` per class (n values).
    precision : int
        Decimals shown in the labels.
    """

    quantity: str
    unit_suffix: str
    breaks: tuple[float, ...]
    colors: tuple[str, ...]
    precision: int = 3

    def label(self, i: int) -> str:
        lo, hi = self.breaks[i], self.breaks[i + 1]
        return f"{_fmt(lo, self.precision)} – {_fmt(hi, self.precision)}{self.unit_suffix}"


def _fmt(value: float, precision: int) -> str:
    if value != 0 and abs(value) < 10 ** -precision:
        return f"{value:.0e}"
    text = f"{value:.{precision}f}".rstrip("0").rstrip(".")
    return text if text not in ("-0", "") else "0"


def _colors(cmap: str, n: int, *, low: float = 0.15, high: float = 1.0) -> tuple[str, ...]:
    from matplotlib import colormaps
    from matplotlib.colors import to_hex

    ramp = colormaps[cmap]
    if n == 1:
        return (to_hex(ramp(high)),)
    return tuple(to_hex(ramp(low + (high - low) * i / (n - 1))) for i in range(n))


def risk_ramp() -> ClassRamp:
    """Classes of H_R (probability of hydroplaning per pass, seed Eq. 14)."""
    breaks = (0.0, 1e-5, 3e-5, 1e-4, 3e-4, 0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0)
    return ClassRamp("H_R (probability per pass)", " per pass", breaks, _colors("YlOrRd", len(breaks) - 1, low=0.05),
                     precision=3)


@dataclass(frozen=True)
class Categories:
    """Values, colours and legend text of a categorized style.

    Attributes
    ----------
    quantity : str
        Legend title.
    values : tuple of str
        Attribute values, one category each.
    labels : tuple of str
        Legend text per value.
    colors : tuple of str
        ``#rrggbb`` per value.
    """

    quantity: str
    values: tuple[str, ...]
    labels: tuple[str, ...]
    colors: tuple[str, ...]


def mechanism_categories() -> Categories:
    """Categories of the friction mechanism of a hotspot (DESIGN §5; kernels.friction.MECHANISMS).

    Purple for the film (hydroplaning proper), blue for wet grip, grey for dry: none
    of them is a colour of the yellow-to-red H_R raster classes they are drawn over.
    """
    return Categories("mechanism (largest part of H_R)", ("film", "wet_grip", "dry"),
                      ("film: hydroplaning (water film above the wet-grip range)",
                       "wet grip: friction loss without a film (≤ wet-grip range)", "dry road"),
                      ("#7b3294", "#2b83ba", "#969696"))


def wft_ramp() -> ClassRamp:
    """Classes of water film thickness above the texture (mm)."""
    breaks = (0.0, 0.5, 1.0, 2.0, 4.0, 6.0, 10.0)
    return ClassRamp("WFT (mm)", " mm", breaks, _colors("Blues", len(breaks) - 1, low=0.2), precision=1)


def pm_ramp() -> ClassRamp:
    """Classes of the minimum performance margin (g, seed Eq. 5); red where it is small."""
    breaks = (-1.0, 0.0, 0.1, 0.2, 0.3, 0.5, 1.0)
    return ClassRamp("min PM (g)", " g", breaks, _colors("RdYlGn", len(breaks) - 1, low=0.0, high=0.9), precision=2)


def ramp_for(layer_name: str) -> ClassRamp:
    """The ramp of a raster table or GeoTIFF by its name (``hydroplaning_risk*``, ``wft_*``, ``min_pm*``)."""
    if layer_name.startswith("wft"):
        return wft_ramp()
    if layer_name.startswith("min_pm"):
        return pm_ramp()
    return risk_ramp()


def _rgba(hex_color: str, alpha: int = 255) -> str:
    h = hex_color.lstrip("#")
    return f"{int(h[0:2], 16)},{int(h[2:4], 16)},{int(h[4:6], 16)},{alpha}"


def _props(values: dict[str, str], indent: str) -> str:
    """Symbol-layer properties in both forms QGIS 3.22 reads (Option map, legacy prop)."""
    options = "".join(f'{indent}  <Option name={quoteattr(k)} type="QString" value={quoteattr(v)}/>\n'
                      for k, v in values.items())
    props = "".join(f"{indent}<prop k={quoteattr(k)} v={quoteattr(v)}/>\n" for k, v in values.items())
    return f'{indent}<Option type="Map">\n{options}{indent}</Option>\n{props}'


def _symbol(geometry: str, name: str, color: str, *, line_width_mm: float, outline: str) -> str:
    indent = "        "
    if geometry == "line":
        layer_class = "SimpleLine"
        values = {"line_color": _rgba(color), "line_width": f"{line_width_mm:g}", "line_width_unit": "MM",
                  "line_style": "solid", "capstyle": "flat", "joinstyle": "round", "offset": "0",
                  "offset_unit": "MM"}
    elif geometry == "fill":
        layer_class = "SimpleFill"
        values = {"color": _rgba(color, 200), "style": "solid", "outline_color": _rgba(outline),
                  "outline_style": "solid", "outline_width": "0.3", "outline_width_unit": "MM",
                  "joinstyle": "bevel", "offset": "0,0", "offset_unit": "MM"}
    else:
        layer_class = "SimpleMarker"
        values = {"color": _rgba(color), "name": "circle", "size": "2.5", "size_unit": "MM",
                  "outline_color": _rgba(outline), "outline_width": "0.2", "outline_width_unit": "MM"}
    extra = ""
    if geometry == "fill":
        # A marker at each polygon's centroid keeps metre-sized hotspots visible when the
        # whole network is in view (their fill is then a few pixels).
        marker = {"color": _rgba(color), "name": "circle", "size": "3", "size_unit": "MM",
                  "outline_color": _rgba(outline), "outline_width": "0.3", "outline_width_unit": "MM"}
        centroid = {"point_on_surface": "1", "point_on_all_parts": "1", "clip_points": "0",
                    "clip_on_current_part_only": "0"}
        extra = ('        <layer class="CentroidFill" enabled="1" locked="0" pass="0">\n'
                 f"{_props(centroid, indent + '  ')}"
                 f'          <symbol type="marker" name="@{name}@1" alpha="1" clip_to_extent="1" force_rhr="0">\n'
                 '            <layer class="SimpleMarker" enabled="1" locked="0" pass="0">\n'
                 f"{_props(marker, indent + '      ')}"
                 "            </layer>\n"
                 "          </symbol>\n"
                 "        </layer>\n")
    return (f'      <symbol type="{geometry}" name="{name}" alpha="1" clip_to_extent="1" force_rhr="0">\n'
            f'        <layer class="{layer_class}" enabled="1" locked="0" pass="0">\n'
            f"{_props(values, indent + '  ')}"
            "        </layer>\n"
            f"{extra}"
            "      </symbol>\n")


#: Field aliases (shown in QGIS's attribute table and identify results) with units.
FIELD_ALIASES = {
    "segment_id": "segment id", "road_id": "road id", "lane_index": "lane (1 = outermost)",
    "direction": "direction (+1 along the line, -1 against)", "station_from_m": "station from (m)",
    "station_to_m": "station to (m)", "speed_kmh": "speed (km/h)", "curvature_1_m": "curvature (1/m, > 0 left)",
    "aadt": "AADT (veh/day)", "lane_aadt": "lane AADT (veh/day)", "surface_type": "surface type",
    "n_cells": "cells", "pavement_area_m2": "pavement area (m²)",
    "ponded_area_m2": "ponded area (m², filled depressions deeper than wft.ponded_min_mm)", "hr_mean": "H_R mean (probability per pass)",
    "hr_max": "H_R max (probability per pass)",
    "hr_cell_p95": "H_R p95 over the section's cells (probability per pass)",
    "hr_dry_mean": "H_R dry part, mean (probability per pass)",
    "hr_wet_grip_mean": "H_R wet-grip part, mean (probability per pass)",
    "hr_film_mean": "H_R film part, mean (probability per pass)",
    "hr_film_max": "H_R film part, max (probability per pass)",
    "hr_film_p95": "H_R film part, p95 (probability per pass)",
    "hr_film_peak": "peak H_R film part (probability per pass)",
    "mechanism": "mechanism (largest part of H_R: film / wet_grip / dry)",
    "min_pm_g": "min PM (g)", "exposures_per_year": "hydroplaning exposures (passes/year)",
    "film_exposures_per_year": "film hydroplaning exposures (passes/year)", "rank": "rank (1 = worst)",
    "hotspot_id": "hotspot id", "area_m2": "area (m²)", "peak_hr": "peak H_R (probability per pass)",
    "mean_hr": "mean H_R (probability per pass)", "rain_class": "dominant rain class",
    "vehicle_class": "dominant vehicle class", "cause": "cause", "peak_x": "peak cell x (m)",
    "peak_y": "peak cell y (m)",
}


def field_alias(name: str) -> str | None:
    """Alias with unit of a field of ``segments`` / ``hotspots`` (``wft_max_<k>_mm`` included)."""
    if name.startswith("wft_max_") and name.endswith("_mm"):
        return f"max WFT {name[len('wft_max_'):-3]} (mm)"
    return FIELD_ALIASES.get(name)


def aliases_xml(fields: list[str]) -> str:
    """The ``<aliases>`` element of a vector style for *fields* (in layer order)."""
    items = "".join(f'    <alias field={quoteattr(f)} index="{i}" name={quoteattr(field_alias(f))}/>\n'
                    for i, f in enumerate(fields) if field_alias(f))
    return f"  <aliases>\n{items}  </aliases>\n"


def graduated_vector_qml(field: str, ramp: ClassRamp, *, geometry: str, line_width_mm: float = 1.2,
                         outline: str = "#5a1010", fields: list[str] | None = None) -> str:
    """QML of a graduated-colour renderer on *field*.

    Parameters
    ----------
    field : str
        Attribute classified.
    ramp : ClassRamp
        Breaks, colours and legend units.
    geometry : {"line", "fill", "marker"}
        QGIS symbol type of the layer (LineString -> line, Polygon -> fill).
    line_width_mm : float
        Width of line symbols (mm on screen).
    outline : str
        Outline colour of fill / marker symbols.
    fields : list of str, optional
        Attribute names of the layer, in order: their aliases with units
        (:data:`FIELD_ALIASES`) go into the style.

    Returns
    -------
    str
        The QML document.  Values outside the breaks are drawn with the nearest end
        class (the first and last ranges are open-ended in effect because the breaks
        cover the quantity's whole range).
    """
    if geometry not in ("line", "fill", "marker"):
        raise ValueError(f"geometry must be line, fill or marker; got {geometry!r}")
    n = len(ramp.colors)
    ranges = "".join(
        f'      <range lower="{ramp.breaks[i]:.15g}" upper="{ramp.breaks[i + 1]:.15g}" symbol="{i}" '
        f'label={quoteattr(ramp.label(i))} render="true"/>\n' for i in range(n))
    symbols = "".join(_symbol(geometry, str(i), ramp.colors[i], line_width_mm=line_width_mm, outline=outline)
                      for i in range(n))
    source = _symbol(geometry, "0", ramp.colors[-1], line_width_mm=line_width_mm, outline=outline)
    return _vector_document(graduated_renderer_xml(field, ramp, ranges, symbols, source), field, geometry=geometry,
                            fields=fields)


def _vector_document(renderer: str, field: str, *, geometry: str, fields: list[str] | None) -> str:
    """The ``<qgis>`` document of a vector style around its ``<renderer-v2>`` element."""
    return (
        "<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>\n"
        f'<qgis version="{QGIS_VERSION}" styleCategories="AllStyleCategories" hasScaleBasedVisibilityFlag="0" '
        'maxScale="0" minScale="100000000" labelsEnabled="0" readOnly="0" simplifyDrawingHints="0">\n'
        f"{renderer}"
        f"{aliases_xml(fields) if fields else ''}"
        "  <layerOpacity>1</layerOpacity>\n"
        "  <blendMode>0</blendMode>\n"
        "  <featureBlendMode>0</featureBlendMode>\n"
        f"  <legend type=\"default-vector\" showLabelLegend=\"0\"/>\n"
        f"  <previewExpression>\"{field}\"</previewExpression>\n"
        "  <layerGeometryType>" + {"marker": "0", "line": "1", "fill": "2"}[geometry] + "</layerGeometryType>\n"
        "</qgis>\n"
    )


def categorized_vector_qml(field: str, categories: Categories, *, geometry: str, line_width_mm: float = 1.2,
                           outline: str = "#202020", fields: list[str] | None = None) -> str:
    """QML of a categorized renderer on the text attribute *field*.

    Parameters
    ----------
    field : str
        Attribute whose values select the category.
    categories : Categories
        Values, colours and legend text.
    geometry : {"line", "fill", "marker"}
        QGIS symbol type of the layer.
    line_width_mm, outline : float, str
        Line width of line symbols; outline colour of fill / marker symbols.
    fields : list of str, optional
        Attribute names of the layer, in order (aliases with units go into the style).

    Returns
    -------
    str
        The QML document; features whose value is none of the categories are not drawn.
    """
    if geometry not in ("line", "fill", "marker"):
        raise ValueError(f"geometry must be line, fill or marker; got {geometry!r}")
    items = "".join(
        f"      <category value={quoteattr(v)} symbol=\"{i}\" label={quoteattr(label)} render=\"true\"/>\n"
        for i, (v, label) in enumerate(zip(categories.values, categories.labels)))
    symbols = "".join(_symbol(geometry, str(i), c, line_width_mm=line_width_mm, outline=outline)
                      for i, c in enumerate(categories.colors))
    source = _symbol(geometry, "0", categories.colors[0], line_width_mm=line_width_mm, outline=outline)
    renderer = (
        f'  <renderer-v2 type="categorizedSymbol" attr={quoteattr(field)} symbollevels="0" forceraster="0" '
        'enableorderby="0" referencescale="-1">\n'
        f"    <categories>\n{items}    </categories>\n"
        f"    <symbols>\n{symbols}    </symbols>\n"
        f"    <source-symbol>\n{source}    </source-symbol>\n"
        "    <rotation/>\n    <sizescale/>\n"
        "  </renderer-v2>\n"
    )
    return _vector_document(renderer, field, geometry=geometry, fields=fields)


def graduated_renderer_xml(field: str, ramp: ClassRamp, ranges: str, symbols: str, source: str) -> str:
    """The ``<renderer-v2 type="graduatedSymbol">`` element of a graduated style."""
    return (
        f'  <renderer-v2 type="graduatedSymbol" attr={quoteattr(field)} graduatedMethod="GraduatedColor" '
        'symbollevels="0" forceraster="0" enableorderby="0" referencescale="-1">\n'
        f"    <ranges>\n{ranges}    </ranges>\n"
        f"    <symbols>\n{symbols}    </symbols>\n"
        f"    <source-symbol>\n{source}    </source-symbol>\n"
        '    <classificationMethod id="Fixed">\n'
        '      <symmetricMode enabled="0" symmetrypoint="0" astride="0"/>\n'
        f'      <labelFormat format="%1 - %2" labelprecision="{ramp.precision}" trimtrailingzeroes="1"/>\n'
        "    </classificationMethod>\n"
        '    <rotation/>\n    <sizescale/>\n'
        "  </renderer-v2>\n"
    )


def pseudocolor_raster_qml(ramp: ClassRamp, *, band: int = 1) -> str:
    """QML of a single-band pseudocolour renderer (discrete colour ramp shader).

    Each class of *ramp* becomes one colour-ramp item (``DISCRETE``: a cell takes the
    colour of the first item whose value is ≥ the cell value), labelled with its
    range and unit; the legend title is the quantity with its unit.
    """
    return (
        "<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>\n"
        f'<qgis version="{QGIS_VERSION}" styleCategories="AllStyleCategories" hasScaleBasedVisibilityFlag="0" '
        'maxScale="0" minScale="1e+08">\n'
        f"{raster_pipe_xml(ramp, band=band)}"
        "  <blendMode>0</blendMode>\n"
        "</qgis>\n"
    )


def raster_pipe_xml(ramp: ClassRamp, *, band: int = 1) -> str:
    """The ``<pipe>`` element of a pseudocolour raster style."""
    n = len(ramp.colors)
    # The last discrete item is open-ended ("inf", as QGIS writes it) so values above
    # the top break keep the top colour instead of going transparent.
    uppers = [f"{b:.15g}" for b in ramp.breaks[1:-1]] + ["inf"]
    items = "".join(
        f'          <item value="{uppers[i]}" color="{ramp.colors[i]}" alpha="255" '
        f"label={quoteattr(ramp.label(i))}/>\n" for i in range(n))
    lo, hi = ramp.breaks[0], ramp.breaks[-1]
    return (
        "  <pipe>\n"
        "    <provider>\n"
        '      <resampling enabled="false" zoomedInResamplingMethod="nearestNeighbour" '
        'zoomedOutResamplingMethod="nearestNeighbour" maxOversampling="2"/>\n'
        "    </provider>\n"
        f'    <rasterrenderer type="singlebandpseudocolor" band="{band}" opacity="1" alphaBand="-1" '
        f'nodataColor="" classificationMin="{lo:.15g}" classificationMax="{hi:.15g}">\n'
        "      <rasterTransparency/>\n"
        "      <minMaxOrigin>\n"
        "        <limits>None</limits>\n        <extent>WholeRaster</extent>\n"
        "        <statAccuracy>Estimated</statAccuracy>\n"
        "        <cumulativeCutLower>0.02</cumulativeCutLower>\n        <cumulativeCutUpper>0.98</cumulativeCutUpper>\n"
        "        <stdDevFactor>2</stdDevFactor>\n"
        "      </minMaxOrigin>\n"
        "      <rastershader>\n"
        f'        <colorrampshader colorRampType="DISCRETE" classificationMode="1" clip="0" '
        f'minimumValue="{lo:.15g}" maximumValue="{hi:.15g}" labelPrecision="{ramp.precision}">\n'
        f"{items}"
        f'          <rampLegendSettings useContinuousLegend="0" prefix="" suffix={quoteattr(ramp.unit_suffix)} '
        'minimumLabel="" maximumLabel="" direction="0" orientation="2"/>\n'
        "        </colorrampshader>\n"
        "      </rastershader>\n"
        "    </rasterrenderer>\n"
        '    <brightnesscontrast brightness="0" contrast="0" gamma="1"/>\n'
        '    <huesaturation saturation="0" grayscaleMode="0" invertColors="0" colorizeOn="0" colorizeRed="255" '
        'colorizeGreen="128" colorizeBlue="128" colorizeStrength="100"/>\n'
        '    <rasterresampler maxOversampling="2"/>\n'
        "    <resamplingStage>resamplingFilter</resamplingStage>\n"
        "  </pipe>\n"
    )


def graduated_vector_sld(layer_name: str, field: str, ramp: ClassRamp, *, geometry: str,
                         line_width_px: float = 4.0, outline: str = "#5a1010") -> str:
    """SLD 1.1 (Symbology Encoding) twin of :func:`graduated_vector_qml`, for other clients.

    One rule per class: ``lower <= field < upper`` (the last class includes its upper
    bound), a line or polygon symbolizer in the class colour, the label as title.
    """
    def rule(i: int) -> str:
        lo, hi = ramp.breaks[i], ramp.breaks[i + 1]
        upper_op = "PropertyIsLessThanOrEqualTo" if i == len(ramp.colors) - 1 else "PropertyIsLessThan"
        if geometry == "line":
            symbolizer = ("<se:LineSymbolizer><se:Stroke>"
                          f'<se:SvgParameter name="stroke">{ramp.colors[i]}</se:SvgParameter>'
                          f'<se:SvgParameter name="stroke-width">{line_width_px:g}</se:SvgParameter>'
                          "</se:Stroke></se:LineSymbolizer>")
        else:
            symbolizer = ("<se:PolygonSymbolizer><se:Fill>"
                          f'<se:SvgParameter name="fill">{ramp.colors[i]}</se:SvgParameter>'
                          "</se:Fill><se:Stroke>"
                          f'<se:SvgParameter name="stroke">{outline}</se:SvgParameter>'
                          '<se:SvgParameter name="stroke-width">1</se:SvgParameter>'
                          "</se:Stroke></se:PolygonSymbolizer>")
        return (f"<se:Rule><se:Name>{escape(ramp.label(i))}</se:Name>"
                f"<se:Description><se:Title>{escape(ramp.label(i))}</se:Title></se:Description>"
                "<ogc:Filter><ogc:And>"
                f"<ogc:PropertyIsGreaterThanOrEqualTo><ogc:PropertyName>{escape(field)}</ogc:PropertyName>"
                f"<ogc:Literal>{lo:.15g}</ogc:Literal></ogc:PropertyIsGreaterThanOrEqualTo>"
                f"<ogc:{upper_op}><ogc:PropertyName>{escape(field)}</ogc:PropertyName>"
                f"<ogc:Literal>{hi:.15g}</ogc:Literal></ogc:{upper_op}>"
                f"</ogc:And></ogc:Filter>{symbolizer}</se:Rule>")

    rules = "".join(rule(i) for i in range(len(ramp.colors)))
    return _sld_document(layer_name, ramp.quantity, rules)


def categorized_vector_sld(layer_name: str, field: str, categories: Categories, *, geometry: str,
                           line_width_px: float = 4.0, outline: str = "#202020") -> str:
    """SLD 1.1 (Symbology Encoding) twin of :func:`categorized_vector_qml`: one rule per value."""
    def rule(value: str, label: str, color: str) -> str:
        if geometry == "line":
            symbolizer = ("<se:LineSymbolizer><se:Stroke>"
                          f'<se:SvgParameter name="stroke">{color}</se:SvgParameter>'
                          f'<se:SvgParameter name="stroke-width">{line_width_px:g}</se:SvgParameter>'
                          "</se:Stroke></se:LineSymbolizer>")
        else:
            symbolizer = ("<se:PolygonSymbolizer><se:Fill>"
                          f'<se:SvgParameter name="fill">{color}</se:SvgParameter>'
                          "</se:Fill><se:Stroke>"
                          f'<se:SvgParameter name="stroke">{outline}</se:SvgParameter>'
                          '<se:SvgParameter name="stroke-width">1</se:SvgParameter>'
                          "</se:Stroke></se:PolygonSymbolizer>")
        return (f"<se:Rule><se:Name>{escape(value)}</se:Name>"
                f"<se:Description><se:Title>{escape(label)}</se:Title></se:Description>"
                f"<ogc:Filter><ogc:PropertyIsEqualTo><ogc:PropertyName>{escape(field)}</ogc:PropertyName>"
                f"<ogc:Literal>{escape(value)}</ogc:Literal></ogc:PropertyIsEqualTo></ogc:Filter>"
                f"{symbolizer}</se:Rule>")

    rules = "".join(rule(v, lab, c) for v, lab, c in zip(categories.values, categories.labels, categories.colors))
    return _sld_document(layer_name, categories.quantity, rules)


def _sld_document(layer_name: str, title: str, rules: str) -> str:
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<StyledLayerDescriptor xmlns="http://www.opengis.net/sld" xmlns:ogc="http://www.opengis.net/ogc" '
        'xmlns:se="http://www.opengis.net/se" xmlns:xlink="http://www.w3.org/1999/xlink" '
        'xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" version="1.1.0" '
        'xsi:schemaLocation="http://www.opengis.net/sld http://schemas.opengis.net/sld/1.1.0/StyledLayerDescriptor.xsd">'
        f"<NamedLayer><se:Name>{escape(layer_name)}</se:Name><UserStyle><se:Name>{escape(layer_name)}</se:Name>"
        f"<se:Description><se:Title>{escape(title)}</se:Title></se:Description>"
        f"<se:FeatureTypeStyle>{rules}</se:FeatureTypeStyle></UserStyle></NamedLayer></StyledLayerDescriptor>\n"
    )


@dataclass(frozen=True)
class VectorStyle:
    """Default style of a vector layer of risk.gpkg.

    Attributes
    ----------
    field : str
        Attribute the colours follow.
    kind : {"graduated", "categorized"}
        QGIS renderer (``graduatedSymbol`` / ``categorizedSymbol``).
    classes : callable
        Factory of the :class:`ClassRamp` (graduated) or :class:`Categories`.
    geometry : {"line", "fill", "marker"}
        QGIS symbol type.
    """

    field: str
    kind: str
    classes: object
    geometry: str

    def describe(self) -> str:
        kind = "graduated colours" if self.kind == "graduated" else "categorized colours"
        return f"{kind} on {self.field}"


#: Vector layers of risk.gpkg and their default styles: segments graduated on the film
#: part's p95 (the default rank key), hotspots categorized by mechanism.
VECTOR_STYLES = {
    "segments": VectorStyle("hr_film_p95", "graduated", risk_ramp, "line"),
    "hotspots": VectorStyle("mechanism", "categorized", mechanism_categories, "fill"),
}


def vector_style(layer_name: str, fields: list[str] | None = None) -> tuple[str, str]:
    """(classified field, QML) of the default style of a vector layer of risk.gpkg."""
    style = VECTOR_STYLES[layer_name]
    if style.kind == "categorized":
        return style.field, categorized_vector_qml(style.field, style.classes(), geometry=style.geometry,
                                                   fields=fields)
    return style.field, graduated_vector_qml(style.field, style.classes(), geometry=style.geometry, fields=fields)


def vector_style_sld(layer_name: str) -> str:
    """SLD of the default style of a vector layer of risk.gpkg."""
    style = VECTOR_STYLES[layer_name]
    if style.kind == "categorized":
        return categorized_vector_sld(layer_name, style.field, style.classes(), geometry=style.geometry)
    return graduated_vector_sld(layer_name, style.field, style.classes(), geometry=style.geometry)
