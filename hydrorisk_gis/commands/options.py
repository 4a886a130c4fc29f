"""Options shared by the ``hydrorisk`` commands, and the one family of CLI argument checks.

As rasterio's ``rio/options.py``: an option that several commands take is defined
once here, with one help text and one check, and each command imports it::

    from hydrorisk_gis.commands import options

    @click.command(name="route")
    @options.output("routing.tif to write ...")
    @options.tile_size()
    @options.workers
    def command(output, tile_size, workers): ...

The checks are click parameter types (:class:`Number`, :class:`Crs`): a bad value is
refused while the command line is parsed, before any file is opened or written, as
one line that names the option, shows the value and says what to give; exit status 2
(:func:`hydrorisk_gis.cli.main` prints click's usage errors as one line).  Checks a
Python caller of a lower layer also needs stay in that layer, once: a value's range in
:func:`hydrorisk_gis.errors.check_range` (the kernels', io's and ops' one check;
``check_positive`` is a call of it), the WFT options in
:func:`hydrorisk_gis.ops.wft.options.validate_options` (the same tile and worker bounds
as here; a test keeps them equal), a CRS in :func:`hydrorisk_gis.io.crs.parse_crs`,
which :class:`Crs` calls, the scheduler in ``ops.blocks.parse_scheduler``.

This module imports click only: ``hydrorisk COMMAND --help`` stays fast.
"""

from __future__ import annotations

import math

import click

__all__ = [
    "Number", "Crs", "WORKERS", "TILE_SIZE", "BLOCK_ROWS", "POSITIVE", "NON_NEGATIVE", "COUNT", "SEED",
    "ALPHA_G", "BETA_1_G", "CRS", "VP_MODELS", "workers", "tile_size", "block_rows", "output", "json_summary",
    "domain_mask", "region", "tangent_curvature", "scheduler", "memory_limit", "tile_cols", "alpha_g", "beta_1_g",
    "record_years", "seed", "vp_model", "crs",
]


# ----------------------------------------------------------------------------- the checks


class Number(click.ParamType):
    """A finite int or float within bounds; one line naming the option otherwise.

    Parameters
    ----------
    kind : {int, float}
        Type of the value (an int option refuses ``2.5``).
    low, high : float, optional
        Bounds (``None``: unbounded on that side).
    low_open, high_open : bool
        Exclude the bound itself (``> low`` instead of ``>= low``).
    what : str
        What the value is, with its unit, for the message (``"threads"``, ``"years"``).
    example : str
        A good value for the message (``"2"``).
    """

    def __init__(self, kind=float, *, low=None, high=None, low_open=False, high_open=False, what="",
                 example=""):
        self.kind = kind
        self.low, self.high = low, high
        self.low_open, self.high_open = low_open, high_open
        self.what, self.example = what, example
        self.name = "integer" if kind is int else "float"

    def range_text(self) -> str:
        """The admissible range, e.g. ``> 0`` or ``in 0..4294967295``."""
        fmt = (lambda v: f"{v:d}") if self.kind is int else (lambda v: f"{v:g}")
        if self.low is not None and self.high is not None and not (self.low_open or self.high_open):
            return f"in {fmt(self.low)}..{fmt(self.high)}"
        parts = []
        if self.low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {fmt(self.low)}")
        if self.high is not None:
            parts.append(f"{'<' if self.high_open else '<='} {fmt(self.high)}")
        return " and ".join(parts) or "finite"

    def _refuse(self, value, param, ctx):
        kind = "an integer" if self.kind is int else "a number"
        what = f" ({self.what})" if self.what else ""
        hint = f"; e.g. {param.opts[0]} {self.example}" if param is not None and self.example else ""
        shown = value if isinstance(value, str) else repr(value)
        self.fail(f"must be {kind} {self.range_text()}{what}, got {shown}{hint}", param, ctx)

    def convert(self, value, param, ctx):
        if isinstance(value, bool):
            self._refuse(value, param, ctx)
        try:
            number = self.kind(value) if not isinstance(value, str) else self._parse(value)
        except (TypeError, ValueError, OverflowError):
            self._refuse(value, param, ctx)
        if self.kind is float and not math.isfinite(number):
            self._refuse(value, param, ctx)
        if self.kind is int and not isinstance(value, str) and number != value:
            self._refuse(value, param, ctx)
        if self.low is not None and not (number > self.low if self.low_open else number >= self.low):
            self._refuse(value, param, ctx)
        if self.high is not None and not (number < self.high if self.high_open else number <= self.high):
            self._refuse(value, param, ctx)
        return number

    def _parse(self, text: str):
        text = text.strip()
        if self.kind is int:
            return int(text, 10)
        return float(text)

    def __repr__(self):
        return f"Number({self.name} {self.range_text()})"


class Crs(click.ParamType):
    """A CRS that PROJ knows (``EPSG:26917``, WKT, a PROJ string), checked by
    :func:`hydrorisk_gis.io.crs.parse_crs` and passed on as the text given."""

    name = "crs"

    def convert(self, value, param, ctx):
        from hydrorisk_gis.errors import CRSError
        from hydrorisk_gis.io.crs import parse_crs

        if value is None:
            return None
        try:
            parse_crs(value, where="CRS")
        except CRSError:
            self.fail(f"{value!r} is not a CRS PROJ knows; give e.g. EPSG:26917 (an EPSG code, WKT or PROJ "
                      "string)", param, ctx)
        return value


#: Threads over tiles or row blocks (Dask's threaded scheduler; numba threads in one dynamic tile).
WORKERS = Number(int, low=1, what="threads", example="2")
#: Tile edge (cells) of the tiled solves: at least 16, so a tile's halo is a small part of it.
TILE_SIZE = Number(int, low=16, what="cells", example="1024")
#: Raster rows per processing block.
BLOCK_ROWS = Number(int, low=1, what="rows", example="256")
#: A positive, finite number.
POSITIVE = Number(float, low=0.0, low_open=True)
#: A non-negative, finite number.
NON_NEGATIVE = Number(float, low=0.0)
#: A count (integer >= 0).
COUNT = Number(int, low=0)
#: A random seed (numpy's and the demo's: an unsigned 32-bit integer).
SEED = Number(int, low=0, high=2**32 - 1, what="random seed", example="1")
#: H_P's alpha of Eq. 8: the PM (g) at H_P = 1/2, > 0.
ALPHA_G = Number(float, low=0.0, low_open=True, what="PM in g at H_P = 1/2", example="0.2")
#: H_P's beta of Eq. 8: the slope dH_P/dPM at PM = alpha (1/g), < 0.
BETA_1_G = Number(float, high=0.0, high_open=True, what="slope of H_P at PM = alpha, 1/g", example="-5")
#: A CRS PROJ knows.
CRS = Crs()

#: Hydroplaning-speed models a command line may choose (hydrorisk_gis.kernels.tires.HYDROPLANING_SPEED_MODELS
#: without horne_far, the truck tires' model the fleet table picks; kept in step by a test, not imported so
#: that the CLI does not load numba at start-up).
VP_MODELS = ("gallaway", "pavdrn", "pavdrn_tire", "nasa")


# ----------------------------------------------------------------------------- the options


#: ``--workers``: one help text and one check for every command with threads.
workers = click.option(
    "--workers", type=WORKERS, default=1, show_default=True,
    help="Threads working on tiles or row blocks at once (>= 1); a dynamic WFT run on one tile uses them as "
         "numba threads.")


def tile_size(default: int | None = None):
    """``--tile-size``: tile edge in cells (>= 16), default :data:`hydrorisk_gis.ops.tiling.DEFAULT_TILE_SIZE`."""
    if default is None:
        from hydrorisk_gis.ops.tiling import DEFAULT_TILE_SIZE as default
    return click.option(
        "--tile-size", type=TILE_SIZE, default=default, show_default=True,
        help="Tile edge (cells, >= 16); memory is set by it (about 200 bytes x tile-size^2 per worker). "
             "A surface larger than one tile runs tile by tile.")


def block_rows(default: int = 256):
    """``--block-rows``: raster rows per processing block (>= 1)."""
    return click.option(
        "--block-rows", type=BLOCK_ROWS, default=default, show_default=True,
        help="Raster rows per processing block (>= 1; potential and risk take at most one 256-row block row); "
             "the result does not depend on it.")


#: ``--scheduler``: where the tile tasks of a per-cell stage run (config ``dask.scheduler``).
scheduler = click.option(
    "--scheduler", type=str, default="threads", show_default=True, metavar="threads|local-cluster|tcp://HOST:PORT",
    help="Dask scheduler of the tiles: threads (this process, --workers threads), local-cluster (--workers process "
         "workers, each limited to --memory-limit) or the address of a running dask scheduler. The output is the "
         "same byte for byte whichever runs it.")

#: ``--memory-limit``: memory per process worker of a local cluster (config ``dask.memory_limit``).
memory_limit = click.option(
    "--memory-limit", type=str, default="auto", show_default=True, metavar="auto|SIZE",
    help="Memory limit per worker of --scheduler local-cluster (e.g. 2GB; auto = the machine's memory / workers).")

#: ``--tile-cols``: columns per tile of a per-cell stage.
tile_cols = click.option(
    "--tile-cols", type=Number(int, low=0, what="columns per tile, 0 = full width", example="512"), default=512,
    show_default=True, help="Columns per tile (0 = the full width), widened to a multiple holding at least 131072 cells "
                            "where the row blocks are short (a very wide grid); tiles without a travel-lane cell "
                            "are skipped. Sets the work per task, not the result.")


def output(help: str, *, name: str = "output", required: bool = True):
    """``-o/--output``: the file the command writes (*help* names it and its content)."""
    return click.option("-o", "--output", name, required=required, type=click.Path(dir_okay=False), help=help)


def json_summary(help: str):
    """``--json``: the JSON summary a stage writes beside its raster."""
    return click.option("--json", "json_path", required=True, type=click.Path(dir_okay=False), help=help)


#: ``--region``: the name of a run (results/<region>/).
region = click.option("--region", default=None, help="Region name (project title, metadata).")

#: ``--mask``: the domain of a surface's solve.
domain_mask = click.option(
    "--mask", "mask", type=click.Path(dir_okay=False), default=None,
    help="Raster on the SURFACE grid: non-zero = inside the domain (e.g. pavement_mask.tif); "
         "outflow is free at its edge.")


def tangent_curvature(name: str):
    """``--tangent-curvature-1-m`` (also spelled ``--tangent-curvature``): the |curvature| (1/m, >= 0)
    below which the road is a tangent, default 1e-4 (radius above 10 km), as
    :func:`hydrorisk_gis.kernels.operating.grade_and_cross_slope`'s (kept equal by a test)."""
    return click.option(
        "--tangent-curvature-1-m", "--tangent-curvature", name, type=NON_NEGATIVE, default=1e-4, show_default=True,
        help="|Curvature| (1/m, >= 0) below which the road is a tangent (1e-4: a radius above 10 km). operating "
             "writes its curvature as 0; potential takes the tangent's adverse cross-slope.")


def alpha_g(default: float, help: str):
    """``--alpha``: H_P's alpha (g), > 0."""
    return click.option("--alpha", type=ALPHA_G, default=default, show_default=True, help=help)


def beta_1_g(default: float, help: str):
    """``--beta``: H_P's beta (1/g), < 0."""
    return click.option("--beta", type=BETA_1_G, default=default, show_default=True, help=help)


def record_years(help: str, *, default: float | None = None):
    """``--years``: the length of a crash record (years), > 0; required without a default."""
    return click.option("--years", type=Number(float, low=0.0, low_open=True, what="length of the record",
                                               example="5"),
                        default=default, required=default is None, show_default=default is not None, help=help)


def seed(default: int, help: str):
    """``--seed``: a random seed, 0 .. 2**32 - 1."""
    return click.option("--seed", type=SEED, default=default, show_default=True, help=help)


def vp_model(default: str, help: str):
    """``--vp-model``: the hydroplaning-speed model of passenger tires (:data:`VP_MODELS`)."""
    return click.option("--vp-model", type=click.Choice(VP_MODELS), default=default, show_default=True, help=help)


def crs(*names: str, help: str, required: bool = False):
    """A CRS option (``--grid-crs``, ``--scan-crs``, ...), checked by :class:`Crs`."""
    return click.option(*names, type=CRS, default=None, required=required, help=help)
