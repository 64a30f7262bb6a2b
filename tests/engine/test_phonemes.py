"""The phone set, its mappings, classes and viseme targets (pure numpy)."""
import numpy as np
import pytest

from engine.core.channels import ARKIT_SPEECH_CHANNELS
from engine.speech.phonemes import (
    ARPABET_PHONES, BILABIALS, CONSONANTS, LABIODENTALS, OPEN_VOWELS, ROUNDED, SILENCE, VOWELS,
    espeak_to_arpabet, festival_to_arpabet, lip_aperture_proxy, piper_to_arpabet, viseme_target,
)

CH = {name: i for i, name in enumerate(ARKIT_SPEECH_CHANNELS)}
# flite's and festival's US phone set, as their -psdur / utt.save.segs output spells it
RADIO_PHONES = ("aa ae ah ao aw ax axr ay b ch d dh dx eh el em en er ey f g hh ih ix iy jh k l m "
                "n ng ow oy p r s sh t th uh uw v w y z zh pau").split()
# every mnemonic espeak-ng 1.51 produced for the Harvard sentences in five English voices
ESPEAK_SEEN = ("0 3 3: ; ? @ @2 @5 @L A: A@ D E I I# I2 IR N O2 O: O@ OI S T U U@ V VR _ _! _: a a# "
               "aI aI2 aI3 aI@ aU aa b d dZ e@ eI f g h i i: i@ i@3 j k l m n n- o@ oU p r r- s t "
               "t# t2 tS t[ u: v w w# z").split()


def test_phone_set_is_arpabet_without_stress():
    assert len(ARPABET_PHONES) == len(set(ARPABET_PHONES)) == 41
    assert SILENCE in ARPABET_PHONES and not (VOWELS & CONSONANTS)
    assert all(p.isupper() and p.isalpha() for p in ARPABET_PHONES)


@pytest.mark.parametrize("symbol", RADIO_PHONES)
def test_festival_phones_map_into_the_set(symbol):
    assert festival_to_arpabet(symbol) in ARPABET_PHONES


def test_festival_special_cases():
    assert festival_to_arpabet("ax") == "AX"  # schwa is not the open vowel AH
    assert festival_to_arpabet("pau") == SILENCE
    assert festival_to_arpabet("em") == "M"
    with pytest.raises(KeyError):
        festival_to_arpabet("qq")


@pytest.mark.parametrize("mnemonic", ESPEAK_SEEN)
def test_espeak_mnemonics_map_into_the_set(mnemonic):
    assert all(p in ARPABET_PHONES for p in espeak_to_arpabet(mnemonic))


def test_espeak_special_cases():
    assert espeak_to_arpabet(";") == ()  # a modifier, not a phone
    assert espeak_to_arpabet("aI@") == ("AY", "ER")
    assert espeak_to_arpabet("l/2") == ("L",)  # variant digit on a known base
    assert espeak_to_arpabet("V") == ("AH",) and espeak_to_arpabet("@") == ("AX",)
    with pytest.raises(KeyError):
        espeak_to_arpabet("Q")


def test_piper_ipa():
    assert piper_to_arpabet("ˈ") is None
    assert piper_to_arpabet("ʃ") == "SH" and piper_to_arpabet("ə") == "AX"
    with pytest.raises(KeyError):
        piper_to_arpabet("Ж")


@pytest.mark.parametrize("phone", ARPABET_PHONES)
def test_every_phone_has_a_target_in_range(phone):
    target = viseme_target(phone)
    assert target.shape == (len(ARKIT_SPEECH_CHANNELS),) and target.dtype == np.float32
    assert np.all((target >= 0) & (target <= 1))
    for name in ("browInnerUp", "browDown_L", "browDown_R", "eyeBlink_L", "eyeBlink_R"):
        assert target[CH[name]] == 0  # speech targets never move brows or eyes
    assert target[CH["mouthClose"]] <= target[CH["jawOpen"]]


@pytest.mark.parametrize("phone", sorted(BILABIALS))
def test_bilabial_targets_seal_the_lips(phone):
    target = viseme_target(phone)
    assert target[CH["jawOpen"]] < 0.1
    assert target[CH["mouthClose"]] == pytest.approx(target[CH["jawOpen"]])
    assert target[CH["mouthPress_L"]] > 0.2
    assert lip_aperture_proxy(target[None])[0] == 0


@pytest.mark.parametrize("phone", sorted(LABIODENTALS))
def test_labiodental_targets_tuck_the_lower_lip(phone):
    target = viseme_target(phone)
    assert target[CH["mouthRollLower"]] > 0.3
    assert lip_aperture_proxy(target[None])[0] < 0.5


def test_open_vowels_open_wider_than_closures_and_close_vowels():
    aperture = {p: lip_aperture_proxy(viseme_target(p)[None])[0] for p in ARPABET_PHONES}
    widest = max(aperture.values())
    for vowel in OPEN_VOWELS:
        assert aperture[vowel] > 0.5 * widest
        assert aperture[vowel] > aperture["IY"] and aperture[vowel] > aperture["UW"]
    assert aperture[SILENCE] == 0


def test_rounded_phones_round_and_spread_phones_smile():
    rounding = lambda p: viseme_target(p)[CH["mouthPucker"]] + viseme_target(p)[CH["mouthFunnel"]]
    for phone in ROUNDED:
        assert rounding(phone) > rounding("IY") + 0.3
    assert viseme_target("IY")[CH["mouthSmile_L"]] > viseme_target("UW")[CH["mouthSmile_L"]]


def test_aperture_proxy_follows_the_jaw_and_respects_the_seal():
    face = np.zeros((3, len(ARKIT_SPEECH_CHANNELS)), np.float32)
    face[:, CH["jawOpen"]] = [0.1, 0.5, 0.5]
    face[2, CH["mouthClose"]] = 0.5  # lips held together against the open jaw
    aperture = lip_aperture_proxy(face)
    assert aperture[1] > aperture[0] > 0
    assert aperture[2] == 0


def test_aperture_proxy_works_on_a_layout_without_some_channels():
    channels = ("jawOpen", "mouthFunnel")
    face = np.array([[0.5, 0.2]], np.float32)
    assert lip_aperture_proxy(face, channels)[0] == pytest.approx(16 * 0.5 + 3 * 0.2)
