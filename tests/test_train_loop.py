"""The loop on the fixture shards with the tiny model: overfitting, bit-for-bit resume, stages, CLI errors, plot."""

from __future__ import annotations

import json
import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import shutil

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from oe_train import checkpoint
from oe_train.config import TrainConfig
from oe_train.loop import train

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def shards(fixture_shards):
    return fixture_shards


def cfg(shards_path, out, **kw) -> TrainConfig:
    base = dict(shards=str(shards_path), out=str(out), max_steps=4, batch_size=2, num_workers=0, lr=1e-3,
                warmup_steps=1, log_every=1, save_every=1000, eval_items=2)
    return TrainConfig(**{**base, **kw})


def test_overfit_a_handful_of_samples(shards, tmp_path):
    from oe_train.evaluate import evaluate_run

    train_set = shards / "training"
    subsets = json.loads((train_set / "manifest.json").read_text())["shards"]["samples"]
    n_subsets = sum(1 for parts in subsets.values() if parts)
    result = train(cfg(train_set, tmp_path / "run", max_steps=150, batch_size=n_subsets, lr=3e-3, warmup_steps=10,
                       overfit=1))
    losses = result.losses
    assert len(losses) == 150
    assert np.mean(losses[-10:]) < 0.05 * np.mean(losses[:5])  # loss falls clearly
    assert set(result.subset_draws) == {s for s, parts in subsets.items() if parts}  # every subset contributes
    report = evaluate_run(tmp_path / "run", train_set, per_subset=1)
    assert report["overall"]["items"] == n_subsets
    assert report["overall"]["action_token_acc"] > 0.95
    assert report["overall"]["gripper_acc"] == 1.0
    for subset in report["subsets"].values():
        assert subset["action_token_acc"] > 0.9
    # A trained model is reported beside the baselines, overall and for every subset, and beats them here.
    for r in (report["overall"], *report["subsets"].values()):
        assert set(r["baselines"]) == {"majority_bin", "median", "constant_gripper"}
        assert r["action_token_acc"] > r["best_baseline"]["action_token_acc"]
    assert report["overall"]["beats_baseline"] is True


def test_resume_is_bit_for_bit(shards, tmp_path):
    train_set = shards / "training"
    full = train(cfg(train_set, tmp_path / "a", max_steps=6, save_every=3))
    # A run killed after its step-3 checkpoint: same directory, newest checkpoint and later metric lines gone.
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    shutil.rmtree(checkpoint.checkpoint_dir(tmp_path / "b", 6))
    with open(tmp_path / "b" / checkpoint.METRICS, "a") as f:
        f.write('{"step": 7, "split": "tr')  # killed while writing a line
    resumed = train(cfg(train_set, tmp_path / "b", max_steps=6, save_every=3, resume=True))
    assert resumed.losses == full.losses[3:]  # exactly equal floats
    a = checkpoint.read_metrics(tmp_path / "a")
    b = checkpoint.read_metrics(tmp_path / "b")
    assert [r["loss"] for r in a] == [r["loss"] for r in b] and [r["step"] for r in b] == [1, 2, 3, 4, 5, 6]
    from safetensors.torch import load_file

    wa = load_file(checkpoint.checkpoint_dir(tmp_path / "a", 6) / "model.safetensors")
    wb = load_file(checkpoint.checkpoint_dir(tmp_path / "b", 6) / "model.safetensors")
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)
    # Same seed, fresh run => the same losses again; another seed => different data order and losses.
    again = train(cfg(train_set, tmp_path / "c", max_steps=3))
    other = train(cfg(train_set, tmp_path / "d", max_steps=3, seed=1))
    assert again.losses == full.losses[:3] and other.losses != full.losses[:3]


def test_a_torn_metrics_line_is_a_one_line_error(tmp_path):
    from oe_data.errors import ConfigError

    (tmp_path / checkpoint.METRICS).write_text('{"step": 1, "loss": 2.0}\n{"step": 2, "lo')
    with pytest.raises(ConfigError, match=r"metrics.jsonl \[2\]: line is not JSON"):
        checkpoint.read_metrics(tmp_path)
    checkpoint.truncate_metrics(tmp_path, 5)  # what --resume does: the torn line goes, the rest stays
    assert checkpoint.read_metrics(tmp_path) == [{"step": 1, "loss": 2.0}]


def test_root_trains_on_training_and_reports_validation(shards, tmp_path):
    run = tmp_path / "r"
    result = train(cfg(shards, run, max_steps=2, grad_accum=2))
    report = json.loads((run / checkpoint.EVAL_JSON).read_text())
    assert report == result.eval
    assert report["shards"].endswith("validation")
    val_subsets = json.loads((shards / "validation" / "manifest.json").read_text())["counts"]["samples"]
    assert set(report["subsets"]) == {s for s, n in val_subsets.items() if n}
    for r in report["subsets"].values():
        assert r["items"] == 2 and 0 <= r["action_token_acc"] <= 1 and len(r["l1_per_dim"]) == 7
    import oe_data.shards

    val = oe_data.shards.open(shards / "validation")
    val_tasks = {val.sample("lang", i).task for i in range(val.num_samples("lang"))}
    assert report["tasks"]["lang"] and set(report["tasks"]["lang"]) <= val_tasks  # tasks of the validation split
    lines = checkpoint.read_metrics(run)
    assert lines[-1]["split"] == "validation" and lines[-1]["step"] == 2
    ckpt = checkpoint.latest(run)
    assert ckpt.name == "step-0000002"
    state = checkpoint.read_state(ckpt)
    assert state["fingerprint"] == json.loads((run / checkpoint.RUN_JSON).read_text())["fingerprint"]
    for name in ("model.safetensors", "config.json", "tokenizer.json", checkpoint.ACTION_TOKENIZER):
        assert (ckpt / name).is_file()


def test_grounding_stage_then_instruct_from_it(shards, tmp_path):
    from PIL import Image

    from oe_train import model as models

    Image.fromarray(np.full((32, 32, 3), 200, np.uint8)).save(tmp_path / "a.png")
    (tmp_path / "mg.json").write_text(json.dumps([{"id": "x", "images": ["a.png", "a.png"], "conversations": [
        {"from": "human", "value": "<image> find it in <image>"},
        {"from": "gpt", "value": "<|box_start|>(0,0),(500,500)<|box_end|>"}]}]))
    stage1 = train(cfg(shards / "training", tmp_path / "s1", stage="grounding", max_steps=3,
                       grounding_json=[str(tmp_path / "mg.json")]))
    assert "mgrounding0" in stage1.subset_draws
    ckpt1 = checkpoint.latest(tmp_path / "s1")
    assert not (ckpt1 / checkpoint.ACTION_TOKENIZER).exists()  # stage 1 predicts text (boxes), not actions
    stage2 = train(cfg(shards / "training", tmp_path / "s2", init=str(tmp_path / "s1"), max_steps=1, lr=1e-9))
    assert len(stage2.losses) == 1
    w1, w2, fresh = (m.model.get_input_embeddings().weight.detach() for m in (
        models.load(str(ckpt1)), models.load(str(checkpoint.latest(tmp_path / "s2"))), models.load("tiny")))
    assert torch.allclose(w2, w1, atol=1e-5) and not torch.allclose(w2, fresh, atol=1e-3)


def test_grounding_without_data_is_a_one_line_error(tmp_path, shards, monkeypatch):
    from oe_data.errors import ConfigError
    from oe_train.grounding import BankGroundingExamples

    # The shard set has an object bank, but bank-made items are used only when asked for (the paper: MGrounding).
    with pytest.raises(ConfigError, match="stage grounding has no data") as err:
        train(cfg(shards / "training", tmp_path / "g", stage="grounding"))
    assert "\n" not in str(err.value) and "--bank-grounding" in str(err.value)
    monkeypatch.setattr(BankGroundingExamples, "__len__", lambda self: 0)  # a shard set without an object bank
    with pytest.raises(ConfigError, match="stage grounding has no data"):
        train(cfg(shards / "training", tmp_path / "g", stage="grounding", bank_grounding=True))
    assert not (tmp_path / "g").exists()


def test_bank_grounding_on_request(tmp_path, shards):
    result = train(cfg(shards / "training", tmp_path / "b", stage="grounding", bank_grounding=True, max_steps=2))
    assert set(result.subset_draws) == {"bank"} and len(result.losses) == 2


# -- CLI ----------------------------------------------------------------------------------------


def run_cli(*args):
    from cli.train import tools_app, train_app

    app = tools_app if args and args[0] in ("plot", "eval") else train_app
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.mark.parametrize("case", ["no-manifest", "exists", "unknown-subset", "missing-model", "resume-nothing"])
def test_cli_bad_input_one_line_errors(case, shards, tmp_path):
    train_set = shards / "training"
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "x").write_text("")
    args, expect = {
        "no-manifest": ([train_set / "frames", "--out", tmp_path / "r"], "has no manifest.json"),
        "exists": ([train_set, "--out", tmp_path / "taken"], "run directory exists; pass --resume"),
        "unknown-subset": ([train_set, "--out", tmp_path / "r", "--subsets", "lang=1,nope=2"], "unknown subset 'nope'"),
        "missing-model": ([train_set, "--out", tmp_path / "r", "--model", tmp_path / "no-model"], "path does not exist"),
        "resume-nothing": ([train_set, "--out", tmp_path / "r", "--resume"], "not a run directory"),
    }[case]
    result = run_cli(*args, "--num-workers", "0")
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expect in lines[0]
    assert "Traceback" not in result.output
    assert not (tmp_path / "r").exists()  # nothing is created for a run that cannot start


def test_cli_train_eval_plot(shards, tmp_path):
    from PIL import Image

    run = tmp_path / "run"
    result = run_cli(shards, "--out", run, "--max-steps", "3", "--batch-size", "2", "--num-workers", "0",
                     "--log-every", "1", "--eval-items", "1", "--subsets", "lang=1,vdl=1")
    assert result.exit_code == 0, result.output
    assert "step 3" in result.stdout and "validation" in result.stdout
    ev = run_cli("eval", run, shards, "--items", "1", "--out", tmp_path / "e.json")
    assert ev.exit_code == 0, ev.output
    report = json.loads((tmp_path / "e.json").read_text())
    assert set(report["subsets"]) == {"lang", "vdl"} and report["step"] == 3 and report["teacher_forced"]
    pl = run_cli("plot", run)
    assert pl.exit_code == 0, pl.output
    png = np.asarray(Image.open(run / checkpoint.PLOT).convert("RGB")).astype(int)
    blue = np.abs(png - [31, 119, 180]).sum(-1) < 30  # matplotlib's tab:blue train-loss line
    assert blue.sum() > 50
    gray = np.abs(png[:, png.shape[1] // 2:] - [127, 127, 127]).sum(-1) < 20  # the best baseline's accuracy line
    assert gray.sum() > 50
    from oe_train.plot import figure

    fig = figure(run)
    fig.canvas.draw()
    ticks = [t.get_text() for ax in fig.axes for t in ax.get_yticklabels() + ax.get_yticklabels(minor=True)]
    assert ticks and all("10^" not in t and "×" not in t and "mathdefault" not in t for t in ticks)
    assert any(t and float(t) > 1 for t in ticks[:len(fig.axes[0].get_yticklabels())])  # plain numbers, e.g. "6"
    assert run_cli("plot", tmp_path / "none").exit_code == 2


def test_defaults_per_model_family(shards, tmp_path):
    import math

    from oe_train.config import FAMILY_DEFAULTS
    from oe_train.data import ShardExamples
    from oe_train.action_tokenizer import ActionTokenizer

    items = sum(ShardExamples(shards / "training", None, ActionTokenizer.unit(list(range(256)))).counts().values())
    run = tmp_path / "d"
    # Nothing but --epochs: lr and warm-up come from the from-scratch family, the steps from the epochs.
    result = train(TrainConfig(shards=str(shards / "training"), out=str(run), epochs=5 / items, batch_size=2,
                               num_workers=0, eval_items=0))
    saved = json.loads((run / checkpoint.RUN_JSON).read_text())
    assert saved["config"]["lr"] == FAMILY_DEFAULTS["scratch"].lr == 3e-3
    assert saved["config"]["warmup_steps"] == 10 and saved["config"]["max_steps"] == 3 == result.step
    assert saved["defaults"]["family"] == "scratch" and saved["defaults"]["epochs"] == 5 / items
    assert saved["defaults"]["from_family"] == ["lr", "warmup_steps"]
    # Fine-tuning a pretrained model: the paper's recipe (lr 2e-5, 3 % warm-up, one epoch).
    tuned = TrainConfig(shards="s", out="o", model="llava-hf/llava-interleave-qwen-0.5b-hf").resolved(1000, 8)
    assert (tuned.family, tuned.lr, tuned.max_steps, tuned.warmup_steps) == ("finetune", 2e-5, 125, 4)
    assert TrainConfig(shards="s", out="o", init="run").resolved(1000, 8).lr == 2e-5  # --init: fine-tuning too
    # ... unless the run it starts from trained the tiny model from scratch (the CPU two-stage recipe).
    assert TrainConfig(shards="s", out="o", init=str(run)).family == "scratch"
    assert TrainConfig(shards="s", out="o", init=str(checkpoint.latest(run))).family == "scratch"
    plain = TrainConfig(shards="s", out="o").resolved(1000, 8)
    assert (plain.max_steps, plain.lr) == (300, 3e-3)
    result = run_cli(shards, "--out", tmp_path / "x", "--epochs", "1", "--max-steps", "3")
    assert result.exit_code == 2 and "give --max-steps or --epochs, not both" in result.stderr
    assert not (tmp_path / "x").exists()


def test_eval_says_an_untrained_model_does_not_beat_the_baselines(shards, tmp_path):
    import oe_data.shards
    from oe_train.baselines import BASELINES_JSON
    from oe_train.evaluate import evaluate_run

    run = tmp_path / "u"
    train(cfg(shards, run, max_steps=1, lr=1e-9, warmup_steps=0, eval_items=0))  # practically untrained
    result = run_cli("eval", run, shards, "--items", "6", "--out", tmp_path / "e.json")
    assert result.exit_code == 0, result.output
    assert "does NOT beat the baselines" in result.stdout and "baseline majority_bin" in result.stdout
    report = json.loads((tmp_path / "e.json").read_text())
    assert report["overall"]["beats_baseline"] is False
    assert report["baselines_fitted_on"].endswith("training")
    for subset, r in report["subsets"].items():
        assert r["beats_baseline"] is False and f"  {subset} (" in result.stdout
    # The baselines come from the training actions: the constant gripper is the training windows' commonest state.
    base = json.loads((checkpoint.latest(run) / BASELINES_JSON).read_text())
    ds = oe_data.shards.open(shards / "training")
    grip = np.concatenate([ds.vectors("rel_actions", s.start_frame, s.end_frame)[:, 6]
                           for sub in base["subsets"] for s in ds.iter_samples(sub)])
    assert np.sign(base["actions"]["constant_gripper"][6]) == (1 if (grip > 0).mean() > 0.5 else -1)
    assert base["items"] == len(grip)
    # The majority baseline's token accuracy is what its constant tokens score on the evaluated items.
    from oe_train.data import ShardExamples
    from oe_train.evaluate import held_out_examples
    from oe_train.policy import OEVLAPolicy

    policy = OEVLAPolicy.load(checkpoint.latest(run))
    tok = policy.action_tokenizer
    const = tok.encode(np.asarray(base["actions"]["majority_bin"])[None])[0]
    hits = total = 0
    val = ShardExamples(shards / "validation", list(report["subsets"]), tok, policy.options)
    for ex in held_out_examples(val, 6):
        real = ex.meta["action_mask"]
        hits += int((tok.encode(ex.meta["actions"])[real] == const).sum())
        total += int(real.sum()) * tok.dim
    assert report["overall"]["baselines"]["majority_bin"]["action_token_acc"] == pytest.approx(hits / total)
    # Progress: evaluate_run reports (done, total) per batch, ending at the total.
    ticks = []
    evaluate_run(run, shards, per_subset=2, batch_size=4, progress=lambda d, t: ticks.append((d, t)))
    assert ticks[-1][0] == ticks[-1][1] == 2 * len(report["subsets"]) and len(ticks) > 1


def test_cli_dispatch_and_help(capsys):
    from cli.train import main

    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "--resume" in out and "oe-train plot RUN" in out and "accelerate launch" in out
    with pytest.raises(SystemExit) as exit_:
        main(["eval", "--help"])
    assert exit_.value.code == 0 and "SHARDS" in capsys.readouterr().out.upper()


@pytest.mark.slow
def test_defaults_learn_on_held_out_real_simulator_data(sim_mini, tmp_path):
    """The issue's bar: `oe-train SHARDS --out RUN --max-steps 150`, nothing else, on converted held-out data
    (calvin_sim_mini/validation, scene D): mean of the last three logged losses < 0.6 x the first three.
    Measured: 5.03 -> 2.16 (0.43); about 1-5 minutes of a shared 2-core CPU."""
    from cli.data import app as data_app

    shards = tmp_path / "val"
    conv = CliRunner().invoke(data_app, ["convert", str(sim_mini / "validation"), "--out", str(shards)])
    assert conv.exit_code == 0, conv.output
    result = run_cli(shards, "--out", tmp_path / "run", "--max-steps", "150")
    assert result.exit_code == 0, result.output
    losses = [r["loss"] for r in checkpoint.read_metrics(tmp_path / "run") if r["split"] == "train"]
    assert len(losses) == 15
    assert np.mean(losses[-3:]) < 0.6 * np.mean(losses[:3])
