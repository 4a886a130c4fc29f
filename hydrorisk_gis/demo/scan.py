"""Simulated mobile-LiDAR scan of the demo pavement, written as LAS 1.4 / LAZ.

A mapping van drives the eastbound lane at 72 km/h with a profiler scanner 2.4 m
above the pavement sweeping 250 lines/s, i.e. one scan line every 8 cm along the
track; the line is sampled every 4 cm across the lanes, shoulders and 0.4 m of
verge on each side (spacings as thinned mobile-mapping deliverables carry them),
with 3–5 mm of position jitter and σ = 4 mm of range noise in z.

The file follows the LAS 1.4 R15 specification (ASPRS 2019): point data record
format 6, adjusted standard GPS time (GPS seconds − 10⁹, global-encoding bit 0
set), the CRS as an OGC WKT VLR, ASPRS classification 11 (road surface) on the
travel lanes and 2 (ground) on the shoulders and verge, and an extra-bytes
dimension ``label`` (uint8, 1 = road surface of the travel lanes) as mobile-mapping
producers add. The header carries fixed dates and a GUID derived from the seed, so
the same seed gives the same bytes.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import logging
import math
import uuid
from pathlib import Path

import laspy
import numpy as np
import pyproj

from hydrorisk_gis.demo.terrain import SiteSurface
from hydrorisk_gis.io.atomic import atomic_output

log = logging.getLogger(__name__)

LINE_SPACING_M = 0.08
POINT_SPACING_M = 0.04
VERGE_M = 0.4
VAN_SPEED_M_S = 20.0
SCANNER_HEIGHT_M = 2.4
SCANNER_OFFSET_M = -1.8  # eastbound lane centre (right of the digitised direction)
NOISE_Z_M = 0.004
JITTER_ALONG_M = 0.003
JITTER_ACROSS_M = 0.005
#: Survey date of the simulated run (header creation date and GPS time origin).
SURVEY_DATE = dt.date(2024, 3, 12)
SURVEY_START_UTC = dt.datetime(2024, 3, 12, 15, 0, 0)
#: GPS − UTC (leap seconds since 2017).
GPS_LEAP_SECONDS = 18
#: Stations per chunk written at once (bounded memory for long corridors).
CHUNK_M = 150.0

CLASS_ROAD_SURFACE = 11
CLASS_GROUND = 2


def adjusted_gps_time(utc: dt.datetime) -> float:
    """Adjusted standard GPS time (s) = GPS seconds since 1980-01-06 − 1e9 (LAS 1.4 R15, global-encoding bit 0 set)."""
    gps_seconds = (utc - dt.datetime(1980, 1, 6)).total_seconds() + GPS_LEAP_SECONDS
    return gps_seconds - 1.0e9


def _intensity(surface: SiteSurface, s, o, rng) -> np.ndarray:
    """Return intensity (uint16): dark asphalt, brighter polished wheel paths, bright markings, grass."""
    d = surface.design
    r = np.abs(o)
    value = np.where(r <= d.lane_width_m, 6500.0 + 900.0 * surface.wheel_path_weight(o), 7200.0)
    edge_line = (r > d.lane_width_m - 0.15) & (r <= d.lane_width_m)  # 6 in white edge lines
    centre_line = (r >= 0.05) & (r <= 0.15)  # double yellow, 4 in lines, 4 in gap
    value = np.where(edge_line, 42000.0, value)
    value = np.where(centre_line, 30000.0, value)
    value = np.where(r > surface.pavement_half_width_m, 16000.0, value)
    slant = np.hypot(o - SCANNER_OFFSET_M, SCANNER_HEIGHT_M)
    value = value * (1.0 - 0.03 * (slant - SCANNER_HEIGHT_M)) * np.exp(0.08 * rng.standard_normal(value.shape))
    return np.clip(np.round(value), 0, 65535).astype(np.uint16)


def make_header(*, seed: int, length_m: float, origin_xy: tuple[float, float], crs: pyproj.CRS) -> laspy.LasHeader:
    """LAS 1.4 / PDRF 6 header with the CRS (WKT VLR), a `label` extra dimension and fixed dates."""
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.add_extra_dim(laspy.ExtraBytesParams(name="label", type=np.uint8,
                                                description="1 = road surface (travel lanes)"))
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.array([math.floor(origin_xy[0] / 1000.0) * 1000.0,
                               math.floor(origin_xy[1] / 1000.0) * 1000.0, 0.0])
    header.add_crs(crs)
    header.creation_date = SURVEY_DATE
    header.system_identifier = "hydrorisk-gis simulated MLS"
    header.generating_software = "hydrorisk-gis demo-data"
    header.file_source_id = 1
    header.global_encoding.gps_time_type = laspy.header.GpsTimeType.STANDARD
    digest = hashlib.sha256(f"hydrorisk-demo-scan:{int(seed)}:{length_m!r}".encode()).digest()
    header.uuid = uuid.UUID(bytes=digest[:16])
    return header


def _chunk_points(surface: SiteSurface, header: laspy.LasHeader, s_lines: np.ndarray, rng) -> laspy.ScaleAwarePointRecord:
    a = surface.alignment
    half = surface.pavement_half_width_m + VERGE_M
    offsets = np.arange(-half, half + 1e-9, POINT_SPACING_M)[::-1]  # the sweep runs left to right
    n_line, n_pt = len(s_lines), len(offsets)
    s = s_lines[:, None] + JITTER_ALONG_M * rng.standard_normal((n_line, n_pt))
    o = offsets[None, :] + JITTER_ACROSS_M * rng.standard_normal((n_line, n_pt))
    s = np.clip(s, 0.0, a.length_m)
    x, y = a.to_map(s, o)
    x_rel, y_rel = x - a.origin_xy[0], y - a.origin_xy[1]
    # z at the nominal line station: the 3 mm along-track jitter moves z by < 0.05 mm on these grades
    z = surface.surface_z(s_lines[:, None], o, x_rel, y_rel, ruts=True) + NOISE_Z_M * rng.standard_normal(s.shape)
    # time: line period = spacing / speed; the road takes a quarter of the mirror's turn
    period = LINE_SPACING_M / VAN_SPEED_M_S
    t = (adjusted_gps_time(SURVEY_START_UTC) + s_lines[:, None] / VAN_SPEED_M_S
         + np.arange(n_pt)[None, :] * (0.25 * period / n_pt))
    lanes = np.abs(o) <= surface.design.lane_width_m
    pts = laspy.ScaleAwarePointRecord.zeros(n_line * n_pt, header=header)
    pts.x = x.ravel()
    pts.y = y.ravel()
    pts.z = z.ravel()
    pts.intensity = _intensity(surface, s, o, rng).ravel()
    pts.return_number = np.ones(pts.x.shape, np.uint8)
    pts.number_of_returns = np.ones(pts.x.shape, np.uint8)
    pts.scan_direction_flag = np.ones(pts.x.shape, np.uint8)
    edge = np.zeros((n_line, n_pt), np.uint8)
    edge[:, [0, -1]] = 1
    pts.edge_of_flight_line = edge.ravel()
    pts.classification = np.where(lanes, CLASS_ROAD_SURFACE, CLASS_GROUND).astype(np.uint8).ravel()
    angle_deg = np.degrees(np.arctan2(o - SCANNER_OFFSET_M, SCANNER_HEIGHT_M))
    pts.scan_angle = np.round(angle_deg / 0.006).astype(np.int16).ravel()
    pts.point_source_id = np.ones(pts.x.shape, np.uint16)
    pts.gps_time = t.ravel()
    pts["label"] = lanes.astype(np.uint8).ravel()
    return pts


def write_points(path, x_m, y_m, z_m, *, origin_xy: tuple[float, float], crs: pyproj.CRS | None = None,
                 scale_m: float = 0.0005, classification: int = 11) -> Path:
    """Write points as a LAS 1.4 / LAZ file (point format 6), for synthetic test and benchmark scans.

    Parameters
    ----------
    path : path-like
        ``.las`` or ``.laz`` (LAZ through lazrs).
    x_m, y_m, z_m : array_like
        Coordinates (m, in *crs*).
    origin_xy : (float, float)
        Header offsets of x and y (m); z's offset is 0.
    crs : pyproj.CRS, optional
        Stored as a WKT VLR; None writes a file without a CRS (as mobile-mapping exports may be).
    scale_m : float
        Coordinate resolution of the file (m).
    classification : int
        ASPRS class of every point (11 = road surface).
    """
    x_m, y_m, z_m = (np.asarray(v, dtype=np.float64) for v in (x_m, y_m, z_m))
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = [scale_m, scale_m, scale_m]
    header.offsets = [float(origin_xy[0]), float(origin_xy[1]), 0.0]
    if crs is not None:
        header.add_crs(crs)
    las = laspy.LasData(header)
    las.x, las.y, las.z = x_m, y_m, z_m
    las.classification = np.full(x_m.size, classification, np.uint8)
    path = Path(path)
    las.write(path)
    return path


def write_scan(path: Path, surface: SiteSurface, *, seed: int, crs: pyproj.CRS) -> int:
    """Write the simulated scan to *path* (LAZ) atomically; returns the number of points."""
    a = surface.alignment
    header = make_header(seed=seed, length_m=a.length_m, origin_xy=a.origin_xy, crs=crs)
    n_lines = int(math.floor(a.length_m / LINE_SPACING_M)) + 1
    s_all = np.arange(n_lines) * LINE_SPACING_M
    per_chunk = int(round(CHUNK_M / LINE_SPACING_M))
    total = 0
    with atomic_output(path) as tmp:
        with laspy.open(tmp, mode="w", header=header, do_compress=True) as writer:
            for i, c0 in enumerate(range(0, n_lines, per_chunk)):
                rng = np.random.default_rng([int(seed), 1, i])
                lines = s_all[c0:c0 + per_chunk]
                lines = np.clip(lines + 0.002 * rng.standard_normal(lines.shape), 0.0, a.length_m)
                pts = _chunk_points(surface, header, lines, rng)
                writer.write_points(pts)
                total += len(pts)
                log.debug("scan: %d points up to station %.0f m", total, lines[-1])
    return total
