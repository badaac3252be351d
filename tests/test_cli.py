"""sharkswarm/cli.py: what both command lines share."""

import click

from sharkswarm.cli import CONTEXT, Group, ListOption, run


@click.group(cls=Group, context_settings=CONTEXT)
def cli() -> None:
    """A test group."""


@cli.command("pick")
@click.option("--ids", cls=ListOption, type=int, help="ids")
@click.option("--name", default="x", help="a name")
def pick(ids, name) -> int:
    """Echo the ids."""
    click.echo(f"{name}: {list(ids)}")
    return 3 if name == "three" else 0


def test_a_list_option_takes_values_after_one_flag_or_after_each(capsys):
    assert run(cli, ["pick", "--ids", "0", "1", "2", "--name", "a"], "t", (ValueError,)) == 0
    assert run(cli, ["pick", "--ids", "4", "--ids", "5"], "t", (ValueError,)) == 0
    assert capsys.readouterr().out.splitlines() == ["a: [0, 1, 2]", "x: [4, 5]"]


def test_exit_status_usage_errors_and_the_command_errors(capsys):
    assert run(cli, ["pick", "--name", "three"], "t", (ValueError,)) == 3
    assert run(cli, ["pick", "--ids", "one"], "t", (ValueError,)) == 2
    assert "Invalid value for '--ids'" in capsys.readouterr().err
    assert run(cli, ["--help"], "t", (ValueError,)) == 0


def test_a_command_error_is_one_line(capsys):
    @cli.command("fail")
    def fail() -> None:
        """Fail."""
        raise ValueError("no pool")

    assert run(cli, ["fail"], "t", (ValueError,)) == 2
    assert capsys.readouterr().err == "t: error: no pool\n"
