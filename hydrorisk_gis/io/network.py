"""Road networks as they come: centrelines or pavement polygons, any schema, OpenStreetMap.

Agencies keep their roads in their own schema (column names, units, codes) and often
with gaps; OpenStreetMap keeps them as free-form tags.  This module maps either onto
the canonical fields the pipeline uses, through an attribute map (a documented default
per kind of source, :data:`DEFAULT_ATTRIBUTE_MAP`, :data:`OSM_ATTRIBUTE_MAP`,
:data:`POLYGON_ATTRIBUTE_MAP`, that a configuration overrides key by key), and fills
what is missing or unreadable from configurable defaults (:func:`resolve_network_options`):
per road class first, then network-wide.  Every default applied is counted per
attribute, logged and returned (``NetworkData.defaults_applied``); a missing or
unreadable *value* is never fatal, a mapped *column* that does not exist is.

Geometries are reprojected to the working CRS, multi-part geometries are exploded into
their parts, and empty / degenerate / wrong-type geometries are dropped and reported.

Canonical fields of :attr:`NetworkData.roads` (one row per single-part LineString):

================ ======== =======================================================
field            unit     meaning
================ ======== =======================================================
road_id          --       road identifier (string; ``row<N>`` if unmapped/NULL)
part             --       index of the part within an exploded multi-part feature
source_row       --       0-based row of the feature in the source layer
road_class       --       road class text (``highway=*`` for OSM; '' if unmapped)
speed_kmh        km/h     posted / operating speed
lanes_forward    --       travel lanes in the digitised direction (+1)
lanes_backward   --       travel lanes against the digitised direction (−1)
shared_lane      --       True: a single lane carries both directions (see below)
lane_width_m     m        width of one travel lane (of the whole shared lane)
shoulder_width_m m        width of the paved shoulder on each outer edge
aadt             veh/day  annual average daily traffic (NaN if unknown)
surface_type     --       surface type string, upper-case (``UNKNOWN`` if missing)
oneway           --       ``both``, ``forward`` or ``backward``
station_start_m  m        route station at the first vertex (0 unless mapped)
geometry         m        LineString in the working CRS (2-D)
================ ======== =======================================================

A two-way road with one lane in total (``lanes=1``, ``lanes_count: total``) has one
lane shared by both directions: ``lanes_forward = lanes_backward = 1`` and
``shared_lane`` True; the operating stage gives each direction the half of the lane on
its own side (vehicles keep to their side when they meet), docs/network.md.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hydrorisk_gis.errors import ConfigError, CRSError, DataFileError
from hydrorisk_gis.kernels.units import KM_PER_MILE, KM_PER_NMI, M_PER_FT

log = logging.getLogger(__name__)

#: Canonical fields that name a column of the source layer (``None`` = not in the data).
COLUMN_FIELDS = ("road_id", "road_class", "speed", "lanes", "lane_width", "shoulder_width", "oneway", "aadt",
                 "surface_type", "begin_station")

#: One-way codes understood by every map (compared as upper-case text, integer-valued
#: numbers as integers): OpenStreetMap's ``oneway=*`` values and common DOT codes.
#: ``reversible`` / ``alternating`` (direction changes with time or by signal) are
#: modelled as two-way.
DEFAULT_ONEWAY_VALUES = {
    "N": "both", "NO": "both", "0": "both", "B": "both", "BOTH": "both", "FALSE": "both",
    "REVERSIBLE": "both", "ALTERNATING": "both",
    "Y": "forward", "YES": "forward", "1": "forward", "FT": "forward", "TRUE": "forward",
    "TF": "backward", "-1": "backward", "REVERSE": "backward",
}

#: Default attribute map: the schema of the embedded demo (``hydrorisk demo-data``),
#: which follows common US DOT roadway-inventory names.  A configuration overrides
#: any key (``--attribute-map FILE`` / ``--map field=COLUMN``); ``oneway_values`` is
#: merged value by value.  Keys:
#:
#: - ``road_id``, ``road_class``, ``speed``, ``lanes``, ``lane_width``,
#:   ``shoulder_width``, ``oneway``, ``aadt``, ``surface_type``: source column of each
#:   canonical field, or ``None`` when the data has no such column; what is unmapped,
#:   NULL or unreadable takes the defaults (:func:`resolve_network_options`).
#: - ``speed_units``: ``mph`` or ``kmh``: unit of speeds written as bare numbers (a
#:   value with its unit, ``"50 mph"``, ``"80 km/h"``, keeps its own).
#: - ``lanes_count``: ``total`` (lanes of both directions together; a two-way road
#:   with an odd total gives the extra lane to the digitised (+1) direction; one lane
#:   in total is shared) or ``per_direction`` (lanes in each direction of a two-way road).
#: - ``lane_width_units``, ``shoulder_width_units``: ``m`` or ``ft``.
#: - ``aadt_count``: ``total`` (both directions together, the usual AADT) or
#:   ``per_direction``.
#: - ``oneway_values``: value of the one-way column -> ``both`` (two-way), ``forward``
#:   (one-way in the digitised direction) or ``backward`` (one-way against it), merged
#:   over :data:`DEFAULT_ONEWAY_VALUES`.
#: - ``begin_station``: column of the route station (milepost) at the first vertex,
#:   in ``begin_station_units`` (``mi``, ``km``, ``m`` or ``ft``); unmapped by
#:   default (stations then start at 0 on every feature).  The demo's is
#:   ``BEGIN_POST`` in miles.
DEFAULT_ATTRIBUTE_MAP: dict = {
    "road_id": "ROADWAY_ID",
    "road_class": None,
    "speed": "SPEED_MPH",
    "speed_units": "mph",
    "lanes": "LANES",
    "lanes_count": "total",
    "lane_width": "LANE_WIDTH_FT",
    "lane_width_units": "ft",
    "shoulder_width": "SHLD_WIDTH_FT",
    "shoulder_width_units": "ft",
    "oneway": "ONEWAY",
    "oneway_values": dict(DEFAULT_ONEWAY_VALUES),
    "aadt": "AADT",
    "aadt_count": "total",
    "surface_type": "SURF_TYPE",
    "begin_station": None,
    "begin_station_units": "mi",
}

#: Attribute map of an OpenStreetMap extract (``.osm`` / ``.osm.pbf``), read with GDAL's
#: OSM driver: ``osm_id``, ``highway`` and the ``maxspeed``, ``lanes``, ``oneway``
#: tags (from ``other_tags``).  ``maxspeed`` without a unit is km/h and ``lanes`` counts
#: both directions (OSM wiki, Key:maxspeed, Key:lanes).
OSM_ATTRIBUTE_MAP: dict = {
    **{key: None for key in COLUMN_FIELDS},
    "road_id": "osm_id", "road_class": "highway", "speed": "maxspeed", "lanes": "lanes", "oneway": "oneway",
    "speed_units": "kmh", "lanes_count": "total", "lane_width_units": "m", "shoulder_width_units": "m",
    "aadt_count": "total", "begin_station_units": "mi", "oneway_values": dict(DEFAULT_ONEWAY_VALUES),
}

#: Attribute map of a pavement-polygon layer: nothing mapped unless the configuration
#: says so (polygon layers rarely carry traffic attributes; lanes then come from the
#: polygon's width, docs/network.md).  OpenStreetMap ``area:highway`` polygons map
#: ``road_class`` to that tag.
POLYGON_ATTRIBUTE_MAP: dict = {
    **{key: None for key in COLUMN_FIELDS},
    "speed_units": "kmh", "lanes_count": "total", "lane_width_units": "m", "shoulder_width_units": "m",
    "aadt_count": "total", "begin_station_units": "mi", "oneway_values": dict(DEFAULT_ONEWAY_VALUES),
}
OSM_POLYGON_ATTRIBUTE_MAP: dict = {**POLYGON_ATTRIBUTE_MAP, "road_id": "osm_way_id", "road_class": "area:highway"}

_CHOICES = {
    "speed_units": ("mph", "kmh"),
    "lanes_count": ("total", "per_direction"),
    "lane_width_units": ("m", "ft"),
    "shoulder_width_units": ("m", "ft"),
    "aadt_count": ("total", "per_direction"),
    "begin_station_units": ("mi", "km", "m", "ft"),
}
_UNIT_ALIASES = {"mile": "mi", "miles": "mi", "km/h": "kmh", "kph": "kmh", "mi/h": "mph", "feet": "ft", "foot": "ft",
                 "metre": "m", "meter": "m", "metres": "m", "meters": "m"}
_ONEWAY_CHOICES = ("both", "forward", "backward")
_NULL_WORDS = ("", "null", "none", "~")

#: Suffixes read with GDAL's OSM driver (OSM XML and PBF).
OSM_SUFFIXES = (".osm", ".pbf")

# --------------------------------------------------------------------------- defaults

#: Network-wide defaults (``network.defaults``) for what the data does not give:
#: speed 50 km/h (the urban limit of most countries, OSM wiki "Default speed limits"),
#: 2 lanes in total, 3.6 m lanes (12 ft, AASHTO Green Book for main roads),
#: 1.2 m paved shoulders (4 ft).
DEFAULT_NETWORK_DEFAULTS: dict = {"speed_kmh": 50.0, "lanes": 2, "lane_width_m": 3.6, "shoulder_width_m": 1.2}

#: Defaults per road class (``network.class_defaults``; keys compared case-insensitively
#: with the ``road_class`` column, here OSM ``highway=*`` values).  Speeds are the
#: context limits of the OSM wiki "Default speed limits" (motorway 130, trunk 110,
#: rural 90, urban 50 km/h, as used by OSRM's car profile) -- starting values to
#: replace with your country's.  ``oneway: forward``: OSM implies ``oneway=yes`` on
#: motorways and their links (each carriageway is its own way), Key:oneway.
DEFAULT_CLASS_DEFAULTS: dict = {
    "motorway": {"speed_kmh": 130.0, "lanes": 2, "oneway": "forward"},
    "motorway_link": {"lanes": 1, "oneway": "forward"},
    "trunk": {"speed_kmh": 110.0},
    "primary": {"speed_kmh": 90.0},
    "secondary": {"speed_kmh": 90.0},
    "tertiary": {"speed_kmh": 90.0},
    "unclassified": {"speed_kmh": 90.0},
    "residential": {"speed_kmh": 50.0},
    "living_street": {"speed_kmh": 20.0, "lanes": 1},
    "service": {"lanes": 1},
}

#: ``maxspeed`` zone codes (``network.speed_zones``), km/h or a text with its unit.  A
#: code ``CC:context`` is looked up whole, then by its context alone (``urban``,
#: ``rural``, ``trunk``, ``motorway``); ``CC:zoneNN`` / ``CC:zone:NN`` is NN km/h (NN mph
#: for GB, UK, US).  Values: OSM wiki "Default speed limits" as tabulated in OSRM's car
#: profile (profiles/car.lua), plus FI:rural 80 (Finland's general limit) and
#: ``none`` = 130 km/h (the German Autobahn advisory speed, for ``maxspeed=none``).
DEFAULT_SPEED_ZONES: dict = {
    "urban": 50.0, "rural": 90.0, "trunk": 110.0, "motorway": 130.0, "none": 130.0, "walk": 7.0,
    "AT:rural": 100.0, "AT:trunk": 100.0, "BE:motorway": 120.0, "CH:rural": 80.0, "CH:trunk": 100.0,
    "CH:motorway": 120.0, "DE:living_street": 7.0, "DE:rural": 100.0, "DK:rural": 80.0, "FI:rural": 80.0,
    "FR:rural": 80.0, "GB:nsl_single": "60 mph", "GB:nsl_dual": "70 mph", "GB:motorway": "70 mph",
    "NL:rural": 80.0, "NL:trunk": 100.0, "NO:rural": 80.0, "NO:motorway": 110.0, "PL:rural": 100.0,
    "PL:motorway": 140.0, "RU:urban": 60.0, "RU:motorway": 110.0,
}

#: OSM ``highway=*`` values kept as roads for motor traffic (``network.osm_highways``);
#: other ways (footway, cycleway, path, track, steps, construction, …) are dropped and counted.
DEFAULT_OSM_HIGHWAYS = ("motorway", "motorway_link", "trunk", "trunk_link", "primary", "primary_link", "secondary",
                        "secondary_link", "tertiary", "tertiary_link", "unclassified", "residential",
                        "living_street", "service", "road", "busway")

#: How a field with several values (``"40;50"``, OSM's separator) is read: ``higher``
#: (default: the conservative choice for a risk screen -- a faster speed lowers the
#: margin, more lanes lengthen the drainage path), ``lower`` or ``first``.
MULTIPLE_VALUE_RULES = ("higher", "lower", "first")

_CLASS_KEYS = ("speed_kmh", "lanes", "lane_width_m", "shoulder_width_m", "oneway")


@dataclass
class NetworkData:
    """Centrelines in canonical fields.

    Attributes
    ----------
    roads : geopandas.GeoDataFrame
        One row per single-part LineString, canonical columns (module docstring), in
        the working CRS.
    source : str
        Path of the source file (and layer).
    source_crs : str
        CRS of the source layer.
    attribute_map : dict
        The resolved attribute map that was applied.
    dropped : list of dict
        Geometries that were dropped: ``{"source_row", "road_id", "reason"}``.
    defaults_applied : dict
        Per attribute: column, how many features took a default and why (``null``,
        ``unparseable``, ``unmapped``), examples of unreadable values and the
        defaults used (``by_source``).
    filtered : dict
        Features left out by road class (OSM ``highway`` values not in
        ``osm_highways``): value -> count.
    """

    roads: object
    source: str
    source_crs: str
    attribute_map: dict
    dropped: list = field(default_factory=list)
    defaults_applied: dict = field(default_factory=dict)
    filtered: dict = field(default_factory=dict)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(west, south, east, north) of the centrelines in the working CRS."""
        return tuple(float(v) for v in self.roads.total_bounds)


@dataclass
class PavementPolygons:
    """Pavement polygons in canonical fields (:func:`read_pavement_polygons`).

    ``polygons`` has one row per single-part Polygon in the working CRS with the
    canonical attribute columns; ``lanes_total`` and ``lane_width_m`` are NaN where the
    layer gives none (they are then taken from the polygon's width when centrelines are
    derived, :func:`hydrorisk_gis.ops.centrelines.roads_from_polygons`).
    """

    polygons: object
    source: str
    source_crs: str
    attribute_map: dict
    options: dict
    dropped: list = field(default_factory=list)
    defaults_applied: dict = field(default_factory=dict)
    filtered: dict = field(default_factory=dict)


# --------------------------------------------------------------------------- maps and options


def is_osm(path) -> bool:
    """True for an OpenStreetMap file read with GDAL's OSM driver (``.osm``, ``.osm.pbf``)."""
    return str(path).lower().endswith(OSM_SUFFIXES)


def default_layer(path, *, polygons: bool = False) -> str | None:
    """Layer to read when none is given: ``lines`` / ``multipolygons`` of an OSM file, else None."""
    if is_osm(path):
        return "multipolygons" if polygons else "lines"
    return None


def _load_mapping(path, what: str) -> dict:
    import yaml

    path = Path(path)
    if not path.is_file():
        raise DataFileError(f"{what} '{path}' does not exist; give a JSON or YAML file")
    text = path.read_text(encoding="utf-8")
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"{what} '{path}' is not valid JSON/YAML ({str(exc).splitlines()[0]}); fix its syntax") from None
    return data


def load_attribute_map(path: str | os.PathLike) -> dict:
    """Read attribute-map overrides from a JSON or YAML file.

    The file holds a mapping with any keys of :data:`DEFAULT_ATTRIBUTE_MAP`, either
    at the top level or under ``attribute_map`` (or ``network: {attribute_map: …}``,
    so a workflow config section can be passed as it is).
    """
    data = _load_mapping(path, "attribute map")
    if isinstance(data, dict) and isinstance(data.get("network"), dict) and "attribute_map" in data["network"]:
        data = data["network"]["attribute_map"]
    elif isinstance(data, dict) and "attribute_map" in data:
        data = data["attribute_map"]
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"attribute map '{path}' must be a mapping of field: COLUMN, got {type(data).__name__}")
    return data


def load_network_options(path: str | os.PathLike) -> dict:
    """Read the ``network`` section of a workflow config (YAML/JSON) as options.

    Accepts the section itself or a whole config with a ``network:`` key.  Keys used:
    ``attribute_map``, ``defaults``, ``class_defaults``, ``speed_zones``,
    ``multiple_values``, ``osm_highways``; others (the stage's own options) are ignored.
    """
    data = _load_mapping(path, "network options")
    if isinstance(data, dict) and isinstance(data.get("network"), dict):
        data = data["network"]
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"network options '{path}' must be a mapping (the network section of a config)")
    return data


def parse_map_options(pairs) -> dict:
    """Turn ``["speed=SPD", "aadt=null"]`` (the ``--map`` options) into a dict.

    ``null`` / ``none`` / empty after ``=`` mean "not in the data".
    """
    out = {}
    for pair in pairs or ():
        if "=" not in pair:
            raise ConfigError(f"--map '{pair}' is not FIELD=COLUMN; write e.g. --map speed=SPEED_LIMIT")
        key, value = pair.split("=", 1)
        key, value = key.strip(), value.strip()
        out[key] = None if value.lower() in _NULL_WORDS else value
    return out


def resolve_attribute_map(*overrides: dict | None, source: str = "attribute map", base: dict | None = None) -> dict:
    """Merge overrides onto *base* (default :data:`DEFAULT_ATTRIBUTE_MAP`) and validate the result.

    Later overrides win.  ``oneway_values`` is merged value by value (keys
    upper-cased).  Unit aliases (``km/h``, ``feet``, …) are normalised.

    Raises
    ------
    ConfigError
        Unknown key, or a unit / count / one-way value outside its choices.
    """
    resolved = copy.deepcopy(DEFAULT_ATTRIBUTE_MAP if base is None else base)
    for override in overrides:
        if not override:
            continue
        for key, value in override.items():
            if key not in DEFAULT_ATTRIBUTE_MAP:
                raise ConfigError(
                    f"{source}: unknown key '{key}'; valid keys are {', '.join(DEFAULT_ATTRIBUTE_MAP)}"
                )
            if key == "oneway_values":
                if not isinstance(value, dict):
                    raise ConfigError(f"{source}: oneway_values must be a mapping VALUE: both|forward|backward, got {value!r}")
                for code, meaning in value.items():
                    resolved["oneway_values"][_code_text(code)] = meaning
            elif isinstance(value, str) and value.strip().lower() in _NULL_WORDS:
                resolved[key] = None
            else:
                resolved[key] = value
    for key, choices in _CHOICES.items():
        value = resolved[key]
        value = _UNIT_ALIASES.get(str(value).lower(), str(value).lower()) if value is not None else None
        if value not in choices:
            raise ConfigError(f"{source}: {key} is {resolved[key]!r}; use one of {', '.join(choices)}")
        resolved[key] = value
    for key in COLUMN_FIELDS:
        if resolved[key] is not None and not isinstance(resolved[key], str):
            raise ConfigError(f"{source}: {key} must name a column (text) or be null, got {resolved[key]!r}")
    for code, meaning in resolved["oneway_values"].items():
        if meaning not in _ONEWAY_CHOICES:
            raise ConfigError(
                f"{source}: oneway_values['{code}'] is {meaning!r}; use one of {', '.join(_ONEWAY_CHOICES)}"
            )
    return resolved


def _class_key(value) -> str:
    """Road-class text for look-ups: stripped, case-folded, integer-valued numbers as ints."""
    return _code_text(value).casefold()


def resolve_network_options(overrides: dict | None = None, *, source: str = "network options") -> dict:
    """Defaults, per-class defaults, speed-zone table and rules, validated.

    Parameters
    ----------
    overrides : dict, optional
        Any of ``defaults`` ({speed_kmh, lanes, lane_width_m, shoulder_width_m},
        merged key by key over :data:`DEFAULT_NETWORK_DEFAULTS`), ``class_defaults``
        (class -> {speed_kmh, lanes, lane_width_m, shoulder_width_m, oneway}; replaces
        :data:`DEFAULT_CLASS_DEFAULTS` when given), ``speed_zones`` (code -> km/h or
        "NN mph"; merged over :data:`DEFAULT_SPEED_ZONES`), ``multiple_values``
        (:data:`MULTIPLE_VALUE_RULES`), ``osm_highways`` (list).  Other keys are ignored.

    Returns
    -------
    dict with ``defaults``, ``class_defaults`` (keys case-folded), ``speed_zones``
    (case-folded code -> km/h), ``multiple_values``, ``osm_highways`` (tuple).
    """
    overrides = dict(overrides or {})
    defaults = dict(DEFAULT_NETWORK_DEFAULTS)
    given = overrides.get("defaults") or {}
    if not isinstance(given, dict):
        raise ConfigError(f"{source}: defaults must be a mapping {{speed_kmh, lanes, lane_width_m, shoulder_width_m}}")
    for key, value in given.items():
        if key not in defaults:
            raise ConfigError(f"{source}: defaults.{key} is not a key; use {', '.join(defaults)}")
        if value is not None:
            defaults[key] = value
    _check_default_values(defaults, f"{source}: defaults")
    defaults["lanes"] = int(defaults["lanes"])

    classes_in = overrides.get("class_defaults")
    classes_in = DEFAULT_CLASS_DEFAULTS if classes_in is None else classes_in
    if not isinstance(classes_in, dict):
        raise ConfigError(f"{source}: class_defaults must be a mapping CLASS: {{speed_kmh, lanes, ...}}")
    classes = {}
    for name, values in classes_in.items():
        values = dict(values or {})
        unknown = set(values) - set(_CLASS_KEYS)
        if unknown:
            raise ConfigError(f"{source}: class_defaults.{name} has unknown key(s) {', '.join(sorted(unknown))}; "
                              f"use {', '.join(_CLASS_KEYS)}")
        values = {k: v for k, v in values.items() if v is not None}
        _check_default_values(values, f"{source}: class_defaults.{name}")
        if "lanes" in values:
            values["lanes"] = int(values["lanes"])
        classes[_class_key(name)] = values

    zones_in = dict(DEFAULT_SPEED_ZONES)
    extra = overrides.get("speed_zones") or {}
    if not isinstance(extra, dict):
        raise ConfigError(f"{source}: speed_zones must be a mapping CODE: km/h (e.g. 'FI:urban': 50)")
    zones_in.update(extra)
    zones = {}
    for code, value in zones_in.items():
        kmh = _speed_token_kmh(str(value) if not isinstance(value, (int, float)) else value, default_units="kmh")
        if kmh is None or not kmh > 0:
            raise ConfigError(f"{source}: speed_zones['{code}'] is {value!r}; give km/h (a number) or e.g. '60 mph'")
        zones[str(code).strip().casefold()] = float(kmh)

    rule = overrides.get("multiple_values") or "higher"
    if rule not in MULTIPLE_VALUE_RULES:
        raise ConfigError(f"{source}: multiple_values is {rule!r}; use one of {', '.join(MULTIPLE_VALUE_RULES)}")
    highways = overrides.get("osm_highways")
    highways = DEFAULT_OSM_HIGHWAYS if highways is None else tuple(str(h) for h in highways)
    return {"defaults": defaults, "class_defaults": classes, "speed_zones": zones, "multiple_values": rule,
            "osm_highways": tuple(highways)}


def _check_default_values(values: dict, where: str) -> None:
    checks = {"speed_kmh": lambda v: v > 0, "lanes": lambda v: v >= 1 and float(v).is_integer(),
              "lane_width_m": lambda v: v > 0, "shoulder_width_m": lambda v: v >= 0}
    for key, ok in checks.items():
        if key in values:
            value = values[key]
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not ok(value):
                raise ConfigError(f"{where}.{key} is {value!r}; give a number "
                                  + {"speed_kmh": "> 0 (km/h)", "lanes": ">= 1 (whole)", "lane_width_m": "> 0 (m)",
                                     "shoulder_width_m": ">= 0 (m)"}[key])
    if "oneway" in values and values["oneway"] not in _ONEWAY_CHOICES:
        raise ConfigError(f"{where}.oneway is {values['oneway']!r}; use one of {', '.join(_ONEWAY_CHOICES)}")


def _code_text(value) -> str:
    """Canonical text of a one-way code: upper-case, integer-valued numbers as ints."""
    if isinstance(value, (bool, np.bool_)):
        return "TRUE" if value else "FALSE"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)) and math.isfinite(value) and float(value).is_integer():
        return str(int(value))
    text = str(value).strip().upper()
    try:
        number = float(text)
    except ValueError:
        return text
    return str(int(number)) if math.isfinite(number) and number.is_integer() else text


# --------------------------------------------------------------------------- value parsing

_SPEED_RE = re.compile(r"^\s*(\d+(?:[.,]\d+)?)\s*(km/h|kmh|kph|mph|mi/h|knots|kn)?\s*$", re.IGNORECASE)
_ZONE_NUMBER_RE = re.compile(r"^([a-z]{2})(?:-[a-z0-9]+)?:zone:?(\d+)$", re.IGNORECASE)
_UNIT_KMH = {"km/h": 1.0, "kmh": 1.0, "kph": 1.0, "mph": KM_PER_MILE, "mi/h": KM_PER_MILE, "knots": KM_PER_NMI,
             "kn": KM_PER_NMI}
_MPH_COUNTRIES = ("gb", "uk", "us")


def _is_null(value) -> bool:
    if value is None:
        return True
    if isinstance(value, str):
        return value.strip().lower() in _NULL_WORDS
    try:
        return bool(np.isnan(value))
    except (TypeError, ValueError):
        return False


def _speed_token_kmh(token, *, default_units: str, zones: dict | None = None) -> float | None:
    """One speed value in km/h: a number (in *default_units*), ``"NN unit"``, or a zone code."""
    if isinstance(token, (bool, np.bool_)):
        return None
    if isinstance(token, (int, float, np.integer, np.floating)):
        value = float(token)
        if not math.isfinite(value):
            return None
        return value * (KM_PER_MILE if default_units == "mph" else 1.0)
    text = str(token).strip()
    match = _SPEED_RE.match(text)
    if match:
        value = float(match.group(1).replace(",", "."))
        unit = (match.group(2) or "").lower()
        factor = _UNIT_KMH[unit] if unit else (KM_PER_MILE if default_units == "mph" else 1.0)
        return value * factor
    if zones is None:
        return None
    key = text.casefold()
    if key in zones:
        return zones[key]
    match = _ZONE_NUMBER_RE.match(text)
    if match:
        value = float(match.group(2))
        return value * (KM_PER_MILE if match.group(1).casefold() in _MPH_COUNTRIES else 1.0)
    if ":" in key:
        context = key.rsplit(":", 1)[1]
        if context in zones:
            return zones[context]
    return None


def _pick(values: list[float], rule: str) -> float:
    if rule == "higher":
        return max(values)
    if rule == "lower":
        return min(values)
    return values[0]


def parse_speed_kmh(value, *, units: str = "kmh", zones: dict | None = None, rule: str = "higher") -> float | None:
    """A speed attribute as km/h, or None when it is NULL or cannot be read.

    Reads a number (in *units*: ``kmh`` or ``mph``), a number with its unit
    (``"50 mph"``, ``"80 km/h"``, ``"80kph"``, ``"10 knots"``), a zone code looked up
    in *zones* (``"FI:urban"``, ``"DE:zone30"``; see :data:`DEFAULT_SPEED_ZONES`),
    or several of these separated by ``;`` (``"40;50"``), combined by *rule*
    (``higher``, ``lower``, ``first``; parts that cannot be read are skipped).  A
    value ≤ 0 is unreadable.  Unit factors are exact (1 mi = 1.609344 km,
    1 nmi = 1.852 km).
    """
    if _is_null(value):
        return None
    if isinstance(value, str) and ";" in value:
        parts = [_speed_token_kmh(p, default_units=units, zones=zones) for p in value.split(";") if p.strip()]
    else:
        parts = [_speed_token_kmh(value, default_units=units, zones=zones)]
    parts = [p for p in parts if p is not None and p > 0]
    return _pick(parts, rule) if parts else None


def parse_lanes(value, *, rule: str = "higher") -> int | None:
    """A lane count, or None when NULL or unreadable (not a whole number ≥ 1).

    Several values separated by ``;`` (``"2;3"``) are combined by *rule*.
    """
    if _is_null(value):
        return None
    if isinstance(value, (bool, np.bool_)):
        return None
    tokens = value.split(";") if isinstance(value, str) else [value]
    numbers = [int(n) for n in map(_parse_number, tokens) if n is not None and n >= 1 and n.is_integer()]
    return int(_pick(numbers, rule)) if numbers else None


def _parse_number(value) -> float | None:
    if _is_null(value) or isinstance(value, (bool, np.bool_)):
        return None
    try:
        number = float(str(value).strip().replace(",", ".")) if isinstance(value, str) else float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


_HSTORE_RE = re.compile(r'"((?:[^"\\]|\\.)*)"=>"((?:[^"\\]|\\.)*)"')


def parse_osm_tags(text) -> dict:
    """The ``other_tags`` field of GDAL's OSM driver (hstore text) as a dict."""
    if _is_null(text):
        return {}
    unescape = lambda s: s.replace('\\"', '"').replace("\\\\", "\\")  # noqa: E731
    return {unescape(k): unescape(v) for k, v in _HSTORE_RE.findall(str(text))}


# --------------------------------------------------------------------------- reading


def _choose_layer(path: Path, layer: str | None, *, what: str = "network", want: str = "LINE") -> str | None:
    import pyogrio

    try:
        layers = pyogrio.list_layers(path)
    except Exception as exc:  # pyogrio raises DataSourceError and friends
        raise DataFileError(f"{what} '{path}' is not a vector file OGR can read ({exc}); "
                            "give a GeoPackage, Shapefile, GeoJSON or OpenStreetMap file") from None
    names = [str(row[0]) for row in layers]
    if layer is not None:
        if layer not in names:
            raise ConfigError(f"{what} '{path}' has no layer '{layer}'; its layers are {', '.join(names) or '(none)'}")
        return layer
    if len(names) == 1:
        return names[0]
    if not names:
        raise DataFileError(f"{what} '{path}' has no layers")
    typed = [str(row[0]) for row in layers if row[1] and want in str(row[1]).upper()]
    if len(typed) == 1:
        return typed[0]
    raise ConfigError(f"{what} '{path}' has {len(names)} layers ({', '.join(names)}); choose one with --layer NAME")


def _find_column(columns, name: str, *, key: str, where: str, what: str = "network") -> str:
    if name in columns:
        return name
    folded = [c for c in columns if c.lower() == name.lower()]
    if len(folded) == 1:
        return folded[0]
    raise ConfigError(
        f"{what} {where}: column '{name}' (mapped to {key}) does not exist; the columns are "
        f"{', '.join(columns)}; map it with --map {key}=COLUMN (or --map {key}=null if the data has none)"
    )


class _osm_area_config:
    """GDAL's own ``osmconf.ini`` with ``area:highway`` added to ``closed_ways_are_polygons``.

    GDAL's OSM driver turns a closed way into a polygon only for the keys that list
    names; carriageway areas (``area:highway=*``, OSM wiki Key:area:highway) are not
    among them.  Yields the path of the amended copy (in a temporary folder), or None
    when GDAL's data folder cannot be found (the driver's defaults are used then).
    """

    def __enter__(self):
        import tempfile

        import pyogrio

        source = None
        for folder in (pyogrio.get_gdal_data_path(), os.environ.get("GDAL_DATA")):
            if folder and (Path(folder) / "osmconf.ini").is_file():
                source = Path(folder) / "osmconf.ini"
                break
        if source is None:
            log.warning("GDAL's osmconf.ini was not found; closed ways tagged area:highway may not be read as polygons")
            self._tmp = None
            return None
        self._tmp = tempfile.TemporaryDirectory(prefix="hydrorisk-osmconf-")
        text = source.read_text(encoding="utf-8")
        text = re.sub(r"^(closed_ways_are_polygons=.*)$", lambda m: m.group(1).rstrip() + ",area:highway", text,
                      count=1, flags=re.M)
        target = Path(self._tmp.name) / "osmconf.ini"
        target.write_text(text, encoding="utf-8")
        return str(target)

    def __exit__(self, *exc):
        if self._tmp is not None:
            self._tmp.cleanup()
        return False


def _read_frame(path: Path, layer: str | None, *, what: str, polygons: bool, tag_keys=()):
    """Read one layer (OSM: with the wanted tags of ``other_tags`` as columns).

    Returns (frame, layer name, where-text for messages).
    """
    import pyogrio

    if not path.exists():
        raise DataFileError(f"{what} '{path}' does not exist; check the path")
    osm = is_osm(path)
    layer_name = _choose_layer(path, layer or default_layer(path, polygons=polygons), what=what,
                               want="POLYGON" if polygons else "LINE")
    where = f"'{path}'" + (f" layer '{layer_name}'" if layer_name and (path.suffix.lower() == ".gpkg" or osm) else "")
    try:
        if osm and polygons:
            with _osm_area_config() as config_file:
                frame = pyogrio.read_dataframe(path, layer=layer_name,
                                               **({"CONFIG_FILE": config_file} if config_file else {}))
        else:
            frame = pyogrio.read_dataframe(path, layer=layer_name)
    except Exception as exc:
        raise DataFileError(f"{what} {where} cannot be read ({exc})") from None
    if frame.crs is None:
        raise CRSError(f"{what} {where} has no CRS; assign one (ogr2ogr -a_srs EPSG:XXXX out.gpkg in.gpkg) "
                       "or add a .prj beside a Shapefile")
    if osm and "other_tags" in frame.columns:
        tags = [parse_osm_tags(t) for t in frame["other_tags"]]
        for key in tag_keys:
            if key and key not in frame.columns:
                frame[key] = [t.get(key) for t in tags]
    return frame.reset_index(drop=True), layer_name, where


def _record(report: dict, attr: str, column, *, null=0, unparseable=0, unmapped=0, examples=(), by_source=None):
    entry = report.setdefault(attr, {"column": column, "defaulted": 0, "null": 0, "unparseable": 0, "unmapped": 0,
                                     "examples": [], "by_source": {}})
    entry["null"] += int(null)
    entry["unparseable"] += int(unparseable)
    entry["unmapped"] += int(unmapped)
    entry["defaulted"] = entry["null"] + entry["unparseable"] + entry["unmapped"]
    for e in examples:
        if len(entry["examples"]) < 5 and e not in entry["examples"]:
            entry["examples"].append(e)
    for k, v in (by_source or {}).items():
        entry["by_source"][k] = entry["by_source"].get(k, 0) + int(v)


def _log_defaults(report: dict, n: int, where: str, what: str) -> None:
    for attr, entry in report.items():
        if not entry["defaulted"]:
            continue
        reasons = []
        if entry["unmapped"]:
            reasons.append("no column mapped")
        if entry["null"]:
            reasons.append(f"{entry['null']} NULL")
        if entry["unparseable"]:
            shown = ", ".join(repr(e) for e in entry["examples"])
            reasons.append(f"{entry['unparseable']} unreadable (e.g. {shown})")
        sources = ", ".join(f"{k} ({v})" for k, v in entry["by_source"].items())
        quiet = entry["unmapped"] and not (entry["null"] or entry["unparseable"]) and attr not in ("speed", "lanes")
        (log.info if quiet else log.warning)(
            "%s %s: %s: %d of %d feature(s) took a default (%s): %s", what, where, attr, entry["defaulted"], n,
            "; ".join(reasons), sources)


def _parse_unique(values, parse):
    """Parse each distinct value once: (parsed object array, NULL mask, unreadable mask, examples)."""
    import pandas as pd

    n = len(values)
    codes, uniques = pd.factorize(pd.Series(values, dtype=object), use_na_sentinel=True)
    parsed_u = np.empty(len(uniques), dtype=object)
    null_u = np.zeros(len(uniques), dtype=bool)
    for k, value in enumerate(uniques):
        if _is_null(value):
            null_u[k] = True
            parsed_u[k] = None
        else:
            parsed_u[k] = parse(value)
    parsed = np.full(n, None, dtype=object)
    null = codes < 0
    known = ~null
    parsed[known] = parsed_u[codes[known]]
    null[known] = null_u[codes[known]]
    bad = ~null & np.array([p is None for p in parsed], dtype=bool)
    examples = [str(uniques[k]) for k in range(len(uniques)) if not null_u[k] and parsed_u[k] is None][:5]
    return parsed, null, bad, examples


def _canonical_attributes(frame, amap: dict, options: dict, where: str, *, what: str = "network",
                          lanes_from_width: bool = False) -> tuple[dict, dict]:
    """Map the source columns onto canonical per-feature arrays, filling defaults.

    With *lanes_from_width* (polygons), lanes and lane widths the data does not give
    stay NaN (they come from the polygon's width later) instead of taking defaults.
    Returns (arrays, defaults report).
    """
    import pandas as pd

    n = len(frame)
    rows = np.arange(n)
    columns = [c for c in frame.columns if c != frame.geometry.name]
    col = {key: _find_column(columns, amap[key], key=key, where=where, what=what)
           for key in COLUMN_FIELDS if amap[key] is not None}
    values = {key: frame[name].to_numpy(dtype=object) for key, name in col.items()}
    report: dict = {}
    defaults = options["defaults"]
    rule = options["multiple_values"]

    def text(v):
        return v.strip() if isinstance(v, str) else _code_text(v)

    # road id and class
    if "road_id" in col:
        ids, null, _, _ = _parse_unique(values["road_id"], text)
        road_id = np.where(null, np.array([f"row{r}" for r in rows], dtype=object), ids)
    else:
        road_id = np.array([f"row{r}" for r in rows], dtype=object)
    if "road_class" in col:
        classes, null, _, _ = _parse_unique(values["road_class"], text)
        road_class = np.where(null, "", classes).astype(object)
    else:
        road_class = np.full(n, "", dtype=object)
    class_idx, class_names = pd.factorize(pd.Series(road_class, dtype=object))
    class_tables = [options["class_defaults"].get(_class_key(c), {}) if c else {} for c in class_names]

    def class_value(key):
        """Per feature, its class's default of *key* (None where the class has none)."""
        per_class = np.array([t.get(key) for t in class_tables] + [None], dtype=object)
        return per_class[np.where(class_idx >= 0, class_idx, len(class_tables))]

    def fill(key, got, need, *, network_default=True):
        """Fill rows where *need*: the class default of *key*, else (if allowed) the network-wide one."""
        by_class = class_value(key)
        from_class = need & np.array([v is not None for v in by_class], dtype=bool)
        got[from_class] = by_class[from_class].astype(float) if got.dtype != object else by_class[from_class]
        by_source = {}
        for c in np.unique(class_idx[from_class]):
            count = int((from_class & (class_idx == c)).sum())
            by_source[f"class_defaults.{class_names[c]}.{key} = {class_tables[c][key]}"] = count
        rest = need & ~from_class
        if network_default and rest.any():
            got[rest] = defaults[key]
            by_source[f"defaults.{key} = {defaults[key]}"] = int(rest.sum())
        return by_source, rest

    # one-way: NULL -> class default (e.g. motorways) / roundabout (OSM) / two-way
    if "oneway" in col:
        parsed, null, bad, unknown = _parse_unique(values["oneway"],
                                                   lambda v: amap["oneway_values"].get(_code_text(v)))
        oneway = np.where(null | bad, "both", parsed).astype(object)
    else:
        oneway = np.full(n, "both", dtype=object)
        null, bad, unknown = np.ones(n, dtype=bool), np.zeros(n, dtype=bool), []
    need = null | bad
    by_source, rest = fill("oneway", oneway, need, network_default=False)
    if "junction" in frame.columns:
        round_about = rest & np.array([str(j).lower() in ("roundabout", "circular")
                                       for j in frame["junction"].to_numpy(dtype=object)], dtype=bool)
        oneway[round_about] = "forward"
        if round_about.any():
            by_source["junction=roundabout implies forward"] = int(round_about.sum())
        rest &= ~round_about
    oneway[rest] = "both"
    if rest.any():
        by_source["two-way"] = int(rest.sum())
    if "oneway" in col:
        _record(report, "oneway", col["oneway"], null=null.sum(), unparseable=bad.sum(), examples=unknown,
                by_source=by_source)
    else:
        _record(report, "oneway", None, unmapped=n, by_source=by_source)

    def number_column(key, parse):
        """(float array with NaN where missing, need mask, counts for the report)."""
        out = np.full(n, np.nan)
        if key in col:
            parsed, null, bad, examples = _parse_unique(values[key], parse)
            ok = ~(null | bad)
            out[ok] = parsed[ok].astype(float)
            return out, null | bad, {"null": null.sum(), "unparseable": bad.sum(), "examples": examples}
        return out, np.ones(n, dtype=bool), {"unmapped": n}

    # speed
    speed_kmh, need, counts = number_column(
        "speed", lambda v: parse_speed_kmh(v, units=amap["speed_units"], zones=options["speed_zones"], rule=rule))
    sources, _ = fill("speed_kmh", speed_kmh, need)
    _record(report, "speed", col.get("speed"), by_source=sources, **counts)

    # lanes (a count of the feature, in lanes_count units)
    lanes, need, counts = number_column("lanes", lambda v: parse_lanes(v, rule=rule))
    sources, _ = fill("lanes", lanes, need, network_default=not lanes_from_width)
    if lanes_from_width:
        left = int(np.isnan(lanes[need]).sum())
        if left:
            sources["from the polygon's width"] = left
    elif amap["lanes_count"] == "per_direction":  # defaults are totals: halve them on two-way roads
        halve = need & (oneway == "both")
        lanes[halve] = np.maximum(np.floor(lanes[halve] / 2), 1)
    _record(report, "lanes", col.get("lanes"), by_source=sources, **counts)

    # widths
    def width(key, default_key, units_key, *, allow_zero):
        factor = M_PER_FT if amap[units_key] == "ft" else 1.0

        def parse(v):
            number = _parse_number(v)
            return None if number is None or not (number >= 0 if allow_zero else number > 0) else number * factor

        out, need, counts = number_column(key, parse)
        sources, _ = fill(default_key, out, need, network_default=not (lanes_from_width and key == "lane_width"))
        if lanes_from_width and key == "lane_width":
            left = int(np.isnan(out[need]).sum())
            if left:
                sources["from the polygon's width"] = left
        _record(report, key, col.get(key), by_source=sources, **counts)
        return out

    lane_width_m = width("lane_width", "lane_width_m", "lane_width_units", allow_zero=False)
    shoulder_width_m = width("shoulder_width", "shoulder_width_m", "shoulder_width_units", allow_zero=True)

    # traffic: unknown stays NaN (no default for AADT)
    aadt, need, counts = number_column("aadt", lambda v: (lambda x: None if x is None or x < 0 else x)(_parse_number(v)))
    if amap["aadt_count"] == "per_direction":
        aadt = np.where(oneway == "both", 2.0 * aadt, aadt)
    _record(report, "aadt", col.get("aadt"), by_source={"unknown (NaN)": int(need.sum())} if need.any() else {},
            **counts)

    if "surface_type" in col:
        parsed, null, _, _ = _parse_unique(values["surface_type"], lambda v: str(v).strip().upper())
        surface_type = np.where(null, "UNKNOWN", parsed).astype(object)
        _record(report, "surface_type", col["surface_type"], null=null.sum(),
                by_source={"UNKNOWN": int(null.sum())} if null.any() else {})
    else:
        surface_type = np.full(n, "UNKNOWN", dtype=object)
        _record(report, "surface_type", None, unmapped=n, by_source={"UNKNOWN": n})

    station_start_m = np.zeros(n)
    if "begin_station" in col:
        factor = {"mi": KM_PER_MILE * 1000.0, "km": 1000.0, "m": 1.0, "ft": M_PER_FT}[amap["begin_station_units"]]
        station, need, counts = number_column("begin_station", _parse_number)
        station_start_m = np.where(need, 0.0, station * factor)
        _record(report, "begin_station", col["begin_station"], by_source={"0": int(need.sum())} if need.any() else {},
                **counts)

    arrays = {"road_id": road_id, "source_row": rows, "road_class": road_class, "speed_kmh": speed_kmh,
              "lanes": lanes, "oneway": oneway, "lane_width_m": lane_width_m, "shoulder_width_m": shoulder_width_m,
              "aadt": aadt, "surface_type": surface_type, "station_start_m": station_start_m}
    return arrays, report


def split_lanes(lanes, oneway, *, lanes_count: str = "total"):
    """Lanes per direction from a lane count and the one-way state.

    Parameters
    ----------
    lanes : array of int
        Lanes of each feature in *lanes_count* units (``total`` or ``per_direction``).
    oneway : array of {"both", "forward", "backward"}

    Returns
    -------
    (lanes_forward, lanes_backward, shared_lane) arrays.  ``total``: a two-way road's
    odd total gives the extra lane to the digitised (+1) direction; a total of 1 is one
    lane shared by both directions (1 and 1, ``shared_lane`` True).
    """
    lanes = np.asarray(lanes, dtype=int)
    oneway = np.asarray(oneway, dtype=object)
    n = lanes.size
    forward = np.zeros(n, dtype=int)
    backward = np.zeros(n, dtype=int)
    two_way = oneway == "both"
    shared = np.zeros(n, dtype=bool)
    if lanes_count == "total":
        shared = two_way & (lanes == 1)
        forward[two_way] = np.maximum((lanes[two_way] + 1) // 2, 1)
        backward[two_way] = np.maximum(lanes[two_way] // 2, 1)
    else:
        forward[two_way] = lanes[two_way]
        backward[two_way] = lanes[two_way]
    forward[oneway == "forward"] = lanes[oneway == "forward"]
    backward[oneway == "backward"] = lanes[oneway == "backward"]
    return forward, backward, shared


def _first_rows(mask, rows, limit=5) -> str:
    idx = np.flatnonzero(mask)
    shown = ", ".join(str(rows[i]) for i in idx[:limit])
    return shown + (f" (and {idx.size - limit} more)" if idx.size > limit else "")


def _filter_osm(frame, options: dict, *, class_column: str | None):
    """Keep OSM ways whose class is a motor road; returns (frame, {class: dropped count})."""
    if class_column is None or class_column not in frame.columns:
        return frame, {}
    keep_classes = {h.casefold() for h in options["osm_highways"]}
    classes = frame[class_column].to_numpy(dtype=object)
    keep = np.array([not _is_null(c) and str(c).casefold() in keep_classes for c in classes])
    dropped: dict = {}
    for c in classes[~keep]:
        key = "(none)" if _is_null(c) else str(c)
        dropped[key] = dropped.get(key, 0) + 1
    return frame[keep].reset_index(drop=True), dropped


def check_network_columns(path: str | os.PathLike | None, *, layer: str | None = None,
                          attribute_map: dict | None = None, config_key: str | None = None) -> str | None:
    """Check, without reading the features, that *path* opens and has every mapped column.

    Meant for the workflow's start, so a wrong ``network.attribute_map`` stops the
    run before any job.  Column names match case-insensitively, as in
    :func:`read_network`.  An OpenStreetMap file is checked for its ``lines`` layer
    only (its tags are not columns).  ``None`` (no centrelines: pavement polygons
    only) is accepted and returns None.

    Parameters
    ----------
    path : path-like or None
        Vector file of the centrelines.
    layer : str, optional
        Layer name (needed when the file has several line layers).
    attribute_map : dict, optional
        Overrides of :data:`DEFAULT_ATTRIBUTE_MAP`.
    config_key : str, optional
        Config key of the attribute map (e.g. ``network.attribute_map``); the
        message then says which key to set instead of the ``--map`` option.

    Returns
    -------
    str or None
        The layer checked.

    Raises
    ------
    DataFileError, ConfigError
        As :func:`read_network` for a missing file, a bad layer or a missing column.
    """
    import pyogrio

    if path is None:
        return None
    path = Path(path)
    if not path.exists():
        raise DataFileError(f"network '{path}' does not exist; check the path")
    source = f"config key {config_key}" if config_key else "attribute map"
    osm = is_osm(path)
    amap = resolve_attribute_map(attribute_map, source=source, base=OSM_ATTRIBUTE_MAP if osm else None)
    layer = _choose_layer(path, layer or default_layer(path))
    if osm:
        return layer
    columns = [str(c) for c in pyogrio.read_info(path, layer=layer)["fields"]]
    where = f"'{path}' layer '{layer}'"
    for key in COLUMN_FIELDS:
        name = amap.get(key)
        if name is None:
            continue
        try:
            _find_column(columns, name, key=key, where=where)
        except ConfigError:
            if not config_key:
                raise
            raise ConfigError(
                f"network {where}: column '{name}' (config key {config_key}.{key}) does not exist; the columns "
                f"are {', '.join(columns)}; set {config_key}.{key} to one of them, or null if the data has none"
            ) from None
    return layer


def check_pavement_polygons(path: str | os.PathLike | None, *, layer: str | None = None,
                            config_key: str = "inputs.pavement_polygons") -> str | None:
    """Check that a pavement-polygon file exists and has a polygon layer; returns the layer."""
    import pyogrio

    if path is None:
        return None
    path = Path(path)
    if not path.exists():
        raise DataFileError(f"config key {config_key}: '{path}' does not exist; fix the path")
    layer = _choose_layer(path, layer or default_layer(path, polygons=True), what="pavement polygons",
                          want="POLYGON")
    kind = str(pyogrio.read_info(path, layer=layer).get("geometry_type") or "")
    if "POLYGON" not in kind.upper() and kind.upper() not in ("UNKNOWN", "GEOMETRY", ""):
        raise ConfigError(f"pavement polygons '{path}' layer '{layer}' holds {kind} geometries, not polygons; "
                          f"give the carriageway polygons (or set {config_key}_layer)")
    return layer


def read_network(path: str | os.PathLike, *, working_crs, layer: str | None = None,
                 attribute_map: dict | None = None, speed_units: str | None = None, options: dict | None = None,
                 default_lane_width_m: float | None = None, default_shoulder_width_m: float | None = None,
                 default_lanes_total: int | None = None) -> NetworkData:
    """Read road centrelines and map their attributes onto the canonical fields.

    Parameters
    ----------
    path : path-like
        GeoPackage, Shapefile, GeoJSON, any vector file pyogrio reads, or an
        OpenStreetMap extract (``.osm``, ``.osm.pbf``; layer ``lines``, ways filtered by
        ``osm_highways``, base map :data:`OSM_ATTRIBUTE_MAP`).
    working_crs : CRS-like
        Projected CRS in metres the geometries are reprojected to (the surface grid's).
    layer : str, optional
        Layer name; needed when the file has several line layers.
    attribute_map : dict, optional
        Overrides of the base attribute map (already merged ones are fine).
    speed_units : {"mph", "kmh"}, optional
        Overrides ``speed_units`` of the map.
    options : dict, optional
        Overrides of the defaults and tables (:func:`resolve_network_options`).
    default_lane_width_m, default_shoulder_width_m, default_lanes_total : optional
        Override ``defaults.lane_width_m`` / ``shoulder_width_m`` / ``lanes``.

    Returns
    -------
    NetworkData

    Raises
    ------
    DataFileError
        Missing or unreadable file.
    CRSError
        The layer has no CRS.
    ConfigError
        A mapped column is missing (message lists the existing columns), or no usable
        line remains.  NULL or unreadable values are not errors: they take the
        defaults, counted in ``defaults_applied`` and logged.
    """
    import geopandas as gpd
    import pandas as pd
    import shapely

    path = Path(path)
    osm = is_osm(path)
    amap = _map_with(attribute_map, speed_units, base=OSM_ATTRIBUTE_MAP if osm else None)
    opts = _options_with(options, default_lane_width_m, default_shoulder_width_m, default_lanes_total)
    frame, layer_name, where = _read_frame(path, layer, what="network", polygons=False, tag_keys=_tag_keys(amap))
    if osm and amap["speed_units"] == "mph":
        log.warning("network %s: speed_units is mph, but OpenStreetMap's bare maxspeed numbers are km/h; "
                    "set network.speed_units to null unless these data really hold mph", where)
    filtered = {}
    if osm:
        frame, filtered = _filter_osm(frame, opts, class_column=amap["road_class"])
        if filtered:
            log.info("network %s: left out %d way(s) that are not motor roads (%s)", where, sum(filtered.values()),
                     ", ".join(f"{k} {v}" for k, v in sorted(filtered.items(), key=lambda kv: -kv[1])[:8]))
    if len(frame) == 0:
        raise ConfigError(f"network {where} has no features" + (" with a road highway=* class" if osm else ""))
    n = len(frame)
    arrays, report = _canonical_attributes(frame, amap, opts, where)
    lanes = arrays.pop("lanes").astype(int)
    lanes_forward, lanes_backward, shared = split_lanes(lanes, arrays["oneway"], lanes_count=amap["lanes_count"])
    odd = (arrays["oneway"] == "both") & (lanes % 2 == 1) & (lanes > 1) & (amap["lanes_count"] == "total")
    if odd.any():
        log.warning("network %s: %d two-way feature(s) have an odd lane total; the extra lane is assigned to the "
                    "digitised (+1) direction (rows %s)", where, int(odd.sum()), _first_rows(odd, arrays["source_row"]))
    if shared.any():
        log.info("network %s: %d two-way feature(s) have one lane in total: one lane shared by both directions, "
                 "each keeping to its half (rows %s)", where, int(shared.sum()), _first_rows(shared, arrays["source_row"]))
    _log_defaults(report, n, where, "network")
    table = pd.DataFrame({
        "road_id": pd.Series(arrays["road_id"], dtype=object), "source_row": arrays["source_row"],
        "road_class": pd.Series(arrays["road_class"], dtype=object), "speed_kmh": arrays["speed_kmh"],
        "lanes_forward": lanes_forward, "lanes_backward": lanes_backward, "shared_lane": shared,
        "lane_width_m": arrays["lane_width_m"], "shoulder_width_m": arrays["shoulder_width_m"],
        "aadt": arrays["aadt"], "surface_type": pd.Series(arrays["surface_type"], dtype=object),
        "oneway": pd.Series(arrays["oneway"], dtype=object), "station_start_m": arrays["station_start_m"],
    })

    # geometry: report the unusable, explode multi-parts, drop Z, reproject
    geoms = shapely.force_2d(np.asarray(frame.geometry.values, dtype=object))
    keep, dropped = _usable(geoms, arrays, lines=True)
    gdf = gpd.GeoDataFrame(table[keep].reset_index(drop=True), geometry=list(geoms[keep]), crs=frame.crs)
    parts = gdf.explode(index_parts=True)
    parts["part"] = parts.index.get_level_values(1).astype(int)
    parts = parts.reset_index(drop=True)
    # later parts of a multi-part feature continue the station of the earlier ones
    part_length = parts.geometry.to_crs(working_crs).length.to_numpy()
    previous = parts.groupby("source_row").cumcount().to_numpy() > 0
    offset = np.zeros(len(parts))
    for i in range(1, len(parts)):
        if previous[i]:
            offset[i] = offset[i - 1] + part_length[i - 1]
    parts["station_start_m"] = parts["station_start_m"].to_numpy() + offset
    source_crs = frame.crs.to_string()
    parts = parts.to_crs(working_crs)
    length = parts.geometry.length.to_numpy()
    degenerate = ~(length > 1e-6) | parts.geometry.is_empty.to_numpy()
    parts = _without(parts, degenerate, dropped, reason="zero-length line part")
    _log_dropped(dropped, where, "network")
    if len(parts) == 0:
        raise ConfigError(f"network {where} has no usable line geometry ({len(dropped)} dropped: "
                          f"{dropped[0]['reason'] if dropped else 'none'}); give LineString or MultiLineString features")
    order = ["road_id", "part", "source_row", "road_class", "speed_kmh", "lanes_forward", "lanes_backward",
             "shared_lane", "lane_width_m", "shoulder_width_m", "aadt", "surface_type", "oneway", "station_start_m",
             "geometry"]
    parts = parts[order]
    log.info("network %s: %d feature(s) -> %d line part(s), %d dropped, %s -> %s", where, n, len(parts), len(dropped),
             source_crs, parts.crs.to_string())
    return NetworkData(roads=parts, source=_source_text(path, layer_name),
                       source_crs=source_crs, attribute_map=amap, dropped=dropped, defaults_applied=report,
                       filtered=filtered)


def _map_with(attribute_map, speed_units, **resolve) -> dict:
    """:func:`resolve_attribute_map` of *attribute_map* with *speed_units* (when given) on top."""
    overrides = [attribute_map]
    if speed_units is not None:
        overrides.append({"speed_units": speed_units})
    return resolve_attribute_map(*overrides, **resolve)


def _tag_keys(amap: dict) -> list[str]:
    """The OSM tags a reader wants as columns: the mapped ones and ``junction``."""
    return [amap[k] for k in COLUMN_FIELDS if amap[k]] + ["junction"]


def _source_text(path, layer_name) -> str:
    """``PATH`` or ``PATH:LAYER``, as the readers name their source."""
    return f"{path}" + (f":{layer_name}" if layer_name else "")


def _without(frame, drop, dropped: list, *, reason: str):
    """*frame* without the rows where *drop* is true, each recorded in *dropped* with *reason*."""
    for i in np.flatnonzero(drop):
        dropped.append({"source_row": int(frame["source_row"].iat[i]), "road_id": str(frame["road_id"].iat[i]),
                        "reason": reason})
    return frame[~drop].reset_index(drop=True)


def _options_with(options, lane_width_m=None, shoulder_width_m=None, lanes_total=None) -> dict:
    opts = resolve_network_options(options)  # idempotent: resolved options resolve to themselves
    for key, value in (("lane_width_m", lane_width_m), ("shoulder_width_m", shoulder_width_m),
                       ("lanes", lanes_total)):
        if value is not None:
            opts["defaults"][key] = value
    _check_default_values(opts["defaults"], "defaults")
    return opts


def _usable(geoms, arrays, *, lines: bool):
    """Which geometries are usable lines / polygons, and the dropped ones with a reason."""
    import shapely

    geoms = np.asarray(geoms, dtype=object)
    n = geoms.size
    types = shapely.get_type_id(geoms)
    wanted = (1, 5) if lines else (3, 6)  # LineString, MultiLineString / Polygon, MultiPolygon
    missing = np.array([g is None for g in geoms], dtype=bool)
    empty = ~missing & shapely.is_empty(geoms)
    wrong = ~missing & ~empty & ~np.isin(types, wanted)
    coords, index = shapely.get_coordinates(geoms, return_index=True)
    finite = np.ones(n, dtype=bool)
    bad_rows = index[~np.isfinite(coords).all(axis=1)]
    finite[bad_rows] = False
    nonfinite = ~missing & ~empty & ~wrong & ~finite
    keep = ~(missing | empty | wrong | nonfinite)
    dropped = []
    for i in np.flatnonzero(~keep):
        reason = ("no geometry" if missing[i] else "empty geometry" if empty[i] else
                  f"not a {'line' if lines else 'polygon'} ({geoms[i].geom_type})" if wrong[i] else
                  "non-finite coordinates")
        dropped.append({"source_row": int(arrays["source_row"][i]), "road_id": str(arrays["road_id"][i]),
                        "reason": reason})
    return keep, dropped


def _log_dropped(dropped, where, what):
    if dropped:
        log.warning("%s %s: dropped %d geometr%s: %s", what, where, len(dropped), "y" if len(dropped) == 1 else "ies",
                    "; ".join(f"row {d['source_row']} ({d['road_id']}): {d['reason']}" for d in dropped[:5]))


def read_pavement_polygons(path: str | os.PathLike, *, working_crs, layer: str | None = None,
                           attribute_map: dict | None = None, speed_units: str | None = None,
                           options: dict | None = None, default_lane_width_m: float | None = None,
                           default_shoulder_width_m: float | None = None) -> PavementPolygons:
    """Read a pavement (carriageway) polygon layer with its attributes.

    Parameters
    ----------
    path : path-like
        GeoPackage, Shapefile, GeoJSON, SpatiaLite or any vector file pyogrio reads with
        Polygon / MultiPolygon features; or an OpenStreetMap extract, whose
        ``multipolygons`` with an ``area:highway`` tag are read.
    working_crs : CRS-like
        Projected working CRS in metres.
    layer : str, optional
        Layer name; needed when the file has several polygon layers.
    attribute_map : dict, optional
        Overrides of :data:`POLYGON_ATTRIBUTE_MAP` (nothing mapped by default).
    options, default_lane_width_m, default_shoulder_width_m
        As :func:`read_network`.

    Returns
    -------
    PavementPolygons
        Invalid polygons are repaired (``shapely.make_valid``), multi-polygons exploded;
        ``lanes_total`` / ``lane_width_m`` stay NaN where neither the layer nor a class
        default gives them.

    Raises
    ------
    DataFileError, CRSError, ConfigError
        As :func:`read_network`; also when no polygon remains.
    """
    import geopandas as gpd
    import pandas as pd
    import shapely

    path = Path(path)
    osm = is_osm(path)
    amap = _map_with(attribute_map, speed_units, source="attribute map of the pavement polygons",
                     base=OSM_POLYGON_ATTRIBUTE_MAP if osm else POLYGON_ATTRIBUTE_MAP)
    opts = _options_with(options, default_lane_width_m, default_shoulder_width_m)
    frame, layer_name, where = _read_frame(path, layer, what="pavement polygons", polygons=True,
                                           tag_keys=_tag_keys(amap))
    filtered = {}
    if osm:
        has_area = frame[amap["road_class"]].notna().to_numpy() if amap["road_class"] in frame.columns else \
            np.zeros(len(frame), dtype=bool)
        filtered = {"no area:highway tag": int((~has_area).sum())} if (~has_area).any() else {}
        frame = frame[has_area].reset_index(drop=True)
    if len(frame) == 0:
        raise ConfigError(f"pavement polygons {where} has no features" +
                          (" with an area:highway tag" if osm else ""))
    arrays, report = _canonical_attributes(frame, amap, opts, where, what="pavement polygons", lanes_from_width=True)
    _log_defaults(report, len(frame), where, "pavement polygons")
    table = pd.DataFrame({k: (pd.Series(v, dtype=object) if v.dtype == object else v) for k, v in arrays.items()})
    table = table.rename(columns={"lanes": "lanes_total"})
    geoms = shapely.force_2d(np.asarray(frame.geometry.values, dtype=object))
    keep, dropped = _usable(geoms, arrays, lines=False)
    fixed = shapely.make_valid(geoms[keep])
    gdf = gpd.GeoDataFrame(table[keep].reset_index(drop=True), geometry=list(fixed), crs=frame.crs)
    # make_valid may return collections: keep their polygonal parts
    gdf = gdf.explode(index_parts=True)
    gdf["part"] = gdf.index.get_level_values(1).astype(int)
    gdf = gdf[gdf.geometry.geom_type == "Polygon"].reset_index(drop=True)
    source_crs = frame.crs.to_string()
    gdf = gdf.to_crs(working_crs)
    gdf = _without(gdf, ~(gdf.geometry.area.to_numpy() > 1e-6), dropped, reason="zero-area polygon part")
    _log_dropped(dropped, where, "pavement polygons")
    if len(gdf) == 0:
        raise ConfigError(f"pavement polygons {where} have no usable polygon ({len(dropped)} dropped); "
                          "give Polygon or MultiPolygon features")
    log.info("pavement polygons %s: %d feature(s) -> %d polygon(s), %.0f m² in %s", where, len(frame), len(gdf),
             float(gdf.geometry.area.sum()), gdf.crs.to_string())
    return PavementPolygons(polygons=gdf, source=_source_text(path, layer_name),
                            source_crs=source_crs, attribute_map=amap, options=opts, dropped=dropped,
                            defaults_applied=report, filtered=filtered)


def read_centreline_geometries(path: str | os.PathLike, *, working_crs, layer: str | None = None,
                               options: dict | None = None) -> list:
    """Centreline geometries alone (no attributes) as 2-D shapely LineStrings in *working_crs*.

    For uses that need only the lines (the transverse profiles of the rut-depth
    diagnostic): the same reading, OSM filtering, explosion and clean-up as
    :func:`read_network`, without the attribute map.
    """
    import shapely

    path = Path(path)
    opts = resolve_network_options(options)
    frame, _, where = _read_frame(path, layer, what="network", polygons=False, tag_keys=())
    if is_osm(path):
        frame, _ = _filter_osm(frame, opts, class_column="highway")
    geoms = frame.to_crs(working_crs).geometry.explode(index_parts=False)
    lines = [shapely.force_2d(g) for g in geoms
             if g is not None and not g.is_empty and g.geom_type == "LineString" and g.length > 1e-6]
    if not lines:
        raise DataFileError(f"network {where} holds no line geometry (centrelines expected)")
    return lines
