"""Transcript words and pronunciations for words the aligner's dictionary does not know.

`transcript_words` turns free text into the lowercase words a forced aligner expects (numbers
spelled out, punctuation dropped). `letter_to_sound` guesses an ARPAbet pronunciation from the
spelling with ordered context rules: good enough to align a name or a coined word around its
neighbours, and it gets the lip phones (P B M F V W) right whenever the spelling shows them.

Pure Python; the phones are ARPAbet without stress digits and without AX (the dictionary's set).
"""
from __future__ import annotations

import re
import unicodedata
from functools import lru_cache

VOWEL_LETTERS = "aeiouy"
_C = "[bcdfghjklmnpqrstvwxz]"  # a consonant letter
_V = "[aeiouy]"
# One consonant, then a final e: the "magic e" that makes the vowel before it long (bake, hope).
_MAGIC_E = "[bcdfgklmnprstvz]e(?:s|d)?$"

# (letters, left context, right context, phones). Contexts are regexes: left must match at the
# end of what comes before, right at the start of what follows. The first matching rule for the
# letter at the cursor wins, so specific rules come before general ones.
_RULES: dict[str, list[tuple[str, str, str, str]]] = {
    "a": [("augh", "", "", "AO"), ("ai", "", "", "EY"), ("ay", "", "", "EY"), ("au", "", "", "AO"),
          ("aw", "", "", "AO"), ("all", "", "s?$", "AO L"), ("al", "", "k", "AO"),
          ("a", "", "tion", "EY"), ("ar", "", "(?![aeiouyr])", "AA R"), ("a", "w", "(?![aeiouy])", "AA"),
          ("a", "", _MAGIC_E, "EY"), ("a", ".", "$", "AH"), ("a", "", "", "AE")],
    "e": [("eau", "", "", "OW"), ("eigh", "", "", "EY"), ("ee", "", "", "IY"), ("ea", "", "", "IY"),
          ("ey", "", "$", "IY"), ("ey", "", "", "EY"), ("ei", "", "", "EY"), ("eu", "", "", "UW"),
          ("ew", "", "", "UW"), ("er", "", "(?![aeiouyr])", "ER"),
          ("e", "^" + _C + "*", "$", "IY"),  # he, me, be
          ("e", "(?:[szx]|ch|sh|[cg])", "s$", "IH"), ("e", "[td]", "d$", "IH"),
          ("e", _V + ".*", "(?:s|d)?$", ""),  # silent final e (and the e of -es, -ed)
          ("e", "", _MAGIC_E, "IY"), ("e", "", "", "EH")],
    "i": [("igh", "", "", "AY"), ("ie", "^" + _C + "+", "(?:s|d)?$", "AY"), ("ie", "", "", "IY"),
          ("ir", "", "(?![aeiouyr])", "ER"), ("i", "", "(?:nd|ld)s?$", "AY"), ("i", "", _MAGIC_E, "AY"),
          ("i", ".", "$", "IY"), ("i", "", "", "IH")],
    "o": [("ough", "", "", "AO"), ("oo", "", "", "UW"), ("oa", "", "", "OW"), ("oi", "", "", "OY"),
          ("oy", "", "", "OY"), ("ou", "", "", "AW"), ("ow", "", "[nl]", "AW"), ("ow", "", "", "OW"),
          ("or", "", "(?![aeiouyr])", "AO R"), ("o", "", "l[dtl]", "OW"), ("o", "", _MAGIC_E, "OW"),
          ("o", "", "$", "OW"), ("o", "", "", "AA")],
    "u": [("ue", "", "", "UW"), ("ui", "", "", "UW"), ("ur", "", "(?![aeiouyr])", "ER"),
          ("u", "", _MAGIC_E, "UW"), ("u", "", "", "AH")],
    "y": [("y", "^", _V, "Y"), ("y", _V + ".*" + _C, "$", "IY"), ("y", "^" + _C + "+", "$", "AY"),
          ("y", "", _MAGIC_E, "AY"), ("y", "", "", "IH")],
    "b": [("b", "m", "$", ""), ("b", "", "", "B")],
    "c": [("ch", "s", "", "K"), ("ch", "", "", "CH"), ("ck", "", "", "K"), ("cc", "", "[eiy]", "K S"),
          ("ci", "", "[ao]", "SH"), ("c", "", "[eiy]", "S"), ("c", "", "", "K")],
    "d": [("dg", "", "e", "JH"), ("d", "(?:[pkfsx]|sh|ch)e", "$", "T"), ("d", "", "", "D")],
    "f": [("f", "", "", "F")],
    "g": [("gh", "^", "", "G"), ("gh", "", "", ""), ("gn", "^", "", "N"), ("gn", "", "$", "N"),
          ("g", "", "e(?:s|d)?$", "JH"), ("g", "", "[iy]", "JH"), ("g", "", "", "G")],
    "h": [("h", "", "(?:$|" + _C + ")", ""), ("h", "", "", "HH")],
    "j": [("j", "", "", "JH")],
    "k": [("kn", "^", "", "N"), ("k", "", "", "K")],
    "l": [("le", _C, "$", "AH L"), ("l", "", "", "L")],
    "m": [("m", "", "", "M")],
    "n": [("ng", "", "", "NG"), ("n", "", "k", "NG"), ("n", "", "", "N")],
    "p": [("ph", "", "", "F"), ("ps", "^", "", "S"), ("p", "", "", "P")],
    "q": [("qu", "", "", "K W"), ("q", "", "", "K")],
    "r": [("rh", "", "", "R"), ("r", "", "", "R")],
    "s": [("sh", "", "", "SH"), ("sion", _V, "", "ZH AH N"), ("sion", "", "", "SH AH N"),
          ("sure", "", "", "SH ER"), ("s", _V, _V, "Z"), ("s", "(?:" + _V + "|[bdglmnrvw]|[bdglmnrvw]e)", "$", "Z"),
          ("s", "", "", "S")],
    "t": [("tch", "", "", "CH"), ("th", "", "", "TH"), ("tion", "", "", "SH AH N"), ("ti", "", "[ao]", "SH"),
          ("ture", "", "", "CH ER"), ("t", "", "", "T")],
    "v": [("v", "", "", "V")],
    "w": [("wh", "", "", "W"), ("wr", "^", "", "R"), ("w", "", "", "W")],
    "x": [("x", "^", "", "Z"), ("x", "", "", "K S")],
    "z": [("z", "", "", "Z")],
}


@lru_cache(maxsize=None)
def _compiled(letter: str):
    return [(letters, re.compile("(?:" + left + ")$") if left else None, re.compile(right) if right else None,
             tuple(phones.split())) for letters, left, right, phones in _RULES[letter]]


def letter_to_sound(word: str) -> tuple[str, ...]:
    """A guessed ARPAbet pronunciation of an English-looking `word` (letters only are read);
    empty only when the word has no letter a-z."""
    text = re.sub(r"[^a-z]", "", word.lower())
    phones: list[str] = []
    i = 0
    while i < len(text):
        letter = text[i]
        # A doubled consonant is one sound (butter, hiss), except "cc" before e/i/y (accept).
        if i and letter == text[i - 1] and letter not in VOWEL_LETTERS and not (
                letter == "c" and re.match("[eiy]", text[i + 1:i + 2])):
            i += 1
            continue
        before = text[:i]
        for letters, left, right, out in _compiled(letter):
            if not text.startswith(letters, i):
                continue
            after = text[i + len(letters):]
            if (left is None or left.search(before)) and (right is None or right.match(after)):
                phones.extend(out)
                i += len(letters)
                break
    # A word whose letters are all silent ("hh") still takes its stretch of audio.
    return tuple(phones) or (("AH",) if text else ())


# --- transcript text to words -------------------------------------------------------------------
_ONES = ("zero one two three four five six seven eight nine ten eleven twelve thirteen fourteen "
         "fifteen sixteen seventeen eighteen nineteen").split()
_TENS = "_ _ twenty thirty forty fifty sixty seventy eighty ninety".split()
_SCALES = ((10**9, "billion"), (10**6, "million"), (1000, "thousand"))
_ORDINAL_WORDS = {"one": "first", "two": "second", "three": "third", "five": "fifth", "eight": "eighth",
                  "nine": "ninth", "twelve": "twelfth"}


def number_words(n: int) -> list[str]:
    """A non-negative integer as spoken English words (2024 -> twenty twenty four is not tried)."""
    if n < 20:
        return [_ONES[n]]
    if n < 100:
        return [_TENS[n // 10]] + (number_words(n % 10) if n % 10 else [])
    if n < 1000:
        return number_words(n // 100) + ["hundred"] + (number_words(n % 100) if n % 100 else [])
    for size, name in _SCALES:
        if n >= size:
            return number_words(n // size) + [name] + (number_words(n % size) if n % size else [])
    raise AssertionError("unreachable")


def _spoken_number(digits: str, suffix: str) -> list[str]:
    if len(digits) > 12:  # a code, not a quantity: read digit by digit
        return [_ONES[int(d)] for d in digits]
    n = int(digits)
    if len(digits) == 4 and 1100 <= n <= 1999 and n % 100:  # years: nineteen eighty four
        words = number_words(n // 100) + (number_words(n % 100) if n % 100 >= 10 else ["oh"] + number_words(n % 100))
    else:
        words = number_words(n)
    if suffix in ("st", "nd", "rd", "th"):
        last = words[-1]
        words[-1] = _ORDINAL_WORDS.get(last) or (last[:-1] + "ieth" if last.endswith("y") else last + "th")
    return words


def _ascii_folded(text: str) -> str:
    """Accents dropped (José -> jose), curly apostrophes made straight, lowercase."""
    text = text.replace("\u2019", "'").replace("\u2018", "'").replace("\u00df", "ss")
    return "".join(ch for ch in unicodedata.normalize("NFKD", text.lower()) if not unicodedata.combining(ch))


def latin_letter_share(text: str) -> float:
    """Share of the letters in `text` that are a-z once accents are dropped (1.0 without letters)."""
    letters = [ch for ch in _ascii_folded(text) if ch.isalpha()]
    return sum("a" <= ch <= "z" for ch in letters) / len(letters) if letters else 1.0


def transcript_words(text: str) -> list[str]:
    """Lowercase words to align: accents dropped, apostrophes inside words kept (don't), numbers
    spelled out; everything else (punctuation, symbols, other scripts) separates words."""
    text = _ascii_folded(text)
    words: list[str] = []
    for token in re.findall(r"\d+(?:st|nd|rd|th)?|[a-z]+(?:'[a-z]+)*", text):
        number = re.fullmatch(r"(\d+)(st|nd|rd|th)?", token)
        words.extend(_spoken_number(number.group(1), number.group(2) or "") if number else [token])
    return words
