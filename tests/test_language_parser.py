"""Rule-based command parser: a table of commands -> goal and I_C entries, a table of rejections."""
from __future__ import annotations

from pathlib import Path

import pytest

from navidiff.language import make_parser
from navidiff.language.parser import CLOSE, GIVE_SPACE, MODERATE, NOT_TOO_CLOSE, SLOW, RuleParser, load_places
from navidiff.language.schema import DEFAULT_PREFERENCE, Command, CommandError
from navidiff.sim.config import PreferenceConfig

PLACES = {"door": (4.0, 0.0), "kitchen": (-3.0, 2.5), "front door": (0.0, -5.0), "charging_station": (1.0, 1.0),
          "exit": (4.0, 0.0)}
P = RuleParser(PLACES, v_pref=1.2)
DOOR, KITCHEN = (4.0, 0.0), (-3.0, 2.5)

# text -> (goal, place, social_distance, passing_side, speed_fraction)
ACCEPTED = [
    ("go to the door and keep at least one metre from people", (DOOR, "door", 1.0, None, None)),
    ("pass on the right, walk slowly", (None, None, None, 1, SLOW)),
    ("head to the kitchen", (KITCHEN, "kitchen", None, None, None)),
    ("Go to the KITCHEN!", (KITCHEN, "kitchen", None, None, None)),
    ("go to (3, -2)", ((3.0, -2.0), None, None, None, None)),
    ("go to x 3 y -2", ((3.0, -2.0), None, None, None, None)),
    ("move to x=2.5, y=-1", ((2.5, -1.0), None, None, None, None)),
    ("drive to 4.5, 1", ((4.5, 1.0), None, None, None, None)),
    ("go to [0, 0] then pass on the left", ((0.0, 0.0), None, None, -1, None)),
    ("go to the front door", ((0.0, -5.0), "front door", None, None, None)),
    ("head to the charging-station", ((1.0, 1.0), "charging station", None, None, None)),
    ("go to the exit", (DOOR, "exit", None, None, None)),
    ("keep 1.5 m from people", (None, None, 1.5, None, None)),
    ("stay 50 cm away", (None, None, 0.5, None, None)),
    ("keep two meters from pedestrians", (None, None, 2.0, None, None)),
    ("keep 80 centimetres from people", (None, None, 0.8, None, None)),
    ("keep half a metre from people", (None, None, 0.5, None, None)),
    ("keep one and a half metres from people", (None, None, 1.5, None, None)),
    ("keep a distance of 1.2 m", (None, None, 1.2, None, None)),
    ("at least a metre from everyone", (None, None, 1.0, None, None)),
    ("give people space", (None, None, GIVE_SPACE, None, None)),
    ("give people plenty of space", (None, None, 1.5, None, None)),
    ("keep your distance", (None, None, GIVE_SPACE, None, None)),
    ("stay close", (None, None, CLOSE, None, None)),
    ("you can get close to people", (None, None, CLOSE, None, None)),
    ("don't get too close to people", (None, None, GIVE_SPACE, None, None)),
    ("walk slowly", (None, None, None, None, SLOW)),
    ("slow", (None, None, None, None, SLOW)),
    ("very slowly", (None, None, None, None, 0.25)),
    ("no rush", (None, None, None, None, SLOW)),
    ("at normal speed", (None, None, None, None, 1.0)),
    ("hurry", (None, None, None, None, 1.0)),
    ("go fast", (None, None, None, None, 1.0)),
    ("at 0.6 m/s", (None, None, None, None, 0.5)),  # 0.6 / v_pref 1.2
    ("at 2.16 km/h", (None, None, None, None, 0.5)),
    ("half speed", (None, None, None, None, 0.5)),
    ("60 percent speed", (None, None, None, None, 0.6)),
    ("at 75% of full speed", (None, None, None, None, 0.75)),
    ("pass on the right", (None, None, None, 1, None)),
    ("keep right", (None, None, None, 1, None)),
    ("pass people on their left-hand side", (None, None, None, -1, None)),
    ("either side is fine", (None, None, None, 0, None)),
    ("go to the door and the door", (DOOR, "door", None, None, None)),
    ("pass on the right and keep right", (None, None, None, 1, None)),
    ("Head to the kitchen, give people space, keep left and walk slowly.", (KITCHEN, "kitchen", GIVE_SPACE, -1, SLOW)),
    ("please go to (1.5, 2) at half speed keeping 2 m from people", ((1.5, 2.0), None, 2.0, None, 0.5)),
    # how people phrase it: verb forms, polite words, relative phrasings (docs/language.md)
    ("walk slowly to the kitchen passing people on the left", (KITCHEN, "kitchen", None, -1, SLOW)),
    ("overtaking people on the right, go to the door", (DOOR, "door", None, 1, None)),
    ("could you please go to the kitchen, thanks", (KITCHEN, "kitchen", None, None, None)),
    ("give everyone lots of room", (None, None, 1.5, None, None)),
    ("not too close", (None, None, NOT_TOO_CLOSE, None, None)),
    ("not so close to the people and go to the door", (DOOR, "door", NOT_TOO_CLOSE, None, None)),
    ("go to the kitchen but not too fast", (KITCHEN, "kitchen", None, None, MODERATE)),
    ("a little slower please", (None, None, None, None, MODERATE)),
    ("a bit faster", (None, None, None, None, 1.0)),
    ("walk to the door passing people on the left and keep half a metre from them", (DOOR, "door", 0.5, -1, None)),
]

# text -> (substrings of the message, understood, not_understood)
REJECTED = [
    ("go to the moon", ["unknown place 'moon'", "known places: charging station, door, exit"], {}, ["moon"]),
    ("go to the moon slowly", ["unknown place 'moon'"], {"speed_fraction": SLOW}, ["moon"]),
    ("go to the door then the kitchen", ["ambiguous", "2 different goals"], {}, ["to the door", "then the kitchen"]),
    ("go to the door at (3, 2)", ["ambiguous", "goals"], {}, ["(3, 2)", "to the door"]),
    ("walk slowly and fast", ["contradictory speed_fraction", "'slowly' (0.5) vs 'fast' (1)"], {}, ["slowly", "fast"]),
    ("pass on the left or right", ["ambiguous side 'left or right'"], {}, ["left or right"]),
    ("pass on the right and on the left", ["contradictory passing_side"], {}, ["pass on the right", "on the left"]),
    ("stay close and give people space", ["contradictory social_distance"], {}, ["give people space", "stay close"]),
    ("go to the door and keep 20 m from people", ["social distance 20 m", "[0, 3] m"], {"goal": DOOR, "place": "door"},
     ["20 m from people"]),
    ("keep -1 m from people", ["social distance -1 m"], {}, ["-1 m from people"]),
    ("at 1.5 m/s", ["out of range", "v_pref 1.2 m/s"], {}, ["at 1.5 m/s"]),
    ("150 percent speed", ["out of range", "100 percent"], {}, ["150 percent speed"]),
    ("", ["empty command"], {}, []),
    ("   ", ["empty command"], {}, []),
    ("please", ["nothing understood"], {}, []),
    ("fly like a bird", ["words not understood: 'fly', 'bird'"], {}, ["fly", "bird"]),
    ("turn left at the door", ["'turn'"], {"goal": DOOR, "place": "door", "passing_side": -1}, ["turn"]),
    ("don't pass on the left", ['words not understood: "don\'t"'], {"passing_side": -1}, ["don't"]),
    ("stay close to the door", ["'close'"], {"goal": DOOR, "place": "door"}, ["close"]),
    ("keep away from the door", ["'away from'", "'door'"], {}, ["away from", "door"]),
    ("go to the door and keep 1 from people", ["'1 from people'"], {"goal": DOOR, "place": "door"}, ["1 from people"]),
]


@pytest.mark.parametrize(("text", "expected"), ACCEPTED, ids=[t for t, _ in ACCEPTED])
def test_accepted(text: str, expected: tuple) -> None:
    cmd = P.parse(text)
    goal, place, sd, side, speed = expected
    assert cmd.goal == goal and cmd.place == place and cmd.passing_side == side
    assert cmd.social_distance == (None if sd is None else pytest.approx(sd))
    assert cmd.speed_fraction == (None if speed is None else pytest.approx(speed))
    assert cmd.text == text


@pytest.mark.parametrize(("text", "parts", "understood", "missed"), REJECTED,
                         ids=[t.strip() or "<blank>" for t, *_ in REJECTED])
def test_rejected(text: str, parts: list[str], understood: dict, missed: list[str]) -> None:
    with pytest.raises(CommandError) as info:
        P.parse(text)
    err = info.value
    msg = str(err)
    for part in parts:
        assert part in msg, msg
    assert "Understood:" in msg and "Not understood:" in msg
    assert err.understood.keys() == understood.keys()
    for key, value in understood.items():
        assert err.understood[key] == pytest.approx(value), key
    assert sorted(err.not_understood) == sorted(missed)
    assert isinstance(err, ValueError)


def test_table_sizes() -> None:
    assert len(ACCEPTED) + len(REJECTED) >= 40 and len(REJECTED) >= 10


def test_to_preference_fills_defaults() -> None:
    pr = PreferenceConfig()
    assert DEFAULT_PREFERENCE == (pr.social_distance_range[0], float(pr.sides[0]), pr.speed_fraction_range[0])
    cmd = P.parse("pass on the right, walk slowly")
    assert cmd.to_preference() == [0.25, 1.0, 0.5]
    assert cmd.to_preference([1.0, 0.0, 0.9]) == [1.0, 1.0, 0.5]
    assert cmd.to_preference({"social_distance": 0.4, "passing_side": -1, "speed_fraction": 1.0}) == [0.4, 1.0, 0.5]
    assert Command.from_dict(cmd.to_dict()) == cmd
    with pytest.raises(ValueError, match="3 values"):
        cmd.to_preference([1.0])


def test_v_pref_scales_metres_per_second() -> None:
    assert RuleParser({}, v_pref=1.0).parse("at 0.6 m/s").speed_fraction == pytest.approx(0.6)
    assert RuleParser({}, v_pref=0.5).parse("at 0.5 m/s").speed_fraction == pytest.approx(1.0)
    with pytest.raises(ValueError, match="v_pref"):
        RuleParser({}, v_pref=0.0)


def test_no_places_names_coordinates() -> None:
    with pytest.raises(CommandError, match=r"known places: none \(give coordinates"):
        RuleParser({}).parse("go to the door")


def test_load_default_places() -> None:
    places = load_places(Path(__file__).resolve().parents[1] / "conf" / "language" / "places.yaml")
    assert places["door"] == places["exit"] == places["main door"]
    assert places["charging station"] == places["charger"]
    assert RuleParser(places).parse("go to the Charger").goal == places["charging station"]


def test_load_places_forms_and_errors(tmp_path: Path) -> None:
    f = tmp_path / "p.yaml"
    f.write_text("door: [1, 2]\nLab_A: {at: [3, 4], aliases: [lab]}\n")
    assert load_places(f) == {"door": (1.0, 2.0), "lab a": (3.0, 4.0), "lab": (3.0, 4.0)}
    f.write_text("places: {door: [1, 2]}\naliases: {exit: door}\n")
    assert load_places(f) == {"door": (1.0, 2.0), "exit": (1.0, 2.0)}
    f.write_text("places: {door: [1, 2]}\naliases: {exit: gate}\n")
    with pytest.raises(ValueError, match="unknown place 'gate'"):
        load_places(f)
    f.write_text("door: [1, two]\n")
    with pytest.raises(ValueError, match=r"place 'door'.*\[x, y\]"):
        load_places(f)
    with pytest.raises(FileNotFoundError, match="nope.yaml"):
        load_places(tmp_path / "nope.yaml")


def test_place_names_are_normalised_like_the_text() -> None:
    parser = RuleParser({"Zone_One": (1.0, 2.0), "lab-2": (3.0, 4.0)})
    assert parser.parse("go to zone one").place == "zone one"
    assert parser.parse("head to the LAB 2, slowly").goal == (3.0, 4.0)


def test_bounds_types_and_number_formats_are_refused_with_the_reason():
    parser = make_parser()
    with pytest.raises(CommandError, match=r"goal \(99999999, 0\) is outside the arena: coordinates must lie within "
                                           r"\+-100 m \(language.max_goal_distance\)"):
        parser.parse("go to (99999999, 0)")
    assert parser.parse("go to (100, -100)").goal == (100.0, -100.0)  # the arena's edge is inside
    with pytest.raises(CommandError, match="a command is text \\(str\\), got int 123"):
        parser.parse(123)
    with pytest.raises(CommandError, match="number '1e-300' in scientific notation; write it as a decimal"):
        parser.parse("keep 1e-300 m from people")
    with pytest.raises(CommandError, match="'2.5e1'"):
        parser.parse("go to (2.5e1, 0)")
    small = make_parser({"backend": "rules", "places": None, "v_pref": 1.0, "max_goal_distance": 5.0})
    with pytest.raises(CommandError, match=r"goal \(6, 0\) is outside the arena: coordinates must lie within \+-5 m"):
        small.parse("go to (6, 0)")
    with pytest.raises(ValueError, match="language.max_goal_distance=-1: must be a positive number"):
        make_parser({"backend": "rules", "places": None, "max_goal_distance": -1})
