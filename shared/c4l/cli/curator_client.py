"""Client commands for the curator, over HTTP: `c4l upload`, `c4l batches`, `c4l datasets`, `c4l scenarios`."""

from __future__ import annotations

import json
import mimetypes
import os
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

import typer
from pydantic import BaseModel
from rich.console import Console
from rich.progress import BarColumn, DownloadColumn, Progress, TextColumn, TimeRemainingColumn, TransferSpeedColumn
from rich.table import Column, Table

from c4l.cli.common import fail, jsonable, service_calls
from c4l.platform.client import UPLOAD_TIMEOUT, ApiError, SuiteClient, UploadFile, validated
from c4l.platform.schemas.batches import BatchRead
from c4l.platform.schemas.datasets import DatasetCreate, DatasetRead

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".webp")
ARCHIVE_SUFFIXES = (".zip", ".tar", ".tar.gz", ".tgz")
FINISHED = ("done", "failed")

out = Console()
err = Console(stderr=True)

batches_app = typer.Typer(help="Uploaded batches on the curator.", no_args_is_help=True)
datasets_app = typer.Typer(help="Dataset versions on the curator (extracted or routine).", no_args_is_help=True)
scenarios_app = typer.Typer(help="Corner-case scenarios (prompt ensembles) on the curator.", no_args_is_help=True)

UrlOption = typer.Option(None, "--url", help="Curator URL (env C4L_CURATOR_URL; default http://127.0.0.1:8001).")
JsonOption = typer.Option(False, "--json", help="Print the server's JSON instead of a summary.")


def _curator_error(client: SuiteClient, exc: ApiError) -> str:
    """The curator's commands name the request that failed, and how to start the stack."""
    if exc.status == 0:
        cause = exc.__cause__
        return (f"cannot reach the curator at {client.base_url('curator')} ({type(cause).__name__}: {cause}); "
                "start the stack with `c4l up` or pass --url")
    return f"{exc.where}: {exc.status} {exc.detail}"


def curator(url: str | None) -> AbstractContextManager[SuiteClient]:
    """The client for one curator command: --url over settings, long reads (big batches), one-line errors."""
    return service_calls(_curator_error, curator_url=url, timeout_s=UPLOAD_TIMEOUT)


def _dump(value: BaseModel | list[BaseModel]) -> str:
    return json.dumps(jsonable(value), indent=2)


class _ProgressFile:
    """A file opened only while httpx streams it (thousands of files, few descriptors); reports bytes read."""

    def __init__(self, path: Path, advance: Callable[[int], None]) -> None:
        self.path = path
        self.size = path.stat().st_size
        self._advance = advance
        self._pos = 0
        self._handle: Any = None

    def tell(self) -> int:
        return self._pos

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        base = {os.SEEK_SET: 0, os.SEEK_CUR: self._pos, os.SEEK_END: self.size}[whence]
        self._pos = base + offset
        if self._handle is not None:
            self._handle.seek(self._pos)
        return self._pos

    def read(self, size: int = -1) -> bytes:
        if self._handle is None:
            self._handle = open(self.path, "rb")  # noqa: SIM115 - closed at end of stream
            self._handle.seek(self._pos)
        data = self._handle.read(size)
        self._pos += len(data)
        self._advance(len(data))
        if not data:
            self._handle.close()
            self._handle = None
        return data


def upload_files(directory: Path) -> list[tuple[str, Path]]:
    """(name sent, path) for every image and archive under `directory` (or the one file it names)."""
    if directory.is_file():
        return [(directory.name, directory)]
    found = []
    for path in sorted(directory.rglob("*")):
        lowered = path.name.lower()
        if path.is_file() and (lowered.endswith(IMAGE_SUFFIXES) or lowered.endswith(ARCHIVE_SUFFIXES)):
            found.append((path.relative_to(directory).as_posix(), path))
    return found


def _print_batch(batch: BatchRead, scenario: str | None = None) -> None:
    counts = batch.counts
    out.print(f"batch {batch.id}{' (' + batch.name + ')' if batch.name else ''}: "
              f"[bold]{batch.status}[/bold]  job {batch.job_id}  VLM {batch.vlm_id or '-'}")
    out.print(f"  files {counts.files}  accepted {counts.accepted}  rejected {counts.rejected}  "
              f"new images {counts.new_images}  annotated {counts.annotated_images}")
    if batch.error:
        out.print(f"  [red]error: {batch.error}[/red]")
    if batch.rejections:
        table = Table("rejected file", "reason", title="rejections", title_justify="left")
        for rejection in batch.rejections[:50]:
            table.add_row(rejection.file_name, rejection.reason)
        out.print(table)
        if len(batch.rejections) > 50:
            out.print(f"  ... and {len(batch.rejections) - 50} more (see --json)")
    if batch.extractions:
        table = Table("scenario", "threshold", "extracted", "scored", title="extraction (C >= threshold)",
                      title_justify="left")
        for row in batch.extractions:
            style = "bold green" if row.scenario == scenario else None
            table.add_row(row.scenario, f"{row.threshold:.2f}", str(row.extracted), str(row.scored), style=style)
        out.print(table)


def _wait_scored(client: SuiteClient, batch: BatchRead, timeout_s: float) -> BatchRead:
    deadline = time.monotonic() + timeout_s
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  console=err, transient=True) as progress:
        task = progress.add_task("scoring (queued)", total=None)
        while batch.status not in FINISHED:
            if time.monotonic() > deadline:
                fail(f"batch {batch.id} is still {batch.status} after {timeout_s:.0f} s; check it later "
                     f"with `c4l batches show {batch.id}`")
            time.sleep(0.5)
            batch = client.get_batch(batch.id)
            job = batch.progress or {}
            progress.update(task, description=f"scoring ({job.get('stage', batch.status)})",
                            total=job.get("total_steps"), completed=job.get("step", 0))
    return batch


def upload(
    directory: Path = typer.Argument(..., exists=True, help="Folder of images / archives, or one file."),
    annotations: Path | None = typer.Option(
        None, "--annotations", "-a", exists=True, dir_okay=False,
        help="COCO JSON matched by file name (default: DIR/annotations.json when present)."),
    scenario: str | None = typer.Option(None, "--scenario", "-s", help="Scenario to highlight in the summary."),
    name: str | None = typer.Option(None, "--name", help="Batch name."),
    wait: bool = typer.Option(True, "--wait/--no-wait", help="Wait until the batch is scored."),
    timeout_s: float = typer.Option(3600.0, "--timeout", help="Seconds to wait for scoring."),
    url: str | None = UrlOption,
    as_json: bool = JsonOption,
) -> None:
    """Upload a folder of images and archives as one batch, wait for scoring, print the batch summary."""
    files = upload_files(directory)
    if not files:
        fail(f"no images ({', '.join(IMAGE_SUFFIXES)}) or archives ({', '.join(ARCHIVE_SUFFIXES)}) in {directory}")
    if annotations is None and directory.is_dir() and (directory / "annotations.json").is_file():
        annotations = directory / "annotations.json"
        err.print(f"annotations: {annotations}")
    with curator(url) as client:
        if scenario:
            client.get_scenario(scenario)  # fail before uploading anything
        total = sum(path.stat().st_size for _, path in files)
        columns = (TextColumn("uploading {task.fields[n]} files"), BarColumn(), DownloadColumn(),
                   TransferSpeedColumn(), TimeRemainingColumn())
        with Progress(*columns, console=err, transient=True) as progress:
            task = progress.add_task("upload", total=total, n=len(files))

            def advance(n: int) -> None:
                progress.advance(task, n)

            parts: list[UploadFile] = [
                (sent, _ProgressFile(path, advance), mimetypes.guess_type(path.name)[0] or "application/octet-stream")
                for sent, path in files]
            coco: UploadFile | None = None
            if annotations is not None:
                coco = (annotations.name, _ProgressFile(annotations, lambda _n: None), "application/json")
            batch = client.upload_batch(parts, annotations=coco, name=name)
        if wait:
            batch = _wait_scored(client, batch, timeout_s)
    if as_json:
        typer.echo(_dump(batch))
    else:
        _print_batch(batch, scenario)
    if batch.status == "failed":
        raise typer.Exit(1)


@batches_app.command("show")
def show_batch(batch_id: int, url: str | None = UrlOption, as_json: bool = JsonOption) -> None:
    """Print a batch's status, counts, rejections and extraction counts."""
    with curator(url) as client:
        batch = client.get_batch(batch_id)
    if as_json:
        typer.echo(_dump(batch))
    else:
        _print_batch(batch)


def _ratios(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.replace(":", ",").split(",")]
    except ValueError:
        fail(f"--ratios {text!r}: write three numbers like 4,3,3")
    if len(values) != 3:
        fail(f"--ratios {text!r}: give three numbers (train, val, test)")
    return values


def _print_dataset(dataset: DatasetRead) -> None:
    counts = dataset.counts
    what = f"scenario {dataset.scenario} (C >= {dataset.threshold})" if dataset.scenario else "routine"
    out.print(f"dataset {dataset.id}{' (' + dataset.name + ')' if dataset.name else ''}: {what}, "
              f"{dataset.partition} partition {':'.join(f'{r:g}' for r in dataset.ratios)}, "
              f"seed {dataset.seed}, batches {dataset.batch_ids}")
    out.print(f"  VLM {dataset.vlm_id or '-'}")
    out.print(f"  train {counts.train}  val {counts.val}  test {counts.test}  total {counts.total}")
    augmentation = dataset.augmentation or {}
    if augmentation:
        out.print(f"  augmentation: {', '.join(augmentation.get('transforms', []))} x{augmentation.get('copies')}")
    if dataset.statistics:
        _print_split_statistics(dataset.statistics, "confidence", "C")
    if dataset.severity_statistics:  # how strongly the corner case shows (fog beta, glare lift), per split
        _print_split_statistics(dataset.severity_statistics, "severity", "severity")


def _print_split_statistics(stats: dict, title: str, symbol: str) -> None:
    """A `split_statistics` summary: count, mean and quartiles per split, then the KS statistic per pair."""
    table = Table("split", "n", f"mean {symbol}", "q1", "median", "q3", title=title, title_justify="left")
    for split, row in stats["splits"].items():
        cells = [row.get(k) for k in ("mean", "q1", "median", "q3")]
        table.add_row(split, str(row["count"]), *("-" if c is None else f"{c:.3f}" for c in cells))
    out.print(table)
    pairs = ", ".join(f"{pair} {v['statistic']:.3f} (p {v['pvalue']:.2f})" for pair, v in stats["ks"].items()
                      if v["statistic"] is not None)
    out.print(f"  KS statistic ({title}): {pairs or '-'}")


@datasets_app.command("create")
def create_dataset(
    batch: list[int] = typer.Option(..., "--batch", "-b", help="Batch id (repeat for several)."),
    scenario: str | None = typer.Option(None, "--scenario", "-s", help="Scenario name or id to extract."),
    routine: bool = typer.Option(False, "--routine", help="Take the batches whole (no extraction)."),
    threshold: float | None = typer.Option(None, "--threshold", help="C threshold (default: the scenario's)."),
    partition: str | None = typer.Option(None, "--partition", help="mean | random (default: mean; random if routine)."),
    ratios: str = typer.Option("4,3,3", "--ratios", help="train,val,test ratios."),
    seed: int = typer.Option(0, "--seed"),
    copies: int | None = typer.Option(None, "--copies", help="Augmented copies per training image (default 2)."),
    transforms: str | None = typer.Option(None, "--transforms",
                                           help="Comma list (default: blur,color,rotate,scale,hflip)."),
    name: str | None = typer.Option(None, "--name"),
    url: str | None = UrlOption,
    as_json: bool = JsonOption,
) -> None:
    """Create a dataset version from scored batches and print its splits and confidence statistics."""
    if bool(scenario) == routine:
        fail("name a --scenario to extract, or pass --routine to take the batches whole")
    augmentation: dict[str, Any] = {}
    if copies is not None:
        augmentation["copies"] = copies
    if transforms is not None:
        augmentation["transforms"] = [t.strip() for t in transforms.split(",") if t.strip()]
    fields = {"scenario": scenario, "batch_ids": batch, "threshold": threshold, "partition": partition,
              "ratios": _ratios(ratios), "seed": seed, "augmentation": augmentation or None, "name": name}
    with curator(url) as client:
        dataset = client.create_dataset(validated(DatasetCreate, fields, where="POST /v1/datasets"))
    if as_json:
        typer.echo(_dump(dataset))
    else:
        _print_dataset(dataset)


@datasets_app.command("show")
def show_dataset(dataset_id: int, url: str | None = UrlOption, as_json: bool = JsonOption) -> None:
    """Print a dataset's split counts, confidence statistics and augmentation policy."""
    with curator(url) as client:
        dataset = client.get_dataset(dataset_id)
    if as_json:
        typer.echo(_dump(dataset))
    else:
        _print_dataset(dataset)


@datasets_app.command("list")
def list_datasets(url: str | None = UrlOption, as_json: bool = JsonOption) -> None:
    """List dataset versions, newest first."""
    with curator(url) as client:
        rows = client.list_datasets()
    if as_json:
        typer.echo(_dump(rows))
        return
    table = Table("id", "name", "kind", "scenario", "partition", "train", "val", "test", "batches")
    for d in rows:
        c = d.counts
        table.add_row(str(d.id), d.name or "", d.kind, d.scenario or "-", d.partition,
                      str(c.train), str(c.val), str(c.test), ",".join(map(str, d.batch_ids)))
    out.print(table)


@datasets_app.command("coco")
def export_coco(
    dataset_id: int,
    split: str | None = typer.Option(None, "--split", help="train | val | test (default: all splits)."),
    output: Path = typer.Option(..., "--out", "-o", dir_okay=False, help="Where to write the COCO JSON."),
    url: str | None = UrlOption,
) -> None:
    """Write a dataset's COCO export (one split or all) to a file."""
    with curator(url) as client:
        coco = client.dataset_coco(dataset_id, split=split)
    output.write_text(json.dumps(coco))
    err.print(f"wrote {output}: {len(coco['images'])} images, {len(coco['annotations'])} annotations")


@scenarios_app.command("list")
def list_scenarios(url: str | None = UrlOption, as_json: bool = JsonOption) -> None:
    """List scenarios with their thresholds and prompts."""
    with curator(url) as client:
        rows = client.list_scenarios()
    if as_json:
        typer.echo(_dump(rows))
        return
    table = Table("id", Column("name", no_wrap=True), "threshold", "built-in", "prompts (pos / neutral)",
                  "first positive prompt")
    for s in rows:
        table.add_row(str(s.id), s.name, f"{s.threshold:.2f}", "yes" if s.builtin else "",
                      f"{len(s.positive_prompts)} / {len(s.neutral_prompts)}", s.positive_prompts[0])
    out.print(table)


@scenarios_app.command("show")
def show_scenario(ref: str, url: str | None = UrlOption) -> None:
    """Print one scenario (by name or id) as JSON."""
    with curator(url) as client:
        typer.echo(_dump(client.get_scenario(ref)))
