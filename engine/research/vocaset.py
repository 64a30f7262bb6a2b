"""VOCASET for training and evaluation: FLAME-topology meshes (5023 vertices) with speech.

Two folder layouts are read:
- raw (as downloaded): data_verts.npy (all frames, N x 5023 x 3, 60 fps), raw_audio_fixed.pkl
  (subject -> sentence -> {'audio', 'sample_rate'}), subj_seq_to_idx.pkl (subject -> sentence ->
  {frame number: row of data_verts}), templates.pkl (subject -> 5023 x 3);
- FaceFormer's: wav/<subject>_sentenceNN.wav, vertices_npy/<subject>_sentenceNN.npy (T x 15069 at
  60 fps), templates.pkl. The subject is the file name without its last "_" token.

Both give sequences at 30 fps (every 2nd frame, as FaceFormer and 3DiFACE do) whose face channels
are the vertex displacements from the subject's template, in metres, flattened x, y, z per vertex:
the 15069 channels v0x, v0y, v0z, v1x, ... of VERTEX_LAYOUT. (The model's per-channel
normalisation divides by max(std, 1 mm), so still vertices are not amplified to unit noise.)

Split (FaceFormer, CodeTalker, Imitator, 3DiFACE): 8 training subjects with all 40 sentences,
2 validation and 2 test subjects with sentences 21-40 (the scripts the training subjects' first
20 sentences do not share).

Lip and upper-face vertex sets (for LVE, FDD and the lip aperture) belong to FLAME's region
masks and landmark embedding, which VOCASET does not ship; the user passes them as a file
(`load_lip_regions`).
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.channels import ChannelLayout
from ..core.errors import UserError
from ..core.safe_pickle import load_pickle
from ..speech.audio import SAMPLE_RATE, load_audio, prepare_samples

N_VERTICES = 5023
N_CHANNELS = 3 * N_VERTICES
FRAME_STEP = 2  # 60 fps -> 30 fps

TRAIN_SUBJECTS = tuple(f"FaceTalk_{s}_TA" for s in (
    "170728_03272", "170904_00128", "170725_00137", "170915_00223",
    "170811_03274", "170913_03279", "170904_03276", "170912_03278"))
VAL_SUBJECTS = ("FaceTalk_170811_03275_TA", "FaceTalk_170908_03277_TA")
TEST_SUBJECTS = ("FaceTalk_170809_00138_TA", "FaceTalk_170731_00024_TA")
SPLIT_SUBJECTS = {"train": TRAIN_SUBJECTS, "val": VAL_SUBJECTS, "test": TEST_SUBJECTS}
SPLIT_SENTENCES = {"train": range(1, 41), "val": range(21, 41), "test": range(21, 41)}
TABLE4_SUBJECT = "FaceTalk_170731_00024_TA"  # the paper's Table 4 evaluates editing on subject 024

RAW_FILES = ("data_verts.npy", "raw_audio_fixed.pkl", "subj_seq_to_idx.pkl", "templates.pkl")
FACEFORMER_ENTRIES = ("wav", "vertices_npy", "templates.pkl")


def vertex_channel_names(n_vertices: int = N_VERTICES) -> tuple[str, ...]:
    return tuple(f"v{i}{axis}" for i in range(n_vertices) for axis in "xyz")


VERTEX_LAYOUT = ChannelLayout("vertex", vertex_channel_names())


@dataclass
class VocaSequence:
    subject: str
    sentence: int
    samples: np.ndarray  # float32 mono at 16 kHz
    displacements: np.ndarray  # (T, 15069) float32 metres at 30 fps, vertices - template
    template: np.ndarray  # (5023, 3) float32 metres

    @property
    def name(self) -> str:
        return f"{self.subject}_sentence{self.sentence:02d}"


def split_of(subject: str, sentence: int) -> str | None:
    """'train', 'val' or 'test' for a subject and sentence of the standard split, else None."""
    for split, subjects in SPLIT_SUBJECTS.items():
        if subject in subjects and sentence in SPLIT_SENTENCES[split]:
            return split
    return None


def detect_layout(folder: str | Path) -> str:
    """'faceformer' or 'raw', whichever is complete (FaceFormer's converter writes its folders
    beside the raw files, and reading them is faster); an incomplete or foreign folder is a
    UserError naming what is missing."""
    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(f"The VOCASET folder {folder} does not exist.")
    faceformer, raw = _missing(folder, FACEFORMER_ENTRIES), _missing(folder, RAW_FILES)
    if not faceformer:
        return "faceformer"
    if not raw:
        return "raw"
    if (folder / "vertices_npy").exists() or (folder / "wav").exists():
        raise UserError(f"The VOCASET folder {folder} lacks {' and '.join(faceformer)}.")
    if len(raw) < len(RAW_FILES):
        raise UserError(f"The VOCASET folder {folder} lacks {' and '.join(raw)}.")
    raise UserError(f"{folder} is not a VOCASET folder: it needs {', '.join(RAW_FILES)} (raw layout) "
                    f"or wav/, vertices_npy/ and templates.pkl (FaceFormer layout).")


def _missing(folder: Path, entries: tuple[str, ...]) -> list[str]:
    return [name + ("" if "." in name else "/") for name in entries if not (folder / name).exists()]


def load_sequences(folder: str | Path, split: str, limit: int | None = None,
                   subjects: tuple[str, ...] | None = None) -> list[VocaSequence]:
    """Sequences of one split, sorted by subject, then sentence; `subjects` narrows the split.

    `limit` keeps the first sentences of every subject in turn (sentence 1 of each subject, then
    sentence 2, ...), so a small selection still covers all subjects."""
    folder = Path(folder)
    reader = _RawReader(folder) if detect_layout(folder) == "raw" else _FaceFormerReader(folder)
    templates = _templates(folder)
    entries = reader.entries()
    keys = sorted((key for key in entries if split_of(*key) == split and (subjects is None or key[0] in subjects)),
                  key=lambda k: (k[1], k[0]))
    out = []
    for subject, sentence in sorted(keys[:limit] if limit else keys):
        if subject not in templates:
            raise UserError(f"templates.pkl in {folder} has no template for {subject}.")
        template = templates[subject]
        samples, vertices = reader.read(entries[subject, sentence])
        out.append(VocaSequence(subject, sentence, samples,
                                (vertices - template.reshape(1, -1)).astype(np.float32), template))
    return out


def training_clips(folder: str | Path, max_clips: int | None = None, styles: list[str] | None = None,
                   flame=None, layout: ChannelLayout | None = None):
    """(training Clips, validation Clips, styles): one style per training subject, in split order.

    `styles` continues a model: its styles are kept and other subjects are left out.
    Validation subjects are unseen, so their clips use the first style. With `flame` (a
    FlameModel) and a FLAME `layout`, the faces are fitted into FLAME space (`flame_face`)."""
    from ..learning.training import Clip

    train = load_sequences(folder, "train", max_clips, subjects=tuple(styles) if styles is not None else None)
    if not train:
        raise UserError(f"The VOCASET folder {folder} holds no sequences of the training subjects.")
    val = load_sequences(folder, "val", max_clips and max(1, max_clips // 10))
    if styles is None:
        styles = [s for s in TRAIN_SUBJECTS if any(q.subject == s for q in train)]

    def clip(q: VocaSequence) -> Clip:
        face = q.displacements if flame is None else flame_face(q.displacements, flame, layout)
        return Clip(q.samples, face, np.zeros((face.shape[0], 3), np.float32),
                    styles.index(q.subject) if q.subject in styles else 0)

    return [clip(q) for q in train], [clip(q) for q in val], styles


def flame_face(displacements: np.ndarray, flame, layout: ChannelLayout) -> np.ndarray:
    """Displacements (T, 15069) as FLAME-space face channels of `layout` (Exp1..ExpK + jaw), by
    engine.flame.fit's per-frame least-squares fit.

    VOCASET's displacements are taken from each subject's own template and fitted on FLAME's
    generic neutral head: identity and expression are nearly separable in FLAME, and this keeps
    one model for all subjects (the fit error of this approximation is what the fit reports)."""
    from ..flame.fit import fit_expression_jaw
    from ..flame.layout import expression_columns, join_face

    fit = fit_expression_jaw(flame, displacements, len(expression_columns(layout)))
    return join_face(layout, fit.expression, fit.jaw)


# --- the two layouts ---------------------------------------------------------------------------

_SENTENCE = re.compile(r"sentence(\d+)$")


def _sentence_number(name: str) -> int | None:
    match = _SENTENCE.search(str(name))
    return int(match.group(1)) if match else None


def _templates(folder: Path) -> dict[str, np.ndarray]:
    data = load_pickle(folder / "templates.pkl", "VOCASET template file")
    if not isinstance(data, dict):
        raise UserError(f"templates.pkl in {folder} is not a subject -> template mapping.")
    out = {}
    for subject, template in data.items():
        template = np.asarray(template, np.float32)
        if template.size != N_CHANNELS:
            raise UserError(f"The template of {subject} in {folder / 'templates.pkl'} has {template.size} values, "
                            f"not {N_VERTICES} x 3.")
        out[str(subject)] = template.reshape(N_VERTICES, 3)
    return out


def _as_frames(vertices: np.ndarray, where: str) -> np.ndarray:
    """(T, 5023, 3) or (T, 15069) vertices -> (T, 15069) float32, checked."""
    vertices = np.asarray(vertices)
    if vertices.ndim < 2 or vertices[0].size != N_CHANNELS:
        per_frame = vertices[0].size if vertices.ndim >= 2 and len(vertices) else vertices.size
        raise UserError(f"{where} holds {per_frame} values per frame, not {N_CHANNELS} ({N_VERTICES} vertices x 3).")
    return vertices.reshape(-1, N_CHANNELS).astype(np.float32)


class _RawReader:
    def __init__(self, folder: Path):
        self.folder = folder
        self.index = load_pickle(folder / "subj_seq_to_idx.pkl", "VOCASET frame index")
        self.audio = load_pickle(folder / "raw_audio_fixed.pkl", "VOCASET audio file")
        # Memory-mapped: the full file is several GB, and only the wanted rows are read.
        self.verts = np.load(folder / "data_verts.npy", mmap_mode="r", allow_pickle=False)

    def entries(self) -> dict:
        """(subject, sentence number) -> (subject, sentence name as the index spells it)."""
        return {(str(subject), _sentence_number(name)): (subject, name)
                for subject, sentences in self.index.items() for name in sentences
                if _sentence_number(name) is not None}

    def read(self, entry):
        subject, name = entry
        frames = self.index[subject][name]
        rows = np.array([frames[k] for k in sorted(frames)], np.int64)
        if rows.size == 0 or rows.max() >= len(self.verts):
            raise UserError(f"subj_seq_to_idx.pkl in {self.folder} points past the end of data_verts.npy "
                            f"for {subject} {name}.")
        sentences = self.audio.get(subject, {})
        audio_name = next((n for n in sentences if _sentence_number(n) == _sentence_number(name)), None)
        if audio_name is None:
            raise UserError(f"raw_audio_fixed.pkl in {self.folder} has no audio for {subject} {name}.")
        clip = sentences[audio_name]
        samples = prepare_samples(np.asarray(clip["audio"]), float(clip["sample_rate"]), SAMPLE_RATE,
                                  f"The audio of {subject} {name}")
        return samples, _as_frames(self.verts[rows[::FRAME_STEP]], f"data_verts.npy in {self.folder}")


class _FaceFormerReader:
    def __init__(self, folder: Path):
        self.folder = folder

    def entries(self) -> dict:
        """(subject, sentence number) -> file stem; a wav without vertices is skipped, as FaceFormer does."""
        out = {}
        for path in (self.folder / "wav").glob("*.wav"):
            subject, _, last = path.stem.rpartition("_")
            number = _sentence_number(last)
            if number is not None and (self.folder / "vertices_npy" / (path.stem + ".npy")).is_file():
                out[subject, number] = path.stem
        return out

    def read(self, stem: str):
        npy = self.folder / "vertices_npy" / f"{stem}.npy"
        try:
            vertices = np.load(npy, allow_pickle=False)
        except (OSError, ValueError) as error:
            raise UserError(f"{npy} cannot be read as a numpy array ({error}).") from None
        return load_audio(self.folder / "wav" / f"{stem}.wav"), _as_frames(vertices[::FRAME_STEP], str(npy))


# --- lip and upper-face regions ----------------------------------------------------------------

@dataclass
class LipRegions:
    """Vertex sets of the FLAME topology the lip metrics need.

    lips: vertices of LVE (FLAME_masks.pkl 'lips' in FaceFormer/CodeTalker).
    upper_face: vertices of FDD, or None.
    upper_inner / lower_inner: the inner upper- and lower-lip midpoints as (vertex ids, weights)
    (a vertex, or a landmark's barycentric point on a triangle: FLAME static landmarks 45 and 49
    in 3DiFACE's code), or None when unknown.
    """

    lips: np.ndarray
    upper_face: np.ndarray | None = None
    upper_inner: tuple[np.ndarray, np.ndarray] | None = None
    lower_inner: tuple[np.ndarray, np.ndarray] | None = None

    def point(self, vertices: np.ndarray, which: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """(T, V, 3) vertices -> (T, 3) weighted point."""
        ids, weights = which
        return np.einsum("tvc,v->tc", vertices[:, ids], weights)

    def aperture_mm(self, vertices_m: np.ndarray) -> np.ndarray | None:
        """Inner-lip opening in mm per frame, from (T, V, 3) vertices in metres; None if unknown."""
        if self.upper_inner is None or self.lower_inner is None:
            return None
        gap = self.point(vertices_m, self.upper_inner) - self.point(vertices_m, self.lower_inner)
        return np.linalg.norm(gap, axis=1) * 1000.0


UPPER_FACE_MASKS = ("forehead", "eye_region", "nose")


def load_lip_regions(path: str | Path) -> LipRegions:
    """Read lip regions from a JSON file or FLAME's FLAME_masks.pkl.

    JSON: {"lips": [vertex ids], "upper_face": [vertex ids] (optional),
           "lip_upper_inner": vertex id or {"vertices": [a, b, c], "weights": [wa, wb, wc]},
           "lip_lower_inner": the same (both optional; without them there is no lip aperture)}.
    FLAME_masks.pkl (region name -> vertex ids): lips = 'lips', upper face = the union of
    'forehead', 'eye_region' and 'nose'; it has no lip midpoints.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"The lip region file {path} does not exist.")
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(path.read_text())
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise UserError(f"The lip region file {path} is not valid JSON.") from None
    else:
        masks = load_pickle(path, "FLAME region mask file")
        if not isinstance(masks, dict):
            raise UserError(f"{path} is not a FLAME region mask file (a region -> vertex ids mapping).")
        uppers = [np.asarray(masks[k]).reshape(-1) for k in UPPER_FACE_MASKS if k in masks]
        data = {"lips": masks.get("lips"),
                "upper_face": np.unique(np.concatenate(uppers)).tolist() if uppers else None}
    if not isinstance(data, dict) or data.get("lips") is None:
        raise UserError(f"The lip region file {path} names no 'lips' vertices.")
    try:
        return LipRegions(_vertex_ids(data["lips"]),
                          None if data.get("upper_face") is None else _vertex_ids(data["upper_face"]),
                          _landmark(data.get("lip_upper_inner")), _landmark(data.get("lip_lower_inner")))
    except (TypeError, ValueError, KeyError):
        raise UserError(f"The lip region file {path} has vertex ids outside 0..{N_VERTICES - 1} "
                        "or malformed midpoints.") from None


def _vertex_ids(values) -> np.ndarray:
    ids = np.asarray(values, np.int64).reshape(-1)
    if ids.size == 0 or ids.min() < 0 or ids.max() >= N_VERTICES:
        raise ValueError("vertex ids out of range")
    return ids


def _landmark(value) -> tuple[np.ndarray, np.ndarray] | None:
    if value is None:
        return None
    if isinstance(value, dict):
        ids, weights = _vertex_ids(value["vertices"]), np.asarray(value["weights"], np.float64).reshape(-1)
        if weights.shape != ids.shape:
            raise ValueError("one weight per vertex")
        return ids, weights
    return _vertex_ids([value]), np.ones(1)
