"""ALFRED object and receptacle names (the lower-cased `high_pddl` args) and the words people use for them.

The canonical names are those of the train subgoal args; `Vocabulary.from_names` keeps only the
synonyms whose canonical name exists in the given names, so the vocabulary never proposes an arg the
graph has never seen. Surface forms are matched on whole words after normalisation (lower case,
punctuation removed), longest first, so "butter knife" wins over "knife" and "floor lamp" over "lamp".
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass

# canonical -> surface forms (plural forms are added automatically for single words).
SYNONYMS: dict[str, tuple[str, ...]] = {
    "alarmclock": ("alarm clock", "alarmclock", "clock", "alarm"),
    "apple": ("apple",),
    "armchair": ("armchair", "arm chair", "chair", "recliner"),
    "baseballbat": ("baseball bat", "bat"),
    "basketball": ("basketball", "basket ball", "ball"),
    "bathtubbasin": ("bathtub", "bath tub", "tub", "bathtub basin", "bath"),
    "bed": ("bed",),
    "book": ("book", "notebook", "novel"),
    "bowl": ("bowl",),
    "box": ("box", "cardboard box", "carton"),
    "bread": ("bread", "loaf", "loaf of bread", "toast"),
    "butterknife": ("butter knife", "butterknife"),
    "cabinet": ("cabinet", "cupboard", "cabinets"),
    "candle": ("candle",),
    "cart": ("cart", "trolley", "rack", "metal rack", "wire rack"),
    "cd": ("cd", "disc", "compact disc", "dvd", "disk"),
    "cellphone": ("cell phone", "cellphone", "phone", "mobile phone", "smartphone", "cell"),
    "cloth": ("cloth", "rag", "washcloth", "wash cloth", "towel"),
    "coffeemachine": ("coffee machine", "coffee maker", "coffeemaker", "espresso machine"),
    "coffeetable": ("coffee table",),
    "countertop": ("counter", "countertop", "counter top", "kitchen counter", "island"),
    "creditcard": ("credit card", "creditcard", "card", "debit card"),
    "cup": ("cup", "glass", "drinking glass", "glass cup", "goblet"),
    "desk": ("desk",),
    "desklamp": ("desk lamp", "lamp", "light", "table lamp"),
    "diningtable": ("dining table", "table", "kitchen table", "dinner table"),
    "dishsponge": ("dish sponge", "sponge", "dishsponge"),
    "drawer": ("drawer",),
    "dresser": ("dresser", "chest of drawers", "bureau", "tv stand", "television stand", "tv table"),
    "egg": ("egg",),
    "floorlamp": ("floor lamp", "standing lamp", "tall lamp"),
    "fork": ("fork",),
    "fridge": ("fridge", "refrigerator", "freezer", "refridgerator", "frige", "icebox"),
    "garbagecan": ("garbage can", "trash can", "garbage", "trash", "bin", "trash bin", "garbage bin",
                   "waste basket", "wastebasket", "recycling bin", "rubbish bin", "trashcan"),
    "glassbottle": ("glass bottle", "bottle"),
    "handtowel": ("hand towel", "handtowel"),
    "handtowelholder": ("towel holder", "towel rack", "towel ring", "hand towel holder"),
    "kettle": ("kettle", "tea kettle", "teapot", "tea pot"),
    "keychain": ("keychain", "key chain", "keys", "key", "key ring"),
    "knife": ("knife",),
    "ladle": ("ladle", "scoop", "ice cream scoop", "serving spoon", "large spoon"),
    "laptop": ("laptop", "computer", "lap top"),
    "lettuce": ("lettuce", "head of lettuce", "cabbage", "vegetable"),
    "microwave": ("microwave", "microwave oven"),
    "mug": ("mug", "coffee mug", "coffee cup"),
    "newspaper": ("newspaper", "paper", "news paper"),
    "ottoman": ("ottoman", "footstool", "foot stool", "stool", "foot rest", "footrest"),
    "pan": ("pan", "frying pan", "skillet"),
    "pen": ("pen",),
    "pencil": ("pencil",),
    "peppershaker": ("pepper shaker", "pepper", "peppershaker", "pepper grinder"),
    "pillow": ("pillow", "cushion"),
    "plate": ("plate", "dish", "tray"),
    "plunger": ("plunger",),
    "pot": ("pot", "cooking pot"),
    "potato": ("potato",),
    "remotecontrol": ("remote control", "remote", "controller", "tv remote"),
    "safe": ("safe",),
    "saltshaker": ("salt shaker", "salt", "saltshaker"),
    "shelf": ("shelf", "shelves", "bookshelf", "book shelf", "shelving", "wooden rack", "shelf rack", "bench"),
    "sidetable": ("side table", "end table", "night stand", "nightstand", "bedside table", "stand", "small table",
                  "little table", "night table"),
    "sinkbasin": ("sink", "basin", "sink basin", "kitchen sink", "bathroom sink"),
    "soapbar": ("soap bar", "bar of soap", "soap"),
    "soapbottle": ("soap bottle", "bottle of soap", "soap dispenser", "dispenser", "shampoo", "lotion"),
    "sofa": ("sofa", "couch", "love seat", "loveseat"),
    "spatula": ("spatula", "turner"),
    "spoon": ("spoon",),
    "spraybottle": ("spray bottle", "spray", "bottle of spray", "sprayer", "cleaner"),
    "statue": ("statue", "figurine", "sculpture", "statuette", "trophy"),
    "stoveburner": ("stove", "burner", "stove burner", "stovetop", "stove top", "oven"),
    "tennisracket": ("tennis racket", "racket", "racquet", "tennis racquet"),
    "tissuebox": ("tissue box", "tissues", "box of tissues", "box of tissue", "tissue"),
    "toilet": ("toilet", "commode"),
    "toiletpaper": ("toilet paper", "roll of toilet paper", "toilet roll", "roll", "tp", "tube", "cardboard tube"),
    "toiletpaperhanger": ("toilet paper hanger", "toilet paper holder", "paper holder", "roll holder", "holder"),
    "tomato": ("tomato",),
    "vase": ("vase",),
    "watch": ("watch", "wristwatch", "wrist watch"),
    "wateringcan": ("watering can", "watering pot", "water can"),
    "winebottle": ("wine bottle", "wine", "bottle of wine"),
}

# Names that are receptacles in ALFRED (targets of PutObject, places to go to), not things to carry.
RECEPTACLES = frozenset({
    "armchair", "bathtubbasin", "bed", "cabinet", "cart", "coffeemachine", "coffeetable", "countertop",
    "desk", "diningtable", "drawer", "dresser", "fridge", "garbagecan", "handtowelholder", "microwave",
    "ottoman", "safe", "shelf", "sidetable", "sinkbasin", "sofa", "stoveburner", "toilet",
    "toiletpaperhanger",
})
# Objects that are carried and also receive another object (pick_and_place_with_movable_recep).
MOVABLE_RECEPTACLES = frozenset({"bowl", "box", "cup", "mug", "pan", "plate", "pot"})
LAMPS = frozenset({"desklamp", "floorlamp"})
KNIVES = frozenset({"knife", "butterknife"})

_NON_WORD = re.compile(r"[^a-z0-9 ]+")


def normalise(text: str) -> str:
    return " ".join(_NON_WORD.sub(" ", text.lower().replace("'", "")).split())


def _plural(word: str) -> str:
    if word.endswith(("s", "x", "ch", "sh", "to")):  # tomato -> tomatoes
        return word + "es"
    if word.endswith("y") and word[-2:-1] not in "aeiou":
        return word[:-1] + "ies"
    if word.endswith("fe"):
        return word[:-2] + "ves"
    if word.endswith(("lf", "af")):  # shelf -> shelves, loaf -> loaves
        return word[:-1] + "ves"
    return word + "s"


def _plural_form(form: str) -> str:
    """The plural of a surface form: its head noun pluralised, the last word ("tissue boxes") or,
    in "X of Y", the X ("boxes of tissues", "bars of soap")."""
    words = form.split()
    head = words.index("of") - 1 if "of" in words[1:-1] else len(words) - 1
    return " ".join([*words[:head], _plural(words[head]), *words[head + 1:]])


# Surface words that name several ALFRED classes; the first is the default, train statistics
# (GroundingPriors) choose among them when available.
AMBIGUOUS: dict[str, tuple[str, ...]] = {
    "table": ("diningtable", "sidetable", "coffeetable", "desk", "countertop"),
    "cup": ("mug", "cup"),
    "coffee cup": ("mug", "cup"),
    "lamp": ("desklamp", "floorlamp"),
    "light": ("desklamp", "floorlamp"),
    "knife": ("butterknife", "knife"),
    "bottle": ("glassbottle", "winebottle", "soapbottle", "spraybottle"),
    "towel": ("handtowel", "cloth"),
    "stand": ("sidetable", "dresser", "desk"),
    "chair": ("armchair", "sofa"),
    "shelf": ("shelf", "sidetable", "dresser"),
    "stool": ("ottoman",),
    "dish": ("plate", "bowl"),
    "container": ("bowl", "box", "pot"),
    "bin": ("garbagecan",),
    "pan": ("pan", "pot"),
    "pot": ("pot", "pan", "kettle"),
    "spoon": ("spoon", "ladle", "spatula"),
    "shaker": ("saltshaker", "peppershaker"),
}


@dataclass(frozen=True)
class Mention:
    name: str     # the default canonical name (candidates[0])
    start: int    # word offset in the normalised text
    end: int      # one past the last word
    surface: str  # the surface form matched, singular (plural forms map to it)
    candidates: tuple[str, ...] = ()  # every canonical name the surface may mean, default first
    plural: bool = False


class Vocabulary:
    """Canonical names and their surface forms; finds the mentions of names in free text."""

    def __init__(self, surfaces: dict[str, tuple[str, ...]], singular: dict[str, str]) -> None:
        self._surfaces = surfaces  # surface form -> candidate canonical names, default first
        self._singular = singular  # surface form -> its singular form
        self.names = frozenset(n for names in surfaces.values() for n in names)
        self._by_length = sorted(surfaces, key=lambda s: -len(s.split()))
        self._max_words = max((len(s.split()) for s in surfaces), default=1)

    @classmethod
    def from_names(cls, names: Iterable[str]) -> Vocabulary:
        known = {n for n in names if n}
        singular_forms: dict[str, list[str]] = {}
        for name in sorted(known):
            for form in (*SYNONYMS.get(name, ()), name):
                singular_forms.setdefault(normalise(form), []).append(name)
        for form, names_meant in AMBIGUOUS.items():  # "cup" names a mug even where no cup is known
            singular_forms.setdefault(form, []).extend(n for n in names_meant if n in known)
        surfaces: dict[str, tuple[str, ...]] = {}
        singular: dict[str, str] = {}
        for form, owners in singular_forms.items():
            if not owners:
                continue
            ambiguous = tuple(n for n in AMBIGUOUS.get(form, ()) if n in known)
            candidates = ambiguous or tuple(dict.fromkeys(owners))
            for variant in (form, _plural_form(form)):
                if variant not in surfaces or variant == form:
                    surfaces[variant] = candidates
                    singular[variant] = form
        return cls(surfaces, singular)

    @classmethod
    def default(cls) -> Vocabulary:
        return cls.from_names(SYNONYMS)

    def mentions(self, text: str) -> list[Mention]:
        """Non-overlapping mentions, left to right; at each position the longest surface form wins."""
        words = normalise(text).split()
        found: list[Mention] = []
        i = 0
        while i < len(words):
            for n in range(min(self._max_words, len(words) - i), 0, -1):
                surface = " ".join(words[i:i + n])
                candidates = self._surfaces.get(surface)
                if candidates:
                    base = self._singular[surface]
                    start = i
                    if found and found[-1].end == i and found[-1].name == candidates[0]:
                        # "toilet paper roll", "lamp light": two words for one thing, the last the head.
                        start = found.pop().start
                    found.append(Mention(candidates[0], start, i + n, base, candidates, plural=surface != base))
                    i += n
                    break
            else:
                i += 1
        return found
