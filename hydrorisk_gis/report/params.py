"""The parameters a run used, read from the run's own outputs (never a default of the report's).

The report explains a result, so every number it draws a curve or a label with comes
from the files the stages wrote:

==========================  ==============================================================
parameter                   read from
==========================  ==============================================================
α, β, share of each class   ``work/fleet.json`` (``hydrorisk fleet``: the table's value or
                            the config's default, recorded with ``alpha_from``); checked
                            against the fleet stored in ``work/potential.tif``
                            (``hydrorisk_potential_inputs``: the fleet H_P was computed
                            with) and ``work/risk.json`` when those are present
scenarios (name, A_brk),    ``work/potential.tif`` tag ``hydrorisk_potential``
WFT classes, V_p model,
wet-grip range, peak slip,
footprint, speed spread
surface friction (F60,      ``work/potential.tif`` tag ``hydrorisk_potential_inputs``
μ_dry), speed factors       (the inputs the potential stage ran with)
primary scenario            ``work/risk.tif`` tag ``primary_scenario``
rain classes                ``work/rain_classes.json``
hotspot part, threshold,    ``risk.gpkg`` table ``run_metadata`` (kind ``run``:
table units                 ``hotspot_on``, ``hotspot_threshold_used_hr``, ``table_units``)
==========================  ==============================================================

A parameter missing from its file is one :class:`~hydrorisk_gis.errors.DataFileError`
line naming the file, the parameter and the stage to rerun.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from hydrorisk_gis.errors import DataFileError

#: Relative tolerance when α / β of fleet.json are compared with the copies in potential.tif / risk.json.
_SAME_RTOL = 1e-9


@dataclass
class VehicleClass:
    """One fleet class as the run used it (seed Eq. 8 parameters, share of traffic)."""

    name: str
    share: float
    alpha_g: float
    beta_1_g: float
    alpha_from: str | None = None
    beta_from: str | None = None
    vp_model: str | None = None
    tire_pressure_kpa: float | None = None
    tread_depth_mm: float | None = None


@dataclass
class RunParameters:
    """Everything the report needs to know about the run (see the module docstring for the sources)."""

    vehicles: list[VehicleClass]
    rain_classes: list[dict]
    primary_scenario: str
    hotspot_on: str
    units: str
    potential: dict | None = None
    potential_inputs: dict | None = None
    run_metadata: dict[str, str] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)

    def vehicle(self, name: str) -> VehicleClass:
        """The class named *name*; a one-line error when the run had none."""
        for v in self.vehicles:
            if v.name == name:
                return v
        raise DataFileError(f"vehicle class '{name}' is not in the run's fleet ({self.sources.get('fleet')}: "
                            f"{', '.join(v.name for v in self.vehicles)}); rerun the risk stage")

    def rows(self) -> list[tuple[str, str, str, str]]:
        """(group, name, value, source) rows of the parameters, for ``run_parameters.csv``."""
        out = []
        for v in self.vehicles:
            src = self.sources["fleet"]
            out += [("fleet", f"{v.name}.share", repr(v.share), src),
                    ("fleet", f"{v.name}.alpha_g", repr(v.alpha_g), f"{src} ({v.alpha_from or 'given'})"),
                    ("fleet", f"{v.name}.beta_1_g", repr(v.beta_1_g), f"{src} ({v.beta_from or 'given'})")]
            if v.vp_model:
                out.append(("fleet", f"{v.name}.vp_model", v.vp_model, self.sources.get("potential", src)))
        for c in self.rain_classes:
            for key in ("lower_mm_h", "upper_mm_h", "representative_mm_h", "mean_probability"):
                if key in c:
                    out.append(("rain", f"{c['name']}.{key}", repr(c[key]), self.sources["rain"]))
        out.append(("risk", "primary_scenario", self.primary_scenario, self.sources["risk"]))
        if self.potential:
            src = self.sources["potential"]
            for s in self.potential.get("scenarios", []):
                out.append(("potential", f"scenario.{s['name']}.a_brk_g", repr(s.get("a_brk_g")), src))
            for key in ("vp_model", "wet_grip_max_mm", "peak_slip_ratio"):
                if self.potential.get(key) is not None:
                    out.append(("potential", key, str(self.potential[key]), src))
            out.append(("potential", "wft_classes", " ".join(self.potential.get("wft_classes", [])), src))
            footprint = self.potential.get("footprint") or {}
            for key in ("length_m", "width_m"):
                if footprint.get(key) is not None:
                    out.append(("potential", f"footprint_{key}", repr(footprint[key]), src))
            spread = self.potential.get("speed_spread") or {}
            for key in ("sd_kmh", "nodes"):
                if spread.get(key) is not None:
                    out.append(("potential", f"speed_spread_{key}", repr(spread[key]), src))
        if self.potential_inputs:
            src = f"{self.sources['potential']} (hydrorisk_potential_inputs)"
            for t in self.potential_inputs.get("surface_types", []):
                for key in ("f60", "mu_dry"):
                    if t.get(key) is not None:
                        out.append(("friction", f"{t.get('name', t.get('code'))}.{key}", repr(t[key]), src))
            for w in self.potential_inputs.get("wft_classes", []):
                if w.get("speed_factor") is not None:
                    out.append(("potential", f"{w['name']}.speed_factor", repr(w["speed_factor"]), src))
            if self.potential_inputs.get("tangent_curvature_1_m") is not None:
                out.append(("potential", "tangent_curvature_1_m",
                            repr(self.potential_inputs["tangent_curvature_1_m"]), src))
        for key in ("hotspot_on", "hotspot_threshold_used_hr", "hotspot_min_area_m2", "segment_rank_by",
                    "table_units"):
            if key in self.run_metadata:
                out.append(("package", key, self.run_metadata[key], self.sources["gpkg"]))
        return out


def _missing(what: str, path, how: str) -> DataFileError:
    return DataFileError(f"{what} is missing from '{path}'; {how}")


def _number(value, what: str, path, how: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise _missing(what, path, how) from None
    if not math.isfinite(out):
        raise _missing(what, path, how)
    return out


def read_fleet_classes(fleet_json: dict, path) -> list[VehicleClass]:
    """The fleet classes of a fleet.json with their α, β and share (each required)."""
    how = "rerun `hydrorisk fleet` (it records every class's alpha and beta)"
    classes = fleet_json.get("classes") if isinstance(fleet_json, dict) else None
    if not classes:
        raise _missing("the 'classes' list", path, how)
    out = []
    for c in classes:
        name = c.get("name")
        if not name:
            raise _missing("a class 'name'", path, how)
        out.append(VehicleClass(
            name=str(name), share=_number(c.get("share"), f"share of class '{name}'", path, how),
            alpha_g=_number(c.get("alpha"), f"alpha of class '{name}'", path, how),
            beta_1_g=_number(c.get("beta"), f"beta of class '{name}'", path, how),
            alpha_from=c.get("alpha_from"), beta_from=c.get("beta_from"), vp_model=c.get("vp_model"),
            tire_pressure_kpa=c.get("tire_pressure_kpa"), tread_depth_mm=c.get("tread_depth_mm")))
    return out


def _check_same(vehicles: list[VehicleClass], other: list[dict], fleet_path, other_path, rerun: str) -> None:
    """α and β of *vehicles* equal those of the class records *other*; a one-line error otherwise."""
    by_name = {str(c.get("name")): c for c in other}
    for v in vehicles:
        c = by_name.get(v.name)
        if c is None:
            raise DataFileError(f"class '{v.name}' of '{fleet_path}' is not in '{other_path}': the fleet changed "
                                f"after that stage ran; {rerun}")
        for key, mine in (("alpha", v.alpha_g), ("beta", v.beta_1_g)):
            theirs = c.get(key)
            if theirs is None or not math.isclose(float(theirs), mine, rel_tol=_SAME_RTOL):
                raise DataFileError(f"{key} of class '{v.name}' is {mine:g} in '{fleet_path}' but {theirs} in "
                                    f"'{other_path}': the fleet changed after that stage ran; {rerun}")


def potential_metadata(path: Path) -> tuple[dict | None, dict | None]:
    """(``hydrorisk_potential`` tag, ``hydrorisk_potential_inputs`` tag) of potential.tif, or (None, None)."""
    from hydrorisk_gis.io.rasters import open_raster

    if not path.is_file():
        return None, None
    with open_raster(path, what="potential raster") as src:
        tags = src.tags()
    how = "rerun `hydrorisk potential`"
    out = []
    for key in ("hydrorisk_potential", "hydrorisk_potential_inputs"):
        text = tags.get(key)
        if not text:
            out.append(None)
            continue
        try:
            out.append(json.loads(text))
        except json.JSONDecodeError:
            raise DataFileError(f"tag {key} of '{path}' is not valid JSON; {how}") from None
    return out[0], out[1]


def read_gpkg_layer(gpkg: Path, layer: str):
    """One layer of risk.gpkg as a (Geo)DataFrame; a missing or unreadable layer is one error line."""
    import pyogrio

    try:
        return pyogrio.read_dataframe(gpkg, layer=layer)
    except (pyogrio.errors.DataSourceError, pyogrio.errors.DataLayerError) as exc:
        reason = str(exc).split(";")[0]
        raise DataFileError(f"risk GeoPackage '{gpkg}' has no readable '{layer}' layer ({reason}); give the "
                            "GeoPackage `hydrorisk package` wrote (results/<region>/risk.gpkg)") from None


def run_metadata_table(gpkg: Path) -> dict[str, str]:
    """The ``run`` rows of risk.gpkg's ``run_metadata`` as {key: value}."""
    meta = read_gpkg_layer(gpkg, "run_metadata")
    if not {"kind", "key", "value"} <= set(meta.columns):
        raise DataFileError(f"'run_metadata' of '{gpkg}' lacks the kind / key / value columns; rerun `hydrorisk "
                            "package`")
    rows = meta.loc[meta["kind"] == "run"]
    return {str(k): str(v) for k, v in zip(rows["key"], rows["value"])}


def read_run_parameters(work: str | Path, gpkg: str | Path) -> RunParameters:
    """The parameters of the run whose stage files are in *work* and whose package is *gpkg*.

    Parameters
    ----------
    work : path-like
        ``results/<region>/work`` (fleet.json, rain_classes.json, risk.tif; potential.tif
        and risk.json when present).
    gpkg : path-like
        ``results/<region>/risk.gpkg`` (``run_metadata``).

    Raises
    ------
    DataFileError
        One line when a file or a parameter is missing, or when the copies of α / β
        in the stage files disagree (a stage ran on another fleet).
    """
    from hydrorisk_gis.io.atomic import read_json
    from hydrorisk_gis.io.rasters import open_raster
    from hydrorisk_gis.ops.agency_tables import UNIT_SYSTEMS

    work, gpkg = Path(work), Path(gpkg)
    sources = {"fleet": str(work / "fleet.json"), "rain": str(work / "rain_classes.json"),
               "risk": str(work / "risk.tif"), "potential": str(work / "potential.tif"), "gpkg": str(gpkg)}
    vehicles = read_fleet_classes(read_json(work / "fleet.json", "fleet file"), work / "fleet.json")
    potential, potential_inputs = potential_metadata(work / "potential.tif")
    rerun = "rerun the workflow (snakemake reruns the stages after fleet.json) or `hydrorisk potential` and " \
            "`hydrorisk risk`"
    if potential_inputs is not None:
        _check_same(vehicles, potential_inputs.get("fleet", {}).get("classes", []), work / "fleet.json",
                    work / "potential.tif", rerun)
    if (work / "risk.json").is_file():
        summary = read_json(work / "risk.json", "risk summary")
        _check_same(vehicles, summary.get("vehicle_classes", []), work / "fleet.json", work / "risk.json", rerun)
    if potential is not None:
        models = potential.get("vp_models") or {}
        for v in vehicles:
            v.vp_model = models.get(v.name) or v.vp_model or potential.get("vp_model")

    rain = read_json(work / "rain_classes.json", "rain classes summary")
    how = "rerun `hydrorisk rain-classes`"
    classes = rain.get("classes") if isinstance(rain, dict) else None
    if not classes or any("name" not in c for c in classes):
        raise _missing("the 'classes' list with a 'name' per class", work / "rain_classes.json", how)
    for c in classes:
        _number(c.get("representative_mm_h"), f"representative_mm_h of rain class '{c['name']}'",
                work / "rain_classes.json", how)

    with open_raster(work / "risk.tif", what="risk raster") as src:
        primary = src.tags().get("primary_scenario")
    if not primary:
        raise _missing("the primary_scenario tag", work / "risk.tif", "rerun `hydrorisk risk`")

    meta = run_metadata_table(gpkg)
    how = "rerun `hydrorisk package` (it records the options it ran with)"
    for key in ("hotspot_on", "table_units"):
        if not meta.get(key):
            raise _missing(f"run_metadata key '{key}'", gpkg, how)
    if meta["table_units"] not in UNIT_SYSTEMS:
        raise DataFileError(f"run_metadata key 'table_units' of '{gpkg}' is {meta['table_units']!r}, not one of "
                            f"{', '.join(UNIT_SYSTEMS)}; {how}")
    return RunParameters(vehicles=vehicles, rain_classes=list(classes), primary_scenario=str(primary),
                         hotspot_on=meta["hotspot_on"], units=meta["table_units"], potential=potential,
                         potential_inputs=potential_inputs, run_metadata=meta, sources=sources)
