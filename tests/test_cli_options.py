"""CLI options derived from the config dataclasses: one default, one help text, every field on the command line."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from types import SimpleNamespace

import pytest
import typer
from typer.testing import CliRunner

from cli.bench import app as bench_app
from cli.data import app as data_app
from cli.options import Opt, Values, field_help, from_dataclasses
from cli.train import train_app
from oe_bench.build_config import BuildConfig
from oe_bench.evaluate.runner import EvalConfig
from oe_bench.evaluate.runner import RunOptions as EvalRunOptions
from oe_data.config import SUBSETS, ConvertConfig
from oe_data.convert import RunOptions
from oe_train.config import TrainConfig

# types / deprecated_types: the hidden, deprecated name --types of --subsets
CLI_ONLY = {"convert": {"src", "out", "debug"}, "train": {"debug"},
            "build": {"src", "out", "workers", "overwrite", "debug", "types"}, "eval": {"debug", "deprecated_types"}}
HIDDEN = {"run"}  # EvalConfig.run: its RunOptions fields are options of their own


def command(app: typer.Typer, name: str | None):
    """The click command Typer builds now (it reads the dataclasses afresh each time)."""
    built = typer.main.get_command(app)
    return built.commands[name] if name else built


def help_of(app, *args: str) -> str:
    result = CliRunner().invoke(app, [*args, "--help"], env={"COLUMNS": "250"})
    assert result.exit_code == 0, result.output
    return result.output


@pytest.mark.parametrize("app, name, classes", [(data_app, "convert", (ConvertConfig, RunOptions)),
                                                 (train_app, None, (TrainConfig,)),
                                                 (bench_app, "build", (BuildConfig,)),
                                                 (bench_app, "eval", (EvalConfig, EvalRunOptions))])
def test_every_field_is_an_option_and_every_option_a_field(app, name, classes):
    params = {p.name: p for p in command(app, name).params}
    names = {f.name for cls in classes for f in fields(cls)} - HIDDEN
    assert set(params) == names | CLI_ONLY[name or "train"]
    for cls in classes:
        helps = field_help(cls)
        for f in fields(cls):
            if f.name in HIDDEN:
                continue
            assert len(helps[f.name]) > 10, f"{cls.__name__}.{f.name} has no help comment"
            assert helps[f.name].split()[0].lower() in (params[f.name].help or "").lower()


def test_a_changed_dataclass_default_changes_the_cli_default(monkeypatch):
    convert_fields, train_fields = ConvertConfig.__dataclass_fields__, TrainConfig.__dataclass_fields__
    monkeypatch.setattr(convert_fields["seed"], "default", 7)
    monkeypatch.setattr(convert_fields["fractions"], "default_factory", lambda: {s: 0.25 for s in SUBSETS})
    monkeypatch.setattr(convert_fields["subsets"], "default", ("vgr", "lang"))
    monkeypatch.setattr(RunOptions.__dataclass_fields__["workers"], "default", 3)
    monkeypatch.setattr(train_fields["batch_size"], "default", 5)
    text = help_of(data_app, "convert")
    assert "[default: 7]" in text and "0.25 each" in text and "(vgr,lang)" in text and "[default: 3]" in text
    assert "[default: 5]" in help_of(train_app)

    seen = {}
    monkeypatch.setattr("oe_data.convert.convert", lambda src, out, config, run, update: seen.update(c=config, r=run) or {})
    result = CliRunner().invoke(data_app, ["convert", "src", "--out", "out"])
    assert result.exit_code == 0, result.output
    assert seen["c"].seed == 7 and seen["c"].fractions == {s: 0.25 for s in SUBSETS} and seen["r"].workers == 3
    assert seen["c"].subsets == ("lang", "vgr")  # canonical order, as the config keeps it

    monkeypatch.setattr("oe_train.loop.train", lambda cfg, hook: seen.update(t=cfg) or SimpleNamespace(
        notes=[], losses=[], step=0, run=Path(cfg.out), eval=None))
    result = CliRunner().invoke(train_app, ["shards", "--out", "run"])
    assert result.exit_code == 0, result.output
    assert seen["t"].batch_size == 5 and seen["t"].shards == "shards" and seen["t"].grounding_json == []


def test_parsed_options_keep_their_syntax(monkeypatch, tmp_path):
    seen = {}
    monkeypatch.setattr("oe_data.convert.convert", lambda src, out, config, run, update: seen.update(c=config) or {})

    def run(*args: str) -> ConvertConfig:
        result = CliRunner().invoke(data_app, ["convert", "src", "-o", "out", *args])
        assert result.exit_code == 0, result.output
        return seen["c"]

    assert run("--fraction", "0.3").fractions == {s: 0.3 for s in SUBSETS}
    assert run("--fraction", "lang=0.1,vgr=0.9").fractions == {**{s: 0.4 for s in SUBSETS}, "lang": 0.1, "vgr": 0.9}
    config = run("--subsets", "vgr, vos", "--vocabulary", str(tmp_path / "v.json"), "--format", "both")
    assert config.subsets == ("vos", "vgr") and config.vocabulary == str(tmp_path / "v.json")
    assert config.formats == ("arrow", "mcap")
    result = CliRunner().invoke(data_app, ["convert", "src", "-o", "out", "--fraction", "lang=x"])
    assert result.exit_code == 2 and result.output.strip() == "error: --fraction: 'lang=x' is not NAME=NUMBER"

    monkeypatch.setattr("oe_train.loop.train", lambda cfg, hook: seen.update(t=cfg) or SimpleNamespace(
        notes=[], losses=[], step=0, run=Path(cfg.out), eval=None))
    result = CliRunner().invoke(train_app, ["s", "-o", "r", "--grounding-json", "a.json", "--grounding-json", "b.json",
                                            "--init", "prev", "--lr", "0.5", "--no-resume"])
    assert result.exit_code == 0, result.output
    cfg = seen["t"]
    assert cfg.grounding_json == ["a.json", "b.json"] and cfg.init == "prev" and cfg.lr == 0.5 and cfg.out == "r"


def test_help_comes_from_the_field_comments_with_brackets_kept():
    @dataclass
    class Example:
        """Not a field's help."""

        # Above, on
        # two lines [with brackets].
        first_value: int = 1
        second: str = "x"  # beside
        third: list[str] = field(default_factory=list)
        # about what follows, after a blank line

        fourth: bool = False

    assert field_help(Example) == {"first_value": "Above, on two lines [with brackets].", "second": "beside",
                                   "third": "", "fourth": ""}
    app = typer.Typer(add_completion=False)

    @app.command()
    @from_dataclasses(Example, options={"third": Opt(hidden=True), "second": Opt(flags=("--second", "-s"),
                                                                                note="See first_value.")})
    def show(values: Values = None) -> None:
        typer.echo(repr(values.build(Example)))

    text = help_of(app)
    assert "Above, on two lines [with brackets]." in text and "Beside. See --first-value." in text
    assert "--third" not in text
    result = CliRunner().invoke(app, ["-s", "y", "--first-value", "4"])
    assert result.output.strip() == "test_help_comes_from_the_field_comments_with_brackets_kept.<locals>.Example(" \
                                    "first_value=4, second='y', third=[], fourth=False)"


def test_an_option_for_no_field_is_refused():
    with pytest.raises(TypeError, match="nothing"):
        from_dataclasses(RunOptions, options={"nothing": Opt()})(lambda values: None)


def fake_build(seen: dict):
    """build_suite that records what the CLI passed and returns an empty suite's manifest."""

    def build(src, out, config, update, overwrite, workers):
        seen.update(c=config, w=workers, o=overwrite)
        return {"level": config.level, "counts": {}, "assets": {"demos": {}, "objects": {}}, "fallbacks": []}

    return build


def test_bench_defaults_follow_the_dataclasses(monkeypatch, tmp_path):
    build_fields, eval_fields = BuildConfig.__dataclass_fields__, EvalConfig.__dataclass_fields__
    monkeypatch.setattr(build_fields["num_sequences"], "default", 12)
    monkeypatch.setattr(build_fields["subsets"], "default", ("vgr", "lang"))
    monkeypatch.setattr(build_fields["jpeg_quality"], "default", 80)
    monkeypatch.setattr(eval_fields["max_steps"], "default", 99)
    monkeypatch.setattr(EvalRunOptions.__dataclass_fields__["videos"], "default", 2)
    text = help_of(bench_app, "build")
    assert "[default: 12]" in text and "(vgr,lang)" in text and "[default: 80]" in text
    text = help_of(bench_app, "eval")
    assert "[default: 99]" in text and "[default: 2]" in text

    seen = {}
    monkeypatch.setattr("oe_bench.build.build_suite", fake_build(seen))
    result = CliRunner().invoke(bench_app, ["build", "src", "--out", "suite"])
    assert result.exit_code == 0, result.output
    assert seen["c"].num_sequences == 12 and seen["c"].jpeg_quality == 80 and seen["c"].level == "base"
    assert seen["c"].subsets == ("lang", "vgr") and seen["w"] == 1 and seen["o"] is False  # canonical type order

    def evaluate(config, progress):
        seen["e"] = config
        Path(config.out).mkdir()
        (Path(config.out) / "results.md").write_text("report\n")
        return {}

    monkeypatch.setattr("oe_bench.evaluate.runner.evaluate", evaluate)
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(bench_app, ["eval", "suite", "--policy", "replay", "-o", "r"])
    assert result.exit_code == 0, result.output
    assert result.output.startswith("report\n")
    e = seen["e"]
    assert e.max_steps == 99 and e.run.videos == 2 and e.run.workers == 1 and e.subsets is None and e.out == "r"


def test_bench_options_keep_their_syntax(monkeypatch, tmp_path):
    seen = {}
    monkeypatch.setattr("oe_bench.build.build_suite", fake_build(seen))
    result = CliRunner().invoke(bench_app, ["build", "src", "-o", "suite", "--level", "hard", "--subsets", "vdl, oif",
                                            "--object-images", str(tmp_path / "objects"), "--disjoint", "--seed", "3",
                                            "--allow-fallback", "--image-codec", "png", "--workers", "2", "--overwrite"])
    assert result.exit_code == 0, result.output
    c = seen["c"]
    assert c.subsets == ("oif", "vdl") and c.object_images == str(tmp_path / "objects") and c.level == "hard"
    assert c.disjoint and c.allow_fallback and c.seed == 3 and c.image_codec == "png"
    assert seen["w"] == 2 and seen["o"] is True
    result = CliRunner().invoke(bench_app, ["build", "src", "-o", "suite", "--subsets", "lang,nope"])
    assert result.exit_code == 2 and "unknown subset(s) nope" in result.output
    assert CliRunner().invoke(bench_app, ["build", "src", "-o", "suite", "--subsets", ""]).exit_code == 2
    # --types: the deprecated, hidden name of --subsets
    result = CliRunner().invoke(bench_app, ["build", "src", "-o", "suite", "--types", "vgr,lang"])
    assert result.exit_code == 0, result.output
    assert seen["c"].subsets == ("lang", "vgr") and "--types" not in help_of(bench_app, "build")

    monkeypatch.setattr("oe_bench.evaluate.runner.evaluate", lambda config, progress: seen.update(e=config) or {})
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "results.md").write_text("")
    result = CliRunner().invoke(bench_app, [
        "eval", str(tmp_path / "suite"), "--policy", "http://h:1", "-o", str(tmp_path / "r"), "--subsets", "vgr,lang",
        "--sequences", "0:5", "--render-every-step", "--no-serve-policy", "--dataset", str(tmp_path / "calvin"),
        "--executor", "ray", "--ray-address", "h:2", "--workers", "3", "--resume", "--video-format", "gif"])
    assert result.exit_code == 0, result.output
    e = seen["e"]
    assert e.suite == str(tmp_path / "suite") and e.policy == "http://h:1" and e.subsets == ("vgr", "lang")
    assert e.sequences == "0:5" and e.render_every_step and e.dataset == str(tmp_path / "calvin")
    assert e.run == EvalRunOptions(workers=3, executor="ray", ray_address="h:2", resume=True, video_format="gif",
                                   serve_policy=False)
    result = CliRunner().invoke(bench_app, ["eval", "s", "--policy", "replay", "-o", "r", "--max-steps", "0"])
    assert result.exit_code == 2 and result.output.strip() == "error: --max-steps must be at least 1, got 0"
    # --types with --subsets is one line in every command that still takes it
    both, said = ["--subsets", "lang", "--types", "vgr"], "error: give --subsets only (--types is its deprecated name)"
    for args in (["build", "src", "-o", "suite"], ["eval", "s", "--policy", "replay", "-o", "r"],
                 ["show", "s", "-n", "0", "-o", "x.png"]):
        result = CliRunner().invoke(bench_app, [*args, *both])
        assert result.exit_code == 2 and result.output.strip() == said, (args, result.output)
