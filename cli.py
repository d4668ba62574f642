"""voxtaichi command line: a thin layer over the voxtaichi, evo and analysis packages.

Run `python cli.py --help`; every command has its own `--help`. This file assembles the app;
the commands live in commands/, one module per command group.
"""

from __future__ import annotations

import typer

from commands import analyze, coopt, grad, landscape, simulator, status, sweep
from commands.common import TYPER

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

if __name__ == "__main__":
    app()
