"""Checkpoint retention: which epoch checkpoints a training job keeps, recorded where the garbage collector looks.

Every epoch writes a checkpoint (the resume point, recorded on the job row). With `keep="best"` the job keeps the
selected epoch's and the last one's while it can still resume, and only the selected one once it succeeded;
`"best+last"` keeps both for good; `"all"` keeps every epoch. The kept list lives in the job's progress while it
runs and on the model's card after; a checkpoint leaves the list (into `checkpoints_dropped`, in the same
write) before its blob is deleted, so a crash in between never leaves a list naming a missing blob, and the
attempt that resumes deletes what the dead one dropped (after success, `c4l gc` does). The resume point is
never dropped while the job runs.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from typing import Any

from c4l.platform.blobs import BlobStore
from c4l.platform.jobs.lifecycle import JobContext
from c4l.platform.schemas.jobs import CheckpointKeep
from c4l.platform.storage import blob_references

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StoredCheckpoint:
    """One epoch's training state in the blob store; `mtime` is when this job wrote it."""

    epoch: int
    sha256: str
    bytes: int
    mtime: float


def kept_epochs(epochs: set[int], *, best: int, last: int, keep: CheckpointKeep, finished: bool) -> set[int]:
    """The epochs whose checkpoints stay: the best always, the last while running (or always with best+last)."""
    if keep == "all":
        return set(epochs)
    kept = {best}
    if not finished or keep == "best+last":
        kept.add(last)
    return kept & epochs


class CheckpointRetention:
    """Records each epoch's checkpoint on the job and deletes the ones its policy no longer keeps."""

    def __init__(self, ctx: JobContext, blobs: BlobStore, keep: CheckpointKeep, *, resumed_from: int | None,
                 previous: dict[str, Any]) -> None:
        self.ctx, self.blobs, self.keep = ctx, blobs, keep
        recorded = [StoredCheckpoint(**c) for c in previous.get("checkpoints") or []]
        if ctx.checkpoint and ctx.checkpoint_epoch and ctx.checkpoint not in {c.sha256 for c in recorded}:
            # the last attempt died between recording its resume point and its kept list
            info = blobs.stat(ctx.checkpoint)
            if info is not None:
                recorded.append(StoredCheckpoint(ctx.checkpoint_epoch, ctx.checkpoint, info.size, info.mtime))
        self.checkpoints = recorded
        # the last attempt died after recording a checkpoint's drop and before deleting its blob
        self._release([StoredCheckpoint(**c) for c in previous.get("checkpoints_dropped") or []])
        # what a run that starts over will write again is garbage now
        self.keep_only({c.epoch for c in recorded if resumed_from is not None and c.epoch <= resumed_from})

    def epoch_stored(
        self, epoch: int, sha256: str, *, best_epoch: int, progress: dict[str, Any] | None = None
    ) -> None:
        """Make this epoch's checkpoint the resume point, then delete what the policy no longer keeps.

        The resume point, the kept list and the epoch's `progress` (its history) commit together; the dropped
        checkpoints' blobs go only after that, so a kill in between leaves garbage, never a missing blob.
        """
        info = self.blobs.stat(sha256)
        stored = StoredCheckpoint(epoch, sha256, info.size if info else 0, info.mtime if info else 0.0)
        candidates = [c for c in self.checkpoints if c.epoch != epoch] + [stored]
        kept = kept_epochs({c.epoch for c in candidates}, best=best_epoch, last=epoch, keep=self.keep,
                           finished=False)
        self.checkpoints = [c for c in candidates if c.epoch in kept]
        dropped = [c for c in candidates if c.epoch not in kept]
        self.ctx.save_checkpoint(sha256, epoch, **self._lists(dropped), **(progress or {}))
        self._release(dropped)

    def after_success(self, best_epoch: int) -> set[int]:
        """The epochs kept once the model row exists."""
        last = max((c.epoch for c in self.checkpoints), default=best_epoch)
        return kept_epochs({c.epoch for c in self.checkpoints}, best=best_epoch, last=last, keep=self.keep,
                           finished=True)

    def card(self, epochs: set[int]) -> dict[str, Any]:
        """The policy and the checkpoints kept under it, for the model card."""
        kept = [c for c in self.checkpoints if c.epoch in epochs]
        return {"keep": self.keep, "kept": [{"epoch": c.epoch, "sha256": c.sha256, "bytes": c.bytes} for c in kept]}

    def keep_only(self, epochs: set[int]) -> None:
        """Record the kept list on the job (written at once), then delete the checkpoints that left it."""
        dropped = [c for c in self.checkpoints if c.epoch not in epochs]
        self.checkpoints = [c for c in self.checkpoints if c.epoch in epochs]
        self.ctx.progress(**self._lists(dropped))
        self.ctx.flush()
        self._release(dropped)

    def _lists(self, dropped: list[StoredCheckpoint]) -> dict[str, Any]:
        """The job's progress fields: the kept list, and the dropped ones whose blobs go next (a resumed
        attempt deletes them if this one dies first, so a kill leaves no garbage behind)."""
        return {"checkpoints": [asdict(c) for c in self.checkpoints],
                "checkpoints_dropped": [asdict(c) for c in dropped]}

    def _release(self, dropped: list[StoredCheckpoint]) -> None:
        """Delete each dropped checkpoint unless another row names the same bytes or they were written again."""
        if not dropped:
            return
        with self.ctx.factory() as session:
            named = blob_references(session, only={c.sha256 for c in dropped}, except_job=self.ctx.job_id)
        for checkpoint in dropped:
            if checkpoint.sha256 in named:
                continue
            if self.blobs.delete_if_untouched(checkpoint.sha256, since=checkpoint.mtime):
                log.info("job %s: checkpoint of epoch %s deleted (keep=%s)", self.ctx.job_id, checkpoint.epoch,
                         self.keep)
