"""Rule-based parser: a command in English -> `Command` (goal and the I_C preference entries).

The text is lower-cased and normalised (number words to digits, "half" to 0.5, dashes between
words to spaces), then phrase patterns are matched in a fixed order and each match is cut out of
the text: coordinates, speeds in m/s, km/h or percent, distances with units, place names, then
word phrases (speeds, distances, sides). Whatever remains must be filler (`STOP_WORDS`); any other
word makes the command an error that lists what was understood and what was not.
The grammar and the numbers chosen are in docs/language.md.
"""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

from navidiff.language.schema import MAX_SOCIAL_DISTANCE, Command, CommandError, place_key

GIVE_SPACE = 1.0  # m, "give people space", "keep your distance", "avoid people"
PLENTY_OF_SPACE = 1.5  # m, "plenty of space", "a wide berth"
CLOSE = 0.1  # m, "stay close", "you can get close to people"
VERY_SLOW = 0.25  # fraction of v_pref, "very slowly", "at a crawl"
SLOW = 0.5  # fraction of v_pref, "slowly", "carefully", "no rush"
MODERATE = 0.75  # fraction of v_pref, "moderate speed"
FULL = 1.0  # fraction of v_pref, "normal speed", "fast", "hurry", "a bit faster" (the default is full speed already)
NOT_TOO_CLOSE = 0.5  # m, "not too close", "not so close to people"

STOP_WORDS = frozenset(
    "a an the please pls kindly and then also now just ok okay so but while as when all times always "
    "i i'd id i'm we you your my me us it robot let's lets would like want need could can should must will "
    "to towards toward into at on in of for with by go head drive walk move navigate travel proceed get come return "
    "take bring keep stay maintain remain pass overtake be try make sure back way "
    "going heading driving walking moving keeping staying passing "
    "thanks thank thankyou cheers hey hi hello dear mate buddy".split())

_NUM = r"-?(?:\d+(?:\.\d+)?|\.\d+)"
_PEOPLE = r"(?:people|persons?|humans?|pedestrians?|others|everyone|everybody|anyone|anybody|crowds?|folks|them)"
_PEOPLE_AFTER = rf"(?:\s+(?:away\s+)?(?:from|of|to|between)\s+(?:the\s+|other\s+|any\s+)*{_PEOPLE})?"
_UNIT_ALT = r"centimet(?:re|er)s?|millimet(?:re|er)s?|met(?:re|er)s?|feet|foot|cm|mm|ft|m"
_UNIT = rf"(?P<unit>{_UNIT_ALT})\b"
_SPEED_OF = r"(?:of\s+)?(?:(?:the|my|your|full|max|maximum|top|normal|usual|preferred)\s+)*"
_WORDS = {w: str(i) for i, w in enumerate("zero one two three four five six seven eight nine ten".split())}
# a place counts only after a cue, so "keep away from the door" is not a trip to the door
_DEST = (r"\b(?:to|towards?|into|at|reach|then|and|(?:go|head|drive|walk|move|navigate|travel|proceed|come|return|get)"
         r"(?:\s+back)?)\s+(?:(?:the|my|your)\s+)?")


def _unit_scale(unit: str) -> float:
    """Metres per unit."""
    if unit.startswith(("centi", "cm")):
        return 0.01
    if unit.startswith(("milli", "mm")):
        return 0.001
    return 0.3048 if unit in ("feet", "foot", "ft") else 1.0


# word phrases: (field, value, pattern); earlier entries win, so "no hurry" comes before "hurry"
_SPACE = rf"(?:give|leave|allow)\s+(?:the\s+)?(?:{_PEOPLE}\s+)?"
_PHRASES: list[tuple[str, Any, str]] = [
    # relative phrasings come before the absolute ones they contain ("not too close" is not "close")
    ("social_distance", NOT_TOO_CLOSE, rf"not\s+(?:too|so|very)\s+close(?:\s+to\s+(?:the\s+)?{_PEOPLE})?"),
    ("social_distance", PLENTY_OF_SPACE,
     rf"{_SPACE}(?:plenty\s+of|lots\s+of|a\s+lot\s+of)\s+(?:personal\s+)?(?:space|room){_PEOPLE_AFTER}"),
    ("social_distance", PLENTY_OF_SPACE, rf"(?:give\s+)?(?:(?:the\s+)?{_PEOPLE}\s+)?a\s+wide\s+berth{_PEOPLE_AFTER}"),
    ("social_distance", GIVE_SPACE,
     rf"{_SPACE}(?:some\s+|enough\s+|more\s+|extra\s+)?(?:personal\s+)?(?:space|room){_PEOPLE_AFTER}"),
    ("social_distance", GIVE_SPACE, rf"keep\s+(?:your|a|some|its)\s+distance{_PEOPLE_AFTER}"),
    ("social_distance", GIVE_SPACE,
     rf"(?:keep|stay)\s+(?:well\s+)?(?:away|clear)\s+(?:from|of)\s+(?:the\s+)?{_PEOPLE}"),
    ("social_distance", GIVE_SPACE, rf"avoid\s+(?:the\s+)?{_PEOPLE}"),
    ("social_distance", GIVE_SPACE,
     rf"(?:don'?t|do\s+not|never)\s+get\s+(?:too\s+)?close(?:\s+to\s+(?:the\s+)?{_PEOPLE})?"),
    # "close" right before a goal ("stay close to the door") is not about people: left over, an error
    ("social_distance", CLOSE,
     rf"(?:(?:you\s+)?(?:can|may)\s+(?:get|go|pass)\s+|stay\s+|keep\s+)?(?:very\s+|really\s+)?"
     rf"close(?:\s+to\s+(?:the\s+)?{_PEOPLE}|(?!\s+(?:to\b|@)))(?:\s+is\s+(?:ok|okay|fine))?"),
    # relative speed phrasings ("not too fast" is not "fast")
    ("speed_fraction", MODERATE,
     r"not\s+(?:too|so|very)\s+(?:fast|quick(?:ly)?|slow(?:ly)?)|(?:a\s+(?:bit|little)|slightly|somewhat)\s+slower"),
    ("speed_fraction", FULL, r"(?:a\s+(?:bit|little)|slightly|somewhat)\s+(?:faster|quicker|more\s+quickly)"),
    ("speed_fraction", VERY_SLOW,
     r"(?:very|really|extra|super)\s+slow(?:ly)?|(?:at\s+)?a\s+crawl|crawl|(?:at\s+)?a\s+snail'?s\s+pace"),
    ("speed_fraction", SLOW,
     r"(?:at\s+)?(?:a\s+)?(?:slow|gentle|leisurely|relaxed|easy|walking)\s+(?:pace|speed)|slow(?:ly|er)?(?:\s+down)?|"
     r"carefully|gently|leisurely|take\s+it\s+easy|(?:there'?s\s+)?no\s+(?:rush|hurry)|(?:don'?t|do\s+not)\s+"
     r"(?:rush|hurry)|stroll"),
    ("speed_fraction", MODERATE, r"(?:at\s+)?(?:a\s+)?(?:moderate|medium)\s+(?:speed|pace)|moderately"),
    ("speed_fraction", FULL,
     r"(?:at\s+)?(?:a\s+|your\s+)?(?:normal|regular|usual|standard|default)\s+(?:speed|pace)|normally|"
     r"(?:at\s+)?(?:full|max|maximum|top)\s+speed|as\s+fast\s+as\s+(?:possible|you\s+can)|fast(?:er)?|quickly|"
     r"quick|(?:in\s+a\s+)?hurry(?:\s+up)?|asap|briskly"),
    ("passing_side", "ambiguous", r"(?:left|right)\s+or\s+(?:left|right)"),
    ("passing_side", 0,
     r"(?:(?:on|by)\s+)?(?:either|any|whichever|both)\s+sides?(?:\s+is\s+(?:fine|ok|okay))?|either\s+way|"
     r"no\s+side\s+preference|(?:the\s+)?side\s+(?:does\s*n'?t|doesnt)\s+matter"),
    ("passing_side", "side",
     rf"(?:(?:pass(?:ing)?|overtak(?:e|ing)|keep(?:ing)?|stay(?:ing)?|walk(?:ing)?|go(?:ing)?|mov(?:e|ing)|"
     rf"driv(?:e|ing)|bear(?:ing)?)\s+(?:(?:the\s+)?{_PEOPLE}\s+)?)?"
     r"(?:(?:on|to|by|at)\s+)?(?:the\s+|your\s+|my\s+|their\s+)?(?P<side>left|right)(?:\s+hand)?(?:\s+side)?"
     rf"(?:\s+of\s+(?:the\s+)?{_PEOPLE})?(?!\s+(?:now|away|here|there)\b)"),
]


_PAIR = rf"(?P<x>{_NUM})\s*(?:,\s*|\s+)(?P<y>{_NUM})"
_COORDS = [re.compile(p) for p in (  # goal coordinates, metres
    rf"(?:\b(?:the\s+)?(?:point|position|location|coordinates?|goal)\s*)?[(\[]\s*{_PAIR}\s*[)\]]",  # (3, -2)
    rf"\bx\s*[=:]?\s*(?P<x>{_NUM})\s*,?\s*(?:and\s+)?y\s*[=:]?\s*(?P<y>{_NUM})",  # x 3 y -2
    rf"\b(?:to|towards?|at)\s+(?:the\s+)?(?:(?:point|position|location|coordinates?|goal)\s+)?{_PAIR}"  # to 4.5, 1
    rf"(?![\d.]|\s*(?:(?:{_UNIT_ALT})\b|/|%|percent|per\s+cent))",
)]
_MPS = re.compile(
    rf"\b(?:at\s+)?(?:a\s+speed\s+of\s+)?(?P<v>{_NUM})\s*(?:m\s*/\s*s|mps|met(?:re|er)s?\s+(?:per|a|an)\s+second|"
    rf"(?P<kmh>km\s*/\s*h|kmh|kph|km\s+per\s+hour|kilomet(?:re|er)s?\s+(?:per|an)\s+hour))(?![a-z])")
_PERCENT = re.compile(rf"\b(?:at\s+)?(?P<v>{_NUM})\s*(?:%|percent\b|per\s+cent\b)\s*(?:{_SPEED_OF}(?:speed|pace)\b)?")
_FRACTION = re.compile(rf"\b(?:at\s+)?(?P<v>{_NUM})\s*(?:x\s+|times\s+)?{_SPEED_OF}(?:speed|pace)\b")
_DISTANCE = re.compile(
    rf"(?:\b(?:a\s+)?(?:distance|gap|clearance)\s+(?:of\s+)?)?(?:\b(?:at\s+least|a\s+minimum\s+of|minimum\s+of|"
    rf"minimum|min|no\s+less\s+than|no\s+closer\s+than|more\s+than|around|about|roughly)\s+)?"
    rf"(?P<n>(?<![\w.]){_NUM}|\ban?\b)\s*{_UNIT}(?:\s+(?:of\s+)?(?:space|distance|room|clearance|gap)\b)?"
    rf"{_PEOPLE_AFTER}(?:\s+away\b)?")
_PHRASE_RES = [(f, v, re.compile(rf"\b(?:{p})\b")) for f, v, p in _PHRASES]


def _normalize(text: str) -> str:
    s = text.lower().replace("\u2019", "'").replace("\u2018", "'").replace("\u2013", "-").replace("\u2014", " ")
    s = re.sub(r"(?<=[a-z])-(?=[a-z])", " ", s)
    s = re.sub(r"[^a-z0-9.,()\[\]/%=:'\-\s]", " ", s)
    s = re.sub(r"\.(?!\d)", " ", s)
    s = re.sub(r"-(?![\d.])", " ", s)
    s = re.sub(r"(?<![a-z])'|'(?![a-z])", " ", s)
    s = re.sub(r"\b(" + "|".join(_WORDS) + r")\b", lambda m: _WORDS[m.group(1)], s)
    s = re.sub(r"\b(\d+)\s+point\s+(\d+)\b", r"\1.\2", s)
    s = re.sub(r"\b(\d+)\s+and\s+an?\s+half\b", lambda m: f"{int(m.group(1)) + 0.5:g}", s)
    s = re.sub(r"\b(?:an?\s+)?half(?:\s+of)?(?:\s+(?:an?|the)\b)?", " 0.5 ", s)
    s = re.sub(r"\b(?:an?\s+)?quarter(?:\s+of)?(?:\s+(?:an?|the)\b)?", " 0.25 ", s)
    s = re.sub(r"\b(?:minus|negative)\s+(?=\d)", "-", s)
    return " ".join(s.split())


class _Cutter:
    """Cuts pattern matches out of the normalised text, collecting (value, phrase) per field."""

    def __init__(self, text: str) -> None:
        self.residual = text
        self.found: dict[str, list[tuple[Any, str]]] = {}
        self.rejected: list[tuple[str, str]] = []  # (reason, phrase)

    def __call__(self, pattern: re.Pattern[str], handle: Any, mark: str = ";") -> None:
        """``handle(match)`` returns (field, value) or a rejection reason, where "{phrase}" names the match."""
        out, pos = [], 0
        for m in pattern.finditer(self.residual):
            out += [self.residual[pos:m.start()], f" {mark} "]
            pos = m.end()
            got, phrase = handle(m), m[0].strip()
            if isinstance(got, str):
                self.rejected.append((got.replace("{phrase}", repr(phrase)), phrase))
            else:
                self.found.setdefault(got[0], []).append((got[1], phrase))
        self.residual = "".join(out) + self.residual[pos:]


def _speed(value: float, allowed: str) -> tuple[str, float] | str:
    if not 0.0 < value <= 1.0 + 1e-9:
        return f"speed {{phrase}} is out of range (allowed: {allowed})"
    return "speed_fraction", min(value, 1.0)


def _distance(m: re.Match[str]) -> tuple[str, float] | str:
    d = (1.0 if m["n"] in ("a", "an") else float(m["n"])) * _unit_scale(m["unit"])
    if not 0.0 <= d <= MAX_SOCIAL_DISTANCE:
        return f"social distance {d:g} m is outside the allowed [0, {MAX_SOCIAL_DISTANCE:g}] m"
    return "social_distance", d


class RuleParser:
    """Rule-based command parser (the default backend); see docs/language.md for the grammar.

    Args:
        places: place name -> (x, y) in metres, world frame (aliases are extra names).
        v_pref: the robot's preferred speed in m/s, to turn "at 0.6 m/s" into a fraction.
        max_goal_distance: m, the arena: a coordinate goal with |x| or |y| beyond it is refused.
    """

    def __init__(self, places: Mapping[str, Sequence[float]] | None = None, v_pref: float = 1.0,
                 max_goal_distance: float = 100.0) -> None:
        if not (isinstance(v_pref, (int, float)) and math.isfinite(v_pref) and v_pref > 0):
            raise ValueError(f"v_pref: {v_pref!r} must be a positive number (m/s)")
        if not (isinstance(max_goal_distance, (int, float)) and not isinstance(max_goal_distance, bool)
                and math.isfinite(max_goal_distance) and max_goal_distance > 0):
            raise ValueError(f"language.max_goal_distance={max_goal_distance!r}: must be a positive number (m)")
        self.v_pref, self.max_goal = float(v_pref), float(max_goal_distance)
        self.places = {place_key(k): (float(v[0]), float(v[1])) for k, v in (places or {}).items()}
        self._spelled = {_normalize(k): k for k in self.places}  # as the text reads after normalising
        alt = "|".join(r"\s+".join(map(re.escape, n.split())) for n in sorted(self._spelled, key=len, reverse=True))
        self._place_re = re.compile(rf"{_DEST}\b(?P<place>{alt})\b") if self._spelled else None

    def parse(self, text: str) -> Command:
        """Parse one command.

        Raises:
            CommandError: empty, unknown, ambiguous, contradictory or out-of-range text; its
                ``understood`` and ``not_understood`` say which parts were parsed and which not.
        """
        if not isinstance(text, str):
            raise CommandError(f"a command is text (str), got {type(text).__name__} {text!r}")
        if not text.strip():
            raise CommandError("empty command: say where to go and/or how (distance, side, speed)")
        normalized = _normalize(text)
        sci = re.search(r"(?<![a-z])\d+(?:\.\d*)?e[+-]?\d+", normalized)
        if sci:
            raise CommandError(f"cannot parse {text!r}: number {sci[0]!r} in scientific notation; "
                               "write it as a decimal (e.g. 0.5 m, (3, -2))", {}, [sci[0]])
        cut = _Cutter(normalized)
        for pattern in _COORDS:  # a goal leaves "@": "close" right before it is not "close to people"
            cut(pattern, self._goal, "@")
        cut.residual = re.sub(r"[=:]", " ", cut.residual)
        cut(_MPS, self._metres_per_second)
        cut(_PERCENT, lambda m: _speed(float(m["v"]) / 100.0, "above 0 up to 100 percent"))
        cut(_FRACTION, lambda m: _speed(float(m["v"]), "a fraction of v_pref in (0, 1]"))
        cut(_DISTANCE, _distance)
        if self._place_re is not None:
            cut(self._place_re, lambda m: self._place(" ".join(m["place"].split())), "@")
        for field, value, pattern in _PHRASE_RES:
            if value == "ambiguous":
                cut(pattern, lambda m: f"ambiguous side {m[0].strip()!r}: choose left, right or either")
            elif value == "side":
                cut(pattern, lambda m, f=field: (f, -1 if m["side"] == "left" else 1))
            else:
                cut(pattern, lambda m, f=field, v=value: (f, v))
        return self._finish(text, cut.residual, cut.found, cut.rejected)

    def _goal(self, m: re.Match[str]) -> tuple[str, tuple[tuple[float, float], None]] | str:
        x, y = float(m["x"]), float(m["y"])
        if not (abs(x) <= self.max_goal and abs(y) <= self.max_goal):
            return (f"goal ({m['x']}, {m['y']}) is outside the arena: coordinates must lie within "
                    f"+-{self.max_goal:g} m (language.max_goal_distance)")
        return "goal", ((x, y), None)

    def _place(self, spelled: str) -> tuple[str, tuple[tuple[float, float], str]]:
        name = self._spelled[spelled]
        return "goal", (self.places[name], name)

    def _metres_per_second(self, m: re.Match[str]) -> tuple[str, float] | str:
        v = float(m["v"]) / (3.6 if m["kmh"] else 1.0)
        return _speed(v / self.v_pref, f"above 0 up to the robot's v_pref {self.v_pref:g} m/s")

    def _finish(self, text: str, residual: str, found: dict[str, list[tuple[Any, str]]],
                rejected: list[tuple[str, str]]) -> Command:
        reasons = [r for r, _ in rejected]
        missed = [p for _, p in rejected]
        understood: dict[str, Any] = {}
        for field, hits in found.items():
            values = list(dict.fromkeys(v[0] if field == "goal" else v for v, _ in hits))
            if len(values) > 1 and field == "goal":
                shown = ", ".join(repr(p) for _, p in hits)
                reasons.append(f"ambiguous: {len(values)} different goals ({shown}); one command takes one goal")
                missed.extend(p for _, p in hits)
            elif len(values) > 1:
                shown = " vs ".join(f"{p!r} ({v:g})" for v, p in hits)
                reasons.append(f"contradictory {field}: {shown}")
                missed.extend(p for _, p in hits)
            elif field == "goal":
                understood["goal"], place = hits[0][0]
                if place is not None:
                    understood["place"] = place
            else:
                understood[field] = values[0]
        unknown = self._unknown_places(residual)
        for phrase in unknown:
            known = ", ".join(sorted(self.places)) or "none (give coordinates such as (3, -2))"
            reasons.append(f"unknown place {phrase!r} (known places: {known})")
        chunks = [c.split() for c in re.split(r"[;@,()\[\]]|\band\b|\bthen\b", residual)]
        leftover: list[str] = []
        for words in chunks:
            run: list[str] = []
            for w in [*words, "and"]:
                w = w.strip("/'%")
                if w and w not in STOP_WORDS:
                    run.append(w)
                elif run:
                    leftover.append(" ".join(run))
                    run = []
        leftover = [p for p in leftover if p not in unknown]
        if leftover:
            reasons.append("words not understood: " + ", ".join(repr(p) for p in leftover))
        missed.extend(unknown + leftover)
        if not reasons and not understood:
            reasons.append("nothing understood: say where to go and/or how (distance, side, speed)")
        if reasons:
            raise CommandError(f"cannot parse {text!r}: " + "; ".join(reasons), understood, missed)
        return Command(goal=understood.get("goal"), place=understood.get("place"),
                       social_distance=understood.get("social_distance"), passing_side=understood.get("passing_side"),
                       speed_fraction=understood.get("speed_fraction"), text=text)

    @staticmethod
    def _unknown_places(residual: str) -> list[str]:
        """Non-filler words right after "to"/"towards"/"into" (up to the next clause), e.g. "moon"."""
        out = []
        for m in re.finditer(r"\b(?:to|towards?|into)\s+(?=((?:(?:the|a|an|my|your)\s+)?)([^;@,()\[\]]*))", residual):
            words = re.split(r"\s+(?:and|then)\b", m.group(2))[0].split()
            run = []
            for w in words:
                if w in STOP_WORDS:
                    break
                run.append(w)
            if run:
                out.append(" ".join(run))
        return out


def load_places(path: str | Path) -> dict[str, tuple[float, float]]:
    """Named places from YAML: name -> (x, y) in metres, aliases included as extra names.

    Accepted forms, under an optional top-level ``places:`` key: ``door: [4.0, 0.0]`` or
    ``door: {at: [4.0, 0.0], aliases: [exit, entrance]}``; plus an optional top-level
    ``aliases:`` map ``exit: door``. Names are matched case-insensitively, ``_`` and ``-`` as spaces.

    Raises:
        FileNotFoundError: naming the path.
        ValueError: naming the path, the place and the bad value.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"places file not found: {p}")
    raw = yaml.safe_load(p.read_text()) or {}
    if not isinstance(raw, dict):
        raise ValueError(f"{p}: expected a mapping of place name -> [x, y], got {type(raw).__name__}")
    table = raw["places"] if "places" in raw else {k: v for k, v in raw.items() if k != "aliases"}
    aliases = raw.get("aliases") or {}
    if not isinstance(table, dict) or not isinstance(aliases, dict):
        raise ValueError(f"{p}: 'places' and 'aliases' must be mappings")
    out: dict[str, tuple[float, float]] = {}

    def put(name: Any, xy: tuple[float, float]) -> None:
        key = place_key(str(name))
        if key in out and out[key] != xy:
            raise ValueError(f"{p}: place name {key!r} is defined twice, at {list(out[key])} and {list(xy)}")
        out[key] = xy

    for name, spec in table.items():
        at, more = (spec.get("at"), spec.get("aliases") or []) if isinstance(spec, dict) else (spec, [])
        if (not isinstance(at, (list, tuple)) or len(at) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in at)):
            raise ValueError(f"{p}: place {name!r}: {at!r} must be [x, y], two finite numbers in metres")
        xy = (float(at[0]), float(at[1]))
        put(name, xy)
        for alias in [more] if isinstance(more, str) else more:
            put(alias, xy)
    for alias, target in aliases.items():
        if place_key(str(target)) not in out:
            raise ValueError(f"{p}: alias {alias!r} points at unknown place {target!r}; known: {sorted(out)}")
        put(alias, out[place_key(str(target))])
    return out
