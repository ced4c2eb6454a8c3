"""Dataset schemas: a request for a dataset version and the version as read back."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field

from c4l.platform.schemas.base import Id, RequestModel, Seed

PositiveRatio = Annotated[float, Field(gt=0, allow_inf_nan=False)]


class DatasetCreate(RequestModel):
    """`POST /v1/datasets`: extract a scenario from batches (or take them whole) and split the images."""

    scenario: str | Id | None = Field(None, description="name or id; none for a routine dataset")
    batch_ids: list[Id] = Field(min_length=1, max_length=10_000)
    threshold: float | None = Field(None, ge=0, le=1, description="default: the scenario's threshold")
    partition: Literal["mean", "random"] | None = Field(
        None, description="default: mean for an extracted dataset, random for a routine one"
    )
    ratios: list[PositiveRatio] = Field(default_factory=lambda: [4.0, 3.0, 3.0], min_length=3, max_length=3)
    seed: Seed = 0
    augmentation: dict[str, Any] | None = Field(
        None, description="AugmentationPolicy fields (transforms, copies, ...); default: the core's policy"
    )
    name: str | None = Field(None, max_length=200)


class SplitCounts(BaseModel):
    train: int
    val: int
    test: int
    total: int


class DatasetSummary(BaseModel):
    id: int
    name: str | None
    kind: str
    scenario_id: int | None
    scenario: str | None
    threshold: float | None
    vlm_id: str | None
    partition: str
    ratios: list[float]
    seed: int
    batch_ids: list[int]
    created_at: datetime
    counts: SplitCounts


class DatasetRead(DatasetSummary):
    augmentation: dict[str, Any]
    categories: list[dict[str, Any]]
    # per split: count, mean, min, q1, median, q3, max of C; KS statistic and p-value per split pair
    statistics: dict[str, Any] | None
    # the same per split and pair for the images' "severity" attribute (fog beta, glare lift), over the images
    # that carry a finite one; null when none does
    severity_statistics: dict[str, Any] | None = None
    # images above the threshold left out so that each image is in one scenario's family: reason -> count
    # ("in_another_family", "scores_higher_for_another_scenario")
    exclusions: dict[str, int] = {}
