"""Stage-file contracts: the bands, dtype, units and nodata of every raster a stage writes.

One declaration per file, next to the code (the landlab habit of a component's
``_info``), instead of band lists scattered through the stages: the stage that
writes a file takes its band names from here (``ops.operating`` writes
:data:`OPERATING`'s bands), a stage that reads a file names the subset it reads
(``OPERATING.reads("speed_kmh", ...)``, which fails loudly if a name is not in the
contract), and one parametrised test (``tests/test_contracts.py``) runs the stages
and checks every file against its contract with :func:`check_file`.

This module sits in ``io`` because both ``ops`` (the writers and readers) and the
packaging read these names; it imports nothing above ``errors``.

Band names with a placeholder in angle brackets stand for a family: ``p_<class>``
is one band per rain class, ``hp__<scenario>__<vehicle>__<class>`` one per scenario ×
vehicle class × WFT class. The functions :func:`hp_band`, :func:`mechanism_band` and
:func:`risk_band_names` spell the members.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

from hydrorisk_gis.errors import DataFileError, InvalidArgumentError
from hydrorisk_gis.kernels.friction import MECHANISMS as _MECHANISMS  # 0 dry, 1 wet grip, 2 film

_PLACEHOLDER = re.compile(r"<[a-z_]+>")


@dataclass(frozen=True)
class Band:
    """One band (or a family of bands, ``name`` with ``<placeholder>``) of a stage file."""

    name: str
    units: str
    description: str = ""

    @property
    def is_family(self) -> bool:
        return bool(_PLACEHOLDER.search(self.name))

    def matches(self, name: str) -> bool:
        """Whether a file's band name is this band (or a member of this family)."""
        if not self.is_family:
            return name == self.name
        pattern = "".join(re.escape(p) if i % 2 == 0 else r"[A-Za-z0-9_]+?"
                          for i, p in enumerate(re.split(r"(<[a-z_]+>)", self.name)) if p)
        return re.fullmatch(pattern, name) is not None


@dataclass(frozen=True)
class StageFile:
    """The contract of one stage file.

    Attributes
    ----------
    file : str
        Its path under ``results/<region>/`` (``<k>`` = a rain class).
    stage : str
        The Snakemake rule / ``hydrorisk`` command that writes it.
    bands : tuple of Band
        In file order. Fixed bands must all be present in this order (``optional``
        ones may be left out); a family stands for one or more consecutive bands.
    dtype : str
        numpy dtype name of every band.
    nodata : float
        The file's nodata value (``math.nan`` for NaN).
    optional : tuple of str
        Fixed band names a file may omit (e.g. the velocity bands of ``wft_<k>.tif``).
    unnamed : bool
        The file's bands carry no description (single-band masks).
    """

    file: str
    stage: str
    bands: tuple[Band, ...]
    dtype: str
    nodata: float
    optional: tuple[str, ...] = ()
    unnamed: bool = False

    @property
    def names(self) -> tuple[str, ...]:
        """The fixed band names in file order (families left out)."""
        return tuple(b.name for b in self.bands if not b.is_family)

    def reads(self, *names: str) -> tuple[str, ...]:
        """The subset of bands a reading stage takes; refuses a name the contract does not have."""
        bad = [n for n in names if not any(b.matches(n) for b in self.bands)]
        if bad:
            raise InvalidArgumentError(f"{self.file} has no band(s) {bad} in its contract (bands: "
                                       f"{[b.name for b in self.bands]})")
        return tuple(names)

    def units_of(self, name: str) -> str:
        """The unit of a band (or of its family)."""
        for b in self.bands:
            if b.matches(name):
                return b.units
        raise InvalidArgumentError(f"{self.file} has no band '{name}' in its contract")

    def problems(self, descriptions, dtypes, nodata, units=None) -> list[str]:
        """What in a file's bands breaks the contract (empty when it holds)."""
        out = []
        if any(d != self.dtype for d in dtypes):
            out.append(f"dtype {sorted(set(dtypes))}, contract {self.dtype}")
        same_nodata = (nodata is not None and ((math.isnan(self.nodata) and math.isnan(nodata))
                                               or nodata == self.nodata))
        if not same_nodata:
            out.append(f"nodata {nodata!r}, contract {self.nodata!r}")
        names = [d or "" for d in descriptions]
        if self.unnamed:
            if len(names) != len(self.bands) or any(names):
                out.append(f"bands {names}, contract {len(self.bands)} unnamed band(s)")
            return out
        i = 0
        for k, b in enumerate(self.bands):
            if b.is_family:
                start = i
                after = self.bands[k + 1:]
                # a family takes the consecutive bands it matches, up to the first that the next band takes
                while i < len(names) and b.matches(names[i]) and not (after and after[0].matches(names[i])):
                    i += 1
                if i == start:
                    out.append(f"no band of the family '{b.name}' at position {start + 1}")
            elif i < len(names) and names[i] == b.name:
                i += 1
            elif b.name not in self.optional:
                out.append(f"band {i + 1} is {names[i] if i < len(names) else 'missing'!r}, contract '{b.name}'")
                return out
        if i != len(names):
            out.append(f"bands {names[i:]} are not in the contract")
        for name, unit in zip(names, units or [None] * len(names)):
            if unit and self.units_of(name) != unit:
                out.append(f"band '{name}' unit '{unit}', contract '{self.units_of(name)}'")
        return out


def check_file(path: str | Path, contract: StageFile) -> None:
    """Raise :class:`DataFileError` naming every way *path* breaks *contract*."""
    import rasterio

    try:
        with rasterio.open(path) as src:
            found = contract.problems(src.descriptions, src.dtypes, src.nodata, src.units)
    except rasterio.errors.RasterioIOError as exc:
        raise DataFileError(f"cannot open {contract.file} '{path}' ({exc}); rerun `hydrorisk {contract.stage}`") from None
    if found:
        raise DataFileError(f"'{path}' breaks the {contract.file} contract ({'; '.join(found)}); rerun "
                            f"`hydrorisk {contract.stage}`")


# --- the contracts -------------------------------------------------------------------------

PAVEMENT_MASK = StageFile("work/pavement_mask.tif", "operating", (Band("pavement", "1", "1 = pavement"),),
                          "uint8", 255.0, unnamed=True)

OPERATING = StageFile("work/operating.tif", "operating", (
    Band("heading_x", "1", "east component of the unit travel direction"),
    Band("heading_y", "1", "north component of the unit travel direction"),
    Band("curvature_1_m", "1/m", "signed curvature, > 0 for a left turn in the travel direction"),
    Band("speed_kmh", "km/h", "posted / operating speed"),
    Band("lane_index", "1", "1 = outermost lane of its direction"),
    Band("direction", "1", "+1 along the digitised centreline, -1 against"),
    Band("segment_id", "1", "joins segments.gpkg"),
    Band("surface_code", "1", "surface_types code"),
    Band("station_m", "m", "distance along the centreline"),
), "float32", math.nan)

SURFACE = StageFile("work/surface.tif", "surface", (Band("z_m", "m", "surface height"),), "float64", -9999.0)
MPD = StageFile("work/mpd_mm.tif", "surface", (Band("mpd_mm", "mm", "mean profile depth"),
                                               Band("mpd_source", "1", "where the MPD came from")),
                "float32", -9999.0)
COVERAGE = StageFile("work/coverage.tif", "surface", (Band("scan_coverage", "1"), Band("scan_gap_filled", "1")),
                     "uint8", 255.0)
RUT_DEPTH = StageFile("work/rut_depth_mm.tif", "surface", (Band("rut_depth_mm", "mm"),), "float32", -9999.0)
MANNINGS_N = StageFile("work/mannings_n.tif", "mannings-n", (Band("mannings_n", "s/m^(1/3)"),), "float32", math.nan)

ROUTING = StageFile("work/routing.tif", "route", (
    Band("filled_z_m", "m"), Band("ponded_depth_m", "m"), Band("sca_m", "m", "specific contributing area"),
    Band("slope", "m/m", "local D-infinity slope, bounded below by min_slope"),
    Band("flow_dir_rad", "rad", "D-infinity angle, counter-clockwise from east"),
    Band("flowpath_length_m", "m"), Band("flowpath_mean_slope", "m/m"),
    Band("min_slope_flag", "1", "1 where the slope bound binds"),
), "float32", -9999.0)

WFT = StageFile("work/wft/wft_<k>.tif", "wft", (
    Band("wft_mm", "mm", "water film above the texture"),
    Band("velocity_x_m_s", "m/s"), Band("velocity_y_m_s", "m/s"),
    Band("ponded_depth_mm", "mm", "depth of the filled depression (routing)"),
    Band("ponded", "1", "1 = pond: deeper than wft.ponded_min_mm"),
), "float32", -9999.0, optional=("velocity_x_m_s", "velocity_y_m_s", "ponded_depth_mm", "ponded"))
DEPTH = StageFile("work/wft/depth_<k>.tif", "wft", (Band("water_depth_m", "m"),), "float32", -9999.0)

RAIN_CLASSES = StageFile("work/rain_classes.tif", "rain-classes", (
    Band("p_dry", "probability", "P(W = dry | S)"),
    Band("p_<class>", "probability", "P(W = rain class | S); with p_dry they sum to 1"),
), "float32", math.nan)

POTENTIAL = StageFile("work/potential.tif", "potential", (
    Band("hp__<scenario>__<vehicle>__<class>", "1", "H_P (Eq. 8) averaged over the speed spread"),
    Band("min_pm_g__<scenario>", "g", "minimum PM over vehicles and WFT classes"),
    Band("mechanism__<class>", "1", "0 dry, 1 wet grip, 2 film"),
    Band("grade", "m/m", "tan of the grade, footprint plane"),
    Band("cross_slope", "m/m", "tan of the cross-slope, footprint plane"),
), "float32", math.nan)

RISK = StageFile("work/risk.tif", "risk", (
    Band("hydroplaning_risk", "1", "H_R (Eq. 14), primary scenario"),
    *(Band(f"hydroplaning_risk_{m}", "1", f"the {m} part of H_R") for m in _MECHANISMS),
    Band("hydroplaning_risk_<scenario>", "1"),
    Band("hydroplaning_risk_film_<scenario>", "1"),
    Band("min_pm_g", "g"), Band("dominant_rain_class", "1", "index, 0 = dry"),
    Band("dominant_vehicle_class", "1", "index into the fleet"),
    Band("dominant_mechanism", "1", "0 dry, 1 wet grip, 2 film"),
    Band("grade", "m/m"), Band("cross_slope", "m/m"),
), "float32", math.nan)

#: every stage-file contract, by a short name
CONTRACTS = {c.file.rsplit("/", 1)[-1].split(".")[0]: c for c in (
    PAVEMENT_MASK, OPERATING, SURFACE, MPD, COVERAGE, RUT_DEPTH, MANNINGS_N, ROUTING, WFT, DEPTH, RAIN_CLASSES,
    POTENTIAL, RISK)}


def hp_band(scenario: str, vehicle: str, wft_class: str) -> str:
    """Band name of H_P for one scenario, vehicle class and WFT class in potential.tif."""
    return f"hp__{scenario}__{vehicle}__{wft_class}"


def mechanism_band(wft_class: str) -> str:
    """Band name of the friction mechanism (0 dry, 1 wet grip, 2 film) of a WFT class in potential.tif."""
    return f"mechanism__{wft_class}"


def potential_band_names(scenarios: list[str], vehicles: list[str], classes: list[str]) -> list[str]:
    """The bands of potential.tif, in order (:data:`POTENTIAL`)."""
    names = [hp_band(s, v, w) for s in scenarios for v in vehicles for w in classes]
    names += [f"min_pm_g__{s}" for s in scenarios] + [mechanism_band(w) for w in classes]
    return names + ["grade", "cross_slope"]


def risk_band_names(scenarios: list[str]) -> list[str]:
    """The bands of risk.tif, in order (:data:`RISK`; the agreed names of issue 8)."""
    return (["hydroplaning_risk"] + [f"hydroplaning_risk_{m}" for m in _MECHANISMS]
            + [f"hydroplaning_risk_{s}" for s in scenarios] + [f"hydroplaning_risk_film_{s}" for s in scenarios]
            + ["min_pm_g", "dominant_rain_class", "dominant_vehicle_class", "dominant_mechanism", "grade",
               "cross_slope"])
