"""Model construction: the transformers LLaVA-interleave model and its processor, pretrained or tiny."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from oe_data.errors import ConfigError
from oe_data.hub import check_hub_model
from oe_train.action_tokenizer import N_BINS, least_used_ids

TINY = "tiny"
PRETRAINED_DEFAULT = "llava-hf/llava-interleave-qwen-0.5b-hf"  # 7B sibling: llava-hf/llava-interleave-qwen-7b-hf
ACTION_TOKEN = "<act_{:03d}>"


@dataclass
class Loaded:
    """A model with the processor that feeds it (image processor + tokenizer)."""

    model: "LlavaForConditionalGeneration"  # noqa: F821
    processor: "LlavaProcessor"  # noqa: F821

    @property
    def tokenizer(self):
        return self.processor.tokenizer


def load(spec: str, *, seed: int = 0, dtype: str | None = None) -> Loaded:
    """`tiny`, a local directory (a checkpoint or a downloaded model) or a hub id (`org/name`)."""
    from transformers.utils import logging as hf_logging

    hf_logging.disable_progress_bar()
    if spec == TINY:
        return _tiny(seed)
    path = Path(spec).expanduser()
    if path.exists():
        if not (path / "config.json").is_file():
            raise ConfigError(f"--model {spec}: not a model directory (no config.json)")
        return _pretrained(str(path), dtype)
    if _looks_local(spec):
        raise ConfigError(f"--model {spec}: path does not exist")
    check_hub_model(spec, "--model")  # in seconds, where transformers would retry for minutes offline
    return _pretrained(spec, dtype)


def _looks_local(spec: str) -> bool:
    # A hub id is exactly `org/name`; anything else that names no existing path is a missing local path.
    return spec.startswith(("/", ".", "~")) or spec.count("/") != 1 or "\\" in spec


def _tiny(seed: int) -> Loaded:
    import torch
    from transformers import LlavaForConditionalGeneration

    import oe_train.tiny as tiny

    tokenizer = tiny.build_tokenizer()
    config = tiny.build_config(tokenizer)
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        model = LlavaForConditionalGeneration(config)
    return Loaded(model, tiny.build_processor(tokenizer))


def _pretrained(name: str, dtype: str | None) -> Loaded:
    import torch
    from transformers import AutoProcessor, LlavaForConditionalGeneration

    kwargs = {"dtype": getattr(torch, dtype)} if dtype else {}
    try:
        processor = AutoProcessor.from_pretrained(name)
        model = LlavaForConditionalGeneration.from_pretrained(name, **kwargs)
    except (OSError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"--model {name}: cannot load ({first})") from None
    if getattr(processor, "image_token_id", None) != model.config.image_token_id:
        raise ConfigError(f"processor image token {processor.image_token_id} != model's {model.config.image_token_id}",
                          name)
    return Loaded(model, processor)


def action_token_ids(loaded: Loaded, mode: str = "least-used") -> list[int]:
    """The 256 ids the action bins map onto: the vocabulary's least-used ids, or newly added tokens."""
    tok = loaded.tokenizer
    if mode == "least-used":
        special = set(tok.all_special_ids) | set(tok.added_tokens_decoder)
        ids = least_used_ids(tok.vocab_size, sorted(special), N_BINS)
        if max(ids) >= loaded.model.get_input_embeddings().num_embeddings:
            raise ConfigError("vocabulary is larger than the model's embedding table")
        return ids
    if mode == "added":
        names = [ACTION_TOKEN.format(i) for i in range(N_BINS)]
        missing = [n for n in names if n not in tok.get_vocab()]
        if missing:
            tok.add_tokens(missing, special_tokens=True)
        ids = tok.convert_tokens_to_ids(names)
        if max(ids) >= loaded.model.get_input_embeddings().num_embeddings:
            loaded.model.resize_token_embeddings(len(tok))
        return list(ids)
    raise ConfigError(f"unknown action-token mode '{mode}'; choose least-used or added")


def save(loaded: Loaded, path: Path) -> None:
    """config.json + model.safetensors + processor/tokenizer files, loadable by `load(path)`."""
    loaded.model.save_pretrained(path, safe_serialization=True)
    loaded.processor.save_pretrained(path)
