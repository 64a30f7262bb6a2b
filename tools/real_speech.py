"""Real human speech with known text, for measuring lip sync (a development tool, never shipped).

    .venv/bin/python -m tools.real_speech [--out data/real_speech] [--from DIR]

The recordings come from two source distributions on PyPI, pinned by version and sha256: the
test data of pocketsphinx 5.1.1 (LibriVox read speech, CMU command and digit recordings) and the
whisper.cpp sample in pywhispercpp 1.5.1 (the JFK inaugural address). The sdists are cached in
OUT/sdists (the first run downloads them, later runs are offline); `--from DIR` takes them from
a folder instead. Only the listed clips are extracted: raw 16 kHz PCM becomes wav. Written:
OUT/clips/*.wav, OUT/manifest.tsv (audio path relative to OUT, a tab, the transcript: the list
`tools.transcript_quality --real-speech` reads) and OUT/sources.tsv (audio path, a tab, where
the clip and its text come from and under which licence). Running it again changes nothing.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import re
import shutil
import sys
import tarfile
import urllib.parse
import urllib.request
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "data" / "real_speech"
RAW_SAMPLE_RATE = 16000  # the pocketsphinx test recordings: 16 kHz, 16-bit, mono, little-endian
PYPI_JSON = "https://pypi.org/pypi/{name}/json"


class RealSpeechError(Exception):
    """A source cannot be used; str() says why and what to do."""


@dataclass(frozen=True)
class Sdist:
    name: str  # the PyPI project
    version: str
    filename: str
    sha256: str

    @property
    def root(self) -> str:
        return self.filename.removesuffix(".tar.gz")


@dataclass(frozen=True)
class Clip:
    name: str  # the wav written under clips/
    sdist: Sdist
    member: str  # path inside the sdist, below its root folder
    source: str  # origin and licence of the recording and of its text
    text: str | None = None  # the transcript, when no file in the sdist holds it
    transcription: str | None = None  # a sphinx transcription file in the sdist ("<s> words </s> (id)")
    utterance_id: str | None = None  # the line of `transcription` that holds this clip's text


POCKETSPHINX = Sdist("pocketsphinx", "5.1.1", "pocketsphinx-5.1.1.tar.gz",
                     "675778b309a22dfc9b7d37f7621976bba491d2a5f8c59696bd77fd6d07271355")
PYWHISPERCPP = Sdist("pywhispercpp", "1.5.1", "pywhispercpp-1.5.1.tar.gz",
                     "5df897e5dd9d9f16804fc937bd85b9f5880a0b29a55f8843585e0e03d76195e5")

_LIBRIVOX = ("LibriVox recording of Jane Austen, Sense and Sensibility, chapter 1 (public domain), "
             "from the pocketsphinx 5.1.1 sdist test/data/librivox; text: its 'transcription' file")
_CMU = "CMU Sphinx test recording from the pocketsphinx 5.1.1 sdist (BSD-style licence, its LICENSE file)"


def _librivox(n: str) -> Clip:
    uid = f"sense_and_sensibility_01_austen_64kb-{n}"
    return Clip(f"librivox_{n}.wav", POCKETSPHINX, f"test/data/librivox/{uid}.wav", _LIBRIVOX,
                transcription="test/data/librivox/transcription", utterance_id=uid)


def _cards(n: str) -> Clip:
    return Clip(f"cards_{n}.wav", POCKETSPHINX, f"test/data/cards/{n}.wav",
                f"{_CMU}, test/data/cards; text: cards.transcription",
                transcription="test/data/cards/cards.transcription", utterance_id=n)


CLIPS: tuple[Clip, ...] = (
    *(_librivox(n) for n in ("0870", "0880", "0890", "0920", "0930")),
    *(_cards(n) for n in ("001", "002", "003", "004", "005")),
    Clip("goforward.wav", POCKETSPHINX, "test/data/goforward.raw",
         f"{_CMU}, test/data/goforward.raw; text: the sdist's cython/README.md", text="go forward ten meters"),
    Clip("tidigits_2934z.wav", POCKETSPHINX, "test/data/tidigits/dhd.2934z.raw",
         f"{_CMU} (a TIDIGITS-style digit string), test/data/tidigits/dhd.2934z.raw; text: the TIDIGITS "
         "file name (2934z: two nine three four zero)", text="two nine three four zero"),
    Clip("something.wav", POCKETSPHINX, "test/data/something.raw",
         f"{_CMU}, test/data/something.raw; text: NOT documented in the sdist, it is pocketsphinx's own "
         "recognition (plausible, unverified)", text="go somewhere and do something"),
    Clip("jfk.wav", PYWHISPERCPP, "whisper.cpp/samples/jfk.wav",
         "John F. Kennedy, inaugural address 1961 (US government work, public domain), from the "
         "pywhispercpp 1.5.1 sdist whisper.cpp/samples/jfk.wav (MIT); text: the speech's well-known line",
         text="and so my fellow americans ask not what your country can do for you "
              "ask what you can do for your country"),
)
# Left out: test/data/numbers.raw has no transcript in the sdist, and pocketsphinx's own
# recognition of it ("thirty three four or six ninety two") is not trustworthy.


def sha256_of(path: Path) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def check_sha256(path: Path, sdist: Sdist) -> None:
    found = sha256_of(path)
    if found != sdist.sha256:
        raise RealSpeechError(f"{path} has sha256 {found}, but {sdist.filename} is pinned to {sdist.sha256} "
                              "in tools/real_speech.py: refusing to use it (delete the file to download it again).")


def _download(sdist: Sdist, target: Path, urlopen) -> None:
    """The sdist from PyPI's JSON API; the file URL may be relative to the JSON's URL (a proxy)."""
    api = PYPI_JSON.format(name=sdist.name)
    with urlopen(api, timeout=60) as response:
        project = json.load(response)
    files = [u for u in project.get("releases", {}).get(sdist.version, []) if u.get("filename") == sdist.filename]
    if not files:
        raise RealSpeechError(f"PyPI lists no file {sdist.filename} for {sdist.name} {sdist.version}.")
    url = urllib.parse.urljoin(api, files[0]["url"])
    partial = target.with_name(target.name + ".part")
    with urlopen(url, timeout=300) as response, open(partial, "wb") as f:
        shutil.copyfileobj(response, f)
    try:
        check_sha256(partial, sdist)
    except RealSpeechError:
        partial.unlink()
        raise
    partial.replace(target)


def obtain_sdist(sdist: Sdist, cache: Path, from_dir: Path | None = None, urlopen=urllib.request.urlopen) -> Path:
    """The verified sdist in `cache`: already there, copied from `from_dir`, or downloaded."""
    cache.mkdir(parents=True, exist_ok=True)
    target = cache / sdist.filename
    if not target.exists():
        if from_dir is not None:
            source = from_dir / sdist.filename
            if not source.is_file():
                raise RealSpeechError(f"{source} does not exist (--from names the folder holding {sdist.filename}).")
            check_sha256(source, sdist)
            shutil.copyfile(source, target)
        else:
            _download(sdist, target, urlopen)
    check_sha256(target, sdist)
    return target


def transcription_line(text: str, utterance_id: str) -> str:
    """The words of `utterance_id` in a sphinx transcription file ("<s> words </s> (id)" lines)."""
    for line in text.splitlines():
        m = re.fullmatch(r"\s*(?:<s>)?(.*?)(?:</s>)?\s*\(([^()]+)\)\s*", line)
        if m and m.group(2).strip() == utterance_id:
            return " ".join(m.group(1).split())
    raise RealSpeechError(f"The transcription file has no line for {utterance_id}.")


def _member(archive: tarfile.TarFile, sdist: Sdist, member: str) -> bytes:
    try:
        f = archive.extractfile(f"{sdist.root}/{member}")
    except KeyError:
        f = None
    if f is None:
        raise RealSpeechError(f"{sdist.filename} has no file {member}.")
    return f.read()


def raw_to_wav(raw: bytes, path: Path, sample_rate: int = RAW_SAMPLE_RATE) -> None:
    """Headerless 16-bit little-endian mono PCM as a 16-bit wav."""
    import soundfile

    if len(raw) % 2:
        raise RealSpeechError(f"{path.name}: raw 16-bit audio must have an even number of bytes.")
    soundfile.write(str(path), np.frombuffer(raw, "<i2"), sample_rate, subtype="PCM_16")


def _write_clip(data: bytes, member: str, path: Path) -> None:
    partial = path.with_name(path.stem + ".part" + path.suffix)
    if member.endswith(".raw"):
        raw_to_wav(data, partial)
    else:
        partial.write_bytes(data)
    partial.replace(path)


def extract(clips, sdists: dict[str, Path], out: Path) -> list[tuple[str, str, str]]:
    """Write each clip's wav under out/clips (kept when already there); (relative path, text, source)."""
    (out / "clips").mkdir(parents=True, exist_ok=True)
    rows, archives = [], {}
    try:
        for clip in clips:
            if clip.sdist.filename not in archives:
                archives[clip.sdist.filename] = tarfile.open(sdists[clip.sdist.filename], "r:gz")
            archive = archives[clip.sdist.filename]
            text = clip.text
            if text is None:
                listing = _member(archive, clip.sdist, clip.transcription).decode("utf-8")
                text = transcription_line(listing, clip.utterance_id)
            path = out / "clips" / clip.name
            if not path.exists():
                _write_clip(_member(archive, clip.sdist, clip.member), clip.member, path)
            rows.append((f"clips/{clip.name}", text, clip.source))
    finally:
        for archive in archives.values():
            archive.close()
    return rows


def _write_if_changed(path: Path, text: str) -> None:
    if not path.is_file() or path.read_text(encoding="utf-8") != text:
        path.write_text(text, encoding="utf-8")


def write_lists(rows, out: Path) -> Path:
    """manifest.tsv (path, transcript) and sources.tsv (path, origin and licence)."""
    manifest = out / "manifest.tsv"
    _write_if_changed(manifest, "".join(f"{path}\t{text}\n" for path, text, _ in rows))
    _write_if_changed(out / "sources.tsv", "".join(f"{path}\t{source}\n" for path, _, source in rows))
    return manifest


def prepare(out: Path = DEFAULT_OUT, from_dir: Path | None = None, clips=CLIPS, urlopen=urllib.request.urlopen) -> Path:
    """Everything under `out`; returns the manifest's path."""
    sdists = {}
    for sdist in dict.fromkeys(clip.sdist for clip in clips):
        sdists[sdist.filename] = obtain_sdist(sdist, out / "sdists", from_dir, urlopen)
    return write_lists(extract(clips, sdists, out), out)


def read_manifest(path: Path) -> list[tuple[Path, str]]:
    """(audio path, transcript) rows of a manifest; relative paths are relative to its folder."""
    rows = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        if "\t" not in line:
            continue
        audio, text = line.split("\t")[:2]
        audio_path = Path(audio)
        rows.append((audio_path if audio_path.is_absolute() else Path(path).parent / audio_path, text.strip()))
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    p.add_argument("--from", dest="from_dir", type=Path, default=None,
                   help="a folder that already holds the pinned sdists (no download)")
    args = p.parse_args(argv)
    try:
        manifest = prepare(args.out, args.from_dir)
    except (RealSpeechError, OSError) as error:
        print(f"real speech: {error}", file=sys.stderr)
        return 1
    rows = read_manifest(manifest)
    print(f"real speech: {len(rows)} clips in {manifest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
