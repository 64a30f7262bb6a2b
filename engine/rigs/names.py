"""Names: ARKit's 52 blendshapes and the rules that match a channel to a key spelled another way.

ARKit spellings met in the wild, all of the same 52 shapes:
  - Apple's own (`ARFaceAnchor.BlendShapeLocation` raw values): `eyeBlinkLeft`, `jawOpen`;
  - the model's channels (engine.core.channels) and many rigs: `eyeBlink_L`, `mouthSmile_R`;
  - Live Link Face / Unreal, PascalCase: `EyeBlinkLeft`, `JawOpen`;
  - Character Creator 3+ ("CC3 Extended"): `A14_Eye_Blink_Left`, `A25_Jaw_Open`.
`ARKIT_52` lists them in Apple's spelling and in the order of Live Link Face's CSV columns.

A key name matches a channel name when, in this order of preference (the first tier with a
match wins; within a tier, the first key in the list):
  1. the names are equal;
  2. they are equal ignoring case;
  3. they are equal after normalising both names (`normalized_channel_name`):
     - a namespace prefix up to the last ".", ":" or "|" is dropped ("blendShape1.jawOpen",
       "head:jawOpen", "Mix::Smile_Left"), and so is a numbered prefix such as "A01_" or "A25_"
       (Character Creator);
     - case and the separators "_", "-", ".", " " are ignored ("Jaw_Open" = "jawOpen");
     - a side suffix is recognised in any of the styles "_L", ".L", "-L", " L", "_l", "L"
       straight after a lower-case letter or digit, "Left" likewise, "_Left", "_LEFT", "_left"
       (same for R / Right), so "mouthSmile_L", "mouthSmileLeft", "MouthSmile.L" and
       "A38_Mouth_Smile_Left" all match.
These are the rules bridge/binding.py applies (it should import them from here: this module is
their one owner).

Bones: `find_bone` picks the neck (or jaw) bone from an armature's bone names: the first of
NECK_BONE_NAMES present (exactly, then ignoring case), else the bone containing "neck" (any case)
closest to the root; `bone_candidates` lists every plausible bone, best first, for a picker.
"""
from __future__ import annotations

import re

ARKIT_52: tuple[str, ...] = (
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft",
    "eyeSquintLeft", "eyeWideLeft",
    "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight", "eyeLookUpRight",
    "eyeSquintRight", "eyeWideRight",
    "jawForward", "jawRight", "jawLeft", "jawOpen",
    "mouthClose", "mouthFunnel", "mouthPucker", "mouthRight", "mouthLeft",
    "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthFrownRight",
    "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight",
    "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper",
    "mouthPressLeft", "mouthPressRight", "mouthLowerDownLeft", "mouthLowerDownRight",
    "mouthUpperUpLeft", "mouthUpperUpRight",
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight",
    "noseSneerLeft", "noseSneerRight",
    "tongueOut",
)

# "mouthLeft" / "jawRight" are whole shapes (the mouth moves left), not sides of one.
_WHOLE_WORD_SIDES = frozenset({"mouthLeft", "mouthRight", "jawLeft", "jawRight"})


def model_channel_name(apple: str) -> str:
    """Apple's spelling -> the model's: 'mouthSmileLeft' -> 'mouthSmile_L' ('jawLeft' stays)."""
    if apple in _WHOLE_WORD_SIDES:
        return apple
    for word, letter in (("Left", "_L"), ("Right", "_R")):
        if apple.endswith(word) and len(apple) > len(word):
            return apple[: -len(word)] + letter
    return apple


def apple_name(channel: str) -> str:
    """The model's spelling -> Apple's: 'mouthSmile_L' -> 'mouthSmileLeft'."""
    for letter, word in (("_L", "Left"), ("_R", "Right")):
        if channel.endswith(letter):
            return channel[: -len(letter)] + word
    return channel


def pascal_name(apple: str) -> str:
    """Apple's spelling -> Live Link Face's: 'eyeBlinkLeft' -> 'EyeBlinkLeft'."""
    return apple[:1].upper() + apple[1:]


# A lower-case "left"/"right" or a bare letter counts only after a separator or a camel-case
# boundary, so words that merely end in "left" or "r" ("chinCleft", "mouthRollUpper") keep theirs.
_SIDE_SUFFIX = re.compile(
    r"(?:[_.\- ](?P<word>Left|Right|LEFT|RIGHT|left|right)"
    r"|(?<=[a-z0-9])(?P<camel_word>Left|Right)"
    r"|[_.\- ](?P<letter>[LRlr])"
    r"|(?<=[a-z0-9])(?P<camel_letter>[LR]))$"
)
_NAMESPACE_PREFIX = re.compile(r"^.*[.:|]")
_NUMBERED_PREFIX = re.compile(r"^[A-Za-z]\d+_")
_SEPARATORS = re.compile(r"[_\-. ]")


def normalized_channel_name(name: str) -> str:
    """The tier-3 comparison form of a channel or shape-key name, e.g. 'mouthsmile|l'."""
    side = ""
    match = _SIDE_SUFFIX.search(name)
    if match and match.start() > 0:
        side = next(group for group in match.groups() if group)[0].lower()
        name = name[: match.start()]
    name = _NUMBERED_PREFIX.sub("", _NAMESPACE_PREFIX.sub("", name))
    return _SEPARATORS.sub("", name).lower() + ("|" + side if side else "")


class NameIndex:
    """The three matching tiers over one list of key names, built once (a character may have
    hundreds of keys and a preset asks for thousands of candidates)."""

    def __init__(self, key_names):
        self.names = list(key_names)
        self._exact = set(self.names)
        self._folded: dict[str, str] = {}
        self._normal: dict[str, str] = {}
        for name in self.names:
            self._folded.setdefault(name.casefold(), name)
            self._normal.setdefault(normalized_channel_name(name), name)

    def match(self, wanted: str) -> str | None:
        """The key name `wanted` matches, or None (tiers in the module docstring)."""
        if wanted in self._exact:
            return wanted
        folded = self._folded.get(wanted.casefold())
        if folded is not None:
            return folded
        return self._normal.get(normalized_channel_name(wanted))

    def match_tier(self, wanted: str) -> int | None:
        """1, 2 or 3: the tier at which `wanted` matches; None when it does not."""
        if wanted in self._exact:
            return 1
        if wanted.casefold() in self._folded:
            return 2
        return 3 if normalized_channel_name(wanted) in self._normal else None


def match_shape_key(channel: str, key_names) -> str | None:
    """The shape key name that `channel` binds to, or None (tiers in the module docstring)."""
    return NameIndex(key_names).match(channel)


NECK_BONE_NAMES: tuple[str, ...] = (
    "neck",  # FLAME add-on, 3DiFACE demo head, Rigify control rig
    "Neck",  # Unreal / generic, Ready Player Me
    "neck_01",  # Unreal Mannequin
    "Neck1",
    "neck_1",
    "CC_Base_NeckTwist01",  # Character Creator / iClone
    "mixamorig:Neck",  # Mixamo
    "Bip01 Neck",  # 3ds Max Biped
    "Bip001 Neck",
    "J_Bip_C_Neck",  # VRoid
    "Neck_M",  # Advanced Skeleton
    "c_neck.x",  # Auto-Rig Pro
    "DEF-neck",
    "ORG-neck",
)

JAW_BONE_NAMES: tuple[str, ...] = (
    "jaw",  # FLAME add-on, 3DiFACE FLAME heads, Rigify
    "Jaw",
    "jaw_01",
    "CC_Base_JawRoot",  # Character Creator / iClone
    "mixamorig:Jaw",
    "DEF-jaw",
    "ORG-jaw",
)


def bone_candidates(bone_names, depths, known_names: tuple[str, ...], word: str) -> list[str]:
    """Every bone that may be the one wanted, best first: the known names in their order (exact,
    then ignoring case), then bones containing `word` (any case) by closeness to the root.

    depths[i] is the number of ancestors of bone_names[i].
    """
    names = list(bone_names)
    out: list[str] = []
    present = set(names)
    folded = {}
    for name in names:
        folded.setdefault(name.casefold(), name)
    for candidate in known_names:
        if candidate in present and candidate not in out:
            out.append(candidate)
    for candidate in known_names:
        hit = folded.get(candidate.casefold())
        if hit is not None and hit not in out:
            out.append(hit)
    containing = sorted((depth, i) for i, (name, depth) in enumerate(zip(names, depths))
                        if word in name.casefold() and name not in out)
    out.extend(names[i] for _, i in containing)
    return out


def find_bone(bone_names, depths, known_names: tuple[str, ...], word: str) -> str | None:
    """The best of `bone_candidates`, or None."""
    found = bone_candidates(bone_names, depths, known_names, word)
    return found[0] if found else None
