"""Sentences for the corpus: the 720 public-domain Harvard sentences plus generated text.

Generated text comes from three deterministic sources, so the corpus sees more than one
sentence shape and many lip closures:
- a small grammar (statements, questions, exclamations, commands) over a word list rich in
  P/B/M/F/V;
- a bigram model over the Harvard sentences (new recombinations of real phrases);
- short random word strings (phonetic variety without syntax).
"""
from __future__ import annotations

import random
from collections import defaultdict
from pathlib import Path

HARVARD_PATH = Path(__file__).with_name("harvard_sentences.txt")

NAMES = "Bob Pam Mabel Phil Vivian Bobby Fiona Maggie Peter Victor Molly Ben Fred Mavis Paul Beth".split()
NOUNS = (
    "puppy map bubble muffin pepper fever movie velvet vampire buffalo bamboo balloon window mirror "
    "farm pump shop lamp boat moth path bottle apple bench harbour valley violin oven pebble "
    "feather meadow pillow basket boxer wave forest mountain bridge plumber parrot beaver marble "
    "ferry fountain puzzle picnic pocket mob bomb chimney rumble photo phone coffee muffler "
    "wolf cave hoof roof stove glove sheep shoe juice moon spoon ruby garden teacher river"
).split()
ADJECTIVES = (
    "brave big bumpy fluffy vivid purple pompous famous humble plump happy mellow bitter "
    "frozen velvety bouncy bold pale fierce vast proper modern soft warm muddy shabby "
    "furious playful mighty empty smooth blue yellow oval frightful lovely"
).split()
VERBS_PAST = (
    "bumped popped fumbled moved proved mopped grabbed bought fixed pushed pulled dropped "
    "picked baked flipped missed found burned painted folded wrapped swept pumped poured "
    "measured polished carved buried vanished followed"
).split()
VERBS = (
    "bump pop move prove mop grab buy fix push pull drop pick bake flip find burn paint fold "
    "wrap sweep pump pour measure polish carve bury follow"
).split()
PREPOSITIONS = "above behind beneath beside from past before over by for of with near".split()
ADVERBS = "bravely promptly happily firmly slowly swiftly boldly fully barely perfectly".split()
NUMBERS = "five seven nine four eleven fifty twelve twenty".split()

_TEMPLATES = (
    "The {adj} {noun} {verb_past} {prep} the {noun}.",
    "{Name} {verb_past} the {adj} {noun} {prep} the {noun}.",
    "My {noun} {verb_past} the {noun} {adv}.",
    "{Name} and {name} {verb_past} {number} {noun}s.",
    "Did {name} {verb} the {adj} {noun}?",
    "Why did the {noun} {verb} the {noun} {prep} the {noun}?",
    "Where is the {adj} {noun}?",
    "Can you {verb} the {noun} before the {noun} moves?",
    "Is the {noun} {adj} or {adj}?",
    "What a {adj} {noun}!",
    "{Name}, {verb} the {noun} {adv}!",
    "Wow, the {noun} {verb_past} {prep} the {noun}!",
    "Please {verb} the {adj} {noun} {prep} my {noun}.",
    "{Verb} the {noun}, then {verb} the {adj} {noun}.",
    "Maybe the {adj} {noun} {verb_past} the {noun}.",
    "Before the {noun} {verb_past}, {name} was {adj}.",
    "I promise the {noun} will be {adj} by five.",
    "Perhaps {name} bought a {adj} {noun} from the {noun} shop.",
)


def harvard_sentences() -> list[str]:
    return [line.strip() for line in HARVARD_PATH.read_text().splitlines() if line.strip()]


def _fill(template: str, rng: random.Random) -> str:
    def pick(words: list[str]) -> str:
        return rng.choice(words)

    out = []
    for part in template.split("{"):
        if "}" not in part:
            out.append(part)
            continue
        slot, rest = part.split("}", 1)
        words = {
            "adj": ADJECTIVES, "noun": NOUNS, "verb_past": VERBS_PAST, "verb": VERBS,
            "prep": PREPOSITIONS, "adv": ADVERBS, "number": NUMBERS, "name": NAMES,
        }[slot.lower()]
        word = pick(words)
        out.append((word.capitalize() if slot[0].isupper() else word) + rest)
    sentence = "".join(out)
    return sentence[0].upper() + sentence[1:]


def grammar_sentence(rng: random.Random) -> str:
    return _fill(rng.choice(_TEMPLATES), rng)


class BigramModel:
    """Word bigrams over a sentence list; sampling walks from <s> to </s>."""

    def __init__(self, sentences: list[str]):
        self.successors: dict[str, list[str]] = defaultdict(list)
        for sentence in sentences:
            words = ["<s>"] + sentence.rstrip(".?!").replace(",", "").lower().split() + ["</s>"]
            for a, b in zip(words, words[1:]):
                self.successors[a].append(b)

    def sample(self, rng: random.Random, min_words=4, max_words=14) -> str | None:
        words, current = [], "<s>"
        while len(words) < max_words:
            current = rng.choice(self.successors[current])
            if current == "</s>":
                break
            words.append(current)
        if not (min_words <= len(words) < max_words):
            return None
        ending = rng.choice(".....?!")
        return " ".join(words).capitalize() + ending


def word_string(rng: random.Random) -> str:
    pool = NOUNS + ADJECTIVES + VERBS + NAMES
    return " ".join(rng.choice(pool) for _ in range(rng.randint(4, 8))).capitalize() + "."


def generated_sentences(count: int, seed: int, exclude: set[str]) -> list[str]:
    """`count` distinct generated sentences: 50 % grammar, 35 % bigram, 15 % word strings."""
    rng = random.Random(seed)
    bigrams = BigramModel(harvard_sentences())
    seen = set(exclude)
    out: list[str] = []
    while len(out) < count:
        roll = rng.random()
        if roll < 0.5:
            sentence = grammar_sentence(rng)
        elif roll < 0.85:
            sentence = bigrams.sample(rng)
        else:
            sentence = word_string(rng)
        if sentence and sentence not in seen:
            seen.add(sentence)
            out.append(sentence)
    return out


def sentence_pool(n_generated: int, seed: int) -> list[str]:
    """Harvard sentences followed by generated ones; identical for identical arguments."""
    harvard = harvard_sentences()
    return harvard + generated_sentences(n_generated, seed, set(harvard))


def split_sentences(sentences: list[str], heldout_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """(train indices, held-out indices): a seeded shuffle, the last `heldout_fraction` held out."""
    order = list(range(len(sentences)))
    random.Random(seed + 1).shuffle(order)
    n_heldout = int(round(heldout_fraction * len(sentences)))
    return sorted(order[n_heldout:]), sorted(order[:n_heldout])
