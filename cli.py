"""voxtaichi command line: a thin layer over the voxtaichi, evo and analysis packages.

Run `python cli.py --help`; every command has its own `--help`. This file assembles the app;
the commands live in commands/, one module per command group.
"""

from __future__ import annotations

import sys

import typer

from commands import analyze, coopt, grad, landscape, simulator, status, sweep
from commands.common import TYPER, click_errors

app = typer.Typer(add_completion=False, **TYPER,
                  help="EvoGym-faithful soft-robot simulation, the landscape sweep and gradient "
                       "training (python cli.py COMMAND --help).")

# `--help` lists the top-level commands in this order, then the groups in theirs.
for command in (simulator.simulate, simulator.bench, simulator.screen, sweep.sweep,
                simulator.render, simulator.draw, status.status):
    app.command()(command)
app.add_typer(simulator.space_app, name="space")
app.add_typer(landscape.app, name="landscape")
app.add_typer(grad.app, name="grad")
app.add_typer(analyze.app, name="analyze")
app.add_typer(coopt.app, name="coopt")



def main(argv: list[str] | None = None) -> int:
    """Runs the app and returns its exit code; a usage error (an unknown command or option, a
    value out of range or of the wrong type) is one line, as every other bad input."""
    command = typer.main.get_command(app)
    try:
        return command.main(args=argv, prog_name="cli.py", standalone_mode=False) or 0
    except click_errors.NoArgsIsHelpError as err:   # a group without its command: its help
        err.show()
        return err.exit_code
    except click_errors.UsageError as err:
        where = f"{err.ctx.command_path}: " if err.ctx is not None else ""
        hint = f" ({err.ctx.command_path} --help)" if err.ctx is not None else ""
        typer.secho(f"error: {where}{err.format_message()}{hint}", fg=typer.colors.RED, err=True)
        return err.exit_code
    except click_errors.ClickException as err:
        err.show()
        return err.exit_code
    except typer.Abort:
        typer.echo("Aborted!", err=True)
        return 1


if __name__ == "__main__":
    sys.exit(main())
