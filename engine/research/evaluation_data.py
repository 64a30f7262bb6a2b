"""Test sequences of every dataset kind for the evaluation protocol (engine/research/evaluation.py).

VOCASET (vertex face, or FLAME expression + jaw fitted with the user's FLAME model, no head),
HDTF (head; DiffPoseTalk's variant also FLAME expression + jaw) and the project's synthetic
corpus (ARKit face + head). All on the 30 fps model grid; a part the data lacks is None.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.channels import ARKIT_LAYOUT, ChannelLayout
from ..core.errors import UserError
from .recipes import DATASET_KINDS


@dataclass
class EvalSequence:
    """One test sequence on the 30 fps model grid; face/head are None when the data lacks them."""

    name: str
    group: str  # subject, sequence or voice
    samples: np.ndarray
    face: np.ndarray | None
    head: np.ndarray | None
    template: np.ndarray | None = None  # (V, 3) metres: the neutral mesh the displacements are from
    reference: np.ndarray | None = None  # (T, 3V) recorded displacements when `face` holds fitted parameters

    @property
    def n_frames(self) -> int:
        return int((self.face if self.face is not None else self.head).shape[0])


@dataclass
class EvalData:
    kind: str
    sequences: list[EvalSequence]
    layout: ChannelLayout | None  # the data's face channels; None when it has no face
    editing: list[int]  # indices of the sequences Table 4 uses
    lips: object = None  # vocaset.LipRegions (FLAME topology) for vertex and FLAME data
    notes: list[str] = field(default_factory=list)
    flame: object = None  # engine.flame.model.FlameModel decoding FLAME-space faces


def detect_dataset(folder: str | Path) -> str:
    """'corpus', 'vocaset' or 'hdtf' from what the folder holds."""
    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(f"The dataset folder {folder} does not exist.")
    if (folder / "manifest.json").is_file():
        return "corpus"
    from .vocaset import RAW_FILES

    # A wav/ folder alone says nothing: HDTF folders may have one too.
    if any((folder / name).exists() for name in RAW_FILES + ("vertices_npy",)):
        return "vocaset"
    if next(folder.rglob("*.pkl"), None) or next(folder.rglob("*.npz"), None):
        return "hdtf"
    raise UserError(f"{folder} holds no dataset this tool knows (VOCASET, HDTF or a synthetic corpus); "
                    "pass --dataset to say which it should be.")


def load_eval_data(kind: str, folder: str | Path, limit: int | None = None, lips_file=None, flame=None,
                   face_layout: ChannelLayout | None = None) -> EvalData:
    """The test split of a dataset on the model grid.

    `flame` (engine.flame.model.FlameModel) decodes FLAME-space faces for the vertex metrics; with a
    FLAME `face_layout`, VOCASET's recorded displacements are fitted into that layout (the
    ground truth of the lip metrics stays the recording). `lips_file` defaults to a
    lip_regions.json or FLAME_masks.pkl inside a VOCASET folder.
    """
    folder = Path(folder)
    if kind == "vocaset":
        data = _vocaset_data(folder, limit, flame, face_layout)
        if lips_file is None:
            lips_file = next((folder / n for n in ("lip_regions.json", "FLAME_masks.pkl") if (folder / n).is_file()), None)
    elif kind == "hdtf":
        from ..flame.layout import flame_layout
        from . import hdtf

        seqs = hdtf.load_sequences(folder, "test", limit)
        if not seqs:
            raise UserError(f"The HDTF folder {folder} holds no test sequences.")
        face = seqs[0].face
        layout = flame_layout(face.shape[1] - 3) if face is not None else None
        data = EvalData("hdtf", [EvalSequence(q.name, q.name, q.samples, q.face, q.pose) for q in seqs],
                        layout, list(range(len(seqs))))
    elif kind == "corpus":
        from .datasets import corpus_files, load_split

        manifest, _ = corpus_files(folder)
        utterances = load_split(folder, "test", limit)
        if not utterances:
            raise UserError(f"The corpus in {folder} has no test utterances.")
        channels = manifest.get("face_channels")
        layout = ChannelLayout("arkit", tuple(channels)) if channels else ARKIT_LAYOUT
        data = EvalData("corpus", [EvalSequence(u.path.stem, u.voice, u.samples, u.face, u.head) for u in utterances],
                        layout, list(range(len(utterances))))
    else:
        raise UserError(f"Unknown dataset kind {kind!r} (known: {', '.join(DATASET_KINDS)}).")
    data.flame = flame
    if data.layout is not None and data.layout.kind in ("vertex", "flame"):
        from .vocaset import load_lip_regions

        data.lips = load_lip_regions(lips_file) if lips_file is not None else None
        if data.lips is None:
            data.notes.append("No lip region file (--lips): LVE, FDD, Div^L and Lip-Sync need FLAME's lip vertices.")
        elif data.lips.upper_inner is None:
            data.notes.append("The lip region file has no inner-lip midpoints: Lip-Sync (aperture DTW) is not available.")
        if data.layout.kind == "flame" and flame is None:
            data.notes.append("No FLAME model (--flame): FLAME-space faces cannot be decoded for the lip metrics.")
    return data


def _vocaset_data(folder: Path, limit: int | None, flame, face_layout: ChannelLayout | None) -> EvalData:
    from . import vocaset

    seqs = vocaset.load_sequences(folder, "test", limit)
    if not seqs:
        raise UserError(f"The VOCASET folder {folder} holds no sequences of the test subjects.")
    in_flame = face_layout is not None and face_layout.kind == "flame"
    if in_flame and flame is None:
        raise UserError("A FLAME-space model is evaluated on VOCASET through the FLAME fit: pass --flame FILE.")
    out = []
    for q in seqs:
        face = vocaset.flame_face(q.displacements, flame, face_layout) if in_flame else q.displacements
        out.append(EvalSequence(q.name, q.subject, q.samples, face, None, q.template,
                                q.displacements if in_flame else None))
    notes = []
    editing = [i for i, q in enumerate(seqs) if q.subject == vocaset.TABLE4_SUBJECT]
    if not editing:
        editing = list(range(len(seqs)))
        notes.append(f"No sequence of {vocaset.TABLE4_SUBJECT} selected: Table 4 uses all test sequences.")
    return EvalData("vocaset", out, face_layout if in_flame else vocaset.VERTEX_LAYOUT, editing, notes=notes)
