"""Writing generated takes to files other pipelines read: .npz, .json and ARKit-style .csv."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from ..core.channels import ChannelLayout
from ..core.errors import UserError
from ..core.motion import Motion

FORMATS = (".npz", ".json", ".csv")


def take_paths(out: Path, n_takes: int) -> list[Path]:
    """CSV holds one take per file: out.csv, or out_take1.csv, out_take2.csv, ... for several."""
    if out.suffix.lower() != ".csv" or n_takes == 1:
        return [out]
    return [out.with_name(f"{out.stem}_take{i + 1}{out.suffix}") for i in range(n_takes)]


def check_output_path(out: str | Path) -> None:
    """Refuse an output path write_takes cannot write (checked before the work starts, too)."""
    out = Path(out)
    if out.suffix.lower() not in FORMATS:
        raise UserError(f"Unknown output format {out.suffix or '(none)'}; use .npz, .json or .csv.")
    if not out.parent.is_dir():
        raise UserError(f"The output folder {out.parent} does not exist.")


def write_takes(out: str | Path, takes: list[Motion], layout: ChannelLayout, meta: dict) -> list[Path]:
    """Write K takes; returns the files written. The folder must exist."""
    out = Path(out)
    check_output_path(out)
    suffix = out.suffix.lower()
    fps = takes[0].fps
    if suffix == ".npz":
        np.savez_compressed(out, face=np.stack([t.face for t in takes]), head=np.stack([t.head for t in takes]),
                            face_channels=np.array(layout.face), head_channels=np.array(layout.head),
                            fps=np.float64(fps), meta=json.dumps(meta))
        return [out]
    if suffix == ".json":
        doc = {"fps": fps, "face_channels": list(layout.face), "head_channels": list(layout.head), "meta": meta,
               "takes": [{"face": t.face.round(6).tolist(), "head": t.head.round(6).tolist()} for t in takes]}
        out.write_text(json.dumps(doc))
        return [out]
    paths = take_paths(out, len(takes))
    for path, take in zip(paths, takes):
        with open(path, "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["frame", "time_s", *layout.face, *layout.head])
            for i in range(take.n_frames):
                writer.writerow([i, f"{i / fps:.6f}", *(f"{v:.6f}" for v in take.face[i]),
                                 *(f"{v:.6f}" for v in take.head[i])])
    return paths
