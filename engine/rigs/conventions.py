"""Naming conventions animators meet, as presets: model channel -> candidate keys with gains.

Every preset is written against the model's channel names (engine.core.channels spelling:
`mouthSmile_L`) for the 52 ARKit shapes where the convention has them. A candidate is a key name
and a gain; a channel with several candidates drives every one of them that the character has
(Character Creator 4 splits `mouthFunnel` into four quadrant keys). Candidates are matched to a
character's keys with the tiers of engine.rigs.names, so case, separators, namespace prefixes
("Mix::", "head:") and the side spellings do not matter.

Sources of the names (checked against public material, not guessed):
  - ARKit: Apple's `ARFaceAnchor.BlendShapeLocation` names; Live Link Face's CSV header
    (PascalCase); Character Creator 3+ "A01_Brow_Inner_Up" .. "A51_Mouth_Stretch_Right".
  - Character Creator 3 base and 4 Extended: Reallusion's own profile table (CC Unity tools,
    FacialProfileMapper: CC3 / CC3Ex / CC4 columns), e.g. CC4 `Brow_Raise_Inner_L/R`,
    `Mouth_Funnel_Up_L` .. `Mouth_Funnel_Down_R`, `Mouth_Roll_In_Upper_L/R`, `Mouth_Up_Upper_L`.
  - Daz Genesis 8.1: the ARKit morphs the Daz bridges export (`facs_jnt_JawOpen`,
    `facs_bs_MouthClose_div2`, `facs_ctrl_BrowInnerUp`, ...). Genesis 9: `facs_bs_` + the
    PascalCase name, with some shapes split by side and by lip (`facs_bs_MouthPurseUpperLeft`).
  - Mixamo / Fuse: the 50 Fuse blendshapes (`Blink_Left`, `MouthOpen`, `Smile_Left`,
    `UpperLipIn`, `MouthWhistle_NarrowAdjust_Left`, ...). Fuse has no mouthClose, press or
    stretch shapes: those channels stay unmapped, and its funnel and pucker are approximations.
Viseme sets (no ARKit keys; engine.rigs.visemes retargets to them):
  - Oculus / Ready Player Me: `viseme_sil` `viseme_PP` ... `viseme_U` (15); VRChat's `vrc.v_*`.
  - VRM 1.0 `aa ih ou ee oh`; VRM 0.x `A I U E O`; VRoid's own keys `Fcl_MTH_A` ...
  - Rhubarb Lip Sync mouth shapes A-H and X, with Preston Blair's names as aliases
    (MBP = A, etc = B, E = C, AI = D, O = E, U / WQ = F, FV = G, L = H, rest = X).
"""
from __future__ import annotations

from dataclasses import dataclass

from .names import ARKIT_52, NameIndex, model_channel_name, pascal_name

# The model's spelling of all 52 shapes, in Live Link Face's order.
ARKIT_CHANNELS: tuple[str, ...] = tuple(model_channel_name(name) for name in ARKIT_52)

Candidates = tuple[tuple[str, float], ...]


@dataclass(frozen=True)
class Preset:
    name: str
    label: str
    targets: dict[str, Candidates]  # model channel -> (key name, gain) candidates

    def resolve(self, channel: str, index: NameIndex) -> tuple[tuple[str, float], ...]:
        """The (key, gain) pairs `channel` drives on a character whose keys are in `index`."""
        found = []
        for name, gain in self.targets.get(channel, ()):
            key = index.match(name)
            if key is not None and all(key != other for other, _ in found):
                found.append((key, gain))
        return tuple(found)


def _one_each(names: dict[str, str | tuple[str, ...]]) -> dict[str, Candidates]:
    return {channel: tuple((n, 1.0) for n in ((v,) if isinstance(v, str) else v)) for channel, v in names.items()}


def _sides(channel_stem: str, left: str, right: str) -> dict[str, str]:
    return {channel_stem + "_L": left, channel_stem + "_R": right}


# ----- ARKit spellings ------------------------------------------------------------------------
ARKIT_APPLE = Preset("arkit_apple", "ARKit (Apple: eyeBlinkLeft)",
                     _one_each({model_channel_name(a): a for a in ARKIT_52}))
ARKIT_LR = Preset("arkit_lr", "ARKit (_L/_R: eyeBlink_L)", _one_each({c: c for c in ARKIT_CHANNELS}))
LIVE_LINK = Preset("live_link", "Live Link / Unreal (PascalCase: EyeBlinkLeft)",
                   _one_each({model_channel_name(a): pascal_name(a) for a in ARKIT_52}))

_CC3_PLUS = (
    "A01_Brow_Inner_Up", "A02_Brow_Down_Left", "A03_Brow_Down_Right", "A04_Brow_Outer_Up_Left",
    "A05_Brow_Outer_Up_Right", "A06_Eye_Look_Up_Left", "A07_Eye_Look_Up_Right", "A08_Eye_Look_Down_Left",
    "A09_Eye_Look_Down_Right", "A10_Eye_Look_Out_Left", "A11_Eye_Look_In_Left", "A12_Eye_Look_In_Right",
    "A13_Eye_Look_Out_Right", "A14_Eye_Blink_Left", "A15_Eye_Blink_Right", "A16_Eye_Squint_Left",
    "A17_Eye_Squint_Right", "A18_Eye_Wide_Left", "A19_Eye_Wide_Right", "A20_Cheek_Puff",
    "A21_Cheek_Squint_Left", "A22_Cheek_Squint_Right", "A23_Nose_Sneer_Left", "A24_Nose_Sneer_Right",
    "A25_Jaw_Open", "A26_Jaw_Forward", "A27_Jaw_Left", "A28_Jaw_Right", "A29_Mouth_Funnel",
    "A30_Mouth_Pucker", "A31_Mouth_Left", "A32_Mouth_Right", "A33_Mouth_Roll_Upper", "A34_Mouth_Roll_Lower",
    "A35_Mouth_Shrug_Upper", "A36_Mouth_Shrug_Lower", "A37_Mouth_Close", "A38_Mouth_Smile_Left",
    "A39_Mouth_Smile_Right", "A40_Mouth_Frown_Left", "A41_Mouth_Frown_Right", "A42_Mouth_Dimple_Left",
    "A43_Mouth_Dimple_Right", "A44_Mouth_Upper_Up_Left", "A45_Mouth_Upper_Up_Right",
    "A46_Mouth_Lower_Down_Left", "A47_Mouth_Lower_Down_Right", "A48_Mouth_Press_Left",
    "A49_Mouth_Press_Right", "A50_Mouth_Stretch_Left", "A51_Mouth_Stretch_Right",
)


def _cc3_plus() -> dict[str, Candidates]:
    index = NameIndex(_CC3_PLUS)
    out = {}
    for channel in ARKIT_CHANNELS:
        key = index.match(channel)
        if key is not None:
            out[channel] = ((key, 1.0),)
    return out


CC3_PLUS = Preset("cc3_plus", "Character Creator 3+ (A01_Brow_Inner_Up)", _cc3_plus())

# ----- Character Creator 3 base and 4 Extended (Reallusion's profile table) --------------------
_LR = ("_L", "_R")
CC4 = Preset("cc4", "Character Creator 4 (Mouth_Smile_L, Jaw_Open)", _one_each({
    "browInnerUp": ("Brow_Raise_Inner_L", "Brow_Raise_Inner_R"),
    **_sides("browDown", "Brow_Drop_L", "Brow_Drop_R"),
    **_sides("browOuterUp", "Brow_Raise_Outer_L", "Brow_Raise_Outer_R"),
    **_sides("eyeBlink", "Eye_Blink_L", "Eye_Blink_R"),
    **_sides("eyeSquint", "Eye_Squint_L", "Eye_Squint_R"),
    **_sides("eyeWide", "Eye_Wide_L", "Eye_Wide_R"),
    **_sides("eyeLookUp", "Eye_L_Look_Up", "Eye_R_Look_Up"),
    **_sides("eyeLookDown", "Eye_L_Look_Down", "Eye_R_Look_Down"),
    # Character Creator names eye directions by the screen: the left eye looks out to the left.
    **_sides("eyeLookOut", "Eye_L_Look_L", "Eye_R_Look_R"),
    **_sides("eyeLookIn", "Eye_L_Look_R", "Eye_R_Look_L"),
    "cheekPuff": ("Cheek_Puff_L", "Cheek_Puff_R"),
    **_sides("cheekSquint", "Cheek_Raise_L", "Cheek_Raise_R"),
    **_sides("noseSneer", "Nose_Sneer_L", "Nose_Sneer_R"),
    "jawOpen": "Jaw_Open", "jawForward": "Jaw_Forward", "jawLeft": "Jaw_L", "jawRight": "Jaw_R",
    "mouthClose": "Mouth_Close",
    "mouthFunnel": tuple(f"Mouth_Funnel_{v}{s}" for v in ("Up", "Down") for s in _LR),
    "mouthPucker": tuple(f"Mouth_Pucker_{v}{s}" for v in ("Up", "Down") for s in _LR),
    "mouthLeft": "Mouth_L", "mouthRight": "Mouth_R",
    "mouthRollUpper": ("Mouth_Roll_In_Upper_L", "Mouth_Roll_In_Upper_R"),
    "mouthRollLower": ("Mouth_Roll_In_Lower_L", "Mouth_Roll_In_Lower_R"),
    "mouthShrugUpper": "Mouth_Shrug_Upper", "mouthShrugLower": "Mouth_Shrug_Lower",
    **_sides("mouthSmile", "Mouth_Smile_L", "Mouth_Smile_R"),
    **_sides("mouthFrown", "Mouth_Frown_L", "Mouth_Frown_R"),
    **_sides("mouthDimple", "Mouth_Dimple_L", "Mouth_Dimple_R"),
    **_sides("mouthUpperUp", "Mouth_Up_Upper_L", "Mouth_Up_Upper_R"),
    **_sides("mouthLowerDown", "Mouth_Down_Lower_L", "Mouth_Down_Lower_R"),
    **_sides("mouthPress", "Mouth_Press_L", "Mouth_Press_R"),
    **_sides("mouthStretch", "Mouth_Stretch_L", "Mouth_Stretch_R"),
    "tongueOut": "Tongue_Out",
}))

# CC3 base has no jaw-open key (its jaw is the CC_Base_JawRoot bone): pick that bone by hand.
CC3 = Preset("cc3", "Character Creator 3 base (Mouth_Pucker_Open, Brow_Drop_L)", _one_each({
    "browInnerUp": ("Brow_Raise_Inner_L", "Brow_Raise_Inner_R"),
    **_sides("browDown", "Brow_Drop_L", "Brow_Drop_R"),
    **_sides("browOuterUp", "Brow_Raise_Outer_L", "Brow_Raise_Outer_R"),
    **_sides("eyeBlink", "Eye_Blink_L", "Eye_Blink_R"),
    **_sides("eyeSquint", "Eye_Squint_L", "Eye_Squint_R"),
    **_sides("eyeWide", "Eye_Wide_L", "Eye_Wide_R"),
    "cheekPuff": ("Cheek_Puff_L", "Cheek_Puff_R"),
    **_sides("cheekSquint", "Cheek_Raise_L", "Cheek_Raise_R"),
    **_sides("noseSneer", "Nose_Flank_Raise_L", "Nose_Flank_Raise_R"),
    "mouthFunnel": "Mouth_Pucker_Open", "mouthPucker": "Mouth_Pucker",
    "mouthLeft": "Mouth_L", "mouthRight": "Mouth_R",
    "mouthRollUpper": "Mouth_Top_Lip_Under", "mouthRollLower": "Mouth_Bottom_Lip_Under",
    "mouthShrugUpper": "Mouth_Top_Lip_Up",
    **_sides("mouthSmile", "Mouth_Smile_L", "Mouth_Smile_R"),
    **_sides("mouthFrown", "Mouth_Frown_L", "Mouth_Frown_R"),
    **_sides("mouthDimple", "Mouth_Dimple_L", "Mouth_Dimple_R"),
}))


# ----- Daz Genesis 8.1 and 9 ---------------------------------------------------------------------
def _genesis8() -> dict[str, Candidates]:
    out = {}
    for apple in ARKIT_52:
        pascal = pascal_name(apple)
        if apple.startswith(("eyeBlink", "eyeWide", "jaw")):
            name = f"facs_jnt_{pascal}"
        elif apple.startswith("eyeLook") or apple in ("browInnerUp", "cheekPuff"):
            name = f"facs_ctrl_{pascal}"
        elif apple == "tongueOut":
            name = "facs_bs_TongueOut"
        else:
            name = f"facs_bs_{pascal}_div2"
        out[model_channel_name(apple)] = ((name, 1.0),)
    return out


def _genesis9() -> dict[str, Candidates]:
    out = {model_channel_name(a): ((f"facs_bs_{pascal_name(a)}", 1.0),) for a in ARKIT_52}
    lips = ("Upper", "Lower")
    sides = ("Left", "Right")
    out.update(_one_each({
        "browInnerUp": ("facs_bs_BrowInnerUpLeft", "facs_bs_BrowInnerUpRight"),
        "cheekPuff": ("facs_bs_CheekPuffLeft", "facs_bs_CheekPuffRight"),
        "mouthPucker": tuple(f"facs_bs_MouthPurse{v}{s}" for v in lips for s in sides),
        "mouthFunnel": tuple(f"facs_bs_MouthFunnel{v}{s}" for v in lips for s in sides),
        "mouthClose": tuple(f"facs_bs_MouthClose{v}{s}" for v in lips for s in sides),
        "mouthRollUpper": tuple(f"facs_bs_MouthRollUpper{s}" for s in sides),
        "mouthRollLower": tuple(f"facs_bs_MouthRollLower{s}" for s in sides),
        "mouthShrugUpper": tuple(f"facs_bs_MouthShrugUpper{s}" for s in sides),
        "mouthShrugLower": tuple(f"facs_bs_MouthShrugLower{s}" for s in sides),
        **_sides("eyeWide", "facs_bs_EyelidOpenUpperLeft", "facs_bs_EyelidOpenUpperRight"),
        **_sides("mouthPress", ("facs_bs_MouthPressUpperLeft", "facs_bs_MouthPressLowerLeft"),
                 ("facs_bs_MouthPressUpperRight", "facs_bs_MouthPressLowerRight")),
    }))
    return out


DAZ_G8 = Preset("daz_genesis8", "Daz Genesis 8.1 ARKit (facs_bs_MouthClose_div2)", _genesis8())
DAZ_G9 = Preset("daz_genesis9", "Daz Genesis 9 (facs_bs_JawOpen)", _genesis9())

# ----- Mixamo / Fuse -----------------------------------------------------------------------------
MIXAMO = Preset("mixamo", "Mixamo / Fuse (Blink_Left, MouthOpen)", {
    **_one_each({
        **_sides("eyeBlink", "Blink_Left", "Blink_Right"),
        **_sides("eyeSquint", "Squint_Left", "Squint_Right"),
        **_sides("eyeWide", "EyesWide_Left", "EyesWide_Right"),
        **_sides("browDown", "BrowsDown_Left", "BrowsDown_Right"),
        "browInnerUp": ("BrowsUp_Left", "BrowsUp_Right"),
        "cheekPuff": ("CheekPuff_Left", "CheekPuff_Right"),
        **_sides("noseSneer", "NoseScrunch_Left", "NoseScrunch_Right"),
        "jawOpen": "MouthOpen", "jawForward": "JawForeward", "jawLeft": "Jaw_Left", "jawRight": "Jaw_Right",
        "mouthLeft": "Midmouth_Left", "mouthRight": "Midmouth_Right",
        "mouthPucker": ("MouthNarrow_Left", "MouthNarrow_Right"),
        "mouthRollUpper": "UpperLipIn", "mouthRollLower": "LowerLipIn",
        **_sides("mouthSmile", "Smile_Left", "Smile_Right"),
        **_sides("mouthFrown", "Frown_Left", "Frown_Right"),
        **_sides("mouthUpperUp", "UpperLipUp_Left", "UpperLipUp_Right"),
        **_sides("mouthLowerDown", "LowerLipDown_Left", "LowerLipDown_Right"),
    }),
    # A funnel rounds the lips like a narrowed whistle: half of each (an approximation).
    "mouthFunnel": (("MouthWhistle_NarrowAdjust_Left", 0.5), ("MouthWhistle_NarrowAdjust_Right", 0.5),
                    ("MouthNarrow_Left", 0.5), ("MouthNarrow_Right", 0.5)),
})

PRESETS: tuple[Preset, ...] = (ARKIT_APPLE, ARKIT_LR, LIVE_LINK, CC3_PLUS, CC4, CC3, DAZ_G8, DAZ_G9, MIXAMO)
PRESETS_BY_NAME = {p.name: p for p in PRESETS}


# ----- viseme sets -------------------------------------------------------------------------------
@dataclass(frozen=True)
class VisemeSet:
    """A character's viseme keys: names, the phones each one shows, and spellings of its keys.

    `rest` is the viseme of silence (its weight is what the others leave: 1 - their sum).
    `phones` lists the ARPAbet phones (engine.speech.phonemes) whose mouth shape the viseme shows; its
    ARKit-space definition is the mean of their viseme targets (engine.rigs.visemes).
    """

    name: str
    label: str
    visemes: tuple[str, ...]
    rest: str
    phones: dict[str, tuple[str, ...]]
    aliases: dict[str, tuple[str, ...]]  # viseme -> key names that show it

    def find_keys(self, key_names) -> dict[str, str]:
        """viseme -> the character's key for it, for the visemes the character has."""
        index = NameIndex(key_names)
        found = {}
        for viseme in self.visemes:
            for alias in self.aliases[viseme]:
                key = index.match(alias)
                if key is not None and key not in found.values():
                    found[viseme] = key
                    break
        return found


_OCULUS = ("sil", "PP", "FF", "TH", "DD", "kk", "CH", "SS", "nn", "RR", "aa", "E", "I", "O", "U")
_VRCHAT = {"I": "ih", "O": "oh", "U": "ou"}
OCULUS = VisemeSet(
    "oculus", "Oculus / Ready Player Me (viseme_PP, viseme_aa)", _OCULUS, "sil",
    {"sil": ("SIL",), "PP": ("P", "B", "M"), "FF": ("F", "V"), "TH": ("TH", "DH"), "DD": ("T", "D"),
     "kk": ("K", "G"), "CH": ("CH", "JH", "SH", "ZH"), "SS": ("S", "Z"), "nn": ("N", "L"), "RR": ("R",),
     "aa": ("AA",), "E": ("EH",), "I": ("IH", "IY"), "O": ("AO", "OW"), "U": ("UW", "UH")},
    {v: (f"viseme_{v}", f"vrc.v_{_VRCHAT.get(v, v).lower()}") for v in _OCULUS},
)
VRM = VisemeSet(
    "vrm", "VRM 1.0 / 0.x (aa ih ou ee oh, A I U E O)", ("neutral", "aa", "ih", "ou", "ee", "oh"), "neutral",
    {"neutral": ("SIL",), "aa": ("AA", "AH"), "ih": ("IY", "IH"), "ou": ("UW", "UH"), "ee": ("EH", "EY"),
     "oh": ("OW", "AO")},
    {"neutral": ("neutral", "Neutral"),
     "aa": ("aa", "A", "Fcl_MTH_A"), "ih": ("ih", "I", "Fcl_MTH_I"), "ou": ("ou", "U", "Fcl_MTH_U"),
     "ee": ("ee", "E", "Fcl_MTH_E"), "oh": ("oh", "O", "Fcl_MTH_O")},
)
RHUBARB = VisemeSet(
    "rhubarb", "Rhubarb / Preston Blair mouth shapes (A-H, X)", tuple("ABCDEFGHX"), "X",
    {"A": ("P", "B", "M"), "B": ("K", "S", "T", "IY"), "C": ("EH", "AE"), "D": ("AA",), "E": ("AO", "ER"),
     "F": ("UW", "OW", "W"), "G": ("F", "V"), "H": ("L",), "X": ("SIL",)},
    {"A": ("A", "mouth_A", "MBP"), "B": ("B", "mouth_B", "etc"), "C": ("C", "mouth_C", "E"),
     "D": ("D", "mouth_D", "AI"), "E": ("E", "mouth_E", "O"), "F": ("F", "mouth_F", "U", "WQ"),
     "G": ("G", "mouth_G", "FV"), "H": ("H", "mouth_H", "L"), "X": ("X", "mouth_X", "rest")},
)
VISEME_SETS: tuple[VisemeSet, ...] = (OCULUS, VRM, RHUBARB)
VISEME_SETS_BY_NAME = {s.name: s for s in VISEME_SETS}


def detect_viseme_set(key_names) -> tuple[VisemeSet, dict[str, str]] | None:
    """The viseme set the character's keys show most of (at least 3 visemes besides rest), and
    viseme -> key; None when the character has no viseme keys."""
    best = None
    for viseme_set in VISEME_SETS:
        keys = viseme_set.find_keys(key_names)
        speaking = sum(1 for v in keys if v != viseme_set.rest)
        if speaking >= 3 and (best is None or speaking > best[0]):
            best = (speaking, viseme_set, keys)
    return None if best is None else (best[1], best[2])


__all__ = ["ARKIT_CHANNELS", "PRESETS", "PRESETS_BY_NAME", "Preset", "VisemeSet", "VISEME_SETS",
           "VISEME_SETS_BY_NAME", "detect_viseme_set"]
