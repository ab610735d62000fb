"""Object phrases: the built-in CALVIN vocabulary, whole-word longest-first matching, user vocabulary files."""

from __future__ import annotations

import json
import re

import pytest
from typer.testing import CliRunner

from oe_data.errors import ConfigError
from oe_data.sources.calvin.vocabulary import VOCABULARY as BUILTIN
from oe_data.subsets.phrases import Match, Vocabulary, load_vocabulary, merge, read_vocabulary_file


def pieces(vocab: Vocabulary, text: str) -> list:
    return [p if isinstance(p, str) else (p.object, p.text) for p in vocab.split(text)]


def test_split_keeps_text_verbatim_and_names_objects():
    v = load_vocabulary()
    assert pieces(v, "grasp the red block and put it into the drawer") == [
        "grasp the ", ("red_block", "red block"), " and put it into the ", ("drawer", "drawer")]
    assert pieces(v, "push the button to turn on the led light") == [
        "push the ", ("button", "button"), " to turn on the ", ("led", "led light")]


@pytest.mark.parametrize("text, obj, phrase", [
    ("push the sliding door to the left", "slider", "sliding door"),
    ("close the cabinet drawer", "drawer", "cabinet drawer"),
    ("lift the red block from the sliding cabinet", "slider", "sliding cabinet"),
    ("move the light switch to turn on the light bulb", "switch", "light switch"),
    ("turn on the led lamp", "led", "led lamp"),
])
def test_longest_phrase_wins(text, obj, phrase):
    found = [(m.object, m.text) for m in load_vocabulary().find(text)]
    assert (obj, phrase) in found
    # The shorter phrase inside it is not matched a second time.
    assert sum(phrase.split()[-1] in t for _, t in found) == 1


def test_whole_word_and_case_insensitive():
    v = load_vocabulary()
    assert [(m.object, m.text) for m in v.find("Take the Red Block from the DRAWER")] == [
        ("red_block", "Red Block"), ("drawer", "DRAWER")]
    assert [m.object for m in v.find("toggle the LED")] == ["led"]
    for text in ("the doors", "a ledge", "drawers", "the buttons", "switches", "redblock"):
        assert v.find(text) == [], text
    # Spacing inside a phrase may vary; the match keeps the original text.
    assert v.find("the sliding   door") == [Match("slider", 4, 18, "sliding   door")]


TASK_OBJECTS = {
    "move_slider": {"slider"}, "open_drawer": {"drawer"}, "close_drawer": {"drawer"},
    "place_in_slider": {"slider"}, "place_in_drawer": {"drawer"}, "push_into_drawer": {"drawer"},
    "turn_on_lightbulb": {"lightbulb", "switch"}, "turn_off_lightbulb": {"lightbulb", "switch"},
    "turn_on_led": {"led", "button"}, "turn_off_led": {"led", "button"},
    "stack_block": set(), "unstack_block": set(),
}


def allowed(task: str) -> tuple[set, str | None]:
    """Objects a sentence of `task` may name, and the one it must name (the block colour)."""
    m = re.match(r"(rotate|push|lift)_(red|blue|pink)_block_?(\w*)", task)
    if m:
        extra = {"slider": {"slider"}, "drawer": {"drawer"}}.get(m.group(3), set())
        return {f"{m.group(2)}_block"} | extra, f"{m.group(2)}_block"
    key = next(k for k in TASK_OBJECTS if task.startswith(k))
    return TASK_OBJECTS[key], None


def test_every_calvin_training_sentence(shared_calvin):
    """FACTS §3.1: each of the 389 sentences names only its task's objects, and names one unless it has none."""
    section = (shared_calvin / "FACTS.md").read_text().split("### 3.1")[1].split("### 3.2")[0]
    v = load_vocabulary()
    task, n = None, 0
    for line in section.splitlines():
        head = re.match(r"\*\*(\w+)\*\* \(\d+\)", line)
        if head:
            task = head.group(1)
        elif line.startswith("- ") and task:
            n += 1
            found = {m.object for m in v.find(line[2:])}
            ok, must = allowed(task)
            assert found <= ok, (task, line)
            assert bool(found) == bool(ok), (task, line)
            assert must is None or must in found, (task, line)
    assert n == 389


def test_user_file_extends_and_overrides(tmp_path):
    path = tmp_path / "vocab.json"
    path.write_text(json.dumps({"red block": ["scarlet cube"], "sliding door": "panel", "mug": ["coffee mug", "cup"],
                                "drawer": ["cabinet"]}))
    v = load_vocabulary(str(path))
    assert [(m.object, m.text) for m in v.find("put the scarlet cube on the panel")] == [
        ("red_block", "scarlet cube"), ("slider", "panel")]
    assert [m.object for m in v.find("fill the coffee mug")] == ["mug"]
    # The user's word wins: "cabinet" moves from the slider to the drawer; the built-ins stay.
    assert [m.object for m in v.find("open the cabinet")] == ["drawer"]
    assert "cabinet" not in v.phrases["slider"] and "sliding door" in v.phrases["slider"]
    assert v.objects[: len(BUILTIN)] == list(BUILTIN) and v.objects[-1] == "mug"


def test_object_name_aliases_come_from_the_source(tmp_path):
    from oe_data.sources.calvin.names import ALIASES
    from oe_data.sources.calvin.split import CalvinSplit

    path = tmp_path / "vocab.json"
    path.write_text(json.dumps({"Sliding Door": ["panel"], "block_red": "scarlet cube", "mug": ["cup"]}))
    assert CalvinSplit.vocabulary_aliases.fget(None) is ALIASES  # what the bank passes for a CALVIN source
    calvin = load_vocabulary(str(path), BUILTIN, ALIASES)
    assert [m.object for m in calvin.find("the panel, the scarlet cube, the cup")] == ["slider", "red_block", "mug"]
    assert calvin.phrases == load_vocabulary(str(path)).phrases  # the default is CALVIN's vocabulary and aliases
    # A source without aliases: the names stay the user's own (lower case, spaces as underscores).
    plain = load_vocabulary(str(path), {"bowl": ("bowl",)})
    assert plain.objects == ["bowl", "sliding_door", "block_red", "mug"]


def test_merge_without_extra_is_builtin():
    assert merge(BUILTIN, {}) == BUILTIN


@pytest.mark.parametrize("content, problem", [
    ("{not json", "not valid JSON"),
    ("[1, 2]", "must hold a JSON object"),
    ('{"red_block": [3]}', "list of non-empty strings"),
    ('{"red_block": ["x"], "blue_block": ["x"]}', "given for both"),
    ('{"bad/name": ["x"]}', "object name"),
])
def test_bad_user_file_is_a_config_error_naming_the_file(tmp_path, content, problem):
    path = tmp_path / "vocab.json"
    path.write_text(content)
    with pytest.raises(ConfigError) as err:
        read_vocabulary_file(path)
    assert problem in err.value.line() and str(path) in err.value.line() and "\n" not in err.value.line()


def test_missing_user_file(tmp_path):
    with pytest.raises(ConfigError, match="missing"):
        load_vocabulary(str(tmp_path / "nope.json"))


def test_cli_bad_vocabulary_exits_2(tmp_path):
    from cli.data import app
    from tests.factories import make_split

    src = make_split(tmp_path / "src", episodes=((0, 59),), window=20, step=20)
    bad = tmp_path / "vocab.json"
    bad.write_text('{"red_block": ["x",]}')
    result = CliRunner().invoke(app, ["convert", str(src), "--out", str(tmp_path / "out"), "--subsets", "lang,vos",
                                      "--vocabulary", str(bad)])
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and str(bad) in lines[0] and "not valid JSON" in lines[0]
