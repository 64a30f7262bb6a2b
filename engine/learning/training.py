"""Training the face model (with its audio encoder) and the SGDiff head model.

Face (paper sec. 4.1.1): short windows (30 frames by default), x0 prediction,
L = L_simple + 10 * L_vel, audio condition dropped for 10 % of the samples so the same network
also predicts unconditionally (classifier-free guidance).
Head (sec. 4.2.1, Algorithm 1): longer windows, the shared audio encoder frozen, random SGDiff
masks (in-between windows, random windows, sparse keyframes, or none) with the known frames
entering clean with flag 1, plus the mask loss on those frames.

Runs on a CPU for small jobs and on a GPU, or several under torchrun (data parallel: rank 0's
initial weights are broadcast and gradients are averaged over the ranks every step, so the
effective batch is batch x ranks), for big ones. Training is resumable: `state.pt` beside the model folder holds the optimiser and step (our own file,
read back with torch.load(weights_only=True)).
"""
from __future__ import annotations

import json
import math
import os
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ..core.emotion import EMOTION_DIM
from ..core.timing import MODEL_FPS
from ..generation.diffusion import Schedule
from ..models.card import CARD_NAME, WEIGHTS_NAME
from ..models.checkpoint import load_model, save_model
from ..models.model import Normaliser, TalkingHeadModel
from ..speech.audio import SAMPLE_RATE
from ..speech.phonemes import ARPABET_PHONES, BILABIALS, OPEN_VOWELS

SAMPLES_PER_FRAME = SAMPLE_RATE / MODEL_FPS


@dataclass
class Clip:
    """One training utterance: mono 16 kHz audio and motion at 30 fps."""

    samples: np.ndarray
    face: np.ndarray  # (T, F)
    head: np.ndarray  # (T, 3)
    style: int
    phones: np.ndarray | None = None  # (T,) frame phone ids into ARPABET_PHONES, -1 unknown
    # (T, EMOTION_DIM) per-frame emotion (engine.core.emotion.emotion_features); None: not given
    emotion: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return int(self.face.shape[0])


@dataclass
class TrainConfig:
    part: str = "face"  # "face" or "head"
    steps: int = 2000  # the length of the cosine learning-rate schedule
    stop_at: int = 0  # end the run after this many steps of that schedule (0: all of it)
    batch: int = 64
    window: int = 30
    lr: float = 1e-3
    weight_decay: float = 0.01
    vel_weight: float = 10.0
    mask_weight: float = 1.0
    cond_drop: float = 0.1
    # A model with an emotion input: the share of samples whose emotion is dropped (all zeros, "not
    # given"), independently of the audio, so the networks also predict without it (classifier-free).
    emotion_drop: float = 0.1
    augment: float = 1.0  # audio augmentation strength, 0 disables
    # Face with the encoder trained: weight of a frame-wise phone classification loss on the audio
    # features (clips with phone timings only). Every frame carries a label, far denser supervision
    # than the motion alone, and phone identity is what must carry over to voices never heard.
    phone_weight: float = 0.0
    # Weight of the P/B/M classes within that loss. Bilabials are a few percent of the frames, brief,
    # and the phones whose miss an animator sees first (a mouth that never shuts on "b").
    bilabial_phone_weight: float = 1.0
    closure_weight: float = 0.0  # extra loss weight on frames where the lips are shut (face only)
    aperture_weight: float = 0.0  # ARKit face only: loss on the lip aperture (cm), closure-weighted like the channels
    shut_aperture_weight: float = 0.0  # ARKit face only: loss on the lip aperture (cm) on shut-lip frames alone
    open_aperture_weight: float = 0.0  # ARKit face only: the same on open-vowel frames (phone-labelled)
    # The lip geometry the aperture losses measure: {"rest": [x, y, z], "deltas": {channel: [x, y, z]}},
    # the inner-lip gap vector (upper minus lower midpoint, mm) at rest and per unit of each shape
    # key. Empty: engine.speech.phonemes.lip_aperture_proxy.
    lip_gap: dict = field(default_factory=dict)
    # Face: {channel: weight} on the channel and velocity losses (1 for a channel not named). The
    # channel loss averages over every channel, so shapes that move only on some clips (an
    # emotion's) learn slowly beside the speech channels and the lip-aperture terms.
    channel_weights: dict = field(default_factory=dict)
    seed: int = 0
    log_every: int = 50
    save_every: int = 500
    threads: int = 0  # 0: torch default
    device: str = "auto"  # "auto": this process's GPU (LOCAL_RANK) when CUDA is available, else the CPU
    train_encoder: bool = True  # face only; False fine-tunes the U-Net and keeps the head model's features valid
    # Exponential moving average of the trained weights, the decay's upper bound (0: off). The model
    # written to the folder is the average; the raw weights live on in state.pt for resuming.
    ema: float = 0.0
    # Face: a trained model folder whose predictions the network also learns on neutral frames (a
    # grown model's own start, whose speech channels lead this model's): a fine-tune that adds what
    # the start lacks (an emotion) keeps what it had (neutral lip-sync) instead of drifting from it.
    # The teacher must hear the same features (the same frozen encoder) and share its channels'
    # normalisation; its loss is the channel loss on its channels, closure-weighted, neutral frames only.
    teacher: str = ""
    teacher_weight: float = 0.0
    # Keep a copy of the saved model every this many steps (0: only the latest), in
    # snapshots/step_N beside it, so that a run can be chosen from on a validation split.
    keep_every: int = 0


def _is_distributed() -> bool:
    return int(os.environ.get("WORLD_SIZE", "1")) > 1


def _device(name: str) -> torch.device:
    if name != "auto":
        return torch.device(name)
    if torch.cuda.is_available():
        return torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
    return torch.device("cpu")


def _average_gradients(params: list[torch.nn.Parameter]) -> None:
    """Data parallelism across torchrun ranks: every rank steps with the mean gradient."""
    world = torch.distributed.get_world_size()
    for p in params:
        if p.grad is None:
            p.grad = torch.zeros_like(p)  # every rank must take part in every all-reduce
        torch.distributed.all_reduce(p.grad)
        p.grad /= world


class WindowSampler:
    """Random training windows with the audio the encoder needs around them."""

    def __init__(self, clips: list[Clip], window: int, context: int, rng: np.random.Generator,
                 augment: float):
        self.clips = [c for c in clips if c.n_frames >= 2]
        if not self.clips:
            raise ValueError("no clip is long enough to train on")
        lengths = np.array([c.n_frames for c in self.clips], np.float64)
        self.p = lengths / lengths.sum()
        self.window, self.context, self.rng, self.augment = window, context, rng, augment

    def batch(self, size: int):
        w, ctx = self.window, self.context
        n_samples = round((w + 2 * ctx) * SAMPLES_PER_FRAME)
        waves = np.zeros((size, n_samples), np.float32)
        face = np.zeros((size, w, self.clips[0].face.shape[1]), np.float32)
        head = np.zeros((size, w, 3), np.float32)
        valid = np.zeros((size, w), np.float32)
        styles = np.zeros(size, np.int64)
        phones = np.full((size, w), -1, np.int64)
        emotion = np.zeros((size, w, EMOTION_DIM), np.float32)
        for i, ci in enumerate(self.rng.choice(len(self.clips), size=size, p=self.p)):
            clip = self.clips[ci]
            start = int(self.rng.integers(0, max(1, clip.n_frames - w + 1)))
            n = min(w, clip.n_frames - start)
            face[i, :n] = clip.face[start:start + n]
            head[i, :n] = clip.head[start:start + n]
            # Short clips are padded by holding their last pose; padded frames carry no loss.
            face[i, n:] = clip.face[start + n - 1]
            head[i, n:] = clip.head[start + n - 1]
            valid[i, :n] = 1.0
            if clip.phones is not None:
                phones[i, :n] = clip.phones[start:start + n]
            if clip.emotion is not None:
                emotion[i, :n] = clip.emotion[start:start + n]
                emotion[i, n:] = clip.emotion[start + n - 1]
            # Half a frame early: encoders centre frame j on its share (see pipeline.model_grid_wave).
            s0 = round((start - ctx - 0.5) * SAMPLES_PER_FRAME)
            a, b = max(s0, 0), min(s0 + n_samples, clip.samples.shape[0])
            if b > a:
                waves[i, a - s0:b - s0] = clip.samples[a:b]
            styles[i] = clip.style
        if self.augment > 0:
            from .augment import augment_audio

            for i in range(size):
                waves[i] = augment_audio(waves[i], SAMPLE_RATE, self.rng, self.augment)
        return (torch.from_numpy(waves), torch.from_numpy(face), torch.from_numpy(head),
                torch.from_numpy(valid), torch.from_numpy(styles), torch.from_numpy(phones),
                torch.from_numpy(emotion))


def sgdiff_mask(rng: np.random.Generator, n: int) -> np.ndarray:
    """A random guidance mask (True = known clean frame), Algorithm 1's M_t."""
    mode = rng.choice(["none", "inbetween", "window", "keyframes", "mix"], p=[0.2, 0.25, 0.2, 0.2, 0.15])
    mask = np.zeros(n, bool)
    if mode == "none":
        return mask
    if mode in ("inbetween", "mix"):
        keep = int(rng.integers(1, max(2, n // 4)))
        mask[:keep] = True
        mask[n - int(rng.integers(1, max(2, n // 4))):] = True
    if mode == "window":
        mask[:] = True
        a = int(rng.integers(0, n - 1))
        mask[a:a + int(rng.integers(1, n - a + 1))] = False
    if mode in ("keyframes", "mix"):
        per_second = rng.uniform(0.3, 3.0)
        mask |= rng.random(n) < per_second / MODEL_FPS
    return mask


def _velocity(x: torch.Tensor) -> torch.Tensor:
    return x[:, 1:] - x[:, :-1]


def lip_aperture_mm(face: torch.Tensor, channels) -> torch.Tensor:
    """engine.speech.phonemes.lip_aperture_proxy on torch tensors, differentiable: (B, T, F) -> (B, T)."""
    from ..speech.phonemes import aperture_formula

    index = {name: i for i, name in enumerate(channels)}
    zero = torch.zeros_like(face[..., 0])

    def mean_of(*names: str) -> torch.Tensor:
        cols = [face[..., index[n]] for n in names if n in index]
        return torch.stack(cols).mean(0) if cols else zero

    return aperture_formula(mean_of, torch.relu)


def _masked_mse(a: torch.Tensor, b: torch.Tensor, weight: torch.Tensor,
                channels: torch.Tensor | None = None) -> torch.Tensor:
    """Mean squared error weighted per frame (weight (B, T)) and, optionally, per channel ((C,))."""
    err = (a - b) ** 2
    err = (err if channels is None else err * channels).mean(dim=2)
    return (err * weight).sum() / weight.sum().clamp(min=1.0)


class Trainer:
    """One training run of the face or head part of a model; resumable from its folder."""

    def __init__(self, model: TalkingHeadModel, clips: list[Clip], val_clips: list[Clip],
                 cfg: TrainConfig, out_dir: str | os.PathLike, log=print):
        self.model, self.cfg, self.out_dir, self.log = model, cfg, Path(out_dir), log
        self.rank = int(os.environ.get("RANK", "0"))
        self.device = _device(cfg.device)
        if self.device.type == "cuda":
            torch.cuda.set_device(self.device)
        for module in model.modules().values():
            module.to(self.device)
        if cfg.phone_weight and not (cfg.part == "face" and cfg.train_encoder):
            raise ValueError("phone_weight trains the audio encoder: face part with train_encoder only")
        if cfg.bilabial_phone_weight != 1.0 and not cfg.phone_weight:
            raise ValueError("bilabial_phone_weight weighs classes of the phone loss: set phone_weight too")
        unknown = set(cfg.channel_weights) - set(model.layout.face)
        if unknown:
            raise ValueError(f"channel_weights names channels the model lacks: {', '.join(sorted(unknown))}")
        # None when no channel is weighted: the plain mean, exactly as runs before the setting existed.
        self._channel_weights = torch.tensor([float(cfg.channel_weights.get(c, 1.0)) for c in model.layout.face],
                                             device=self.device) if cfg.channel_weights else None
        self.rng = np.random.default_rng(cfg.seed + 7919 * self.rank)
        torch.manual_seed(cfg.seed + self.rank)
        self.schedule = Schedule.cosine()
        # A part trained before keeps its normalisation: refitting it on other data would change
        # what the trained network's outputs mean. Its earlier runs move to the card's history.
        earlier = model.card.get("training", {}).get(cfg.part)
        if earlier and self._state() is None:
            self.history = [*model.card.get("training", {}).get("history", []), {"part": cfg.part, **earlier}]
        else:
            self.history = list(model.card.get("training", {}).get("history", []))
        if cfg.part == "face":
            if not earlier:
                model.face_norm = Normaliser.fit(np.concatenate([c.face for c in clips]))
            model.encoder.set_trainable(cfg.train_encoder)
            parts = {"encoder": model.encoder, "net": model.face} if cfg.train_encoder else {"net": model.face}
            if cfg.phone_weight:  # checked above: the encoder trains
                # A training-only read-out of the features; kept in state.pt, not in the model.
                parts["phone_head"] = torch.nn.Conv1d(model.encoder.out_dim, len(ARPABET_PHONES), 1)
                # None at weight 1: the plain mean, exactly as runs before the setting existed.
                self._phone_class_weight = None if cfg.bilabial_phone_weight == 1.0 else torch.tensor(
                    [cfg.bilabial_phone_weight if p in BILABIALS else 1.0 for p in ARPABET_PHONES], device=self.device)
            self.trainable = torch.nn.ModuleDict(parts)
        elif cfg.part == "head":
            if model.head is None:
                raise ValueError("this model has no head network")
            if not earlier:
                model.head_norm = Normaliser.fit(np.concatenate([c.head for c in clips]))
            model.encoder.set_trainable(False)
            self.trainable = torch.nn.ModuleDict({"net": model.head})
        else:
            raise ValueError(f"unknown part {cfg.part!r}")
        self.teacher = self._load_teacher() if cfg.teacher_weight else None
        # Windows carry the encoder's context on both sides so their features match a full clip's;
        # an attention encoder (no finite context) gets half a second.
        context = model.encoder.context_frames if model.encoder.context_frames is not None else 15
        self.sampler = WindowSampler(clips, cfg.window, context, self.rng, cfg.augment)
        self.val = WindowSampler(val_clips or clips, cfg.window, context, np.random.default_rng(12345), 0.0)
        self.context = context
        self.trainable.to(self.device)
        self.params = [p for p in self.trainable.parameters() if p.requires_grad]
        self.opt = torch.optim.AdamW(self.params, lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.step = 0
        if _is_distributed():
            for tensor in self.trainable.state_dict().values():
                torch.distributed.broadcast(tensor, 0)  # all ranks start from rank 0's weights
        self.average = {name: p.detach().clone() for name, p in self._averaged()} if cfg.ema else None

    # --- one optimisation step -------------------------------------------------------------
    def _features(self, waves: torch.Tensor, train_encoder: bool) -> torch.Tensor:
        w = self.cfg.window
        with torch.set_grad_enabled(train_encoder):
            feats = self.model.encoder(waves, w + 2 * self.context)
        return feats[:, self.context:self.context + w]

    def loss(self, batch, train: bool = True) -> torch.Tensor:
        waves, face, head, valid, styles, phones, emotion = (x.to(self.device) for x in batch)
        cfg, b = self.cfg, waves.shape[0]
        t = torch.randint(0, self.schedule.n_steps, (b,), device=self.device)
        part = cfg.part
        feats = self._features(waves, train and part == "face")
        phone_loss = self._phone_loss(feats, phones) if "phone_head" in self.trainable else 0.0
        drop = (torch.rand(b, device=self.device) < cfg.cond_drop)[:, None, None]
        feats = torch.where(drop, torch.zeros_like(feats), feats)
        if self.model.emotion_dim:  # no draw otherwise: runs without emotion keep their random stream
            emotion_drop = (torch.rand(b, device=self.device) < cfg.emotion_drop)[:, None, None]
            emotion = torch.where(emotion_drop, torch.zeros_like(emotion), emotion)
        else:
            emotion = None
        if part == "face":
            x0 = self.model.face_norm.encode(face)
            x_t = self.schedule.q_sample(x0, t, torch.randn_like(x0))
            style = F.one_hot(styles, len(self.model.styles)).float()
            pred = self.model.face(x_t, t, feats, style, emotion)
            weight, extra = valid, 0.0
            aperture_terms = cfg.aperture_weight or cfg.shut_aperture_weight or cfg.open_aperture_weight
            if (cfg.closure_weight or aperture_terms) and self.model.layout.kind == "arkit":
                # Mean regression hedges on uncertain stops; weighting shut-lip frames makes the
                # model commit to closures (measured: see shared/notes/lip-sync-transfer.md).
                target_mm = lip_aperture_mm(face, self.model.layout.face)
                shut = valid * (target_mm < 0.5).float()
                weight = valid + cfg.closure_weight * shut
                if aperture_terms:
                    # The channel loss spreads the lip gap over many channels of little weight each;
                    # the aperture itself is what the lips are judged by. Measured alone with the
                    # proxy, the loss on every frame opens vowels wider and follows the target
                    # better but closes fewer bilabials; on shut frames alone it closes more of them.
                    # On open-vowel frames it also keeps the unconditional prediction from settling
                    # on a half-open mouth (README, "The default model and its quality").
                    gap_mm = self._lip_gap_mm()
                    pred_mm, target_mm = gap_mm(self.model.face_norm.decode(pred)), gap_mm(face)

                    def aperture_error(frames: torch.Tensor) -> torch.Tensor:
                        return _masked_mse(pred_mm[..., None] / 10.0, target_mm[..., None] / 10.0, frames)

                    extra = (cfg.aperture_weight * aperture_error(weight)
                             + cfg.shut_aperture_weight * aperture_error(shut)
                             + cfg.open_aperture_weight * aperture_error(valid * self._open_vowel(phones)))
            if self.teacher is not None:
                extra = extra + self._teacher_loss(pred, x_t, t, feats, style, emotion, weight)
        else:
            x0 = self.model.head_norm.encode(head)
            x_t = self.schedule.q_sample(x0, t, torch.randn_like(x0))
            mask = torch.from_numpy(np.stack([sgdiff_mask(self.rng, x0.shape[1]) for _ in range(b)]))[:, :, None]
            mask = mask.to(self.device)
            x_in = torch.cat([torch.where(mask, x0, x_t), mask.float()], dim=2)
            pred = self.model.head(x_in, t, feats, None, emotion)
            weight = valid
            extra = cfg.mask_weight * _masked_mse(pred, x0, valid * mask[:, :, 0].float())
        vel_w = weight[:, 1:] * weight[:, :-1]
        cw = self._channel_weights if part == "face" else None
        return (_masked_mse(pred, x0, weight, cw) + cfg.vel_weight * _masked_mse(_velocity(pred), _velocity(x0), vel_w, cw)
                + extra + cfg.phone_weight * phone_loss)

    def _load_teacher(self) -> TalkingHeadModel:
        cfg, model = self.cfg, self.model
        if cfg.part != "face" or cfg.train_encoder or not cfg.teacher:
            raise ValueError("teacher_weight needs the face part, a frozen encoder (train_encoder false) and a teacher folder")
        teacher = load_model(cfg.teacher)
        n = len(teacher.layout.face)
        if tuple(model.layout.face[:n]) != tuple(teacher.layout.face) or list(teacher.styles) != list(model.styles):
            raise ValueError(f"the teacher {cfg.teacher} must have this model's first face channels and its styles")
        mine, theirs = model.encoder.state_dict(), teacher.encoder.state_dict()
        if mine.keys() != theirs.keys() or not all(torch.equal(mine[k].cpu(), theirs[k].cpu()) for k in mine):
            raise ValueError(f"the teacher {cfg.teacher} must have this model's audio encoder")
        if not (np.allclose(model.face_norm.mean[:n], teacher.face_norm.mean) and np.allclose(model.face_norm.std[:n], teacher.face_norm.std)):
            raise ValueError(f"the teacher {cfg.teacher} must share the normalisation of its channels")
        teacher.face.to(self.device).eval().requires_grad_(False)
        return teacher

    def _teacher_loss(self, pred, x_t, t, feats, style, emotion, weight) -> torch.Tensor:
        """The channel loss towards the teacher's prediction on the teacher's channels, on neutral frames
        (emotion given, every emotion's intensity 0) and on no others: an emotion's frames are the
        student's to learn."""
        n = len(self.teacher.layout.face)
        if emotion is None:
            neutral = weight
        else:
            neutral = weight * ((emotion[..., -1] > 0.5) & (emotion[..., :-1].abs().sum(-1) < 1e-3)).float()
        with torch.no_grad():
            target = self.teacher.face(x_t[..., :n], t, feats, style, None)
        cw = None if self._channel_weights is None else self._channel_weights[:n]
        return self.cfg.teacher_weight * _masked_mse(pred[..., :n], target, neutral, cw)

    def _phone_loss(self, feats: torch.Tensor, phones: torch.Tensor) -> torch.Tensor:
        """Cross-entropy of the phone read-out on labelled frames (0 when a batch has none)."""
        logits = self.trainable["phone_head"](feats.transpose(1, 2))
        known = phones >= 0
        if not bool(known.any()):
            return logits.sum() * 0.0
        return F.cross_entropy(logits.transpose(1, 2)[known], phones[known], weight=self._phone_class_weight)

    def _open_vowel(self, phones: torch.Tensor) -> torch.Tensor:
        """(B, T) phone ids -> 1.0 on frames of open vowels (AA AE AH AO AW AY), else 0."""
        ids = torch.tensor([i for i, p in enumerate(ARPABET_PHONES) if p in OPEN_VOWELS], device=phones.device)
        return torch.isin(phones, ids).float()

    def _lip_gap_mm(self):
        """(B, T, F) channel values -> (B, T) lip aperture in mm, as cfg.lip_gap defines it."""
        channels = self.model.layout.face
        if not self.cfg.lip_gap:
            return lambda face: lip_aperture_mm(face, channels)
        deltas = self.cfg.lip_gap["deltas"]
        rest = torch.tensor(self.cfg.lip_gap["rest"], dtype=torch.float32, device=self.device)
        per_channel = torch.tensor([deltas.get(c, [0.0, 0.0, 0.0]) for c in channels], dtype=torch.float32,
                                   device=self.device)
        # Shape keys are linear: the gap vector is the rest gap plus the weighted deltas. The small
        # constant keeps the norm's gradient finite where the lips meet exactly.
        return lambda face: torch.sqrt(((rest + face @ per_channel) ** 2).sum(-1) + 1e-4)

    # --- the loop ----------------------------------------------------------------------------
    def run(self, should_stop=lambda: False) -> dict:
        cfg = self.cfg
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        self._resume()
        started, history = time.time(), []
        self.trainable.train()
        end = min(cfg.stop_at or cfg.steps, cfg.steps)
        while self.step < end and not should_stop():
            lr = cfg.lr * 0.5 * (1 + math.cos(math.pi * self.step / cfg.steps))
            for group in self.opt.param_groups:
                group["lr"] = lr
            loss = self.loss(self.sampler.batch(cfg.batch))
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            if _is_distributed():
                _average_gradients(self.params)
            torch.nn.utils.clip_grad_norm_(self.trainable.parameters(), 1.0)
            self.opt.step()
            self.step += 1
            self._update_average()
            history.append(float(loss.detach()))
            if self.rank == 0:
                _progress_bar(self.step, end, history[-1], time.time() - started)
            if self.step % cfg.log_every == 0 or self.step == end:
                val = self.validate()
                self.log(json.dumps({"part": cfg.part, "step": self.step, "loss": float(np.mean(history[-cfg.log_every:])),
                                     "val": val, "lr": lr, "elapsed_s": round(time.time() - started, 1)}))
            if self.step % cfg.save_every == 0 or self.step == end or (cfg.keep_every and self.step % cfg.keep_every == 0):
                self.save()
        self.trainable.eval()
        return {"steps": self.step, "final_loss": float(np.mean(history[-cfg.log_every:])) if history else None}

    def validate(self, batches: int = 2) -> float:
        self.trainable.eval()
        gen_state = torch.get_rng_state()
        torch.manual_seed(0)
        with torch.no_grad():
            val = float(np.mean([float(self.loss(self.val.batch(self.cfg.batch), train=False)) for _ in range(batches)]))
        torch.set_rng_state(gen_state)
        self.trainable.train()
        return val

    # --- weight averaging ----------------------------------------------------------------------
    def _averaged(self):
        return ((name, p) for name, p in self.trainable.named_parameters() if p.requires_grad)

    def _update_average(self) -> None:
        """EMA step. The decay ramps up as step / (step + 4), an average over about the last quarter
        of the steps so far, so that a short stage (the 500-step closure fine-tune) averages its
        own recent steps rather than the weights it started from."""
        if self.average is None:
            return
        decay = min(self.cfg.ema, self.step / (self.step + 4))
        with torch.no_grad():
            for name, p in self._averaged():
                self.average[name].lerp_(p.detach(), 1.0 - decay)

    def _swap_average(self) -> None:
        """Exchange the raw and the averaged weights in place (twice restores them)."""
        with torch.no_grad():
            for name, p in self._averaged():
                raw = p.detach().clone()
                p.copy_(self.average[name])
                self.average[name].copy_(raw)

    def save(self) -> None:
        if self.rank != 0:
            return
        training = dict(self.model.card.get("training", {}))
        training[self.cfg.part] = {"config": asdict(self.cfg), "steps_done": self.step}
        if self.history:
            training["history"] = self.history
        state = {"part": self.cfg.part, "step": self.step, "opt": self.opt.state_dict()}
        if self.average is not None:
            state["raw"] = {name: p.detach().clone() for name, p in self._averaged()}
            self._swap_average()
        try:
            save_model(self.model, self.out_dir, {"training": training})
        finally:
            if self.average is not None:
                self._swap_average()
        tmp = self.out_dir / "state.pt.tmp"
        if "phone_head" in self.trainable:
            state["phone_head"] = self.trainable["phone_head"].state_dict()
        torch.save(state, tmp)
        os.replace(tmp, self.out_dir / "state.pt")
        if self.cfg.keep_every and self.step % self.cfg.keep_every == 0:
            kept = self.out_dir / "snapshots" / f"step_{self.step}"
            kept.mkdir(parents=True, exist_ok=True)
            for name in (CARD_NAME, WEIGHTS_NAME):
                shutil.copyfile(self.out_dir / name, kept / name)

    def _state(self) -> dict | None:
        """The saved state of this part, when this run continues an interrupted one."""
        state_path = self.out_dir / "state.pt"
        if not state_path.is_file():
            return None
        state = torch.load(state_path, weights_only=True, map_location="cpu")
        return state if state.get("part") == self.cfg.part else None

    def _resume(self) -> None:
        state = self._state()
        if state is None:
            return
        saved = load_model(self.out_dir)
        for name, module in saved.modules().items():
            self.model.modules()[name].load_state_dict(module.state_dict())
        self.model.face_norm, self.model.head_norm = saved.face_norm, saved.head_norm
        if "phone_head" in self.trainable and "phone_head" in state:
            self.trainable["phone_head"].load_state_dict(state["phone_head"])
        if self.average is not None and "raw" in state:
            # The folder's model is the average; training goes on from the raw weights.
            with torch.no_grad():
                for name, p in self._averaged():
                    self.average[name].copy_(p.detach())
                    p.copy_(state["raw"][name])
        self.opt.load_state_dict(state["opt"])
        self.step = int(state["step"])
        self.log(json.dumps({"resumed_at_step": self.step, "part": self.cfg.part}))


def _progress_bar(step: int, total: int, loss: float, elapsed: float) -> None:
    """One updating line on an interactive terminal (logs carry the figures everywhere else)."""
    if not sys.stderr.isatty():
        return
    done = int(30 * step / total)
    eta = elapsed / max(step, 1) * (total - step)
    sys.stderr.write(f"\r[{'#' * done}{'.' * (30 - done)}] {step}/{total} loss {loss:.4f} eta {eta / 60:.1f} min")
    if step == total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def setup_distributed() -> None:
    """Join the process group torchrun created (gloo on CPU, nccl on GPUs)."""
    if _is_distributed() and not torch.distributed.is_initialized():
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        torch.distributed.init_process_group(backend)


def log_to(path: Path):
    """A logger that prints and appends to a file."""
    path.parent.mkdir(parents=True, exist_ok=True)

    def log(line: str) -> None:
        print(line, file=sys.stderr, flush=True)
        with open(path, "a") as fh:
            fh.write(line + "\n")
    return log
