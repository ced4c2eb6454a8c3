"""The `c4l` command line: the embedded stack, data generation, benchmarks and API clients."""

from __future__ import annotations

import typer

from c4l.cli.db import db_app
from c4l.cli.eval import eval_command
from c4l.cli.synth import synth
from c4l.cli.up import up
from c4l.cli.vlm import vlm_app

app = typer.Typer(help="VLM-C4L: teach a detector corner cases without forgetting.", no_args_is_help=True,
                  pretty_exceptions_enable=False)
app.command("up")(up)
app.command("synth")(synth)
app.command("eval")(eval_command)
app.add_typer(db_app, name="db")
app.add_typer(vlm_app, name="vlm")

if __name__ == "__main__":
    app()
