"""Personalisation (paper sec. 4.1.2): teach a trained model the speaking style of one more speaker
from a short reference of their (audio, motion).

The face model gets a NEW style: the one-hot style embedding grows by one input (a new column of
the bias-free Linear), started from the existing style under which the base model explains the
reference best ("nearest") or from the mean of the existing ones ("mean"). Then chosen parameter
groups are fine-tuned with the training objective of Eq. (4) (x0 MSE + 10 x velocity MSE, audio
dropped for 10 % of the windows so guidance keeps working):
- "style_out": the new style row and the output layer (what the authors' code fine-tunes);
- "decoder": also the U-Net's decoder (up-sampling path with its audio infusions and blocks);
- "all": every parameter of the face U-Net (the paper's text: "the entire model").
The audio encoder stays frozen in every group: the head model was trained on its features, and a
minute of speech is far too little to retrain it. So each clip's features are computed once.
The existing styles' rows never change (Adam without weight decay leaves zero-gradient entries
alone), but shared layers do, so the old styles of a personalised model move a little too.

Early stopping: every `eval_every` steps the denoising loss on the held-out part of the reference
(fixed windows, timesteps and noise, so it is a deterministic function of the weights) is
measured; the best weights are kept and `patience` evaluations without improvement end the run.

`PersonaliseJob` is a generator like pipeline.GenerationJob: iterate it for progress (Blender's
modal operator advances it on a timer and may drop it after any step); `personalise()` drains
it with a progress callback and `should_stop`.
"""
from __future__ import annotations

import copy
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..core.emotion import NEUTRAL, emotion_features
from ..core.errors import UserError
from ..core.timing import MODEL_FPS
from ..generation.diffusion import Schedule
from ..generation.pipeline import encode_window
from ..models.card import CARD_NAME
from ..models.checkpoint import save_model
from ..models.model import TalkingHeadModel
from .limits import DEFAULT_STEPS, PARAM_GROUPS
from .training import Clip, _masked_mse, _velocity

INIT_CHOICES = ("nearest", "mean")
MIN_TRAIN_SECONDS = 5.0  # below this there are too few distinct windows to learn anything
RECOMMENDED_SECONDS = 30.0  # the paper's Table 3: 30 s suffice, 5 s do not
# Fixed evaluation windows overlap by half and are scored at this many spread-out noise levels:
# a held-out loss precise enough that early stopping follows the weights, not the sampling.
_TIMESTEPS_PER_WINDOW = 8
_MAX_SELECTION_WINDOWS = 64


@dataclass
class PersonaliseConfig:
    """Defaults measured by tools/personalise_report.py on a synthetic speaker outside the training
    styles: the whole face U-Net at 3e-4 from the mean row had the smallest style distance over
    30, 60 and 100 s of reference with the best lip sync; the authors' style_out group reached
    about 70 % of its lip-sync gain. The nearest start scored the same as the mean one."""

    style_name: str = "personal"
    params: str = "all"
    steps: int = DEFAULT_STEPS
    lr: float = 3e-4
    batch: int = 32
    window: int = 30  # frames, as the face model was trained
    eval_every: int = 25
    patience: int = 6  # evaluations without a better held-out loss before stopping
    init: str = "mean"
    vel_weight: float = 10.0
    cond_drop: float = 0.1
    closure_weight: float | None = None  # None: the value the base model was trained with
    seed: int = 0

    def check(self) -> None:
        if self.params not in PARAM_GROUPS:
            raise UserError(f"Unknown parameter group {self.params!r}; choose {', '.join(PARAM_GROUPS)}.")
        if self.init not in INIT_CHOICES:
            raise UserError(f"Unknown style initialisation {self.init!r}; choose {', '.join(INIT_CHOICES)}.")
        if not self.style_name or not self.style_name.strip():
            raise UserError("The new style needs a name.")
        if not (1 <= self.steps <= 100_000) or self.batch < 1 or self.eval_every < 1 or self.patience < 1:
            raise UserError("Steps, batch, evaluation interval and patience must be positive.")
        if not (0.0 < self.lr < 1.0) or self.window < 4:
            raise UserError("The learning rate must be between 0 and 1 and the window at least 4 frames.")


@dataclass
class PersonaliseProgress:
    phase: str  # "preparing", "training" or "done"
    step: int
    total: int
    val_loss: float | None = None
    best_val_loss: float | None = None

    @property
    def fraction(self) -> float:
        return self.step / self.total if self.total else 0.0


@dataclass
class PersonaliseResult:
    model: TalkingHeadModel
    report: dict = field(default_factory=dict)


# --- the model: one more style -------------------------------------------------------------------

def add_style(model: TalkingHeadModel, name: str, row: torch.Tensor) -> None:
    """Grow the face network's one-hot style embedding by one input whose embedding is `row`."""
    if name in model.styles:
        raise UserError(f"The model already has a style named {name!r}; choose another name.")
    old = model.face.style
    grown = nn.Linear(old.in_features + 1, old.out_features, bias=False)
    with torch.no_grad():
        grown.weight[:, :-1] = old.weight
        grown.weight[:, -1] = row
    model.face.style = grown
    model.face.config["n_styles"] = grown.in_features
    model.styles.append(name)
    model.default_style = name


def _one_hot(model: TalkingHeadModel, index: int, batch: int) -> torch.Tensor:
    style = torch.zeros(batch, len(model.styles))
    style[:, index] = 1.0
    return style


def trainable_parameters(model: TalkingHeadModel, group: str) -> list[nn.Parameter]:
    """Unfreeze exactly `group` of the face network (everything else frozen) and return it."""
    face = model.face
    chosen = {"style_out": [face.style, face.out],
              "decoder": [face.style, face.out, face.up, face.up_audio, face.up_blocks],
              "all": [face]}[group]
    for module in model.modules().values():
        module.requires_grad_(False)
    for module in chosen:
        module.requires_grad_(True)
    return [p for p in face.parameters() if p.requires_grad]


# --- data: clips with their features, and windows of them ------------------------------------------

@dataclass
class _Prepared:
    features: torch.Tensor  # (T, A) audio features on the model grid
    x0: torch.Tensor  # (T, F) normalised face
    weight: torch.Tensor  # (T,) per-frame loss weight

    @property
    def n_frames(self) -> int:
        return int(self.x0.shape[0])


def _prepare(model: TalkingHeadModel, clips: list[Clip], closure_weight: float) -> list[_Prepared]:
    out = []
    with torch.no_grad():
        for clip in clips:
            n = clip.n_frames
            features = encode_window(model, clip.samples, n, 0, n)
            weight = torch.ones(n)
            if closure_weight and model.layout.kind == "arkit":
                # As in training (engine/learning/training.py): shut-lip frames weigh more, so closures stay.
                from ..speech.phonemes import lip_aperture_proxy

                shut = lip_aperture_proxy(clip.face, model.layout.face) < 0.5
                weight += closure_weight * torch.from_numpy(shut.astype(np.float32))
            out.append(_Prepared(features, model.face_norm.encode(torch.from_numpy(clip.face)), weight))
    return out


def _windows(clips: list[_Prepared], picks: list[tuple[int, int]], w: int):
    """Stack windows (clip index, start frame); past a clip's end the last frame is held, weight 0."""
    feats, x0, weight = [], [], []
    for ci, start in picks:
        clip = clips[ci]
        frames = np.arange(start, start + w)
        idx = torch.from_numpy(np.minimum(frames, clip.n_frames - 1))
        inside = torch.from_numpy((frames < clip.n_frames).astype(np.float32))
        feats.append(clip.features[idx])
        x0.append(clip.x0[idx])
        weight.append(clip.weight[idx] * inside)
    return torch.stack(feats), torch.stack(x0), torch.stack(weight)


@dataclass
class _FixedSet:
    """Windows scored at fixed timesteps and noise: a deterministic held-out loss."""

    features: torch.Tensor
    x0: torch.Tensor
    weight: torch.Tensor
    t: torch.Tensor
    noise: torch.Tensor

    @classmethod
    def tile(cls, clips: list[_Prepared], w: int, n_steps: int, seed: int, limit: int | None = None):
        picks = [(ci, s) for ci, c in enumerate(clips) for s in range(0, max(1, c.n_frames - w // 2), w // 2)]
        if limit is not None and len(picks) > limit:
            keep = np.random.default_rng(seed).choice(len(picks), limit, replace=False)
            picks = [picks[i] for i in sorted(keep)]
        feats, x0, weight = _windows(clips, picks, w)
        k = _TIMESTEPS_PER_WINDOW
        rng = np.random.default_rng(seed)
        fractions = (np.arange(k)[None] + rng.random((len(picks), k))) / k  # one per stratum
        t = torch.from_numpy(np.minimum((fractions * n_steps).astype(np.int64), n_steps - 1).reshape(-1))
        gen = torch.Generator().manual_seed(seed)
        return cls(feats.repeat_interleave(k, 0), x0.repeat_interleave(k, 0), weight.repeat_interleave(k, 0),
                   t, torch.randn(len(picks) * k, w, x0.shape[2], generator=gen))


class _RandomWindows:
    """Training batches: windows drawn in proportion to clip length, audio dropped for `cond_drop`
    of them (so guidance keeps its unconditional branch), random timesteps and noise."""

    def __init__(self, clips: list[_Prepared], seed: int):
        self.clips = clips
        lengths = np.array([c.n_frames for c in clips], np.float64)
        self.p = lengths / lengths.sum()
        self.rng = np.random.default_rng(seed)
        self.gen = torch.Generator().manual_seed(seed)

    def draw(self, batch: int, w: int, cond_drop: float, n_steps: int):
        picks = [(int(ci), int(self.rng.integers(0, max(1, self.clips[ci].n_frames - w + 1))))
                 for ci in self.rng.choice(len(self.clips), size=batch, p=self.p)]
        feats, x0, weight = _windows(self.clips, picks, w)
        drop = torch.rand(batch, generator=self.gen) < cond_drop
        feats = torch.where(drop[:, None, None], torch.zeros_like(feats), feats)
        t = torch.randint(0, n_steps, (batch,), generator=self.gen)
        return feats, x0, weight, t, torch.randn(x0.shape, generator=self.gen)


def _neutral(model: TalkingHeadModel, feats: torch.Tensor) -> torch.Tensor | None:
    """The emotion condition of a reference: neutral, given (None for a model without the input).
    The reference is the character's own way of speaking, and a take asks for it as Neutral; the
    emotions are then added on top of the learnt style as on any other."""
    if not model.emotion_dim:
        return None
    return torch.from_numpy(emotion_features([NEUTRAL], [1.0])).to(feats.dtype).expand(*feats.shape[:2], -1)


def _loss(model, schedule, x0, feats, weight, style, t, noise, vel_weight):
    """Eq. (4) on a batch of windows: x0 MSE + vel_weight x velocity MSE, per-frame weights."""
    pred = model.face(schedule.q_sample(x0, t, noise), t, feats, style, _neutral(model, feats))
    vel_w = weight[:, 1:] * weight[:, :-1]
    return _masked_mse(pred, x0, weight) + vel_weight * _masked_mse(_velocity(pred), _velocity(x0), vel_w)


def _fixed_loss(model, schedule, fixed: _FixedSet, style_index: int, vel_weight: float, chunk: int = 128) -> float:
    total, weight_sum = 0.0, 0.0
    with torch.no_grad():
        for a in range(0, fixed.t.shape[0], chunk):
            b = slice(a, a + chunk)
            n = fixed.t[b].shape[0]
            frames = float(fixed.weight[b].sum())
            total += frames * float(_loss(model, schedule, fixed.x0[b], fixed.features[b], fixed.weight[b],
                                          _one_hot(model, style_index, n), fixed.t[b], fixed.noise[b], vel_weight))
            weight_sum += frames
    return total / max(weight_sum, 1e-9)


def style_losses(model: TalkingHeadModel, schedule, fixed: _FixedSet, vel_weight: float):
    """Yield the denoising loss on `fixed` under each existing style's one-hot, in style order
    (one at a time, so a caller can report progress between them)."""
    for index in range(len(model.styles)):
        yield _fixed_loss(model, schedule, fixed, index, vel_weight)


# --- the job ---------------------------------------------------------------------------------

def seconds_of(clips: list[Clip]) -> float:
    return sum(c.n_frames for c in clips) / MODEL_FPS


def check_reference(model: TalkingHeadModel, train: list[Clip], val: list[Clip]) -> None:
    """Clear errors for references that cannot personalise this model."""
    n_face = len(model.layout.face)
    for clip in train + val:
        if clip.face.ndim != 2 or clip.face.shape[1] != n_face:
            raise UserError(f"The reference motion has {clip.face.shape[-1]} face channels but the model has "
                            f"{n_face} ({model.layout.kind}); they must be the model's channels.")
        if not np.isfinite(clip.face).all() or not np.isfinite(clip.samples).all():
            raise UserError("The reference holds values that are not finite numbers.")
    if seconds_of(train) < MIN_TRAIN_SECONDS:
        raise UserError(f"Personalisation needs at least {MIN_TRAIN_SECONDS:.0f} s of reference to train on "
                        f"({RECOMMENDED_SECONDS:.0f} s or more recommended); this one has {seconds_of(train):.1f} s.")
    if not val:
        raise UserError("Personalisation needs a held-out part of the reference for early stopping.")
    spread = np.concatenate([c.face for c in train]).std(axis=0)
    if not (spread > 1e-6).any():
        raise UserError("The reference motion does not move: every face channel holds one value.")
    loud = max(float(np.abs(c.samples).max()) if c.samples.size else 0.0 for c in train)
    if loud < 1e-4:
        raise UserError("The reference audio is silent.")


class PersonaliseJob:
    """Iterate it for PersonaliseProgress; afterwards `result` holds a PersonaliseResult.

    The base model is never changed: the job works on a copy.
    """

    def __init__(self, base: TalkingHeadModel, train: list[Clip], val: list[Clip],
                 config: PersonaliseConfig | None = None):
        self.config = config or PersonaliseConfig()
        self.config.check()
        if self.config.style_name in base.styles:
            raise UserError(f"The model already has a style named {self.config.style_name!r}; choose another name.")
        check_reference(base, train, val)
        self.base, self.train, self.val = base, train, val
        self.result: PersonaliseResult | None = None
        self._stop_requested = False

    def request_stop(self) -> None:
        """End after the current step, keeping the best weights so far."""
        self._stop_requested = True

    def __iter__(self):
        self.result = yield from self._run()

    def _run(self):
        cfg, started = self.config, time.perf_counter()
        yield PersonaliseProgress("preparing", 0, cfg.steps)
        model = copy.deepcopy(self.base).eval()
        model.card = {}
        schedule = Schedule.cosine()
        closure = cfg.closure_weight if cfg.closure_weight is not None else _base_closure_weight(self.base)
        train = _prepare(model, self.train, closure)
        val = _prepare(model, self.val, closure)
        w = cfg.window
        val_set = _FixedSet.tile(val, w, schedule.n_steps, cfg.seed + 1)
        row, init = yield from self._starting_row(model, schedule, train)
        add_style(model, cfg.style_name, row)
        new_index = len(model.styles) - 1
        yield PersonaliseProgress("preparing", 0, cfg.steps)

        params = trainable_parameters(model, cfg.params)
        # No weight decay: it would also shrink the old styles' rows, which get no gradient.
        opt = torch.optim.Adam(params, lr=cfg.lr)
        windows = _RandomWindows(train, cfg.seed)
        val_before = best = _fixed_loss(model, schedule, val_set, new_index, cfg.vel_weight)
        best_state, best_step, since_best, step, history = _snapshot(params), 0, 0, 0, []
        stopped_by = "steps"
        while step < cfg.steps:
            if self._stop_requested:
                stopped_by = "cancel"
                break
            model.face.train()
            feats, x0, weight, t, noise = windows.draw(cfg.batch, w, cfg.cond_drop, schedule.n_steps)
            for group in opt.param_groups:
                group["lr"] = cfg.lr * 0.5 * (1 + math.cos(math.pi * step / cfg.steps))
            loss = _loss(model, schedule, x0, feats, weight, _one_hot(model, new_index, cfg.batch), t, noise,
                         cfg.vel_weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 1.0)
            opt.step()
            step += 1
            history.append(float(loss.detach()))
            val_loss = None
            if step % cfg.eval_every == 0 or step == cfg.steps:
                model.face.eval()
                val_loss = _fixed_loss(model, schedule, val_set, new_index, cfg.vel_weight)
                if val_loss < best:
                    best, best_state, best_step, since_best = val_loss, _snapshot(params), step, 0
                else:
                    since_best += 1
                    if since_best >= cfg.patience:
                        stopped_by = "early_stopping"
            yield PersonaliseProgress("training", step, cfg.steps, val_loss, best)
            if stopped_by == "early_stopping":
                break
        _restore(params, best_state)
        model.eval()
        for module in model.modules().values():
            module.requires_grad_(False)
        report = {
            "style": cfg.style_name,
            "config": asdict(cfg) | {"closure_weight": closure},
            "init": init,
            "reference_s": {"train": round(seconds_of(self.train), 2), "val": round(seconds_of(self.val), 2)},
            "steps_done": step, "best_step": best_step, "stopped_by": stopped_by,
            "val_loss": {"before": round(val_before, 5), "best": round(best, 5)},
            "train_loss_last": round(float(np.mean(history[-cfg.eval_every:])), 5) if history else None,
            "trainable_parameters": sum(p.numel() for p in params),
            "seconds": round(time.perf_counter() - started, 2),
        }
        reference_s = seconds_of(self.train) + seconds_of(self.val)
        if reference_s < RECOMMENDED_SECONDS - 0.5:
            report["warning"] = (f"Only {reference_s:.0f} s of reference: "
                                 f"{RECOMMENDED_SECONDS:.0f} s or more give a reliable style.")
        yield PersonaliseProgress("done", step, cfg.steps, None, best)
        return PersonaliseResult(model, report)


    def _starting_row(self, model: TalkingHeadModel, schedule, train: list[_Prepared]):
        """(embedding row, what it is) the new style starts from; yields progress per style tried."""
        cfg = self.config
        if cfg.init == "mean":
            return model.face.style.weight.detach().mean(dim=1), {"kind": "mean"}
        # The existing style under which the base explains the reference best.
        select_set = _FixedSet.tile(train, cfg.window, schedule.n_steps, cfg.seed + 2, _MAX_SELECTION_WINDOWS)
        losses = []
        for loss in style_losses(model, schedule, select_set, cfg.vel_weight):
            losses.append(loss)
            yield PersonaliseProgress("preparing", 0, cfg.steps)
        start = int(np.argmin(losses))
        return (model.face.style.weight[:, start].detach().clone(),
                {"kind": "nearest", "style": model.styles[start],
                 "losses": dict(zip(model.styles, [round(x, 5) for x in losses]))})


def _base_closure_weight(model: TalkingHeadModel) -> float:
    face = model.card.get("training", {}).get("face", {})
    return float(face.get("config", {}).get("closure_weight", 0.0) or 0.0)


def _snapshot(params: list[nn.Parameter]) -> list[torch.Tensor]:
    return [p.detach().clone() for p in params]


def _restore(params: list[nn.Parameter], state: list[torch.Tensor]) -> None:
    with torch.no_grad():
        for p, saved in zip(params, state):
            p.copy_(saved)


def personalise(base: TalkingHeadModel, train: list[Clip], val: list[Clip], config: PersonaliseConfig | None = None,
                progress=None, should_stop=None) -> PersonaliseResult:
    """Drain a PersonaliseJob; `progress(PersonaliseProgress)` after every step, and when
    `should_stop()` turns true the run ends with the best weights so far."""
    job = PersonaliseJob(base, train, val, config)
    for update in job:
        if progress is not None:
            progress(update)
        if should_stop is not None and should_stop():
            job.request_stop()
    return job.result


# --- saving ---------------------------------------------------------------------------------------

def save_personalised(result: PersonaliseResult, folder: str | os.PathLike, base_folder: str | os.PathLike | None,
                      base: TalkingHeadModel, name: str | None = None, metrics: dict | None = None) -> Path:
    """Write the personalised model as a new model folder; its card says where it came from."""
    folder = Path(folder)
    if (folder / CARD_NAME).exists():
        raise UserError(f"{folder} already holds a model; choose a new folder.")
    record = dict(result.report)
    if metrics:
        record["metrics"] = metrics
    card = {
        "name": name or result.report["style"],
        "description": f"{base.card.get('name') or 'base model'} personalised to the style "
                       f"{result.report['style']!r} from {sum(result.report['reference_s'].values()):.0f} s of reference",
        "base_model": {"folder": str(base_folder) if base_folder else None, "name": base.card.get("name"),
                       "weights_sha256": base.card.get("weights_sha256"), "styles": list(base.styles)},
        "personalisation": json.loads(json.dumps(record)),
        "training": base.card.get("training", {}),
    }
    if "sampler" in base.card:
        card["sampler"] = base.card["sampler"]  # the base's measured sampler defaults still apply
    return save_model(result.model, folder, card)
