"""KeyMapping: which shape keys (and bone channels) each model channel drives, and with what gain.

A mapping is linear: target value = sum over the channels that drive it of gain * channel value.
One channel may drive several targets (Character Creator 4's `Brow_Raise_Inner_L` and `_R` for
browInnerUp) and several channels one target (VRM's single `Blink` from eyeBlink_L and
eyeBlink_R at gain 0.5 each). A target is a shape key (`Target("Jaw_Open")`) or one rotation axis
of a bone in radians per unit channel value (`Target("CC_Base_JawRoot", 0.3, bone=True,
axis="rot_z")`); the bridge writes bone targets as that axis of the bone's Euler rotation.

Filling: `auto_mapping` tries every convention preset of engine.rigs.conventions (or the one
named), keeps the preset that maps the most channels, then maps what is left by the name rules
of engine.rigs.names (a key is never given to two channels by name matching alone).

Lip-sync check: `missing_lip_sync(mapping)` names the channels that carry lip-sync (jawOpen,
mouthClose) that drive nothing; Generate should warn about them (a character whose lips are
driven by visemes instead is checked by the viseme binding, not here).

Reading animator keys back (Regenerate Range): `read_back` turns the values of keyed targets
into known values of model channels, per frame.
  - Exact: a channel whose targets are driven by it alone (one key with non-zero gain: the value
    is key / gain; several such keys: their least-squares mean, exact whenever the animator's
    keys agree, i.e. keep the ratio of the gains).
  - Least squares: channels that share a target (several channels -> one key) form a group; per
    frame, with the group's keyed targets, the minimum-norm least-squares solution is taken and
    a channel counts as known only where those keys determine it uniquely (a `Blink` key alone
    cannot say how much was the left eye: both eyes stay unknown, and are generated).
  - A channel with no target, or whose targets carry no key on a frame, is unknown there.
`exactness(mapping)` says per channel which of 'exact', 'mean', 'shared' or 'unmapped' applies.

Viseme-only characters: `viseme_set` and `visemes` (viseme -> targets) bind the keys of a set of
engine.rigs.conventions; `key_values` feeds them from the viseme retarget (engine.rigs.visemes).
`auto_mapping` binds them when the ARKit keys cannot carry lip-sync. Animator keys on viseme
keys are not read back (many channels -> few visemes: no inverse; those frames are generated).

Meshes: `rank_face_meshes` picks the face mesh among a character's meshes (the one with the most
mapped keys); `meshes_driven` names every mesh that carries the mapped keys (teeth, tongue, eyes).

Files: `save_mapping` / `load_mapping` (JSON, format "3diface-key-mapping", version 1; layout in
docs/characters.md). Loading checks the size before parsing and every field after: a hostile or
broken file is refused with one sentence (UserError), never a traceback.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.errors import UserError
from .conventions import PRESETS, PRESETS_BY_NAME, VISEME_SETS_BY_NAME, detect_viseme_set
from .names import NameIndex
from .visemes import CLOSED_VISEMES, retarget_to_visemes

FORMAT = "3diface-key-mapping"
VERSION = 1
LIP_SYNC_CHANNELS: tuple[str, ...] = ("jawOpen", "mouthClose")
OPENING_VISEMES = frozenset({"aa", "O", "oh", "D", "C"})
BONE_AXES: tuple[str, ...] = ("rot_x", "rot_y", "rot_z")

# Bounds of a mapping file (and of a mapping stored in a .blend).
MAX_FILE_BYTES = 256 * 1024
MAX_CHANNELS = 256
MAX_TARGETS_PER_CHANNEL = 16
MAX_NAME_CHARS = 63  # Blender's limit for shape key and bone names
MAX_GAIN = 100.0


@dataclass(frozen=True)
class Target:
    """A shape key, or one rotation axis of a bone (radians per unit channel value)."""

    name: str
    gain: float = 1.0
    bone: bool = False
    axis: str | None = None  # rot_x / rot_y / rot_z for a bone

    @property
    def address(self) -> str:
        """Identity of the driven value: the key name, or 'bone:axis'."""
        return f"{self.name}:{self.axis}" if self.bone else self.name

    def to_json(self) -> dict:
        if self.bone:
            return {"bone": self.name, "axis": self.axis, "gain": self.gain}
        return {"key": self.name, "gain": self.gain}


@dataclass
class KeyMapping:
    """Model channel -> targets. Channels absent or with no targets drive nothing."""

    channels: dict[str, tuple[Target, ...]] = field(default_factory=dict)
    neck_bone: str | None = None
    name: str = ""
    preset: str = ""  # the preset auto_mapping chose ('' when made by hand or loaded)
    # A viseme-only character: the set (engine.rigs.conventions.VISEME_SETS) and viseme -> keys.
    viseme_set: str = ""
    visemes: dict[str, tuple[Target, ...]] = field(default_factory=dict)

    @property
    def lips_by_visemes(self) -> bool:
        """True when the lips are driven through the viseme retarget (a closing and an opening
        viseme are bound)."""
        if not self.viseme_set:
            return False
        viseme_set = VISEME_SETS_BY_NAME[self.viseme_set]
        bound = {v for v, ts in self.visemes.items() if any(t.gain != 0 for t in ts)}
        closes = CLOSED_VISEMES.get(viseme_set.name, viseme_set.rest)
        return (closes in bound or closes == viseme_set.rest) and bool(bound & OPENING_VISEMES)

    # ----- queries -------------------------------------------------------------------------
    def targets_of(self, channel: str) -> tuple[Target, ...]:
        return tuple(t for t in self.channels.get(channel, ()) if t.gain != 0.0)

    def is_mapped(self, channel: str) -> bool:
        return bool(self.targets_of(channel))

    def mapped(self, channels) -> list[str]:
        return [c for c in channels if self.is_mapped(c)]

    def unmapped(self, channels) -> list[str]:
        return [c for c in channels if not self.is_mapped(c)]

    def addresses(self) -> list[str]:
        """Every driven target once, in first-use order."""
        seen: dict[str, None] = {}
        for targets in self.channels.values():
            for target in targets:
                if target.gain != 0.0:
                    seen.setdefault(target.address, None)
        return list(seen)

    def target_by_address(self) -> dict[str, Target]:
        out: dict[str, Target] = {}
        for targets in self.channels.values():
            for target in targets:
                out.setdefault(target.address, target)
        return out

    def matrix(self, channels) -> tuple[np.ndarray, list[str]]:
        """(G, addresses): G[i, j] is the gain from channels[j] to addresses[i]."""
        channels = list(channels)
        addresses = self.addresses()
        row = {a: i for i, a in enumerate(addresses)}
        gains = np.zeros((len(addresses), len(channels)), np.float64)
        for j, channel in enumerate(channels):
            for target in self.targets_of(channel):
                gains[row[target.address], j] += target.gain
        return gains, addresses

    # ----- forward and back ----------------------------------------------------------------
    def apply(self, values: np.ndarray, channels) -> dict[str, np.ndarray]:
        """(T, C) channel values -> address -> (T,) target values."""
        values = np.asarray(values, np.float64)
        gains, addresses = self.matrix(channels)
        out = values @ gains.T
        return {a: out[:, i].astype(np.float32) for i, a in enumerate(addresses)}

    def key_values(self, values: np.ndarray, channels) -> dict[str, np.ndarray]:
        """What a take writes: address -> (T,) values, the ARKit targets plus (for a viseme
        character) the bound viseme keys fed by the retarget; a key fed by both gets the sum."""
        out = self.apply(values, channels)
        if self.viseme_set and self.visemes:
            weights = retarget_to_visemes(values, list(channels), VISEME_SETS_BY_NAME[self.viseme_set])
            for viseme, targets in self.visemes.items():
                for target in targets:
                    if target.gain != 0.0:
                        add = (weights[viseme] * target.gain).astype(np.float32)
                        out[target.address] = out[target.address] + add if target.address in out else add
        return out

    def exactness(self, channels) -> dict[str, str]:
        """channel -> 'exact' | 'mean' | 'shared' | 'unmapped' (module docstring)."""
        gains, _ = self.matrix(channels)
        drivers = (gains != 0).sum(axis=1)
        out = {}
        for j, channel in enumerate(channels):
            rows = np.flatnonzero(gains[:, j])
            if rows.size == 0:
                out[channel] = "unmapped"
            elif (drivers[rows] > 1).any():
                out[channel] = "shared"
            else:
                out[channel] = "exact" if rows.size == 1 else "mean"
        return out

    def read_back(self, channels, target_values: dict[str, np.ndarray],
                  target_masks: dict[str, np.ndarray], n_frames: int) -> tuple[np.ndarray, np.ndarray]:
        """Keyed target values -> (values (T, C) float32, known (T, C) bool) on the channels.

        target_values[a] and target_masks[a] are (T,) arrays for the addresses the animator
        keyed (missing addresses are unkeyed). See the module docstring for what is known.
        """
        channels = list(channels)
        gains, addresses = self.matrix(channels)
        n_targets = len(addresses)
        y = np.zeros((n_frames, n_targets), np.float64)
        keyed = np.zeros((n_frames, n_targets), bool)
        for i, address in enumerate(addresses):
            if address in target_values:
                y[:, i] = np.asarray(target_values[address], np.float64).reshape(-1)[:n_frames]
                mask = target_masks.get(address)
                keyed[:, i] = True if mask is None else np.asarray(mask, bool).reshape(-1)[:n_frames]
        values = np.zeros((n_frames, len(channels)), np.float64)
        known = np.zeros((n_frames, len(channels)), bool)
        for rows, cols in _groups(gains):
            sub = gains[np.ix_(rows, cols)]
            patterns, inverse = np.unique(keyed[:, rows], axis=0, return_inverse=True)
            for p, pattern in enumerate(patterns):
                if not pattern.any():
                    continue
                frames = np.flatnonzero(inverse.reshape(-1) == p)
                use = sub[pattern]
                pinv = np.linalg.pinv(use)
                determined = np.isclose(np.diag(pinv @ use), 1.0, atol=1e-6)
                solved = y[np.ix_(frames, np.asarray(rows)[pattern])] @ pinv.T
                for k, col in enumerate(cols):
                    if determined[k]:
                        values[frames, col] = solved[:, k]
                        known[frames, col] = True
        return values.astype(np.float32), known

    # ----- files ---------------------------------------------------------------------------
    def to_json(self) -> dict:
        doc = {"format": FORMAT, "version": VERSION, "name": self.name,
               "channels": {c: [t.to_json() for t in ts] for c, ts in self.channels.items()}}
        if self.neck_bone:
            doc["neck_bone"] = self.neck_bone
        if self.preset:
            doc["preset"] = self.preset
        if self.viseme_set:
            doc["visemes"] = {"set": self.viseme_set,
                              "keys": {v: [t.to_json() for t in ts] for v, ts in self.visemes.items()}}
        return doc

    def to_text(self) -> str:
        return json.dumps(self.to_json(), indent=1)


def _groups(gains: np.ndarray):
    """Connected groups of (target rows, channel columns) that share targets."""
    n_rows, n_cols = gains.shape
    col_seen = np.zeros(n_cols, bool)
    for start in range(n_cols):
        if col_seen[start] or not gains[:, start].any():
            continue
        cols, rows = {start}, set()
        frontier = [start]
        while frontier:
            col = frontier.pop()
            for row in np.flatnonzero(gains[:, col]):
                if row not in rows:
                    rows.add(int(row))
                    for other in np.flatnonzero(gains[row]):
                        if int(other) not in cols:
                            cols.add(int(other))
                            frontier.append(int(other))
        col_seen[list(cols)] = True
        yield sorted(rows), sorted(cols)


# ----- filling ---------------------------------------------------------------------------------
@dataclass
class AutoReport:
    preset: str
    by_preset: list[str]  # channels the preset mapped
    by_name: list[str]  # channels mapped by the name rules afterwards
    missing: list[str]
    viseme_set: str = ""  # set when the lips go through the viseme retarget


def auto_mapping(channels, key_names, preset: str | None = None, *, neck_bone: str | None = None) -> tuple[KeyMapping, AutoReport]:
    """Fill a mapping for `channels` from the character's key names (module docstring).

    preset: a name of engine.rigs.conventions.PRESETS, or None to try them all.
    """
    channels = list(channels)
    index = NameIndex(key_names)
    if preset is not None and preset not in PRESETS_BY_NAME:
        raise UserError(f"Unknown mapping preset '{preset}'; choose one of {', '.join(PRESETS_BY_NAME)}.")
    candidates = [PRESETS_BY_NAME[preset]] if preset else list(PRESETS)
    best = None
    for p in candidates:
        found = {c: p.resolve(c, index) for c in channels}
        score = sum(1 for v in found.values() if v)
        if best is None or score > best[0]:
            best = (score, p, found)
    _, chosen, found = best
    mapping = KeyMapping(neck_bone=neck_bone, preset=chosen.name if best[0] else "")
    used = {key for pairs in found.values() for key, _ in pairs}
    by_preset, by_name = [], []
    for c in channels:
        if found[c]:
            mapping.channels[c] = tuple(Target(key, gain) for key, gain in found[c])
            by_preset.append(c)
    for c in channels:
        if c in mapping.channels:
            continue
        key = index.match(c)
        if key is not None and key not in used:
            mapping.channels[c] = (Target(key),)
            used.add(key)
            by_name.append(c)
    if _arkit_lip_gaps(mapping, channels):
        found = detect_viseme_set(key_names)
        if found is not None:
            viseme_set, keys = found
            mapping.viseme_set = viseme_set.name
            mapping.visemes = {v: (Target(key),) for v, key in keys.items()}
    return mapping, AutoReport(mapping.preset, by_preset, by_name, mapping.unmapped(channels), mapping.viseme_set)


def _arkit_lip_gaps(mapping: KeyMapping, channels) -> list[str]:
    return [c for c in LIP_SYNC_CHANNELS if c in channels and not mapping.is_mapped(c)]


def missing_lip_sync(mapping: KeyMapping, channels=LIP_SYNC_CHANNELS) -> list[str]:
    """The lip-sync channels (jawOpen, mouthClose) that drive nothing on the character; none
    when its lips are driven through bound visemes instead (KeyMapping.lips_by_visemes)."""
    return [] if mapping.lips_by_visemes else _arkit_lip_gaps(mapping, channels)


# ----- the character's meshes ------------------------------------------------------------------
def rank_face_meshes(mapping_or_channels, mesh_keys: dict[str, list[str]],
                     sizes: dict[str, int] | None = None) -> list[tuple[str, int]]:
    """(mesh, number of mapped targets it has), best first: the face mesh to bind is the first.

    mapping_or_channels: a KeyMapping (counts its shape-key targets found on each mesh) or model
    channel names (counts the channels auto_mapping maps on each mesh alone). Ties (a Ready
    Player Me avatar repeats all its keys on head, teeth and both eyes) go to the larger mesh by
    `sizes` (vertex counts), then keep the order of `mesh_keys`.
    """
    scores = []
    for mesh, keys in mesh_keys.items():
        if isinstance(mapping_or_channels, KeyMapping):
            names = set(keys)
            wanted = {t.name for ts in (*mapping_or_channels.channels.values(), *mapping_or_channels.visemes.values())
                      for t in ts if not t.bone and t.gain != 0}
            scores.append((mesh, len(wanted & names)))
        else:
            mapping, _ = auto_mapping(mapping_or_channels, keys)
            scores.append((mesh, len(mapping.mapped(mapping_or_channels)) + len(mapping.visemes)))
    sizes = sizes or {}
    return sorted(scores, key=lambda item: (-item[1], -sizes.get(item[0], 0)))


def meshes_driven(mapping: KeyMapping, mesh_keys: dict[str, list[str]]) -> dict[str, list[str]]:
    """mesh -> the shape keys of `mapping` it carries (teeth, tongue, eyes, lashes with the same
    key names move with the face); meshes that carry none are left out."""
    wanted = {t.name for ts in (*mapping.channels.values(), *mapping.visemes.values()) for t in ts
              if not t.bone and t.gain != 0}
    out = {}
    for mesh, keys in mesh_keys.items():
        carried = [k for k in keys if k in wanted]
        if carried:
            out[mesh] = carried
    return out


# ----- validation ------------------------------------------------------------------------------
def _name(value, what: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise UserError(f"The mapping file has an empty or non-text {what}.")
    if len(value) > MAX_NAME_CHARS:
        raise UserError(f"The mapping file has a {what} of {len(value)} characters; the most is {MAX_NAME_CHARS}.")
    if any(ord(ch) < 32 or ord(ch) == 127 for ch in value):
        raise UserError(f"The mapping file has a {what} with control characters.")
    return value


def _gain(value, channel: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise UserError(f"The mapping file gives channel '{channel}' a gain that is not a finite number.")
    if abs(value) > MAX_GAIN:
        raise UserError(f"The mapping file gives channel '{channel}' a gain of {value}; gains lie within ±{MAX_GAIN:g}.")
    return float(value)


def _targets(channel: str, targets) -> tuple[str, tuple[Target, ...]]:
    if not isinstance(targets, list):
        raise UserError(f"The mapping file's entry for '{channel}' is not a list of targets.")
    if len(targets) > MAX_TARGETS_PER_CHANNEL:
        raise UserError(f"The mapping file gives '{channel}' {len(targets)} targets; the most is {MAX_TARGETS_PER_CHANNEL}.")
    out = []
    for entry in targets:
        if not isinstance(entry, dict) or ("key" in entry) == ("bone" in entry):
            raise UserError(f"Each target of '{channel}' must be an object with either \"key\" or \"bone\".")
        gain = _gain(entry.get("gain", 1.0), channel)
        if "key" in entry:
            out.append(Target(_name(entry["key"], "shape key name"), gain))
        else:
            axis = entry.get("axis")
            if axis not in BONE_AXES:
                raise UserError(f"A bone target of '{channel}' needs \"axis\": one of {', '.join(BONE_AXES)}.")
            out.append(Target(_name(entry["bone"], "bone name"), gain, bone=True, axis=axis))
    if len({t.address for t in out}) != len(out):
        raise UserError(f"The mapping file lists a target of '{channel}' twice.")
    return channel, tuple(out)


def mapping_from_json(doc, known_channels=None) -> KeyMapping:
    """Validate a parsed mapping document; `known_channels` (optional) refuses unknown channels."""
    if not isinstance(doc, dict):
        raise UserError("The mapping file does not hold a JSON object.")
    if doc.get("format") != FORMAT:
        raise UserError(f"This is not a 3DiFACE key mapping (its \"format\" is not \"{FORMAT}\").")
    version = doc.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise UserError("The mapping file has no valid version number.")
    if version > VERSION:
        raise UserError(f"The mapping file is version {version}; this extension reads version {VERSION}: update the extension.")
    raw = doc.get("channels")
    if not isinstance(raw, dict):
        raise UserError("The mapping file has no \"channels\" object.")
    if len(raw) > MAX_CHANNELS:
        raise UserError(f"The mapping file maps {len(raw)} channels; the most is {MAX_CHANNELS}.")
    known = set(known_channels) if known_channels is not None else None
    channels: dict[str, tuple[Target, ...]] = {}
    for channel, targets in raw.items():
        _name(channel, "channel name")
        if known is not None and channel not in known:
            raise UserError(f"The mapping file maps '{channel}', which is not a channel of this model.")
        channels[channel] = _targets(channel, targets)[1]
    viseme_set, visemes = "", {}
    viseme_doc = doc.get("visemes")
    if viseme_doc is not None:
        if not isinstance(viseme_doc, dict) or not isinstance(viseme_doc.get("set"), str) \
                or viseme_doc["set"] not in VISEME_SETS_BY_NAME:
            raise UserError(f"The mapping file's \"visemes\" needs \"set\": one of {', '.join(VISEME_SETS_BY_NAME)}.")
        viseme_set = viseme_doc["set"]
        names = VISEME_SETS_BY_NAME[viseme_set].visemes
        keys = viseme_doc.get("keys")
        if not isinstance(keys, dict) or any(v not in names for v in keys):
            raise UserError(f"The mapping file's viseme keys must name visemes of the {viseme_set} set ({' '.join(names)}).")
        visemes = dict(_targets(viseme, entries) for viseme, entries in keys.items())
    neck = doc.get("neck_bone")
    name = doc.get("name", "")
    if not isinstance(name, str) or len(name) > 120:
        raise UserError("The mapping file's name is not text of at most 120 characters.")
    preset = doc.get("preset", "")
    if not isinstance(preset, str) or (preset and preset not in PRESETS_BY_NAME):
        raise UserError("The mapping file names an unknown preset.")
    return KeyMapping(channels, _name(neck, "neck bone name") if neck is not None else None, name, preset,
                      viseme_set, visemes)


def mapping_from_text(text: str, known_channels=None) -> KeyMapping:
    """Parse and validate mapping JSON text (a file's, or the one stored with a character)."""
    if len(text) > MAX_FILE_BYTES:
        raise UserError(f"The mapping is {len(text)} characters long; the most is {MAX_FILE_BYTES}.")
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError) as error:  # ValueError: bad JSON, or a number of 5,000 digits
        reason = getattr(error, "msg", None) or ("nested too deeply" if isinstance(error, RecursionError) else "a number too long")
        raise UserError(f"The mapping is not valid JSON ({reason}).") from None
    return mapping_from_json(doc, known_channels)


def load_mapping(path: str | Path, known_channels=None) -> KeyMapping:
    """Read a mapping file: size checked first, then JSON, then every field."""
    from ..core.safe_paths import regular_file

    path = regular_file(path, "mapping file")
    if path.stat().st_size > MAX_FILE_BYTES:
        raise UserError(f"The mapping file '{path}' is larger than {MAX_FILE_BYTES // 1024} KiB; a mapping is a few KiB.")
    try:
        with open(path, "rb") as fh:  # bounded: the file may have grown since it was checked
            data = fh.read(MAX_FILE_BYTES + 1)
        if len(data) > MAX_FILE_BYTES:
            raise UserError(f"The mapping file '{path}' is larger than {MAX_FILE_BYTES // 1024} KiB.")
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise UserError(f"The mapping file '{path}' is not UTF-8 text.") from None
    except OSError as error:
        raise UserError(f"The mapping file '{path}' could not be read ({error.strerror or error}).") from None
    return mapping_from_text(text, known_channels)


def save_mapping(mapping: KeyMapping, path: str | Path) -> Path:
    """Write `mapping` as JSON (the folder must exist)."""
    path = Path(path)
    if not path.parent.is_dir():
        raise UserError(f"The folder {path.parent} does not exist.")
    text = mapping.to_text()
    mapping_from_text(text)  # never write a file that would not load back
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as error:
        raise UserError(f"The mapping file '{path}' could not be written ({error.strerror or error}).") from None
    return path
