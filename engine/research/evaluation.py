"""The paper's evaluation protocol on a dataset folder, printed beside its published numbers.

Table 1 (synthesis): for every test sequence, K samples at guidance s = 0.5 and s = 1.0 ->
  Lip-Sync (DTW of the lip aperture, mm), LVE (squared, mm^2, and plain, mm), FDD (mm^2),
  Div^L (K samples, mm), BA and Div^H (K samples, rad) where the data allows.
Table 4 (editing, s = 0.5): the ground truth is the imputation signal - in-betweening keeps
  p % of the frames (p = 5, 10, 20, 50), half at the start and half at the end, and generates the
  middle; keyframing keeps r random frames per second (r = 1, 2, 3); the same metrics on the
  whole sequence. On VOCASET only the test subject 024 is used, as in the paper.

Datasets (engine/research/evaluation_data.py): VOCASET, HDTF and the project's synthetic corpus (so the
whole protocol runs in CI). Lip aperture per layout:
- vertex: the distance between the inner-lip midpoints of the user's lip region file
  (vocaset.load_lip_regions), mm; LVE/FDD/Div^L need its lip and upper-face vertices;
- flame: the same after decoding expression + jaw with the user's FLAME model (engine.flame.model);
  without one, no lip metrics (the table says n/a or —);
- arkit: engine.speech.phonemes.lip_aperture_proxy (mm from channel values; chosen over the demo
  head's mesh in tools/quality.py because it lives in the engine and needs no geometry), with
  Div^L on the aperture.
Every number is a mean over sequences (fidelity metrics also over the K samples). Test subjects
are unseen, so every sequence is conditioned on one style (the model's default or --style),
as in the paper's rows without personalisation ("w/o sty").
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..core.channels import ChannelLayout
from ..core.errors import UserError
from ..core.motion import Constraints, Motion
from ..core.timing import MODEL_FPS
from ..speech.audio import SAMPLE_RATE
from . import metrics
from .evaluation_data import EvalData, EvalSequence

GUIDANCE_SCALES = (0.5, 1.0)
EDIT_GUIDANCE = 0.5
INBETWEEN_PERCENT = (5, 10, 20, 50)
KEYFRAMES_PER_SECOND = (1, 2, 3)
TAKE_BATCH_BYTES = 1 << 30  # face memory of the takes generated together
COLUMNS = ("lip_sync", "lve_sq", "lve", "fdd", "div_l", "ba", "div_h")
HEADERS = {"lip_sync": "Lip-Sync↓", "lve_sq": "LVE²↓", "lve": "LVE↓", "fdd": "FDD", "div_l": "Div^L↑",
           "ba": "BA↑", "div_h": "Div^H↑"}

# Typed in from the paper (3DiFACE, Thambiraja et al.). None: not reported.
PAPER_TABLE1 = {
    "ours s=0.5": ("Ours s=0.5: Table 1 row 8 (Div^L, Lip-Sync), row 3 (BA, Div^H)",
                   {"div_l": 2.57, "lip_sync": 1.71, "ba": 0.338, "div_h": 0.007}),
    "ours s=1.0": ("Ours s=1.0: Table 1 row 10", {"div_l": 0.64, "lip_sync": 1.62}),
}
PAPER_TABLE1_PEERS = (
    ("SadTalker (row 1)", {"div_l": 1.59, "lip_sync": 4.01, "ba": 0.285, "div_h": 0.004}),
    ("TalkSHOW (row 2)", {"div_l": 1.80, "lip_sync": 4.35, "ba": 0.296, "div_h": 0.002}),
    ("VOCA (row 4)", {"lip_sync": 5.30}),
    ("FaceFormer (row 5)", {"lip_sync": 2.85}),
    ("Imitator (row 6)", {"lip_sync": 1.95}),
    ("CodeTalker (row 7)", {"div_l": 1.40, "lip_sync": 2.55}),
    ("FaceDiffuser (row 9)", {"div_l": 0.05, "lip_sync": 1.60}),
)
PAPER_TABLE4 = {
    "synthesis": {"div_l": 1.35, "lip_sync": 1.4, "ba": 0.338, "div_h": 0.007},
    "Ip 5%": {"div_l": 1.27, "lip_sync": 1.17, "ba": 0.341, "div_h": 0.007},
    "Ip 10%": {"div_l": 1.24, "lip_sync": 1.15, "ba": 0.352, "div_h": 0.006},
    "Ip 20%": {"div_l": 1.15, "lip_sync": 1.01, "ba": 0.358, "div_h": 0.005},
    "Ip 50%": {"div_l": 0.9, "lip_sync": 0.68, "ba": 0.403, "div_h": 0.004},
    "1KF/sec": {"div_l": 1.26, "lip_sync": 1.28, "ba": 0.321, "div_h": 0.006},
    "2KF/sec": {"div_l": 1.14, "lip_sync": 1.2, "ba": 0.347, "div_h": 0.006},
    "3KF/sec": {"div_l": 1.05, "lip_sync": 1.1, "ba": 0.365, "div_h": 0.005},
}


# --- lip geometry per layout ---------------------------------------------------------------------

@dataclass
class FaceView:
    """What the lip metrics read from one face sequence; None where the layout cannot say."""

    aperture: np.ndarray | None = None  # (T,) mm
    vertices: np.ndarray | None = None  # (T, V, 3) mm
    displacements: np.ndarray | None = None  # (T, V, 3) mm, from the neutral template


class LipGeometry:
    """From face channels to lip aperture, vertices and displacements (mm).

    vertex: the channels are the displacements; flame: decoded with the user's FLAME model
    (displacements = decode(expression, jaw) - its template, put on the sequence's template);
    arkit: only the aperture proxy. Vertex-based measures need the lip regions.
    """

    def __init__(self, layout: ChannelLayout, lips=None, flame=None):
        self.layout, self.lips, self.flame = layout, lips, flame
        meshes = (layout.kind == "vertex" or (layout.kind == "flame" and flame is not None)) and lips is not None
        self.meshes = meshes
        self.div_basis = "lip vertices" if meshes else "aperture" if layout.kind == "arkit" else None

    def view(self, seq: EvalSequence, face: np.ndarray | None = None) -> FaceView:
        """The view of `face`, or of the ground truth when face is None."""
        if self.layout.kind == "arkit":
            from ..speech.phonemes import lip_aperture_proxy

            values = seq.face if face is None else face
            return FaceView(aperture=lip_aperture_proxy(values, self.layout.face).astype(np.float64))
        if not self.meshes:
            return FaceView()
        if face is None and seq.reference is not None:
            disp = _as_vertices(seq.reference)
        else:
            disp = self._displacements(seq.face if face is None else face)
        template = seq.template if seq.template is not None else self.flame.v_template
        vertices = template[None] + disp
        aperture = self.lips.aperture_mm(vertices)
        return FaceView(aperture, vertices * 1000.0, disp * 1000.0)

    def _displacements(self, face: np.ndarray) -> np.ndarray:
        if self.layout.kind == "vertex":
            return _as_vertices(face)
        from ..flame.layout import split_face
        from ..flame.model import decode

        expression, jaw = split_face(self.layout, face)
        return decode(self.flame, expression, jaw=jaw) - self.flame.v_template[None]

    def lip_diversity_values(self, view: FaceView) -> np.ndarray | None:
        """Per-frame values Div^L compares: (T * L, 3) lip vertices (so the distance is per
        vertex, mm) or (T, 1) aperture."""
        if view.vertices is not None:
            return view.vertices[:, self.lips.lips].reshape(-1, 3)
        return None if view.aperture is None else view.aperture[:, None]


def _as_vertices(face: np.ndarray) -> np.ndarray:
    return np.asarray(face, np.float64).reshape(len(face), -1, 3)


# --- one condition: generation and scores -------------------------------------------------------

def known_frames(mode: str, amount: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """Frames given as the imputation signal: 'inbetween' keeps `amount` % of the frames, half at
    the start and half at the end (at least one each; at 50 % the middle half is generated, so the
    percentage must be the total); 'keyframes' keeps round(amount * seconds) random frames (at
    least one); 'none' keeps nothing."""
    known = np.zeros(n, bool)
    if mode == "inbetween":
        keep = max(1, round(n * amount / 200.0))
        known[:keep] = True
        known[max(n - keep, 0):] = True
    elif mode == "keyframes":
        count = min(n, max(1, round(amount * n / MODEL_FPS)))
        known[rng.choice(n, size=count, replace=False)] = True
    elif mode != "none":
        raise ValueError(f"unknown imputation mode {mode!r}")
    return known


def constraints_for(seq: EvalSequence, n_face: int, known: np.ndarray) -> Constraints:
    """Ground truth at the known frames; a part the data lacks is given as known everywhere (zeros),
    so the sampler skips it instead of generating what cannot be scored."""
    c = Constraints.empty(seq.n_frames, n_face)
    if seq.face is None:
        c.face_mask[:] = True
    else:
        c.face_mask[known] = True
        c.face_values[known] = seq.face[known]
    if seq.head is None:
        c.head_mask[:] = True
    else:
        c.head_mask[known] = True
        c.head_values[known] = seq.head[known]
    return c


def generate(model, seq: EvalSequence, constraints: Constraints, guidance: float, samples: int,
             steps: int | None, seed: int, style: str | None) -> list[Motion]:
    """K samples; take k uses seed + k, as one batch or, for long clips of many face channels
    (minutes of HDTF through a vertex model), in smaller batches with the same takes. A face the
    data lacks is dropped from the takes: it was given, not generated."""
    from ..generation.pipeline import GenerationJob, GenerationRequest, run
    from ..generation.settings import SampleSettings

    # The pipeline holds about three float32 copies of every take's face.
    per_take = 3 * 4 * seq.n_frames * len(model.layout.face)
    batch = max(1, min(samples, TAKE_BATCH_BYTES // per_take))
    takes = []
    for first in range(0, samples, batch):
        settings = SampleSettings(takes=min(batch, samples - first), seed=seed + first, guidance=guidance,
                                  steps=steps, style=style)
        request = GenerationRequest(seq.samples, MODEL_FPS, seq.n_frames, settings, constraints)
        for take in run(GenerationJob(model, request)):
            takes.append(take if seq.face is not None else Motion(take.fps, take.face[:, :0], take.head))
    return takes


class Scores:
    """Accumulates one condition's metrics over sequences and their K samples."""

    def __init__(self, geometry: LipGeometry | None):
        self.geometry = geometry
        self.values: dict[str, list[float]] = {c: [] for c in COLUMNS}
        self.lve_frames: list[int] = []

    def add(self, seq: EvalSequence, takes: list[Motion], onsets: np.ndarray | None) -> None:
        if seq.face is not None and self.geometry is not None:
            self._add_face(seq, takes)
        if seq.head is not None:
            if onsets is not None and onsets.size:
                self.values["ba"].append(float(np.mean([metrics.beat_alignment(t.head, onsets) for t in takes])))
            if len(takes) >= 2:
                self.values["div_h"].append(metrics.diversity(np.stack([t.head for t in takes])))

    def _add_face(self, seq: EvalSequence, takes: list[Motion]) -> None:
        g, lips = self.geometry, self.geometry.lips
        truth = g.view(seq)
        views = [g.view(seq, t.face) for t in takes]
        if truth.aperture is not None:
            self.values["lip_sync"].append(float(np.mean([metrics.lip_sync_dtw(truth.aperture, v.aperture)
                                                          for v in views])))
        if truth.vertices is not None:
            for view in views:
                self.values["lve_sq"].append(metrics.lve_squared(truth.vertices, view.vertices, lips.lips))
                self.values["lve"].append(metrics.lve_plain(truth.vertices, view.vertices, lips.lips))
                self.lve_frames.append(seq.n_frames)
                if lips.upper_face is not None:
                    self.values["fdd"].append(metrics.fdd([truth.displacements], [view.displacements], lips.upper_face))
        if len(views) >= 2 and g.lip_diversity_values(views[0]) is not None:
            self.values["div_l"].append(metrics.diversity(np.stack([g.lip_diversity_values(v) for v in views])))

    def summary(self) -> dict[str, float | None]:
        out = {}
        for column, values in self.values.items():
            if not values:
                out[column] = None
            elif column in ("lve_sq", "lve"):
                # Frame-weighted: the same as the metric over all frames concatenated.
                out[column] = float(np.average(values, weights=self.lve_frames))
            else:
                out[column] = float(np.nanmean(values)) if np.isfinite(values).any() else float("nan")
        return out


# --- the protocol --------------------------------------------------------------------------------

def check_model(model, data: EvalData) -> None:
    """The model must produce the data's face channels (when it has any) and a head (when it has one)."""
    if data.layout is not None and tuple(model.layout.face) != tuple(data.layout.face):
        raise UserError(f"The model's face channels ({len(model.layout.face)} {model.layout.kind}) do not match the "
                        f"dataset's ({len(data.layout.face)} {data.layout.kind}).")
    if data.layout is None and model.head is None:
        raise UserError("The dataset has only head motion, and the model has no head network.")


def evaluate(model, data: EvalData, samples: int = 10, steps: int | None = 20, seed: int = 0,
             style: str | None = None, tables=(1, 4), log=lambda line: None) -> dict:
    """Run Table 1 and/or Table 4 of the paper's protocol; returns the numbers and the settings."""
    check_model(model, data)
    # Without a head network there is no head motion to score.
    sequences = data.sequences if model.head is not None else [replace(q, head=None) for q in data.sequences]
    if not 1 <= samples <= 16:
        raise UserError("The number of samples per sequence must be between 1 and 16.")
    geometry = LipGeometry(data.layout, data.lips, data.flame) if data.layout is not None else None
    n_face = len(model.layout.face)
    onsets = [metrics.speech_onsets(q.samples, SAMPLE_RATE, MODEL_FPS) if q.head is not None else None
              for q in sequences]
    started = time.perf_counter()

    def run_condition(label: str, indices, mode: str, amount: float, guidance: float) -> dict:
        scores = Scores(geometry)
        for i in indices:
            seq = sequences[i]
            known = known_frames(mode, amount, seq.n_frames, np.random.default_rng(seed + 7 * i))
            takes = generate(model, seq, constraints_for(seq, n_face, known), guidance, samples, steps,
                             seed + 1000 * i, style)
            scores.add(seq, takes, onsets[i])
        log(f"{label}: {len(indices)} sequences, {time.perf_counter() - started:.1f} s")
        return scores.summary()

    everything = range(len(sequences))
    result = {"dataset": data.kind, "sequences": len(sequences), "editing_sequences": len(data.editing),
              "samples": samples, "steps": steps, "seed": seed, "style": style or model.default_style,
              "div_l_basis": geometry.div_basis if geometry else None, "notes": list(data.notes)}
    if 1 in tables:
        table1 = {f"ours s={s}": run_condition(f"Table 1, s={s}", everything, "none", 0, s) for s in GUIDANCE_SCALES}
        if any(q.head is not None for q in sequences):
            # The beat alignment of the recorded head motion, as a reference for ours.
            truth = Scores(None)
            for seq, seq_onsets in zip(sequences, onsets):
                if seq.head is not None:
                    truth.add(seq, [Motion(MODEL_FPS, seq.head[:, :0], seq.head)], seq_onsets)
            table1["ground truth"] = {**{c: None for c in COLUMNS}, "ba": truth.summary()["ba"]}
        result["table1"] = table1
    if 4 in tables:
        conditions = [("synthesis", "none", 0)]
        conditions += [(f"Ip {p}%", "inbetween", p) for p in INBETWEEN_PERCENT]
        conditions += [(f"{r}KF/sec", "keyframes", r) for r in KEYFRAMES_PER_SECOND]
        result["table4"] = {label: run_condition(f"Table 4, {label}", data.editing, mode, amount, EDIT_GUIDANCE)
                            for label, mode, amount in conditions}
    if samples < 2:
        result["notes"].append("Div^L and Div^H need at least 2 samples per sequence.")
    if model.head is not None and "head" not in model.card.get("training", {}):
        result["notes"].append("The model's head network was never trained: its head motion is constant, "
                               "so BA and Div^H say nothing about it.")
    result["seconds"] = round(time.perf_counter() - started, 1)
    return result


# --- printing ------------------------------------------------------------------------------------

def _cell(value) -> str:
    if value is None:
        return "—"
    if not np.isfinite(value):
        return "n/a"
    return f"{value:.3f}" if abs(value) < 100 else f"{value:.1f}"


def _table(title: str, rows: list[tuple[str, dict]]) -> list[str]:
    width = max(len(label) for label, _ in rows) + 2
    lines = [title, "".ljust(width) + "".join(HEADERS[c].rjust(10) for c in COLUMNS)]
    lines += [label.ljust(width) + "".join(_cell(values.get(c)).rjust(10) for c in COLUMNS) for label, values in rows]
    return lines


def format_report(result: dict) -> str:
    """Our rows beside the paper's published rows, with the units and what each column means."""
    where = (f"{result['dataset']}, {result['sequences']} test sequences, K = {result['samples']} samples, "
             f"{'full DDPM' if result['steps'] is None else str(result['steps']) + ' sampling steps'}, "
             f"style {result['style']}")
    lines = []
    if "table1" in result:
        rows = []
        for label, values in result["table1"].items():
            rows.append((label, values))
            if label in PAPER_TABLE1:
                source, paper = PAPER_TABLE1[label]
                rows.append((f"  paper: {source}", paper))
        rows += [(f"  paper: {name}", values) for name, values in PAPER_TABLE1_PEERS]
        lines += _table(f"Table 1: synthesis ({where})", rows) + [""]
    if "table4" in result:
        rows = []
        for label, values in result["table4"].items():
            rows.append((f"ours {label}", values))
            rows.append((f"  paper Table 4: {label}", PAPER_TABLE4[label]))
        lines += _table(f"Table 4: editing, s = {EDIT_GUIDANCE} ({result['editing_sequences']} sequences; "
                        "Ip p% keeps p% of the frames, half at each end; rKF/sec keeps r random keyframes per second)", rows)
        lines.append("")
    basis = result.get("div_l_basis") or "n/a"
    lines.append("Units: Lip-Sync = DTW (L1, no window) of the inner-lip aperture / GT length, mm; LVE² = mean over "
                 "frames of the max lip-vertex squared error, mm²; LVE = the same unsquared, mm; FDD = upper-face "
                 f"dynamics GT - ours, mm²; Div^L = mean pairwise distance of K samples ({basis}), mm; Div^H = the "
                 "same on head rotation, rad; BA = beat alignment of head motion to speech onsets (sigma 3 frames).")
    lines.append("— = not reported by the paper or not in this data; n/a = not computable here.")
    lines += [f"Note: {note}" for note in result.get("notes", [])]
    return "\n".join(lines)


def write_json(result: dict, path: str | Path) -> None:
    Path(path).write_text(json.dumps(result, indent=2, allow_nan=True))
