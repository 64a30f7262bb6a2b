"""ARKit shape keys of the demo head as analytic deformation fields (pure numpy).

All 52 ARKit shapes (engine.rigs.conventions.ARKIT_CHANNELS, in that order). Every key is a
displacement times a smooth, compactly supported weight around its region (lips, mouth corners,
cheeks, brows, eyelids, nose, jaw), so it moves nothing outside that region. `_L` keys act on
the character's left (+x), `Left` keys move toward it; `_R` and `Right` keys are their mirror
images. The eye-look keys here move the lids with the eyes (the upper lid rides up and down with
the gaze); the eyeballs turn by their own keys (character/eyes.py). The head has no tongue:
tongueOut pushes the floor of the mouth forward between parted lips.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np

from .engine_names import ARKIT_CHANNELS
from .falloff import bump, smoothstep

JAW_PIVOT = np.array([0.0, 0.006, 0.196])   # temporomandibular joint, in front of the ear
JAW_OPEN_ANGLE = np.radians(10.0)
# ARKit semantics: mouthClose equal to jawOpen shuts the lips with the jaw open (the corpus and
# the model use it that way); alone, it pushes the lips past each other, as ARKit's key does.
MOUTH_CLOSE_JAW = 1.0
MOUTH_CLOSE_LOWER_SHARE = 0.65            # the lower lip travels most of the way


@dataclass
class FaceRegions:
    """Per-vertex facts the deformation fields are built from."""

    points: np.ndarray
    normals: np.ndarray
    upper: np.ndarray        # 1 on the upper lip's side of the mouth, 0 on the jaw's side
    lining: np.ndarray       # 1 on the skin, fading into the mouth bag, 0 on the teeth
    is_skin: np.ndarray
    front: np.ndarray        # the face's front, where the mouth's fields may act
    lips: np.ndarray         # lips and the skin right around them
    lip_red: np.ndarray      # the lips proper
    jaw: np.ndarray          # lower face carried by the jaw (before splitting at the lips)
    lid_closing: np.ndarray  # (N, 3) how each vertex moves when the eyelids shut
    mouth_centre: np.ndarray
    mouth_corner_x: float

    @classmethod
    def compute(cls, points, normals, upper, depth, is_teeth, lid_closing, mouth_centre, mouth_corner_x):
        x, y, z = points.T
        is_skin = (depth == 0.0) & ~is_teeth
        lining = np.where(is_teeth, 0.0, bump(depth / 0.012))
        # Mouth fields are ellipses in the face's plane; `front` keeps them off the back of
        # the head, which the same (x, z) would otherwise reach.
        front = smoothstep(mouth_centre[1] + 0.05, mouth_centre[1] + 0.035, y)
        dz = z - mouth_centre[2]
        reach_x = mouth_corner_x / 0.6
        around = np.hypot(x / reach_x, dz / np.where(dz > 0, 0.017, 0.020))
        lips = smoothstep(1.0, 0.6, around) * front * lining
        red = np.hypot(x / reach_x, dz / 0.010)
        lip_red = smoothstep(1.0, 0.6, red) * front * lining
        # The jaw carries everything in front of its joint down to the throat.
        jaw = smoothstep(0.015, -0.02, y) * smoothstep(0.07, 0.112, z)
        return cls(points, normals, upper, lining, is_skin, front, lips, lip_red, jaw, lid_closing,
                   mouth_centre, mouth_corner_x)


def _rotate_x(v, angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([v[..., 0], c * v[..., 1] - s * v[..., 2], s * v[..., 1] + c * v[..., 2]], axis=-1)


def jaw_displacement(points):
    """Where the jaw's full rotation would carry each point (pivot at the jaw joint)."""
    rel = points - JAW_PIVOT
    return _rotate_x(rel, JAW_OPEN_ANGLE) - rel


def _side(r: FaceRegions, sign: float):
    """Weight of the character's left (sign +1) or right (-1) half, soft across the midline."""
    return smoothstep(-0.004, 0.004, sign * r.points[:, 0])


def _mouth_corner_weight(r: FaceRegions, sign: float, radius: float):
    corner = np.array([sign * r.mouth_corner_x, r.mouth_centre[2]])
    d = np.hypot(r.points[:, 0] - corner[0], r.points[:, 2] - corner[1])
    return bump(d / radius) * _side(r, sign) * r.front * r.lining


def _mirror(delta, sign):
    return delta * np.array([sign, 1.0, 1.0])


def _lips_apart(r: FaceRegions):
    """+1 on the upper lip, -1 on the lower: the direction that opens the lips."""
    return 2.0 * r.upper - 1.0


def _across_mouth(r: FaceRegions):
    """1 at the middle of the mouth, 0 at and beyond the corners."""
    return np.clip(1.0 - (r.points[:, 0] / r.mouth_corner_x) ** 2, 0.0, 1.0)


def _col(*values):
    return np.array(values)


def _jaw_open(r: FaceRegions):
    return jaw_displacement(r.points) * (r.jaw * (1.0 - r.upper))[:, None]


def _mouth_close(r: FaceRegions):
    lower = -_jaw_open(r) * MOUTH_CLOSE_JAW * MOUTH_CLOSE_LOWER_SHARE * (r.lips * (1.0 - r.upper))[:, None]
    lip_gap = jaw_displacement(r.mouth_centre[None, :])[0] * MOUTH_CLOSE_JAW
    upper = lip_gap * (1.0 - MOUTH_CLOSE_LOWER_SHARE) * (r.lips * r.upper)[:, None]
    return lower + upper


def _mouth_funnel(r: FaceRegions):
    across = _across_mouth(r)
    d = np.stack([-0.20 * r.points[:, 0], -0.0055 * (0.6 + 0.4 * across), 0.0030 * _lips_apart(r) * across], axis=1)
    return d * r.lips[:, None]


def _mouth_pucker(r: FaceRegions):
    n = len(r.points)
    d = np.stack([-0.32 * r.points[:, 0], np.full(n, -0.0075), -0.0008 * _lips_apart(r)], axis=1)
    return d * r.lips[:, None]


def _mouth_smile(r: FaceRegions, sign: float):
    corner = _mouth_corner_weight(r, sign, 0.022)[:, None]
    cheek_centre = _mirror(_col(0.036, -0.068, 0.172), sign)
    cheek = bump(np.linalg.norm(r.points - cheek_centre, axis=1) / 0.022) * _side(r, sign) * r.is_skin
    return corner * _mirror(_col(0.0065, 0.0045, 0.0075), sign) + cheek[:, None] * _col(0.0, -0.0025, 0.0040)


def _mouth_stretch(r: FaceRegions, sign: float):
    return _mouth_corner_weight(r, sign, 0.022)[:, None] * _mirror(_col(0.0080, 0.0025, -0.0040), sign)


def _mouth_press(r: FaceRegions, sign: float):
    """Lips pressed together: they meet, thin out toward the lip line and draw back a little."""
    half = r.lip_red * _side(r, sign)
    from_line = r.points[:, 2] - r.mouth_centre[2]
    squeeze = -(0.0005 * _lips_apart(r) + 0.22 * from_line)  # both sides at 1 just close the rest gap
    d = np.stack([np.zeros(len(half)), np.full(len(half), 0.0010), squeeze], axis=1)
    return d * half[:, None]


def _lateral_lip(r: FaceRegions, sign: float):
    """One half of a lip, strongest between the middle and the corner."""
    return bump((r.points[:, 0] - sign * 0.011) / 0.016) * _side(r, sign)


def _mouth_upper_up(r: FaceRegions, sign: float):
    return (r.lips * r.upper * _lateral_lip(r, sign))[:, None] * _col(0.0, -0.0010, 0.0045)


def _mouth_lower_down(r: FaceRegions, sign: float):
    return (r.lips * (1.0 - r.upper) * _lateral_lip(r, sign))[:, None] * _col(0.0, -0.0010, -0.0045)


def _mouth_roll(r: FaceRegions, upper: bool):
    side = r.upper if upper else 1.0 - r.upper
    w = r.lip_red * np.sqrt(_across_mouth(r)) * side
    return w[:, None] * _col(0.0, 0.0030, -0.0018 if upper else 0.0018)


def _mouth_shrug_upper(r: FaceRegions):
    return (r.lips * r.upper)[:, None] * _col(0.0, -0.0015, 0.0022)


def _mouth_shrug_lower(r: FaceRegions):
    chin = bump(np.linalg.norm(r.points - (r.mouth_centre + _col(0.0, 0.004, -0.027)), axis=1) / 0.018)
    lower = 1.0 - r.upper
    return (r.lips * lower)[:, None] * _col(0.0, -0.0025, 0.0030) \
        + (chin * lower * r.is_skin)[:, None] * _col(0.0, -0.0015, 0.0025)


def _cheek_puff(r: FaceRegions):
    puff = sum(bump(np.linalg.norm(r.points - _col(s * 0.040, -0.060, 0.152), axis=1) / 0.026) for s in (1.0, -1.0))
    return r.normals * (0.0075 * puff * r.is_skin)[:, None]


def _brow_inner_up(r: FaceRegions):
    inner = sum(bump(np.linalg.norm(r.points - _col(s * 0.014, -0.086, 0.240), axis=1) / 0.018) for s in (1.0, -1.0))
    return (np.minimum(inner, 1.0) * r.is_skin)[:, None] * _col(0.0, 0.0, 0.0080)


def _brow_down(r: FaceRegions, sign: float):
    brow = bump(np.linalg.norm(r.points - _col(sign * 0.027, -0.083, 0.241), axis=1) / 0.020) * _side(r, sign)
    return (brow * r.is_skin)[:, None] * _mirror(_col(-0.0018, -0.0008, -0.0045), sign)


def _eye_blink(r: FaceRegions, sign: float):
    return r.lid_closing * (sign * r.points[:, 0] > 0.0)[:, None]


def _lid(r: FaceRegions, sign: float, upper: bool):
    """One eye's upper (or lower) lid: the part of the blink that moves down (or up)."""
    down = r.lid_closing[:, 2] < 0.0
    return ((down if upper else ~down) & (sign * r.points[:, 0] > 0.0)).astype(float)[:, None]


def _lids_around(r: FaceRegions, sign: float):
    """1 on one eye's lid margins, fading out over the lids."""
    return (np.minimum(np.linalg.norm(r.lid_closing, axis=1) / 0.002, 1.0) * (sign * r.points[:, 0] > 0.0))[:, None]


def _eye_look_up(r: FaceRegions, sign: float):
    return -0.25 * r.lid_closing * _lid(r, sign, upper=True)


def _eye_look_down(r: FaceRegions, sign: float):
    return r.lid_closing * (0.35 * _lid(r, sign, upper=True) - 0.25 * _lid(r, sign, upper=False))


def _eye_look_out(r: FaceRegions, sign: float, out: float):
    """The lids slide a little with the cornea: toward the ear (out = 1) or the nose (-1)."""
    return _lids_around(r, sign) * _mirror(_col(0.0016 * out, 0.0, 0.0), sign)


def _eye_squint(r: FaceRegions, sign: float):
    under = bump(np.linalg.norm(r.points - _mirror(_col(0.034, -0.072, 0.205), sign), axis=1) / 0.016)
    lids = r.lid_closing * (0.55 * _lid(r, sign, upper=False) + 0.1 * _lid(r, sign, upper=True))
    return lids + (under * _side(r, sign) * r.is_skin)[:, None] * _col(0.0, -0.0003, 0.0012)


def _eye_wide(r: FaceRegions, sign: float):
    return -0.4 * r.lid_closing * _lid(r, sign, upper=True)


def _skin_bump(r: FaceRegions, sign: float, centre, radius: float, delta):
    """`delta` (mirrored for the right) at the skin around `centre` on one side."""
    w = bump(np.linalg.norm(r.points - _mirror(_col(*centre), sign), axis=1) / radius) * _side(r, sign) * r.is_skin
    return w[:, None] * _mirror(_col(*delta), sign)


def _brow_outer_up(r: FaceRegions, sign: float):
    return _skin_bump(r, sign, (0.040, -0.074, 0.243), 0.020, (0.0, 0.0, 0.0070))


def _cheek_squint(r: FaceRegions, sign: float):
    return _skin_bump(r, sign, (0.036, -0.074, 0.200), 0.020, (0.0, -0.0010, 0.0025))


def _nose_sneer(r: FaceRegions, sign: float):
    return _skin_bump(r, sign, (0.012, -0.092, 0.178), 0.014, (0.0, -0.0010, 0.0050))


def _mouth_frown(r: FaceRegions, sign: float):
    return _mouth_corner_weight(r, sign, 0.022)[:, None] * _mirror(_col(0.0010, 0.0005, -0.0055), sign)


def _mouth_dimple(r: FaceRegions, sign: float):
    return _mouth_corner_weight(r, sign, 0.016)[:, None] * _mirror(_col(0.0025, 0.0030, 0.0005), sign)


def _mouth_sideways(r: FaceRegions, sign: float):
    """The closed mouth pulled toward the character's left (sign +1) or right (-1)."""
    return r.lips[:, None] * _mirror(_col(0.0060, 0.0008, 0.0), sign)


def _jaw_carried(r: FaceRegions):
    return (r.jaw * (1.0 - r.upper))[:, None]


def _jaw_forward(r: FaceRegions):
    return _jaw_carried(r) * _col(0.0, -0.0040, 0.0)


def _jaw_sideways(r: FaceRegions, sign: float):
    return _jaw_carried(r) * _mirror(_col(0.0040, 0.0, 0.0), sign)


def _tongue_out(r: FaceRegions):
    lower = 1.0 - r.upper
    lip = (r.lips * lower)[:, None] * _col(0.0, -0.0015, -0.0025)
    floor = (lower * (1.0 - r.is_skin) * r.lining * r.front)[:, None] * _col(0.0, -0.0050, 0.0015)
    return lip + floor


LEFT, RIGHT = 1.0, -1.0


def _sided(build, **kw):
    return {"_L": partial(build, sign=LEFT, **kw), "_R": partial(build, sign=RIGHT, **kw)}


_BUILDERS = {
    "jawOpen": _jaw_open,
    "jawForward": _jaw_forward,
    "jawLeft": partial(_jaw_sideways, sign=LEFT),
    "jawRight": partial(_jaw_sideways, sign=RIGHT),
    "mouthClose": _mouth_close,
    "mouthFunnel": _mouth_funnel,
    "mouthPucker": _mouth_pucker,
    "mouthLeft": partial(_mouth_sideways, sign=LEFT),
    "mouthRight": partial(_mouth_sideways, sign=RIGHT),
    "mouthRollUpper": partial(_mouth_roll, upper=True),
    "mouthRollLower": partial(_mouth_roll, upper=False),
    "mouthShrugUpper": _mouth_shrug_upper,
    "mouthShrugLower": _mouth_shrug_lower,
    "cheekPuff": _cheek_puff,
    "browInnerUp": _brow_inner_up,
    "tongueOut": _tongue_out,
}
for stem, build, kw in (("mouthSmile", _mouth_smile, {}), ("mouthFrown", _mouth_frown, {}),
                        ("mouthDimple", _mouth_dimple, {}), ("mouthStretch", _mouth_stretch, {}),
                        ("mouthPress", _mouth_press, {}), ("mouthUpperUp", _mouth_upper_up, {}),
                        ("mouthLowerDown", _mouth_lower_down, {}), ("browDown", _brow_down, {}),
                        ("browOuterUp", _brow_outer_up, {}), ("cheekSquint", _cheek_squint, {}),
                        ("noseSneer", _nose_sneer, {}), ("eyeBlink", _eye_blink, {}),
                        ("eyeLookUp", _eye_look_up, {}), ("eyeLookDown", _eye_look_down, {}),
                        ("eyeLookOut", _eye_look_out, {"out": 1.0}), ("eyeLookIn", _eye_look_out, {"out": -1.0}),
                        ("eyeSquint", _eye_squint, {}), ("eyeWide", _eye_wide, {})):
    for suffix, sided in _sided(build, **kw).items():
        _BUILDERS[stem + suffix] = sided
# The head's shape keys: every ARKit shape, in ARKit's (Live Link Face's) order.
SHAPE_KEYS = {name: _BUILDERS[name] for name in ARKIT_CHANNELS}


def shape_key_deltas(r: FaceRegions) -> dict[str, np.ndarray]:
    """(N, 3) displacement at weight 1 of every shape key."""
    return {name: build(r) for name, build in SHAPE_KEYS.items()}
