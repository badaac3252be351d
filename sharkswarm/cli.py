"""What `shark-runtime` and `shark-policy` share: click commands run as `main(argv) -> exit status`.

`run(group, argv, prog, errors)` runs a click group: a usage error prints click's message and
returns 2, one of `errors` raised by a command prints `prog: error: …` and returns 2, and a
command's int return value is the exit status. `ListOption` is an option that takes every
value up to the next option (`--robots 0 1 2`, as well as `--robots 0 --robots 1`).
"""

from __future__ import annotations

import click

CONTEXT = {"help_option_names": ["-h", "--help"], "max_content_width": 100}


class ListOption(click.Option):
    """A `multiple` option whose one flag may be followed by several values."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, multiple=True, **kwargs)


class Command(click.Command):
    """A command whose ListOptions take every value up to the next option."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        lists = {flag for p in self.params if isinstance(p, ListOption) for flag in p.opts}
        spread, current = [], None
        for arg in args:
            if _is_option(arg):
                current = arg if arg in lists else None
            elif current is not None and spread[-1] != current:
                spread.append(current)  # one more value of the same option
            spread.append(arg)
        return super().parse_args(ctx, spread)


class Group(click.Group):
    """A group whose commands (and sub-groups) are `Command`s."""

    command_class = Command
    group_class = type


def _is_option(arg: str) -> bool:
    return arg.startswith("-") and not arg[1:2].isdigit() and arg != "-"


def run(group: click.Group, argv: list[str] | None, prog: str, errors: tuple[type[Exception], ...]) -> int:
    """Run `group` on `argv` (default: the process's arguments); the exit status (see the module)."""
    try:
        status = group.main(args=argv, prog_name=prog, standalone_mode=False)
    except click.ClickException as err:
        err.show()
        return err.exit_code
    except click.Abort:
        click.echo("Aborted.", err=True)
        return 1
    except errors as err:
        click.echo(f"{prog}: error: {err}", err=True)
        return 2
    return status if isinstance(status, int) else 0
