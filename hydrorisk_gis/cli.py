"""The ``hydrorisk`` command: one thin subcommand per job.

Each subcommand lives in ``hydrorisk_gis/commands/<name>.py`` as a click command
called ``command`` and is imported only when it is run, so ``hydrorisk --help``
stays fast.  A :class:`~hydrorisk_gis.errors.HydroriskError` becomes one line on
stderr and exit status 2 (no traceback for a user's mistake).
"""

from __future__ import annotations

import contextlib
import errno
import importlib
import signal
import sys
import threading

import click

from hydrorisk_gis import __version__
from hydrorisk_gis.errors import HydroriskError

#: subcommand name -> (module under hydrorisk_gis.commands, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "demo-data": ("demo_data", "Write the embedded demo site (DEM, LAZ scan, network, rainfall grids, fleet)."),
    "surface": ("surface", "Fuse DEM tiles and 3-D pavement scans into one surface with texture and coverage."),
    "operating": ("operating", "Rasterise the road network into per-cell operating conditions."),
    "route": ("route", "Compute the rain-independent kinematic routing (fill, D-infinity, flow paths) once."),
    "mannings-n": ("mannings_n", "Write the Manning n raster of the WFT solves from the surface codes."),
    "wft": ("wft", "Water film thickness on a gridded surface for one rain intensity."),
    "rain-classes": ("rain_classes", "P(W|S): probabilities of the rain classes per cell from rainfall-frequency rasters."),
    "fleet": ("fleet", "Validate a fleet table of vehicle/tire classes and write its normalised form."),
    "potential": ("potential", "Performance margin and hydroplaning potential per vehicle x WFT class per cell."),
    "risk": ("risk", "Hydroplaning risk H_R per cell (Eq. 14) from potentials and probabilities."),
    "package": ("package", "Write the styled risk GeoPackage, tiled GeoTIFFs and QGIS project."),
    "design-check": ("design_check", "FDOT's hydroplaning check (Gallaway film, PAVDRN speed) per section, beside H_R."),
    "figures": ("figures", "Draw the report figures (H_P vs PM, WFT map, PE/PM, risk map, hotspots)."),
    "calibrate": ("calibrate", "Fit alpha, beta of Eq. 8 (and a scale) to wet-weather crashes by maximum likelihood."),
    "demo-crashes": ("demo_crashes", "Draw the demo's synthetic wet-crash file from a finished run at a stated truth."),
    "mitigation": ("mitigation", "Mitigation what-ifs: edit a run's rasters along a section; compare H_R per section."),
    "uncertainty": ("uncertainty", "Monte Carlo bands of H_R per section (hr_p5/p50/p95) and hotspot-rank stability."),
    "demo-rainfall-bounds": ("demo_rainfall_bounds", "Stand-in NOAA upper/lower bound grids for the demo (mean x (1 +/- b))."),
    "split": ("split", "Cut a road network into parts (statewide runs), or write one part's network."),
    "merge": ("merge", "Merge the parts of a split run: one risk GeoPackage, network-wide ranks, raster mosaics."),
    "run": ("run", "Run the workflow: check the --configfile(s), then Snakemake with the same arguments."),
}


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def list_commands(self, ctx):
        return sorted(SUBCOMMANDS)

    def get_command(self, ctx, name):
        if name not in SUBCOMMANDS:
            return None
        module_name, help_text = SUBCOMMANDS[name]
        try:
            module = importlib.import_module(f"hydrorisk_gis.commands.{module_name}")
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.endswith(f"commands.{module_name}"):
                @click.command(name=name, help=help_text + " (not available in this build)")
                def _missing():
                    raise click.ClickException(f"'{name}' is not available in this build")

                return _missing
            raise
        return module.command

    def format_commands(self, ctx, formatter):
        rows = [(name, SUBCOMMANDS[name][1]) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="hydrorisk")
def cli():
    """hydrorisk-gis: where, and how likely, vehicles hydroplane on a road network.

    Run `hydrorisk COMMAND --help` for each job. The full pipeline is the
    Snakemake workflow at the repository root: `hydrorisk run --cores 2` checks
    the config, then runs it (`snakemake --cores 2` also works).
    """
    from hydrorisk_gis.logs import configure_command_logging

    configure_command_logging()


def usage_error_line(exc: click.UsageError) -> str:
    """The one line of a command-line mistake, in the form of every user error.

    ``hydrorisk: error: route: Invalid value for '--workers': must be an integer >= 1
    (threads), got 0; e.g. --workers 2 (see 'hydrorisk route --help')``.
    """
    ctx = exc.ctx
    where = ctx.command_path if ctx is not None else "hydrorisk"
    command = f"{ctx.info_name}: " if ctx is not None and ctx.parent is not None else ""
    message = " ".join(exc.format_message().split())  # click may wrap a long message
    return f"hydrorisk: error: {command}{message} (see '{where} --help')"


def _terminated(signum, frame):
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second SIGTERM must not interrupt the clean-up
    raise SystemExit(128 + signum)


@contextlib.contextmanager
def terminate_as_exit():
    """SIGTERM (Snakemake cancelling a job, Slurm at the time limit) raises SystemExit(143)
    in the main thread while the block runs, so the ``finally`` clean-ups run: atomic
    outputs' temporaries and the surface stage's spill folder are removed, nothing
    half-written is left. The previous handler is restored on exit."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    try:
        with terminate_as_exit():
            status = cli.main(args=argv, prog_name="hydrorisk", standalone_mode=False)
    except HydroriskError as exc:
        click.echo(f"hydrorisk: error: {exc}", err=True)
        return 2
    except OSError as exc:
        if exc.errno not in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):  # io.atomic.DISK_FULL_ERRNOS
            raise
        # the disk filled up (or a quota / file-size limit was hit) while writing: the
        # outputs are written atomically, so nothing half-written is left
        from hydrorisk_gis.io.atomic import disk_full_message

        click.echo(f"hydrorisk: error: {disk_full_message(exc)}", err=True)
        return 2
    except click.exceptions.Abort:
        click.echo("hydrorisk: aborted", err=True)
        return 130
    except click.UsageError as exc:
        # one line, as for every user mistake (a bad option value: commands/options.py's checks)
        click.echo(usage_error_line(exc), err=True)
        return 2
    except click.ClickException as exc:
        exc.show()
        return exc.exit_code
    except click.exceptions.Exit as exc:
        return exc.exit_code
    # click returns the status of a command's ctx.exit(N) (`hydrorisk run`: Snakemake's); the others return None
    return status if isinstance(status, int) else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
