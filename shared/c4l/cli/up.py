"""`c4l up`: the embedded stack on one machine, stopped cleanly on Ctrl-C / SIGTERM."""

from __future__ import annotations

import signal
import threading
from pathlib import Path

import typer

from c4l.cli.common import fail, writable_dir
from c4l.cli.lock import DataDirLocked, acquire, release
from c4l.stack import Stack, StackError


def up(
    data_dir: Path = typer.Option(Path("./var"), envvar="C4L_DATA_DIR", help="where database, broker and blobs live"),
    host: str = typer.Option("127.0.0.1", envvar="C4L_HOST"),
    curator_port: int = typer.Option(8001, envvar="C4L_CURATOR_PORT"),
    trainer_port: int = typer.Option(8002, envvar="C4L_TRAINER_PORT"),
    evaluator_port: int = typer.Option(8003, envvar="C4L_EVALUATOR_PORT"),
    check: bool = typer.Option(False, "--check", help="start, check health, print the URLs, then stop"),
) -> None:
    """Start the three APIs and one worker per queue on the embedded default."""
    writable_dir(data_dir)
    try:
        lock, stale = acquire(data_dir, "stack")
    except DataDirLocked as exc:
        fail(str(exc))
    if stale:
        typer.echo(f"note: removed a stale lock left by killed process {stale}", err=True)
    stack = Stack(data_dir=data_dir, host=host,
                  ports={"curator": curator_port, "trainer": trainer_port, "evaluator": evaluator_port})
    stopping = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stopping.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            stack.start()
        except StackError as exc:
            fail(str(exc))
        for name, url in stack.urls.items():
            typer.echo(f"{name:<10} {url}   (docs: {url}/docs)")
        typer.echo(f"logs in {data_dir / 'logs'}; Ctrl-C stops everything")
        while not check and not stopping.wait(1.0):
            dead = stack.dead_children()
            if dead:
                fail(f"{dead[0].name} exited with code {dead[0].process.returncode}; stopping the stack "
                     f"(see {data_dir / 'logs' / (dead[0].name + '.log')})")
    finally:
        stack.stop()
        release(lock)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    typer.echo("stopped")
