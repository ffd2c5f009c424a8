"""The parsed form of a language command and the JSON schema a chat model must answer in.

`Command` is what both parsers return: a goal (world frame, metres) and the three entries of the
preference vector I_C = [social_distance (m), passing_side (-1 left, 0 none, +1 right),
speed_fraction (of the robot's v_pref)], each ``None`` when the text did not mention it.
`COMMAND_SCHEMA` is the JSON schema of a chat model's reply and `validate_reply` checks a decoded
reply against it by hand (no jsonschema dependency), naming the field, the value and what is allowed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

MAX_SOCIAL_DISTANCE = 3.0  # m, largest accepted social distance (parser and schema)
SIDES = (-1, 0, 1)  # passing_side values: left, no preference, right
DEFAULT_PREFERENCE = (0.25, 0.0, 1.0)  # I_C of PreferenceConfig's defaults (sim/config.py)
FIELDS = ("goal", "place", "social_distance", "passing_side", "speed_fraction")

COMMAND_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "goal": {
            "type": ["array", "null"], "items": {"type": "number"}, "minItems": 2, "maxItems": 2,
            "description": "goal point [x, y] in metres, world frame; null when a place is named or no goal given",
        },
        "place": {"type": ["string", "null"], "description": "name of a known place; null when none is named"},
        "social_distance": {
            "type": ["number", "null"], "minimum": 0.0, "maximum": MAX_SOCIAL_DISTANCE,
            "description": "metres to keep from people; null when not mentioned",
        },
        "passing_side": {"enum": [-1, 0, 1, None], "description": "-1 pass on the left, +1 on the right, 0 either"},
        "speed_fraction": {
            "type": ["number", "null"], "exclusiveMinimum": 0.0, "maximum": 1.0,
            "description": "fraction of the robot's preferred speed in (0, 1]; null when not mentioned",
        },
    },
    "additionalProperties": False,
}


class CommandError(ValueError):
    """A command that cannot be turned into a goal and preferences.

    Attributes:
        understood: the fields that were parsed, e.g. ``{"place": "door", "goal": (4.0, 0.0)}``.
        not_understood: the words or phrases that were left over, unknown or rejected.
    """

    def __init__(self, reason: str, understood: Mapping[str, Any] | None = None,
                 not_understood: Sequence[str] = ()) -> None:
        self.reason = reason
        self.understood = dict(understood or {})
        self.not_understood = list(not_understood)
        got = ", ".join(f"{k}={_show(v)}" for k, v in self.understood.items()) or "nothing"
        missed = ", ".join(repr(w) for w in self.not_understood) or "nothing"
        super().__init__(f"{reason}. Understood: {got}. Not understood: {missed}.")


def _show(v: Any) -> str:
    if isinstance(v, tuple):
        return "(" + ", ".join(f"{x:g}" for x in v) + ")"
    return f"{v:g}" if isinstance(v, float) else repr(v) if isinstance(v, str) else str(v)


@dataclass(frozen=True)
class Command:
    """A parsed command; ``None`` fields were not mentioned and take defaults in `to_preference`."""

    goal: tuple[float, float] | None = None  # m, world frame (a named place is resolved to its point)
    place: str | None = None  # the place name used, when the goal came from the places map
    social_distance: float | None = None  # m, gap to keep from people, in [0, MAX_SOCIAL_DISTANCE]
    passing_side: int | None = None  # -1 left, 0 either, +1 right
    speed_fraction: float | None = None  # fraction of the robot's v_pref, in (0, 1]
    text: str = ""  # the command as given

    def to_preference(self, defaults: Sequence[float] | Mapping[str, float] | None = None) -> list[float]:
        """I_C = [social_distance, passing_side, speed_fraction]; unmentioned entries from ``defaults``.

        Args:
            defaults: three values in I_C order, or a mapping with the three field names;
                ``None`` uses `DEFAULT_PREFERENCE` (the simulator's PreferenceConfig defaults).
        """
        if defaults is None:
            base = list(DEFAULT_PREFERENCE)
        elif isinstance(defaults, Mapping):
            base = [float(defaults[k]) for k in FIELDS[2:]]
        else:
            base = [float(v) for v in defaults]
            if len(base) != 3:
                raise ValueError(f"defaults must hold 3 values (social_distance, passing_side, speed_fraction), "
                                 f"got {base}")
        own = (self.social_distance, self.passing_side, self.speed_fraction)
        return [float(b if v is None else v) for v, b in zip(own, base)]

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (goal as a list)."""
        return {"goal": None if self.goal is None else [self.goal[0], self.goal[1]], "place": self.place,
                "social_distance": self.social_distance, "passing_side": self.passing_side,
                "speed_fraction": self.speed_fraction, "text": self.text}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Command:
        """Inverse of `to_dict`; unknown keys are an error."""
        extra = set(d) - set(FIELDS) - {"text"}
        if extra:
            raise ValueError(f"Command.from_dict: unknown keys {sorted(extra)}; allowed: {[*FIELDS, 'text']}")
        goal = d.get("goal")
        side = d.get("passing_side")
        sd, sp = d.get("social_distance"), d.get("speed_fraction")
        return cls(goal=None if goal is None else (float(goal[0]), float(goal[1])), place=d.get("place"),
                   social_distance=None if sd is None else float(sd), passing_side=None if side is None else int(side),
                   speed_fraction=None if sp is None else float(sp), text=str(d.get("text", "")))


def _number(field: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"reply field {field!r}: {value!r} is not a finite number")
    return float(value)


def place_key(name: str) -> str:
    """Canonical spelling of a place name: lower case, words separated by single spaces."""
    return " ".join(name.lower().replace("_", " ").replace("-", " ").split())


def validate_reply(obj: Any, places: Mapping[str, Sequence[float]], text: str = "") -> Command:
    """Check a decoded chat reply against `COMMAND_SCHEMA` and resolve the place.

    Missing keys count as null. A reply may give both ``place`` and ``goal`` only when the goal is
    that place's point.

    Args:
        obj: the decoded JSON reply.
        places: known place names -> (x, y).
        text: the command, stored in the result.

    Raises:
        ValueError: naming the field, the value and what is allowed (unknown places list the known ones).
    """
    if not isinstance(obj, dict):
        raise ValueError(f"reply must be a JSON object with keys {list(FIELDS)}, got {type(obj).__name__}: {obj!r}")
    extra = sorted(set(obj) - set(FIELDS))
    if extra:
        raise ValueError(f"reply has unknown keys {extra}; allowed keys: {list(FIELDS)}")
    goal = obj.get("goal")
    if goal is not None:
        if not isinstance(goal, list) or len(goal) != 2:
            raise ValueError(f"reply field 'goal': {goal!r} must be [x, y] (two numbers, metres) or null")
        goal = (_number("goal", goal[0]), _number("goal", goal[1]))
    place = obj.get("place")
    if place is not None:
        if not isinstance(place, str):
            raise ValueError(f"reply field 'place': {place!r} must be a string or null")
        known = {place_key(k): (k, v) for k, v in places.items()}
        if place_key(place) not in known:
            raise ValueError(f"reply field 'place': unknown place {place!r}; known places: "
                             f"{', '.join(sorted(places)) or 'none (give goal coordinates)'}")
        name, xy = known[place_key(place)]
        at = (float(xy[0]), float(xy[1]))
        if goal is not None and max(abs(goal[0] - at[0]), abs(goal[1] - at[1])) > 1e-6:
            raise ValueError(f"reply fields 'goal' {list(goal)} and 'place' {place!r} (at {list(at)}) disagree; "
                             "give one of them")
        place, goal = name, at
    sd = obj.get("social_distance")
    if sd is not None:
        sd = _number("social_distance", sd)
        if not 0.0 <= sd <= MAX_SOCIAL_DISTANCE:
            raise ValueError(f"reply field 'social_distance': {sd:g} m is outside [0, {MAX_SOCIAL_DISTANCE:g}] m")
    side = obj.get("passing_side")
    if side is not None:
        if isinstance(side, bool) or not isinstance(side, (int, float)) or side not in SIDES:
            raise ValueError(f"reply field 'passing_side': {side!r} is not allowed; allowed: -1, 0, 1 or null")
        side = int(side)
    sp = obj.get("speed_fraction")
    if sp is not None:
        sp = _number("speed_fraction", sp)
        if not 0.0 < sp <= 1.0:
            raise ValueError(f"reply field 'speed_fraction': {sp:g} is outside (0, 1]")
    return Command(goal=goal, place=place, social_distance=sd, passing_side=side, speed_fraction=sp, text=text)
