"""Offline demo VLM: a small open_clip model trained on DriveSynth captions, so scores mean something here."""

from __future__ import annotations

import json
import math
import os
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import open_clip
import torch
from safetensors.torch import save_file

from c4l import __version__
from c4l.ml.precision import DEFAULT_PRECISION
from c4l.ml.vlm.confidence import (
    expected_calibration_error,
    extract,
    fit_logit_scale,
    scenario_similarities,
)
from c4l.ml.vlm.demo_training import captioned_set, fit_demo_vlm, loss_description, recipe_number
from c4l.ml.vlm.graded import (
    CALIBRATION_ROWS,
    GRADED_CALIBRATION_ROWS,
    GRADED_CEILING,
    GRADED_FLOOR,
    GRADED_RANK_WEIGHT,
    GRADED_WEIGHT,
    ScenarioPromptTokens,
    SeverityScale,
    scenario_targets,
)
from c4l.ml.vlm.preprocess import DEFAULT_PREPROCESS
from c4l.ml.vlm.prompts import BUILTIN_SCENARIOS
from c4l.ml.vlm.recipe import (
    CARD_FILE,
    CARD_FORMAT,
    DEFAULT_CALIBRATION_N,
    DEFAULT_EPOCHS,
    DEFAULT_EVAL_N,
    DEFAULT_N_IMAGES,
    DEMO_MODEL_CFG,
    DEMO_MODEL_NAME,
    DEMO_RECIPE,
    TARGET_SCENARIOS,
    WEIGHTS_FILE,
)
from c4l.ml.vlm.scorer import VlmScorer, file_sha256, quiet_open_clip, torch_threads

# Stage callback: (stage, done, total), e.g. ("train", 3, 10) after epoch 3 of 10.
ProgressFn = Callable[[str, int, int], None]

_config_dir: tempfile.TemporaryDirectory[str] | None = None


def register_model_config(name: str, cfg: dict[str, Any]) -> None:
    """Make an architecture known to open_clip by name; re-registering the same config is a no-op."""
    global _config_dir
    wanted = json.loads(json.dumps(cfg))  # tuples → lists, as open_clip reads it back from JSON
    existing = open_clip.get_model_config(name)
    if existing is not None:
        if existing != wanted:
            raise ValueError(f"open_clip already has a different config named {name!r}")
        return
    # open_clip only registers configs from JSON files; keep them in one temp dir for the process
    if _config_dir is None:
        _config_dir = tempfile.TemporaryDirectory(prefix="c4l-open-clip-configs-")
    path = Path(_config_dir.name) / f"{name}.json"
    path.write_text(json.dumps(wanted))
    open_clip.add_model_config(path)


def register_demo_config() -> str:
    """Register the demo architecture with open_clip and return its name."""
    register_model_config(DEMO_MODEL_NAME, DEMO_MODEL_CFG)
    return DEMO_MODEL_NAME


@dataclass(frozen=True)
class ExtractionScore:
    """Zero-shot extraction quality of one scenario against DriveSynth's true domains."""

    scenario: str
    threshold: float
    true_positives: int
    false_positives: int
    false_negatives: int

    @property
    def precision(self) -> float:
        """TP / (TP + FP); 1.0 when nothing was extracted."""
        extracted = self.true_positives + self.false_positives
        return self.true_positives / extracted if extracted else 1.0

    @property
    def recall(self) -> float:
        """TP / (TP + FN); 1.0 when the set holds no image of the scenario."""
        actual = self.true_positives + self.false_negatives
        return self.true_positives / actual if actual else 1.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form with precision and recall."""
        return {**asdict(self), "precision": self.precision, "recall": self.recall}


@dataclass(frozen=True)
class DemoVlmReport:
    """What train_demo_vlm made, how long it took and how well it extracts the built-in scenarios."""

    path: str
    vlm_id: str
    model_name: str
    sha256: str
    training: dict[str, Any]
    timing: dict[str, float]
    final_loss: float
    eval_set: dict[str, Any]
    scores: dict[str, ExtractionScore] = field(default_factory=dict)
    calibration: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (the card's report section)."""
        data = asdict(self)
        data["scores"] = {name: score.to_dict() for name, score in self.scores.items()}
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DemoVlmReport:
        """Inverse of `to_dict`."""
        scores = {
            name: ExtractionScore(
                scenario=s["scenario"], threshold=s["threshold"], true_positives=s["true_positives"],
                false_positives=s["false_positives"], false_negatives=s["false_negatives"],
            )
            for name, s in data["scores"].items()
        }
        return cls(**{**data, "scores": scores})

    def meets_targets(self, precision: float = 0.95, recall: float = 0.90) -> bool | None:
        """Whether fog and light_pollution reach the zero-shot targets; None when not evaluated."""
        if not all(s in self.scores for s in TARGET_SCENARIOS):
            return None
        scores = [self.scores[s] for s in TARGET_SCENARIOS]
        return all(s.precision >= precision and s.recall >= recall for s in scores)

    def summary(self) -> str:
        """Human-readable lines for the CLI."""
        lines = [
            f"demo VLM  {self.vlm_id}",
            f"  weights   {self.path}",
            f"  trained   {self.training['n_images']} DriveSynth images x {self.training['epochs']} epochs, "
            f"seed {self.training['seed']}, {self.training['threads']} threads",
            f"  time      data {self.timing['data_s']:.1f} s, train {self.timing['train_s']:.1f} s, "
            f"eval {self.timing['eval_s']:.1f} s, total {self.timing['total_s']:.1f} s wall "
            f"(data + train {self.timing.get('data_and_train_cpu_s', float('nan')):.1f} s CPU)",
            f"  eval set  fresh mixed DriveSynth, n={self.eval_set['n']}, seed {self.eval_set['seed']} "
            "(in-distribution: the training captions contain the prompts; not zero-shot)"
            if self.scores else "  eval set  none (quick mode: in-distribution evaluation skipped)",
        ]
        if self.calibration:
            c = self.calibration
            lines.append(
                f"  calibrated logit scale {c['logit_scale']:.2f} (trained {c['trained_logit_scale']:.2f}) on "
                f"{c['n']} held-out frames, seed {c['seed']}: ECE {c['ece_trained']:.3f} -> {c['ece_calibrated']:.3f}"
            )
        for name, score in self.scores.items():
            mark = " (target P>=0.95 R>=0.90)" if name in TARGET_SCENARIOS else ""
            lines.append(
                f"  {name:<16} precision {score.precision:.3f}  recall {score.recall:.3f}  "
                f"(tp {score.true_positives}, fp {score.false_positives}, fn {score.false_negatives}){mark}"
            )
        return "\n".join(lines)


def _render(n: int, seed: int, size: tuple[int, int]) -> list[Any]:
    """A mixed DriveSynth set (imported lazily: DriveSynth is only needed to train or evaluate)."""
    from c4l.ml.synth import generate

    return generate("mixed", n, seed, size=size)


def evaluate_extraction(
    scorer: VlmScorer, images: Sequence[np.ndarray], domains: Sequence[str], *, batch_size: int = 64
) -> dict[str, ExtractionScore]:
    """Zero-shot precision/recall of every built-in scenario at its default threshold against true domains."""
    embeddings = scorer.encode_images(images, batch_size=batch_size)
    truth = np.asarray(domains)
    scores = {}
    for name, scenario in BUILTIN_SCENARIOS.items():
        picked = extract(scorer.score_embeddings(embeddings, scenario), scenario.threshold)
        actual = truth == name
        scores[name] = ExtractionScore(
            scenario=name,
            threshold=scenario.threshold,
            true_positives=int(np.sum(picked & actual)),
            false_positives=int(np.sum(picked & ~actual)),
            false_negatives=int(np.sum(~picked & actual)),
        )
    return scores


def calibrate_logit_scale(
    scorer: VlmScorer, images: Sequence[np.ndarray], domains: Sequence[str], *, batch_size: int = 64,
    targets: np.ndarray | None = None, rows: str = "all",
) -> dict[str, Any]:
    """Temperature scaling on held-out frames: the logit scale whose C_s best predicts the true domain.

    One scale for every built-in scenario (each image is a positive of its own domain's scenario and a
    negative of the others'); returns it with the trained scale and the ECE of both on these frames.
    `targets` (n, S; `graded.scenario_targets`) fits the scale to the graded soft targets instead of the
    0/1 domain labels; the ECE is always against the true domains. `rows="positives"` (graded targets
    only) fits on each scenario's own frames alone, the rows whose target is above 0
    (`graded.CALIBRATION_ROWS` says why).
    """
    if rows not in CALIBRATION_ROWS:
        raise ValueError(f"rows must be one of {', '.join(CALIBRATION_ROWS)}, got {rows!r}")
    if rows == "positives" and targets is None:
        raise ValueError("rows='positives' needs graded targets: with 0/1 labels every positive asks for scale 100")
    embeddings = scorer.encode_images(images, batch_size=batch_size)
    truth = np.asarray(domains)
    sims = np.vstack([
        scenario_similarities(embeddings, scorer.scenario_embeddings(scenario))
        for scenario in BUILTIN_SCENARIOS.values()
    ])
    labels = np.concatenate([truth == name for name in BUILTIN_SCENARIOS])
    trained = scorer.logit_scale
    fit_to = labels if targets is None else np.asarray(targets, np.float64).T.ravel()
    fitted_rows = fit_to > 0 if rows == "positives" else np.ones(fit_to.shape, bool)
    if not fitted_rows.any():
        raise ValueError("no held-out frame of any built-in scenario to calibrate on")
    fitted = fit_logit_scale(sims[fitted_rows], fit_to[fitted_rows])

    def ece(scale: float) -> float:
        logits = scale * sims
        weights = np.exp(logits - logits.max(axis=1, keepdims=True))
        return round(expected_calibration_error(weights[:, 0] / weights.sum(axis=1), labels), 4)

    return {
        "method": "temperature scaling (binary log loss over every built-in scenario"
        + (", graded soft targets" if targets is not None else "")
        + (", each scenario's own frames only)" if rows == "positives" else ")"),
        "rows": rows, "n": len(images), "n_rows": int(fitted_rows.sum()),
        "trained_logit_scale": round(trained, 4), "logit_scale": round(fitted, 4),
        "ece_trained": ece(trained), "ece_calibrated": ece(fitted),
    }


def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Write through a temp file in the same directory and rename, so readers never see half a file."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def train_demo_vlm(
    out_path: str | Path,
    *,
    n_images: int = DEFAULT_N_IMAGES,
    seed: int = 0,
    epochs: int = DEFAULT_EPOCHS,
    size: tuple[int, int] = (160, 96),
    threads: int = 2,
    batch_size: int = 64,
    lr: float = 3e-3,
    eval_n: int = DEFAULT_EVAL_N,
    eval_seed: int | None = None,
    calibration_n: int = DEFAULT_CALIBRATION_N,
    graded_weight: float = GRADED_WEIGHT,
    graded_range: tuple[float, float] = (GRADED_FLOOR, GRADED_CEILING),
    rank_weight: float = GRADED_RANK_WEIGHT,
    calibration_rows: str = GRADED_CALIBRATION_ROWS,
    progress: ProgressFn | None = None,
) -> DemoVlmReport:
    """Train the demo open_clip model on DriveSynth captions with ClipLoss; write weights + card to out_path.

    `size` is DriveSynth's render size (W, H) for training; the eval set is a fresh mixed set at DriveSynth's
    default size with `eval_seed` (default seed + 10_000), scored zero-shot with the built-in prompts;
    eval_n=0 skips it (the demo's quick mode). Before the evaluation the logit scale is calibrated on
    `calibration_n` more fresh mixed frames (seed + 20_000; `calibrate_logit_scale`) and written into the
    weights, so every scorer of this VLM applies it; calibration_n=0 keeps the trained scale.
    `graded_weight` > 0 adds the graded C_s loss (`c4l.ml.vlm.graded`) to ClipLoss, and the calibration
    then fits the same soft targets; 0 trains with ClipLoss alone and calibrates on the true domains.
    `graded_range` is the (floor, ceiling) of the soft targets, `rank_weight` the weight of the graded
    loss's pairwise severity ranking (0: the cross-entropy alone), `calibration_rows` which held-out rows
    the graded calibration fits (`calibrate_logit_scale`'s `rows`; "all" was recipe 3's). Only the
    defaults are the current recipe.
    """
    _check_training_args(n_images, batch_size, epochs, eval_n, calibration_n, graded_weight, rank_weight,
                         calibration_rows)
    # recipe 1 calibrates on 0/1 domain labels, where only every row makes sense
    calibration_rows = calibration_rows if graded_weight > 0 else "all"
    SeverityScale({}, *graded_range)  # refuses a bad target range before anything is rendered
    out_dir = Path(out_path)
    out_dir.mkdir(parents=True, exist_ok=True)
    eval_seed = seed + 10_000 if eval_seed is None else eval_seed
    if eval_seed == seed:
        raise ValueError("eval_seed must differ from the training seed")
    report_progress = progress or (lambda stage, done, total: None)
    started, cpu_started = time.perf_counter(), time.process_time()
    # fork the global RNG: training seeds torch, the caller's random stream stays untouched
    with torch_threads(threads), torch.random.fork_rng(devices=[]):
        name = register_demo_config()
        torch.manual_seed(seed)
        with quiet_open_clip():
            model, _, preprocess = open_clip.create_model_and_transforms(name, pretrained=None)
        tokenizer = open_clip.get_tokenizer(name)

        report_progress("data", 0, n_images)
        samples = _render(n_images, seed, size)
        severity_scale = SeverityScale.from_samples(samples, *graded_range) if graded_weight > 0 else None
        data = captioned_set(samples, preprocess, tokenizer, severity_scale)
        del samples
        prompts = ScenarioPromptTokens.build(tokenizer) if severity_scale is not None else None
        report_progress("data", n_images, n_images)
        data_s = time.perf_counter() - started

        loss = fit_demo_vlm(
            model, data, epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, prompts=prompts,
            graded_weight=graded_weight, rank_weight=rank_weight,
            on_epoch=lambda done: report_progress("train", done, epochs),
        )
        train_s = time.perf_counter() - started - data_s
        # CPU seconds next to wall seconds: on a shared machine the wall clock mostly measures the neighbours
        train_cpu_s = time.process_time() - cpu_started

        weights = out_dir / WEIGHTS_FILE
        # drop a previous card first: while the weights change, the entry reads as absent, never as corrupt
        (out_dir / CARD_FILE).unlink(missing_ok=True)
        state = {k: v.detach().contiguous() for k, v in model.state_dict().items()}
        _atomic_write(weights, lambda tmp: save_file(state, str(tmp), metadata={"model_name": name}))
        scorer = scorer_from_weights(weights, name, threads=threads)
        calibration = None
        if calibration_n > 0:
            report_progress("calibrate", 0, calibration_n)
            calibration = _calibrate_into_weights(scorer, weights, state, name, calibration_n, seed + 20_000,
                                                  severity_scale, calibration_rows)
            scorer = scorer_from_weights(weights, name, threads=threads)
            report_progress("calibrate", calibration_n, calibration_n)

        eval_started = time.perf_counter()
        scores = _evaluate(scorer, eval_n, eval_seed, report_progress)
        eval_s = time.perf_counter() - eval_started

    report = DemoVlmReport(
        path=str(weights),
        vlm_id=scorer.vlm_id,
        model_name=name,
        sha256=file_sha256(weights),
        training={
            "data": "DriveSynth mixed (default mix), captions",
            "n_images": n_images, "epochs": epochs, "seed": seed, "size": list(size), "threads": threads,
            "batch_size": batch_size, "lr": lr, "loss": loss_description(graded_weight, graded_range, rank_weight),
        },
        timing={
            "data_s": round(data_s, 2), "train_s": round(train_s, 2), "eval_s": round(eval_s, 2),
            "total_s": round(time.perf_counter() - started, 2),
            "data_and_train_cpu_s": round(train_cpu_s, 2),
        },
        final_loss=loss,
        eval_set={"domain": "mixed", "n": eval_n, "seed": eval_seed, "size": list(_default_size())},
        scores=scores,
        calibration=calibration,
    )
    _write_card(out_dir, report, recipe_number(graded_weight, graded_range, rank_weight, calibration_rows))
    return report


def _check_training_args(n_images: int, batch_size: int, epochs: int, eval_n: int, calibration_n: int,
                         graded_weight: float, rank_weight: float, calibration_rows: str) -> None:
    """Refuse a training request that cannot run or would measure nothing, before anything is rendered."""
    if calibration_rows not in CALIBRATION_ROWS:
        raise ValueError(f"calibration_rows must be one of {', '.join(CALIBRATION_ROWS)}, got {calibration_rows!r}")
    if n_images < batch_size:
        raise ValueError(f"n_images ({n_images}) must be at least batch_size ({batch_size})")
    if epochs < 1 or eval_n < 0 or calibration_n < 0 or not graded_weight >= 0 or not rank_weight >= 0:
        raise ValueError(
            "epochs must be >= 1, eval_n >= 0, calibration_n >= 0, graded_weight >= 0 and rank_weight >= 0"
        )


def _evaluate(
    scorer: VlmScorer, eval_n: int, eval_seed: int, report_progress: ProgressFn
) -> dict[str, ExtractionScore]:
    """Extraction scores on `eval_n` fresh mixed frames of `eval_seed` at DriveSynth's default size (none for 0)."""
    if eval_n <= 0:
        return {}
    report_progress("eval", 0, eval_n)
    eval_samples = _render(eval_n, eval_seed, _default_size())
    images, domains = [s.image for s in eval_samples], [s.domain for s in eval_samples]
    scores = evaluate_extraction(scorer, images, domains)
    report_progress("eval", eval_n, eval_n)
    return scores


def _write_card(out_dir: Path, report: DemoVlmReport, recipe: int | str) -> None:
    """The card: architecture, weights' sha256, recipe and report; written last, it marks a usable cache entry."""
    card = {
        "format": CARD_FORMAT,
        "recipe": recipe,
        "model_name": report.model_name,
        "model_cfg": DEMO_MODEL_CFG,
        "weights": WEIGHTS_FILE,
        "sha256": report.sha256,
        "vlm_id": report.vlm_id,
        "c4l_version": __version__,
        "open_clip_version": open_clip.__version__,
        "report": report.to_dict(),
    }
    _atomic_write(out_dir / CARD_FILE, lambda tmp: tmp.write_text(json.dumps(card, indent=2)))


def _calibrate_into_weights(
    scorer: VlmScorer, weights: Path, state: dict[str, torch.Tensor], model_name: str, n: int, seed: int,
    severity_scale: SeverityScale | None, rows: str = "all",
) -> dict[str, Any]:
    """Calibrate the logit scale on n fresh mixed frames of `seed` and rewrite the weights with it.

    With a `severity_scale` the scale fits the graded soft targets (the recipe's own), else the 0/1 domains.
    Returns the calibration record for the card.
    """
    held_out = _render(n, seed, _default_size())
    calibration = calibrate_logit_scale(
        scorer, [s.image for s in held_out], [s.domain for s in held_out],
        targets=None if severity_scale is None else scenario_targets(held_out, severity_scale), rows=rows,
    )
    calibration["seed"] = seed
    state["logit_scale"] = torch.full_like(state["logit_scale"], math.log(calibration["logit_scale"]))
    _atomic_write(weights, lambda tmp: save_file(state, str(tmp), metadata={"model_name": model_name}))
    return calibration


def _default_size() -> tuple[int, int]:
    """DriveSynth's default render size, the size users upload."""
    from c4l.ml.synth import DEFAULT_SIZE

    return tuple(DEFAULT_SIZE)


def scorer_from_weights(
    path: str | Path, model_name: str, *, threads: int | None = None, preprocess: str = DEFAULT_PREPROCESS,
    precision: str = DEFAULT_PRECISION,
) -> VlmScorer:
    """Scorer from demo weights (safetensors) for an already registered architecture."""
    return VlmScorer.from_checkpoint(path, model_name, threads=threads, preprocess=preprocess, precision=precision)


def read_card(path: str | Path) -> dict[str, Any]:
    """The demo VLM's JSON card from its directory (or from the weights file next to it)."""
    path = Path(path)
    card_path = path / CARD_FILE if path.is_dir() else path.parent / CARD_FILE
    card = json.loads(card_path.read_text())
    if card.get("format") != CARD_FORMAT:
        raise ValueError(f"{card_path}: not a demo VLM card (format {card.get('format')!r})")
    return card


def is_current_recipe(card: dict[str, Any]) -> bool:
    """Whether a demo VLM card was trained by this version's default recipe (`recipe.DEMO_RECIPE`)."""
    return card.get("recipe", 1) == DEMO_RECIPE


def load_demo_vlm(
    path: str | Path, *, threads: int | None = None, preprocess: str = DEFAULT_PREPROCESS,
    precision: str = DEFAULT_PRECISION,
) -> VlmScorer:
    """Scorer from a directory written by train_demo_vlm; refuses weights whose sha256 is not the card's."""
    path = Path(path)
    card = read_card(path)
    weights = path / card["weights"] if path.is_dir() else path
    register_model_config(card["model_name"], card["model_cfg"])
    scorer = scorer_from_weights(weights, card["model_name"], threads=threads, preprocess=preprocess,
                                 precision=precision)
    if f"/sha256:{card['sha256']}" not in scorer.vlm_id:
        raise ValueError(f"{weights}: sha256 differs from its card; run `c4l vlm train-demo --force`")
    return scorer


def demo_report(path: str | Path) -> DemoVlmReport:
    """The training report stored in a demo VLM's card."""
    return DemoVlmReport.from_dict(read_card(path)["report"])
