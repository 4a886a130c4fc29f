"""LAS/LAZ point clouds (laspy with the lazrs backend) read for the working grid.

- CRS: from the header (WKT VLR, or GeoTIFF key VLRs; laspy ``LasHeader.parse_crs``),
  else the CRS the user gives (``--scan-crs``); when neither exists a
  :class:`~hydrorisk_gis.errors.CRSError` asks for it. A given CRS never silently
  replaces a header CRS (a warning is logged when they differ; the header wins).
- Horizontal units come from the CRS: points are transformed to the working CRS
  with pyproj (so feet CRSs such as Oregon Lambert ft work).
- Heights: multiplied by the vertical unit factor
  (:func:`hydrorisk_gis.io.crs.vertical_unit_factor`): a CRS in feet with no
  stated vertical unit is an error.
- Selection: ASPRS classification codes (``11,2``; a repeated option adds codes)
  and/or extra-dimension filters ``NAME=VALUE[,VALUE...]`` (OR within a dimension,
  AND across dimensions); an empty selection names the filter and the values that
  do occur.
- Reading is chunked (``chunk_size`` points at a time) and only points inside the
  grid are kept, so a big file costs memory only for its points on the grid;
  :func:`iter_scan_chunks` hands them over chunk by chunk (the surface stage bins
  them to disk by tile), :func:`read_scan_points` joins them in memory.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hydrorisk_gis.errors import CRSError, DataFileError, GridMismatchError, InvalidArgumentError
from hydrorisk_gis.io.rasters import GridSpec
from hydrorisk_gis.io.crs import horizontal_crs, parse_crs, to_pyproj, vertical_unit_factor

log = logging.getLogger(__name__)

#: points read per chunk: about 200 bytes a point of transient arrays while a chunk is selected,
#: reprojected and binned (1 M: ~450 MB peak of the demo's surface stage, set by its tiles, not by
#: the read; 2 M: ~575 MB, set by the read; the same CPU time; straight corridor, 18 Dec 2026)
CHUNK_POINTS = 1_000_000

#: at most this many distinct values are listed in an empty-selection message
SHOWN_VALUES = 20


@dataclass
class ScanRead:
    """What :func:`iter_scan_chunks` read, filled in as it goes.

    Attributes
    ----------
    points_read : int
        Points in the file(s).
    points_selected : int
        Points passing the classification / dimension filter (anywhere).
    points_on_grid : int
        Selected points inside the working grid.
    crs : str
        CRS of the scan (header or given), as text (the distinct texts of the files, ``"; "``-joined).
    crs_source : str
        ``"header"`` or ``"given"`` (likewise joined).
    vertical_unit : str
        Where the height unit came from (likewise joined).
    files : list of str
        The files given.
    """

    points_read: int = 0
    points_selected: int = 0
    points_on_grid: int = 0
    crs: str = ""
    crs_source: str = ""
    vertical_unit: str = ""
    files: list[str] = field(default_factory=list)


@dataclass(kw_only=True)
class ScanPoints(ScanRead):
    """Selected scan points inside the working grid, in the grid CRS, with what was read
    (the fields of :class:`ScanRead`).

    Attributes
    ----------
    x_m, y_m : ndarray float64
        Easting / northing in the working CRS, m.
    z_m : ndarray float64
        Heights, m (vertical unit applied; datum unchanged).
    """

    x_m: np.ndarray
    y_m: np.ndarray
    z_m: np.ndarray


def _flag_values(value) -> list[str]:
    """The values of a repeatable option: None/"" -> [], a string -> [it], a list -> its items as text."""
    if value is None:
        return []
    if isinstance(value, (list, tuple)):
        return [str(v) for v in value if v is not None and str(v).strip() != ""]
    return [str(value)] if str(value).strip() != "" else []


def parse_classes(text) -> tuple[int, ...] | None:
    """ASPRS classification codes to keep: ``"11,2"`` -> (11, 2).

    *text* is one option value or a list of them (a repeated ``--scan-classes``, a
    config list); each value is comma-separated; the codes of all values are kept
    (OR), in first-seen order without repeats. None/empty -> None (no filter).
    Codes must be integers 0–255.
    """
    codes: list[int] = []
    for item in _flag_values(text):
        for part in item.replace(" ", "").split(","):
            if not part:
                continue
            try:
                codes.append(int(part))
            except ValueError:
                raise InvalidArgumentError(
                    f"--scan-classes '{item}' must be comma-separated integers, e.g. 11,2") from None
    if not codes:
        return None
    bad = [c for c in codes if not 0 <= c <= 255]
    if bad:
        raise InvalidArgumentError(f"--scan-classes code {bad[0]} is outside 0–255 (ASPRS classification codes)")
    return tuple(dict.fromkeys(codes))


def parse_dimension_filters(text) -> dict[str, tuple[float, ...]] | None:
    """Extra-dimension filters: ``"label=1,9"`` -> {"label": (1.0, 9.0)}.

    *text* is one ``NAME=VALUE[,VALUE...]`` or a list of them (a repeated
    ``--scan-dimension``, a config list). A point is kept when, for every NAME, its
    value is one of that NAME's values: OR within a dimension, AND across dimensions;
    a NAME given twice adds its values to the first. None/empty -> None (no filter).
    """
    filters: dict[str, list[float]] = {}
    for item in _flag_values(text):
        name, sep, values = item.partition("=")
        name, values = name.strip(), values.strip()
        if not sep or not name or not values:
            raise InvalidArgumentError(f"--scan-dimension '{item}' must be NAME=VALUE[,VALUE...], e.g. label=1 "
                                       "or label=1,9")
        for value in (v.strip() for v in values.split(",")):
            try:
                number = float(value)
            except ValueError:
                raise InvalidArgumentError(f"--scan-dimension '{item}': value '{value}' is not a number; give "
                                           "NAME=VALUE[,VALUE...], e.g. label=1,9") from None
            filters.setdefault(name, [])
            if number not in filters[name]:
                filters[name].append(number)
    return {name: tuple(v) for name, v in filters.items()} or None


def _open_las(path: Path):
    import laspy

    if not path.exists():
        raise DataFileError(f"scan '{path}' does not exist; check the path")
    if path.suffix.lower() == ".laz" and not laspy.LazBackend.Lazrs.is_available():
        raise DataFileError("reading LAZ needs the lazrs backend: pip install 'laspy[lazrs]'")
    try:
        return laspy.open(path)
    except Exception as exc:  # laspy.errors.LaspyException, OSError
        raise DataFileError(f"scan '{path}' is not a LAS/LAZ file laspy can read ({exc})") from None


def _chunks(reader, chunk_size: int, path: Path):
    """The reader's point chunks; a file cut short or damaged is one :class:`DataFileError` naming it."""
    chunks = reader.chunk_iterator(chunk_size)
    while True:
        try:
            chunk = next(chunks)
        except StopIteration:
            return
        except Exception as exc:  # lazrs.LazrsError, laspy.errors.LaspyException, a short read's ValueError
            raise DataFileError(f"scan '{path}' is damaged or incomplete: its points cannot be read ({exc}); "
                                "copy or export the file again") from None
        if len(chunk) == 0:
            return
        yield chunk


def header_crs(header):
    """The pyproj CRS in a LAS header (WKT preferred, then GeoTIFF keys), or None."""
    try:
        crs = header.parse_crs(prefer_wkt=True)
    except Exception as exc:  # a malformed VLR: say so, and treat it as absent
        log.warning("could not parse the CRS VLRs of the scan header (%s); treating the CRS as absent", exc)
        return None
    return crs


def scan_crs_for(path: Path, header, given) -> tuple[object, str]:
    """Pick the scan's CRS: the header's, else *given*, else raise CRSError."""
    from_header = header_crs(header)
    if from_header is not None:
        if given is not None:
            given_p = to_pyproj(parse_crs(given, where="--scan-crs"))
            if not given_p.equals(from_header, ignore_axis_order=True):
                log.warning("scan '%s' has CRS '%s' in its header; --scan-crs %s is ignored for it",
                            path, from_header.name, given)
        return from_header, "header"
    if given is None:
        raise CRSError(f"scan '{path.name}' has no CRS in its header; pass --scan-crs EPSG:XXXX "
                       "(the CRS its coordinates are in)")
    return to_pyproj(parse_crs(given, where="--scan-crs")), "given"


def _describe_values(values: set, limit: int = SHOWN_VALUES) -> str:
    shown = sorted(values)[:limit]
    text = ", ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in shown)
    return text + (" ..." if len(values) > limit else "") if values else "none"


def read_scan_points(paths, grid: GridSpec, *, crs=None, classes=None, dimension=None,
                     vertical_units: str | None = None, chunk_size: int | None = None) -> ScanPoints:
    """Read, select and reproject LAS/LAZ points that fall inside *grid*, all held in memory.

    The points of :func:`iter_scan_chunks` (same parameters and errors), joined in file order.
    """
    read = ScanRead()
    xs, ys, zs = [], [], []
    for x, y, z in iter_scan_chunks(paths, grid, crs=crs, classes=classes, dimension=dimension,
                                    vertical_units=vertical_units, chunk_size=chunk_size, read=read):
        xs.append(x)
        ys.append(y)
        zs.append(z)
    return ScanPoints(x_m=np.concatenate(xs), y_m=np.concatenate(ys), z_m=np.concatenate(zs), **vars(read))


def iter_scan_chunks(paths, grid: GridSpec, *, crs=None, classes=None, dimension=None,
                     vertical_units: str | None = None, chunk_size: int | None = None, read: ScanRead | None = None):
    """Read, select and reproject LAS/LAZ points that fall inside *grid*, one chunk at a time.

    Yields ``(x_m, y_m, z_m)`` (float64 arrays, m, grid CRS) of each chunk's selected points
    inside the grid, in file order (files in the given order); only one chunk is held at a time.
    *read* (a :class:`ScanRead`) receives the counts and the CRS / unit texts as the files are
    read; the errors below are raised as soon as they are known (an empty selection at the end
    of its file, no point on the grid after the last file).

    Parameters
    ----------
    paths : path-like or sequence of path-like
        LAS/LAZ files.
    grid : GridSpec
        Working grid.
    crs : CRS or str, optional
        CRS of files whose header has none (``--scan-crs``).
    classes : str or sequence of str/int, optional
        ASPRS classification codes to keep (``"11,2"``, or a list of such values:
        their union, :func:`parse_classes`).
    dimension : str, sequence of str or dict, optional
        Extra-dimension filters: ``"label=1,9"``, a list such as
        ``["label=1,9", "lane=2"]`` (OR within a dimension, AND across,
        :func:`parse_dimension_filters`) or a dict ``{name: values}``.
    vertical_units : {"m", "ft", "us-ft"}, optional
        Unit of the heights (``--scan-vertical-units``).
    chunk_size : int, optional
        Points read per chunk (default :data:`CHUNK_POINTS`, looked up at the call).
    read : ScanRead, optional
        Filled with the counts and the CRS / unit texts.

    Raises
    ------
    DataFileError
        Missing or unreadable file.
    CRSError
        No CRS in the header and none given; a CRS in feet without a vertical unit.
    InvalidArgumentError
        Bad filter, unknown dimension, or an empty selection (with the values present).
    GridMismatchError
        Selected points exist but none falls inside the working grid.
    """
    import pyproj

    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    read = ScanRead() if read is None else read
    read.files = [str(p) for p in paths]
    chunk_size = CHUNK_POINTS if chunk_size is None else chunk_size
    classes = parse_classes(classes)
    if isinstance(dimension, dict):
        dimensions = {str(k): tuple(float(v) for v in np.atleast_1d(vals)) for k, vals in dimension.items()} or None
    else:
        dimensions = parse_dimension_filters(dimension)
    west, south, east, north = grid.bounds
    on_grid = 0
    crs_text, crs_source, unit_source = [], [], []
    outside_extents = []
    for raw in paths:
        path = Path(raw)
        with _open_las(path) as reader:
            header = reader.header
            scan_crs, source = scan_crs_for(path, header, crs)
            factor, unit_src = vertical_unit_factor(scan_crs, vertical_units, what=f"scan '{path.name}'",
                                                    option="--scan-vertical-units")
            dims = list(header.point_format.dimension_names)
            missing = [name for name in (dimensions or {}) if name not in dims]
            if missing:
                raise InvalidArgumentError(
                    f"--scan-dimension: scan '{path.name}' has no dimension '{missing[0]}'; "
                    f"it has {', '.join(dims)}"
                )
            transformer = pyproj.Transformer.from_crs(horizontal_crs(scan_crs), to_pyproj(grid.crs), always_xy=True)
            crs_text.append(scan_crs.name)
            crs_source.append(source)
            unit_source.append(unit_src)
            read.crs, read.crs_source, read.vertical_unit = ("; ".join(dict.fromkeys(t))
                                                             for t in (crs_text, crs_source, unit_source))
            log.info("scan '%s': %d points, CRS %s (%s), heights %s", path, header.point_count, scan_crs.name,
                     source, unit_src)
            seen_classes: set[int] = set()
            seen_dim: dict[str, set] = {name: set() for name in (dimensions or {})}
            file_selected = 0
            xmin = ymin = np.inf
            xmax = ymax = -np.inf
            for chunk in _chunks(reader, int(chunk_size), path):
                n = len(chunk)
                read.points_read += n
                keep = np.ones(n, dtype=bool)
                if classes is not None:
                    cls = np.asarray(chunk.classification)
                    if len(seen_classes) <= 256:
                        seen_classes.update(int(v) for v in np.unique(cls))
                    keep &= np.isin(cls, classes)
                for name, wanted in (dimensions or {}).items():  # AND across dimensions, OR within one
                    values = np.asarray(chunk[name])
                    if len(seen_dim[name]) <= SHOWN_VALUES:
                        seen_dim[name].update(v.item() for v in np.unique(values)[: SHOWN_VALUES + 1])
                    keep &= np.isin(values, wanted)
                if not keep.any():
                    continue
                file_selected += int(keep.sum())
                x, y = transformer.transform(np.asarray(chunk.x)[keep], np.asarray(chunk.y)[keep])
                z = np.asarray(chunk.z, dtype=np.float64)[keep] * factor
                xmin, xmax = min(xmin, float(np.min(x))), max(xmax, float(np.max(x)))
                ymin, ymax = min(ymin, float(np.min(y))), max(ymax, float(np.max(y)))
                inside = (x >= west) & (x < east) & (y > south) & (y <= north) & np.isfinite(z)
                if inside.any():
                    on_grid += int(inside.sum())
                    read.points_on_grid = on_grid
                    yield np.asarray(x)[inside], np.asarray(y)[inside], z[inside]
            if file_selected == 0 and (classes is not None or dimensions is not None):
                parts = []
                if classes is not None:
                    parts.append(f"classification in {{{', '.join(map(str, classes))}}} "
                                 f"(classes present: {_describe_values(seen_classes)})")
                for name, wanted in (dimensions or {}).items():
                    parts.append(f"{name} in {{{', '.join(f'{v:g}' for v in wanted)}}} "
                                 f"(values of {name} present: {_describe_values(seen_dim[name])})")
                raise InvalidArgumentError(
                    f"scan '{path.name}': no point matches the selection " + " and ".join(parts)
                    + "; change --scan-classes / --scan-dimension"
                )
            if file_selected == 0:
                raise DataFileError(f"scan '{path.name}' holds no points")
            if np.isfinite(xmin):
                outside_extents.append(f"'{path.name}' covers ({xmin:.1f}, {ymin:.1f}, {xmax:.1f}, {ymax:.1f})")
            else:  # the coordinates do not transform: they are not in the CRS the scan was given
                lo, hi = header.mins, header.maxs
                outside_extents.append(
                    f"'{path.name}' coordinates ({lo[0]:.1f}, {lo[1]:.1f}, {hi[0]:.1f}, {hi[1]:.1f}) are outside "
                    f"the area of its CRS {scan_crs.name} ({source}), so that CRS is wrong"
                )
            read.points_selected += file_selected
    if on_grid == 0:
        raise GridMismatchError(
            f"no selected scan point lies inside the working grid ({west:.1f}, {south:.1f}, {east:.1f}, {north:.1f}) "
            f"in {grid.crs.to_string()}: " + "; ".join(outside_extents)
            + " (grid CRS, W S E N); check --scan-crs, the scan files and --bounds/--extent-from"
        )
