"""`c4l synth`: write a DriveSynth dataset (images, COCO annotations, per-image domain meta)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from c4l.ml.synth import DOMAINS, MIXED, SynthInputError, parse_size, write_dataset

_DOMAINS = ", ".join((*DOMAINS, MIXED))


def synth(
    out: Annotated[
        Path, typer.Option("--out", help="Output directory; must be absent or empty (see --overwrite).")
    ],
    domain: Annotated[str, typer.Option("--domain", help=f"One of: {_DOMAINS}.")],
    n: Annotated[int, typer.Option("--n", help="Number of images.")],
    seed: Annotated[int, typer.Option("--seed", help="Seed; the same arguments give the same bytes.")] = 0,
    size: Annotated[str, typer.Option("--size", help="Image size WxH.")] = "320x192",
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace an existing non-empty --out.")
    ] = False,
) -> None:
    """Write DIR/images/*.png, DIR/annotations.json (COCO) and DIR/meta.json for one domain or a mix."""
    try:
        path = write_dataset(out, domain, n, seed, parse_size(size), overwrite=overwrite)
    except SynthInputError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    except OSError as exc:
        typer.echo(f"error: could not write {out}: {exc.strerror or exc}", err=True)
        raise typer.Exit(1) from None
    typer.echo(f"wrote {n} {domain} images to {path}")
