"""The shared click options (hydrorisk_gis/commands/options.py) and the command line's help.

The expected answers come from the contract, not from the code: an option repeated
across commands has one definition (the same parameter type and help text in every
command); a bad value is refused while the command line is parsed — one line on
stderr that names the option and the value, exit status 2, no file written — on
every command that takes the option; a good value reaches the command unchanged;
``hydrorisk --help`` and every subcommand's ``--help`` work.  The numeric checks are
compared with the stated ranges by brute force over a grid of values.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import click
import pytest

from hydrorisk_gis.cli import SUBCOMMANDS, cli, main
from hydrorisk_gis.commands import options


def _command(name: str) -> click.Command:
    return cli.get_command(None, name)


def _option(command: click.Command, flag: str) -> click.Option | None:
    for param in command.params:
        if isinstance(param, click.Option) and flag in param.opts:
            return param
    return None


def _sample(param_type, where) -> str:
    """A value *param_type* accepts (paths need not exist: the options are checked before any file)."""
    if isinstance(param_type, options.Number):
        if param_type.low is not None:
            return str(param_type.kind(param_type.low + 1))
        if param_type.high is not None:
            return str(param_type.kind(param_type.high - 1))
        return "1"
    if isinstance(param_type, options.Crs):
        return "EPSG:26917"
    if isinstance(param_type, click.Choice):
        return param_type.choices[0]
    if isinstance(param_type, click.Path):
        if param_type.exists:  # an input click itself checks: make one (under given/, not an output)
            if not param_type.file_okay:
                where.mkdir(parents=True, exist_ok=True)
            else:
                where.parent.mkdir(parents=True, exist_ok=True)
                where.touch()
        return str(where)
    if param_type in (click.INT, click.FLOAT):
        return "1"
    return "x"


def _required_args(command: click.Command, tmp_path, *, leave_out: str) -> list[str]:
    """The arguments and required options of *command* (but *leave_out*), each with a value it accepts."""
    args: list[str] = []
    for param in command.params:
        if not param.required or (isinstance(param, click.Option) and leave_out in param.opts):
            continue
        where = tmp_path / ("given" if getattr(param.type, "exists", False) else "out") / param.name
        if isinstance(param.type, click.Tuple):
            values = [_sample(t, where) for t in param.type.types]
        else:
            values = [_sample(param.type, where)] * max(param.nargs, 1)
        args += ([param.opts[0]] if isinstance(param, click.Option) else []) + values
    return args


#: flag -> (the shared parameter type, bad values, (good value as typed, as parsed))
SHARED = {
    "--workers": (options.WORKERS, ["0", "-1", "two", "1.5", ""], ("3", 3)),
    "--tile-size": (options.TILE_SIZE, ["15", "0", "-16", "big", "32.0"], ("16", 16)),
    "--block-rows": (options.BLOCK_ROWS, ["0", "-5", "1e3"], ("7", 7)),
    "--alpha": (options.ALPHA_G, ["0", "-0.1", "nan", "inf", "x"], ("0.25", 0.25)),
    "--beta": (options.BETA_1_G, ["0", "1", "-inf", "nan"], ("-7", -7.0)),
    "--years": (None, ["0", "-1", "inf", "nan"], ("2.5", 2.5)),
    "--seed": (options.SEED, ["-1", str(2**32), "1.5", "seed"], (str(2**32 - 1), 2**32 - 1)),
    "--tangent-curvature-1-m": (options.NON_NEGATIVE, ["-1e-4", "nan", "flat"], ("0", 0.0)),
    "--grid-crs": (options.CRS, ["EPSG:99999", "not a crs"], ("EPSG:26917", "EPSG:26917")),
    "--scan-crs": (options.CRS, ["EPSG:99999"], ("EPSG:28992", "EPSG:28992")),
    "--xy-crs": (options.CRS, ["+proj=nonsense"], ("EPSG:4326", "EPSG:4326")),
    "--source-crs": (options.CRS, ["EPSG:0"], ("EPSG:4269", "EPSG:4269")),
}


def _cases():
    """(command, flag) for every command that takes a shared option."""
    cases = []
    for name in sorted(SUBCOMMANDS):
        command = _command(name)
        for flag in SHARED:
            if _option(command, flag) is not None:
                cases.append((name, flag))
    return cases


CASES = _cases()


def test_each_shared_option_is_on_several_commands():
    """The table above is not empty by accident: the options it checks are on the commands."""
    by_flag = {flag: [c for c, f in CASES if f == flag] for flag in SHARED}
    for flag in ("--workers", "--tile-size", "--alpha", "--beta", "--years", "--seed"):
        assert len(by_flag[flag]) >= 2, (flag, by_flag[flag])
    assert {"route", "wft"} <= set(by_flag["--workers"])
    assert {"route", "wft"} <= set(by_flag["--tile-size"])


@pytest.mark.parametrize("name, flag", CASES)
def test_a_shared_option_is_one_definition(name, flag):
    """Every command's option of that name has the shared type and the shared help text."""
    shared_type = SHARED[flag][0]
    param = _option(_command(name), flag)
    if shared_type is not None:
        assert param.type is shared_type, (name, flag, param.type)
    else:
        assert isinstance(param.type, options.Number), (name, flag, param.type)
    if flag in ("--workers", "--tile-size", "--block-rows"):
        helps = {_option(_command(c), flag).help for c, f in CASES if f == flag}
        assert len(helps) == 1, (flag, helps)


@pytest.mark.parametrize("name, flag", CASES)
def test_a_bad_value_is_one_line_naming_the_option(name, flag, tmp_path, capfd):
    required = _required_args(_command(name), tmp_path, leave_out=flag)
    for bad in SHARED[flag][1]:
        status = main([name, *required, flag, bad])
        err = capfd.readouterr().err
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert status == 2, (name, flag, bad, err)
        assert len(lines) == 1 and "Traceback" not in err, err
        assert lines[0].startswith(f"hydrorisk: error: {name}: "), lines[0]
        assert f"'{flag}'" in lines[0] and bad in lines[0], (bad, lines[0])
        assert f"hydrorisk {name} --help" in lines[0]
        written = [f for f in tmp_path.rglob("*") if "given" not in f.relative_to(tmp_path).parts]
        assert not written, f"{name} {flag} {bad} wrote {written}"


@pytest.mark.parametrize("name, flag", CASES)
def test_a_good_value_reaches_the_command(name, flag, tmp_path):
    command = _command(name)
    typed, parsed = SHARED[flag][2]
    ctx = command.make_context(name, [*_required_args(command, tmp_path, leave_out=flag), flag, typed])
    assert ctx.params[_option(command, flag).name] == parsed
    assert type(ctx.params[_option(command, flag).name]) is type(parsed)


def test_hydrorisk_help_lists_every_command(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for name, (_, line) in SUBCOMMANDS.items():
        assert name in out
        assert line.split()[0] in out


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_every_subcommand_help_works(name, capsys):
    assert main([name, "--help"]) == 0
    captured = capsys.readouterr()
    assert captured.out.startswith(f"Usage: hydrorisk {name} "), captured.out[:200]
    assert "not available in this build" not in captured.out
    assert captured.err == ""


def test_the_console_script_module_answers_help():
    """The entry point itself (a fresh interpreter): ``python -m hydrorisk_gis.cli --help``."""
    repo = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(repo), os.environ.get("PYTHONPATH")]))}
    run = subprocess.run([sys.executable, "-m", "hydrorisk_gis.cli", "--help"], capture_output=True, text=True,
                         timeout=120, cwd=repo, env=env)
    assert run.returncode == 0, run.stderr
    assert "Commands:" in run.stdout and "route" in run.stdout


def test_an_unknown_command_and_a_missing_argument_are_one_line(capfd):
    assert main(["no-such-command"]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert err == ["hydrorisk: error: No such command 'no-such-command'. (see 'hydrorisk --help')"]
    assert main(["route"]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hydrorisk: error: route: ") and "SURFACE" in err[0]


# ----------------------------------------------------------------------------- the checks themselves


def _accepts(param_type, value) -> bool:
    try:
        param_type.convert(value, None, None)
    except click.BadParameter:
        return False
    return True


INTS = [str(v) for v in range(-20, 41)] + ["1.0", "2.5", "", "x", "0x10", " 7 "]
FLOATS = [f"{v / 4:g}" for v in range(-12, 13)] + ["nan", "inf", "-inf", "1e400", "-1e-300", "x", ""]


@pytest.mark.parametrize("param_type, rule", [
    (options.WORKERS, lambda v: v >= 1),
    (options.TILE_SIZE, lambda v: v >= 16),
    (options.BLOCK_ROWS, lambda v: v >= 1),
    (options.COUNT, lambda v: v >= 0),
    (options.SEED, lambda v: 0 <= v <= 4294967295),
])
def test_integer_checks_match_their_stated_range(param_type, rule):
    for text in INTS:
        try:
            value = int(text.strip(), 10)
        except ValueError:
            expected = False  # not a base-10 integer
        else:
            expected = rule(value)
        assert _accepts(param_type, text) is expected, (param_type, text)


@pytest.mark.parametrize("param_type, rule", [
    (options.POSITIVE, lambda v: v > 0),
    (options.NON_NEGATIVE, lambda v: v >= 0),
    (options.ALPHA_G, lambda v: v > 0),
    (options.BETA_1_G, lambda v: v < 0),
])
def test_float_checks_match_their_stated_range(param_type, rule):
    for text in FLOATS:
        try:
            value = float(text)
        except ValueError:
            expected = False
        else:
            expected = math.isfinite(value) and rule(value)
        assert _accepts(param_type, text) is expected, (param_type, text)


def test_defaults_given_as_numbers_are_checked_too():
    """A command's default passes through the same check (a default out of range is a bug, refused)."""
    assert options.WORKERS.convert(1, None, None) == 1
    for bad in (0, 2.5, True, float("nan")):
        assert not _accepts(options.WORKERS, bad)
    assert not _accepts(options.POSITIVE, float("inf"))


def test_vp_models_follow_the_kernel():
    """The CLI's hydroplaning-speed models are the kernel's, without the truck tires' own model."""
    from hydrorisk_gis.kernels.tires import HYDROPLANING_SPEED_MODELS

    assert set(options.VP_MODELS) == set(HYDROPLANING_SPEED_MODELS) - {"horne_far"}


def test_a_wrapped_click_message_stays_one_line():
    from hydrorisk_gis.cli import usage_error_line

    ctx = click.Context(click.Command("route"), info_name="route", parent=click.Context(cli, info_name="hydrorisk"))
    line = usage_error_line(click.UsageError("first part\nsecond part", ctx=ctx))
    assert line == "hydrorisk: error: route: first part second part (see 'hydrorisk route --help')"


def test_cli_and_python_api_agree_on_tiles_and_workers():
    """The WFT options a Python caller gives (ops.wft.options.validate_options) obey the same
    bounds as the command line's --tile-size and --workers: the two checks cannot drift apart."""
    from hydrorisk_gis.errors import InvalidArgumentError
    from hydrorisk_gis.ops.wft.options import WftOptions, validate_options

    for tile, workers in ((15, 1), (16, 1), (16, 0), (2048, 3)):
        cli_ok = _accepts(options.TILE_SIZE, str(tile)) and _accepts(options.WORKERS, str(workers))
        try:
            validate_options(WftOptions(intensity_mm_h=40.0, tile_size=tile, workers=workers))
        except InvalidArgumentError:
            api_ok = False
        else:
            api_ok = True
        assert api_ok is cli_ok, (tile, workers)


def test_tangent_curvature_default_is_the_stages_default():
    """Both spellings on both commands, and the CLI default is the one the kernel and the stages use."""
    import inspect

    from hydrorisk_gis.kernels.operating import grade_and_cross_slope
    from hydrorisk_gis.ops.operating import operating_conditions
    from hydrorisk_gis.ops.potential import PotentialInputs

    kernel = inspect.signature(grade_and_cross_slope).parameters["tangent_curvature_1_m"].default
    assert inspect.signature(operating_conditions).parameters["tangent_curvature_1_m"].default == kernel
    assert PotentialInputs.__dataclass_fields__["tangent_curvature_1_m"].default == kernel
    for name in ("operating", "potential"):
        param = _option(_command(name), "--tangent-curvature")
        assert param is _option(_command(name), "--tangent-curvature-1-m")
        assert param.default == kernel
