"""One phone set (ARPAbet), the mappings into it, phone classes and viseme targets.

Every source of phone timings (flite and festival segments, espeak-ng phoneme events, Piper IPA
alignments, forced alignment) is mapped to ARPAbet here, so targets, metrics and transcript
constraints all speak about the same phones. ARPAbet is used without stress digits; schwa keeps
its own symbol AX (as in the 48-phone ARPAbet) so that "open vowel" AH means the stressed vowel.
SIL is silence or a pause.

Viseme targets are values on the ARKit channels of `channels.ARKIT_SPEECH_CHANNELS`, all in
[0, 1]. They are written as symmetric mouth controls first (one value for a _L/_R pair) and
expanded to channels by `viseme_target`. `seal` is not a channel: it is the share of jawOpen that
mouthClose cancels (ARKit's mouthClose closes the lips against an open jaw), so seal = 1 means
lips together whatever the jaw does.

Pure numpy; no torch.
"""
from __future__ import annotations

import numpy as np

from ..core.channels import ARKIT_SPEECH_CHANNELS

SILENCE = "SIL"

VOWELS = frozenset(
    "AA AE AH AO AW AX AY EH ER EY IH IY OW OY UH UW".split()
)
CONSONANTS = frozenset(
    "B CH D DH F G HH JH K L M N NG P R S SH T TH V W Y Z ZH".split()
)
ARPABET_PHONES: tuple[str, ...] = tuple(sorted(VOWELS | CONSONANTS)) + (SILENCE,)

# Phone classes used by targets, metrics and transcript constraints.
BILABIALS = frozenset({"P", "B", "M"})
LABIODENTALS = frozenset({"F", "V"})
PLOSIVES = frozenset({"P", "B", "T", "D", "K", "G"})
AFFRICATES = frozenset({"CH", "JH"})
ROUNDED = frozenset({"UW", "OW", "W", "OY", "UH", "ER", "R"})
OPEN_VOWELS = frozenset({"AA", "AE", "AH", "AO", "AW", "AY"})
# JALI: these protrude or round the lips and so start early and end late.
LIP_HEAVY = frozenset({"UW", "OW", "OY", "W", "SH", "ZH", "CH", "JH"})
# JALI: articulated with the tongue; the lips are free to take their neighbours' shape.
TONGUE_ONLY = frozenset({"L", "N", "T", "D", "K", "G", "NG"})
SIBILANTS = frozenset({"S", "Z"})
# A diphthong glides from its own target towards the target of its off-glide vowel.
DIPHTHONG_OFFGLIDE = {"AW": "UW", "AY": "IY", "EY": "IY", "OW": "UW", "OY": "IY"}

# flite and festival (US "radio" phone set, lowercase) -> ARPAbet.
FESTIVAL_TO_ARPABET: dict[str, str] = {
    **{p.lower(): p for p in ARPABET_PHONES if p != SILENCE},
    "ax": "AX", "axr": "ER", "ix": "IH", "ux": "UW", "dx": "D", "nx": "N",
    "el": "L", "em": "M", "en": "N", "hv": "HH",
    "pau": SILENCE, "h#": SILENCE, "brth": SILENCE, "#": SILENCE, "sil": SILENCE,
}

# espeak-ng English phoneme mnemonics -> ARPAbet (a sequence: a few mnemonics are two phones).
ESPEAK_TO_ARPABET: dict[str, tuple[str, ...]] = {
    "p": ("P",), "b": ("B",), "t": ("T",), "t#": ("D",), "t2": ("T",), "t[": ("T",), "d": ("D",),
    "d#": ("D",), "k": ("K",), "g": ("G",), "f": ("F",), "v": ("V",), "T": ("TH",), "D": ("DH",),
    "s": ("S",), "z": ("Z",), "S": ("SH",), "Z": ("ZH",), "tS": ("CH",), "dZ": ("JH",),
    "h": ("HH",), "m": ("M",), "n": ("N",), "n-": ("N",), "m-": ("M",), "N": ("NG",),
    "l": ("L",), "l/": ("L",), "@L": ("AX", "L"), "r": ("R",), "r-": ("R",), "j": ("Y",),
    "w": ("W",), "w#": ("W",), "x": ("HH",), "?": ("T",),
    "a": ("AE",), "aa": ("AE",), "a#": ("AX",), "A:": ("AA",), "A@": ("AA", "R"), "0": ("AA",),
    "V": ("AH",), "VR": ("AH", "R"), "@": ("AX",), "@2": ("AX",), "@5": ("AX",), "@-": ("AX",),
    "3": ("ER",), "3:": ("ER",), "e": ("EH",), "E": ("EH",), "E2": ("EH",), "e@": ("EH", "R"),
    "eI": ("EY",), "i": ("IY",), "i:": ("IY",), "i@": ("IY", "AX"), "i@3": ("IY", "R"),
    "I": ("IH",), "I#": ("IH",), "I2": ("IH",), "IR": ("IH", "R"), "O": ("AO",), "O:": ("AO",),
    "O2": ("AO",), "O@": ("AO", "R"), "o@": ("AO", "R"), "OI": ("OY",), "oU": ("OW",),
    "u:": ("UW",), "U": ("UH",), "U@": ("UH", "R"), "aI": ("AY",), "aI2": ("AY",),
    "aI3": ("AY", "ER"), "aI@": ("AY", "ER"), "aU": ("AW",),
    "_": (SILENCE,), "_:": (SILENCE,), "_!": (SILENCE,), "_^_": (SILENCE,),
}
# Mnemonics that mark a property of the previous phone rather than a phone of their own.
ESPEAK_MODIFIERS = frozenset({";", "'", ","})

# Piper (espeak-ng IPA, one code point per alignment entry) -> ARPAbet; stress and length
# marks carry no phone and are folded into the neighbouring phone.
PIPER_IPA_TO_ARPABET: dict[str, str] = {
    "p": "P", "b": "B", "t": "T", "d": "D", "k": "K", "ɡ": "G", "g": "G", "f": "F", "v": "V",
    "θ": "TH", "ð": "DH", "s": "S", "z": "Z", "ʃ": "SH", "ʒ": "ZH", "h": "HH", "m": "M",
    "n": "N", "ŋ": "NG", "l": "L", "ɫ": "L", "ɹ": "R", "r": "R", "ɾ": "D", "j": "Y", "w": "W",
    "ʔ": "T", "ç": "HH", "x": "HH", "ʍ": "W", "ɬ": "L", "ʋ": "V", "β": "B", "ɣ": "G",
    "ɕ": "SH", "ʑ": "ZH", "ɲ": "N", "ɯ": "UW", "ʉ": "UW", "ø": "UW", "y": "UW", "œ": "EH",
    "ɑ": "AA", "ɒ": "AA", "æ": "AE", "a": "AE", "ʌ": "AH", "ɐ": "AX", "ə": "AX", "ᵻ": "IH",
    "ɚ": "ER", "ɝ": "ER", "ɜ": "ER", "ɛ": "EH", "e": "EY", "ɪ": "IH", "i": "IY", "ɔ": "AO",
    "o": "OW", "ʊ": "UH", "u": "UW",
    " ": SILENCE, ".": SILENCE, ",": SILENCE, "?": SILENCE, "!": SILENCE, ";": SILENCE,
    ":": SILENCE, "^": SILENCE, "$": SILENCE, "_": SILENCE,
}
PIPER_MARKS = frozenset({"ˈ", "ˌ", "ː", "ˑ", "ʲ", "ʰ", "ʷ", "\u0303", "\u0329", "\u032f", "\u0361"})


def festival_to_arpabet(symbol: str) -> str:
    """flite or festival phone -> ARPAbet; KeyError for a symbol no table knows."""
    return FESTIVAL_TO_ARPABET[symbol.lower()]


def espeak_to_arpabet(mnemonic: str) -> tuple[str, ...]:
    """espeak-ng mnemonic -> ARPAbet phones (empty for modifiers); KeyError when unknown."""
    if mnemonic in ESPEAK_MODIFIERS:
        return ()
    if mnemonic in ESPEAK_TO_ARPABET:
        return ESPEAK_TO_ARPABET[mnemonic]
    # Rare variants add a digit or diacritic to a known base ("l/2", "z/2", "t#2").
    for cut in range(len(mnemonic) - 1, 0, -1):
        base = mnemonic[:cut]
        if base in ESPEAK_TO_ARPABET:
            return ESPEAK_TO_ARPABET[base]
    raise KeyError(mnemonic)


def piper_to_arpabet(ipa: str) -> str | None:
    """Piper IPA symbol -> ARPAbet; None for stress/length marks; KeyError when unknown."""
    if ipa in PIPER_MARKS:
        return None
    return PIPER_IPA_TO_ARPABET[ipa]


# --- viseme targets ---------------------------------------------------------------------------
# Symmetric mouth controls; each maps to one channel or to an _L/_R pair.
CONTROLS: tuple[str, ...] = (
    "jaw", "seal", "funnel", "pucker", "smile", "stretch", "press", "roll_upper", "roll_lower",
    "upper_up", "lower_down", "shrug_upper", "shrug_lower", "puff",
)
CONTROL_CHANNELS: dict[str, tuple[str, ...]] = {
    "jaw": ("jawOpen",),
    "funnel": ("mouthFunnel",),
    "pucker": ("mouthPucker",),
    "smile": ("mouthSmile_L", "mouthSmile_R"),
    "stretch": ("mouthStretch_L", "mouthStretch_R"),
    "press": ("mouthPress_L", "mouthPress_R"),
    "roll_upper": ("mouthRollUpper",),
    "roll_lower": ("mouthRollLower",),
    "upper_up": ("mouthUpperUp_L", "mouthUpperUp_R"),
    "lower_down": ("mouthLowerDown_L", "mouthLowerDown_R"),
    "shrug_upper": ("mouthShrugUpper",),
    "shrug_lower": ("mouthShrugLower",),
    "puff": ("cheekPuff",),
}

# Mouth at rest: lips closed, jaw barely dropped.
REST_CONTROLS = {"jaw": 0.03, "seal": 1.0}

_VISEME_CONTROLS: dict[str, dict[str, float]] = {
    SILENCE: REST_CONTROLS,
    # Lips closed (A in Preston Blair); P/B build pressure before the release.
    "P": {"jaw": 0.06, "seal": 1.0, "press": 0.45, "shrug_lower": 0.1, "puff": 0.08},
    "B": {"jaw": 0.07, "seal": 1.0, "press": 0.35, "shrug_lower": 0.1, "puff": 0.05},
    "M": {"jaw": 0.06, "seal": 1.0, "press": 0.3, "roll_lower": 0.05},
    # Lower lip tucked under the upper teeth.
    "F": {"jaw": 0.08, "seal": 0.8, "roll_lower": 0.55, "upper_up": 0.1},
    "V": {"jaw": 0.09, "seal": 0.8, "roll_lower": 0.5, "upper_up": 0.1},
    "TH": {"jaw": 0.14, "upper_up": 0.1, "lower_down": 0.15},
    "DH": {"jaw": 0.13, "upper_up": 0.1, "lower_down": 0.12},
    "T": {"jaw": 0.12, "lower_down": 0.08},
    "D": {"jaw": 0.13, "lower_down": 0.08},
    "N": {"jaw": 0.13, "lower_down": 0.05},
    "L": {"jaw": 0.2, "lower_down": 0.08},
    "K": {"jaw": 0.18, "lower_down": 0.05},
    "G": {"jaw": 0.18, "lower_down": 0.05},
    "NG": {"jaw": 0.16},
    "HH": {"jaw": 0.22, "lower_down": 0.1},
    "S": {"jaw": 0.07, "smile": 0.2, "stretch": 0.2, "upper_up": 0.1, "lower_down": 0.12},
    "Z": {"jaw": 0.07, "smile": 0.18, "stretch": 0.18, "upper_up": 0.1, "lower_down": 0.1},
    "SH": {"jaw": 0.1, "funnel": 0.6, "pucker": 0.3, "upper_up": 0.2, "lower_down": 0.2},
    "ZH": {"jaw": 0.1, "funnel": 0.55, "pucker": 0.3, "upper_up": 0.2, "lower_down": 0.2},
    "CH": {"jaw": 0.1, "funnel": 0.55, "pucker": 0.3, "upper_up": 0.18, "lower_down": 0.18},
    "JH": {"jaw": 0.11, "funnel": 0.5, "pucker": 0.28, "upper_up": 0.15, "lower_down": 0.15},
    "R": {"jaw": 0.14, "funnel": 0.35, "pucker": 0.3},
    "W": {"jaw": 0.08, "pucker": 0.85, "funnel": 0.3},
    "Y": {"jaw": 0.14, "smile": 0.3, "stretch": 0.1},
    "AA": {"jaw": 0.62, "lower_down": 0.3, "upper_up": 0.1, "stretch": 0.08},
    "AE": {"jaw": 0.5, "smile": 0.2, "stretch": 0.25, "lower_down": 0.3, "upper_up": 0.18},
    "AH": {"jaw": 0.46, "lower_down": 0.22, "upper_up": 0.08},
    "AO": {"jaw": 0.5, "funnel": 0.3, "pucker": 0.1, "lower_down": 0.2},
    "AW": {"jaw": 0.56, "lower_down": 0.28, "upper_up": 0.08},
    "AY": {"jaw": 0.56, "lower_down": 0.28, "upper_up": 0.1, "stretch": 0.08},
    "AX": {"jaw": 0.24, "lower_down": 0.1},
    "EH": {"jaw": 0.36, "smile": 0.15, "stretch": 0.2, "lower_down": 0.2, "upper_up": 0.08},
    "EY": {"jaw": 0.32, "smile": 0.2, "stretch": 0.2, "lower_down": 0.18},
    "IH": {"jaw": 0.22, "smile": 0.25, "stretch": 0.15, "lower_down": 0.1},
    "IY": {"jaw": 0.15, "smile": 0.45, "stretch": 0.25, "lower_down": 0.08, "upper_up": 0.05},
    "ER": {"jaw": 0.24, "funnel": 0.35, "pucker": 0.15, "upper_up": 0.1},
    "UH": {"jaw": 0.2, "funnel": 0.3, "pucker": 0.3},
    "UW": {"jaw": 0.12, "pucker": 0.75, "funnel": 0.35},
    "OW": {"jaw": 0.4, "funnel": 0.5, "pucker": 0.3, "lower_down": 0.1},
    "OY": {"jaw": 0.38, "funnel": 0.5, "pucker": 0.35},
}


def viseme_controls(phone: str) -> np.ndarray:
    """Target of `phone` as a vector over CONTROLS (missing controls are 0; seal is 0..1)."""
    values = _VISEME_CONTROLS[phone]
    return np.array([values.get(name, 0.0) for name in CONTROLS], np.float32)


def controls_to_channels(controls: np.ndarray, channels=ARKIT_SPEECH_CHANNELS) -> np.ndarray:
    """(..., len(CONTROLS)) symmetric controls -> (..., len(channels)) channel values.

    mouthClose = seal * jawOpen: the lips meet however far the jaw is open.
    Channels with no control (brows, blinks) are 0.
    """
    controls = np.asarray(controls, np.float32)
    out = np.zeros(controls.shape[:-1] + (len(channels),), np.float32)
    index = {name: i for i, name in enumerate(channels)}
    for c, name in enumerate(CONTROLS):
        for channel in CONTROL_CHANNELS.get(name, ()):
            if channel in index:
                out[..., index[channel]] = controls[..., c]
    if "mouthClose" in index:
        jaw = controls[..., CONTROLS.index("jaw")]
        out[..., index["mouthClose"]] = controls[..., CONTROLS.index("seal")] * jaw
    return out


def viseme_target(phone: str, channels=ARKIT_SPEECH_CHANNELS) -> np.ndarray:
    """Target pose of `phone` on `channels` (float32, values in [0, 1])."""
    return controls_to_channels(viseme_controls(phone), channels)


# --- lip aperture proxy -----------------------------------------------------------------------
# mm of inner-lip gap per unit channel value. A PROXY for use where no mesh is available: the
# real lip-sync metric measures the demo head's lip markers on the evaluated mesh.
_APERTURE_OPENING_MM = {"jaw_gap": 16.0, "upper_up": 2.5, "lower_down": 2.5, "funnel": 3.0}
_APERTURE_CLOSING_MM = {"press": 6.0, "roll_upper": 4.0, "roll_lower": 5.0, "pucker": 1.5}


def aperture_formula(mean_of, relu):
    """The proxy's formula over any array type (numpy arrays, torch tensors): `mean_of(*names)`
    gives the mean of those channels (0 where none is present), `relu(x)` is max(x, 0)."""
    opening, closing = _APERTURE_OPENING_MM, _APERTURE_CLOSING_MM
    return relu(opening["jaw_gap"] * relu(mean_of("jawOpen") - mean_of("mouthClose"))
                + opening["upper_up"] * mean_of("mouthUpperUp_L", "mouthUpperUp_R")
                + opening["lower_down"] * mean_of("mouthLowerDown_L", "mouthLowerDown_R")
                + opening["funnel"] * mean_of("mouthFunnel")
                - closing["press"] * mean_of("mouthPress_L", "mouthPress_R")
                - closing["roll_upper"] * mean_of("mouthRollUpper")
                - closing["roll_lower"] * mean_of("mouthRollLower")
                - closing["pucker"] * mean_of("mouthPucker"))


def lip_aperture_proxy(face: np.ndarray, channels=ARKIT_SPEECH_CHANNELS) -> np.ndarray:
    """Approximate inner-lip aperture in mm from ARKit channel values, (T, F) -> (T,).

    aperture = 16 * max(jawOpen - mouthClose, 0) + 2.5 * (mean mouthUpperUp + mean
    mouthLowerDown) + 3 * mouthFunnel - 6 * mean mouthPress - 4 * mouthRollUpper
    - 5 * mouthRollLower - 1.5 * mouthPucker, clipped at 0. Channels absent from `channels`
    count as 0. Only a proxy: the mesh-based metric is the real one.
    """
    face = np.asarray(face, np.float32)
    index = {name: i for i, name in enumerate(channels)}

    def mean_of(*names: str) -> np.ndarray:
        cols = [face[..., index[n]] for n in names if n in index]
        return np.mean(cols, axis=0) if cols else np.zeros(face.shape[:-1], np.float32)

    return aperture_formula(mean_of, lambda x: np.maximum(x, 0.0)).astype(np.float32)
