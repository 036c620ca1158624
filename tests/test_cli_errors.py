"""Every `lcn` subcommand's usage errors: one line on stderr and exit code 2; `--help` still
prints the usage, with every option's default; the defaults come from tools.options; and the
refusals of options that mean nothing for the host, link or controller chosen.

The subcommands are discovered from `tools.cli.COMMANDS` (and their own subcommands, such as
`qtable show`, from the parser), so a new command is covered without touching this file.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import pytest

from firmware import CONTROLLERS
from tools import cli, options

ROOT = Path(__file__).resolve().parents[1]


def leaves(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    """(command words, parser) of every subcommand that takes no further subcommand."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, parser
    for action in subs:
        for name, sp in action.choices.items():
            yield from leaves(sp, path + (name,))


def minimal_argv(parser: argparse.ArgumentParser) -> list[str]:
    """Values for the required options and positionals, so that a bad option is what fails."""
    argv: list[str] = []
    for a in parser._actions:
        if isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        value = str(sorted(a.choices)[0]) if a.choices else "1"
        if not a.option_strings:
            argv.append(value if a.choices else "x")
        elif a.required:
            argv += [a.option_strings[0], value]
    return argv


PARSER = cli.build_parser()
COMMANDS = sorted(leaves(PARSER))
IDS = [" ".join(words) for words, _ in COMMANDS]


def test_every_command_of_cli_commands_is_covered():
    tops = {words[0] for words, _ in COMMANDS}
    assert tops == {name for name, *_ in cli.COMMANDS}
    assert len(COMMANDS) >= len(cli.COMMANDS)


def lcn(argv: list[str]) -> subprocess.CompletedProcess:
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "tools.cli", *argv], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=120)


def one_line(stderr: str) -> str:
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr and "usage:" not in stderr
    return lines[0]


@pytest.mark.parametrize("words, parser", COMMANDS, ids=IDS)
def test_a_bad_option_is_one_line_and_exit_2(words, parser):
    """A real process: the exit code and stderr a user sees."""
    proc = lcn([*words, *minimal_argv(parser), "--no-such-option"])
    assert proc.returncode == 2, proc.stderr
    line = one_line(proc.stderr)
    prog = "lcn " + " ".join(words)
    assert line == f"{prog}: error: unrecognized arguments: --no-such-option; see `{prog} --help`"
    assert proc.stdout == ""


def typed_option(parser: argparse.ArgumentParser) -> argparse.Action | None:
    for a in parser._actions:
        if a.option_strings and a.type in (int, float):
            return a
    return None


@pytest.mark.parametrize("words, parser", COMMANDS, ids=IDS)
def test_a_bad_value_and_a_missing_argument_are_one_line_and_exit_2(words, parser, capsys):
    cases = []
    opt = typed_option(parser)
    if opt is not None:
        cases.append(([*minimal_argv(parser), opt.option_strings[0], "not-a-number"], "invalid"))
    if any(a.required or not a.option_strings for a in parser._actions if not isinstance(a, argparse._HelpAction)):
        cases.append(([], "required"))
    for argv, word in cases:
        assert cli.main([*words, *argv]) == 2
        out, err = capsys.readouterr()
        line = one_line(err)
        assert line.startswith(f"lcn {' '.join(words)}: error: ") and word in line, line
        assert line.endswith("--help`") and out == ""


@pytest.mark.parametrize("words, parser", COMMANDS, ids=IDS)
def test_help_prints_the_usage_and_every_default(words, parser, capsys):
    assert cli.main([*words, "--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: lcn {' '.join(words)}")
    text = " ".join(out.split())
    for a in parser._actions:
        if a.option_strings and a.default not in (None, False, [], argparse.SUPPRESS) and a.help:
            flat = " ".join(parser._get_formatter()._expand_help(a).split())  # as printed, %(default)s filled in
            assert "default" in flat and flat in text, a.option_strings


def test_no_command_unknown_command_and_version():
    proc = lcn([])
    assert proc.returncode == 2 and one_line(proc.stderr).startswith("lcn: error: ")
    proc = lcn(["no-such-command"])
    assert proc.returncode == 2 and "invalid choice" in one_line(proc.stderr)
    proc = lcn(["--version"])
    assert proc.returncode == 0 and proc.stderr == ""
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("lcn ") and any(ln.startswith("numpy ") for ln in lines)


# -- one meaning, one default per option name --------------------------------------------------

#: Options whose name is shared by commands that mean different things by it, and why.
DIFFERENT = {
    "--port": "the TCP port of two different servers (can-hub, serial-pair)",
    "--seed": "lcn train: the first episode's seed, 1000, apart from the evaluation seeds 0-9",
    "--robots": "lcn bench: a list of swarm sizes",
    "--ticks": "lcn bench: a list, one per size",
    "--robot-id": "lcn sim-robot: the bodies, a list (1, 1,3, 1-8; robot 1 when left out); lcn bridge: its one robot",
}


def all_options():
    found: dict[str, dict[str, argparse.Action]] = {}
    for words, parser in COMMANDS:
        for a in parser._actions:
            for o in a.option_strings:
                if o.startswith("--") and o != "--help":
                    found.setdefault(o, {})[" ".join(words)] = a
    return found


def test_an_option_shared_by_commands_has_one_default():
    for name, where in all_options().items():
        if len(where) < 2 or name in DIFFERENT:
            continue
        defaults = {cmd: a.default for cmd, a in where.items()}
        assert len({repr(v) for v in defaults.values()}) == 1, (name, defaults)


def test_the_defaults_are_tools_options():
    opts = all_options()
    for cmd, a in opts["--deadline-ms"].items():
        assert a.default == options.DEADLINE_MS, cmd
    for name, value in (("--baud", options.SERIAL_BAUD), ("--can-bitrate", options.CAN_BITRATE),
                        ("--can-interface", options.CAN_INTERFACE)):
        assert {a.default for a in opts[name].values()} == {value}, name
    assert {a.help for a in opts["--quiet"].values()} == {options.QUIET_HELP}
    for cmd, a in opts["--controller"].items():
        want = set(options.LEARNERS) if cmd == "train" else set(CONTROLLERS)
        assert set(a.choices) == want, cmd
    run = dict(COMMANDS)[("run",)]
    for dest, default in {**options.HIL_OPTIONS, **options.CAN_ONLY, **options.SERIAL_ONLY}.items():
        assert run.get_default(dest) == default, dest


# -- refusals: an option that means nothing here -----------------------------------------------


def refused(argv: list[str], capsys, tmp_path) -> str:
    out = ["--out", str(tmp_path / "o")] if argv[0] in ("run", "export") else []
    rc = cli.main([*argv, *out])
    o, err = capsys.readouterr()
    assert rc == 2, err
    line = one_line(err)
    assert line.startswith(f"lcn {argv[0]}: error: ")
    assert not (tmp_path / "o").exists()
    return line


@pytest.mark.parametrize("argv, words", [
    # CAN options without --host can, even at their default value (typed is typed)
    (["--can-bitrate", "5"], "--can-bitrate is a CAN-bus option: add --host can"),
    (["--can-bitrate", "1000000"], "--can-bitrate is a CAN-bus option: add --host can"),
    (["--can-interface", "virtual"], "--can-interface is a CAN-bus option: add --host can"),
    (["--host", "serial", "--can-channel", "can0"], "--can-channel is a CAN-bus option"),
    # serial options without --host serial
    (["--baud", "9600"], "--baud is a serial-line option: add --host serial"),
    (["--host", "can", "--fault-flip", "0.1"], "--fault-flip is a serial-line option"),
    # plant options without a host
    (["--deadline-ms", "1000"], "--deadline-ms is a hardware-in-the-loop option"),
    (["--watchdog-ticks", "2"], "--watchdog-ticks is a hardware-in-the-loop option"),
    (["--can-log", "bus.log"], "--can-log is a hardware-in-the-loop option"),
])
def test_run_refuses_an_option_of_another_host(argv, words, capsys, tmp_path):
    assert words in refused(["run", "--ticks", "5", "--no-png", "--quiet", *argv], capsys, tmp_path)


@pytest.mark.parametrize("argv, words", [
    (["--serial-port", "loop://", "--can-bitrate", "500000"], "--can-bitrate is a CAN option"),
    (["--can-interface", "virtual", "--baud", "9600"], "--baud is a serial-line option"),
])
def test_bridge_refuses_an_option_of_the_other_link(argv, words, capsys, tmp_path):
    assert words in refused(["bridge", "--controller", "hrsf-hardcoded", "--robot-id", "1", *argv], capsys, tmp_path)


def test_node_refuses_an_option_of_the_other_link(capsys, tmp_path):
    line = refused(["node", "--node-id", "1", "--controller", "hrsf-hardcoded", "--baud", "1000000"], capsys, tmp_path)
    assert "--baud is a serial-line option: add --serial-port URL" in line


TABLE = str(ROOT / "tables" / "hrsf-rl" / "hrsf-rl.qt")


@pytest.mark.parametrize("argv", [
    ["run", "--controller", "hrsf-hardcoded", "--frozen"],
    ["run", "--controller", "lrsf-hardcoded", "--greedy"],
    ["run", "--controller", "hrsf-hardcoded", "--qtable", TABLE],
    ["run", "--frozen"],  # the default controller does not learn
    ["bridge", "--controller", "hrsf-hardcoded", "--robot-id", "1", "--serial-port", "loop://", "--qtable", TABLE],
    ["export", "--controller", "lrsf-hardcoded", "--target", "c", "--qtable", TABLE],
])
def test_rl_only_options_are_refused_for_a_controller_that_does_not_learn(argv, capsys, tmp_path):
    line = refused(argv, capsys, tmp_path)
    assert f"is for the learning controllers ({', '.join(options.LEARNERS)})" in line and "does not learn" in line


@pytest.fixture
def misfits(tmp_path):
    """A truncated table and another controller's, for hrsf-rl."""
    from simhost.qtfile import QTableFile, write_qt

    cut = tmp_path / "cut.qt"
    cut.write_bytes(Path(TABLE).read_bytes()[:-5])
    other = write_qt(tmp_path / "lrsf.qt", QTableFile("lrsf-rl", 4, 8, (0,) * 32))
    return [str(cut), str(other)]


@pytest.mark.parametrize("argv", [
    ["run", "--controller", "hrsf-rl", "--ticks", "5", "--no-png", "--quiet"],
    ["run", "--controller", "hrsf-rl", "--host", "can", "--ticks", "5", "--no-png", "--quiet"],
    ["bridge", "--controller", "hrsf-rl", "--robot-id", "1", "--serial-port", "loop://"],
    ["export", "--controller", "hrsf-rl", "--target", "c"],
], ids=["run", "run --host can (the nodes' table)", "bridge", "export"])
def test_a_table_that_does_not_fit_is_refused_everywhere(argv, misfits, capsys, tmp_path):
    """One rule: a table that does not fit its controller is refused (exit 2, one line) by every
    command that boots a robot from one; none goes on from a default table."""
    for table in misfits:
        line = refused([*argv, "--qtable", table], capsys, tmp_path)
        assert "Q-table refused" in line and Path(table).name in line, line


# -- the generators: python -m tools.gen_tables / tools.gen_dbc --------------------------------


@pytest.mark.parametrize("module, output", [("tools.gen_tables", ROOT / "firmware" / "_tables.py"),
                                            ("tools.gen_dbc", ROOT / "hal" / "lcn.dbc")])
def test_generators_print_help_and_refuse_bad_options_without_writing(module, output):
    before = (output.read_bytes(), output.stat().st_mtime_ns)
    run = lambda *argv: subprocess.run([sys.executable, "-m", module, *argv], cwd=ROOT, capture_output=True,  # noqa: E731
                                       text=True, timeout=120)
    proc = run("--help")
    assert proc.returncode == 0 and proc.stdout.startswith(f"usage: python -m {module}") and "--check" in proc.stdout
    proc = run("--no-such-option")
    assert proc.returncode == 2
    assert one_line(proc.stderr) == (f"python -m {module}: error: unrecognized arguments: --no-such-option; "
                                     f"see `python -m {module} --help`")
    proc = run("--check")
    assert proc.returncode == 0 and "is current" in proc.stdout, proc.stderr
    assert (output.read_bytes(), output.stat().st_mtime_ns) == before  # none of these wrote the file


def test_the_librarys_defaults_are_the_commands():
    """simhost's own keyword defaults (for Python users: LinkOptions, FaultSpec, BusPlant) are the
    values tools/options.py gives the commands: a default changed in one place only fails here."""
    import inspect

    from simhost.links import LinkOptions
    from simhost.plant import BusPlant
    from simhost.transport import FaultSpec

    lo = LinkOptions()
    assert (lo.deadline_s * 1000.0, lo.watchdog_ticks, lo.boot_timeout_s) == \
        (options.DEADLINE_MS, options.WATCHDOG_TICKS, options.BOOT_TIMEOUT_S)
    assert (lo.can_interface, lo.can_bitrate, lo.baud, lo.nodes) == \
        (options.CAN_INTERFACE, options.CAN_BITRATE, options.SERIAL_BAUD, options.HIL_OPTIONS["nodes"])
    assert FaultSpec().delay_p == options.FAULT_DELAY_P
    plant = inspect.signature(BusPlant).parameters
    assert plant["deadline_s"].default * 1000.0 == options.DEADLINE_MS
    assert plant["boot_timeout_s"].default == options.BOOT_TIMEOUT_S
    assert plant["bitrate"].default == options.CAN_BITRATE


@pytest.mark.parametrize("args", [["run", "--host", "can"], ["bridge", "--controller", "hrsf-hardcoded", "--robot-id", "1",
                                                             "--serial-port", "loop://"],
                                  ["sim-robot", "--serial-port", "loop://"]])
def test_one_deadline_range_everywhere(args, capsys):
    """--deadline-ms takes the same range in every command: more than 0, at most DEADLINE_MS_MAX."""
    for bad in ("0", "nan", str(int(options.DEADLINE_MS_MAX) + 1)):
        assert cli.main([*args, "--deadline-ms", bad]) == 2
        line = capsys.readouterr().err
        assert line.count("\n") == 1 and "--deadline-ms" in line and "600000" in line, line
