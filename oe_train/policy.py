"""Inference: OEVLAPolicy.load(run).act(observation, instruction) -> (chunk, action_dim) actions from action tokens."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence, Union

import numpy as np

from oe_data.errors import ConfigError
import oe_train.checkpoint as checkpoint
import oe_train.model as models
from oe_train.action_tokenizer import ActionTokenizer
from oe_train.data import SampleOptions, observation_images
from oe_train.prompt import Encoder, PromptFormat, instruction_prompt

Segment = Union[str, np.ndarray, bytes]  # text, an (H, W, 3) uint8 image, or encoded image bytes


class _OnlyActionTokens:
    """Logits processor: every id outside the action tokens gets -inf (generation cannot leave the action vocabulary)."""

    def __init__(self, token_ids: Sequence[int], vocab: int, device=None):
        import torch

        # Built on the model's device, so that each generated token costs no host-to-device copy.
        self.mask = torch.full((vocab,), float("-inf"), device=device)
        self.mask[list(token_ids)] = 0.0

    def __call__(self, input_ids, scores):
        return scores + self.mask.to(scores.device, scores.dtype)[: scores.shape[-1]]


class OEVLAPolicy:
    """A trained OE-VLA model ready to act: greedy decoding restricted to the 256 action-token ids.

    Its checkpoint records the action vector, its size and normalisation (action_tokenizer.json) and the cameras
    (trainer_state.json's sample options); a checkpoint from before they were recorded is CALVIN's."""

    def __init__(self, loaded: models.Loaded, action_tokenizer: ActionTokenizer, options: SampleOptions,
                 prompt_style: str, device: str | None = None):
        import torch

        self.loaded = loaded
        self.action_tokenizer = action_tokenizer
        self.options = options
        self.encoder = Encoder(loaded.processor, PromptFormat(prompt_style))
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        self.model = loaded.model.to(self.device).eval()
        vocab = self.model.get_output_embeddings().weight.shape[0]
        self._only_actions = _OnlyActionTokens(action_tokenizer.token_ids, vocab, self.device)

    @classmethod
    def load(cls, run: str | Path, device: str | None = None) -> "OEVLAPolicy":
        """From a run directory (its newest checkpoint) or one checkpoint directory."""
        from transformers.utils import logging as hf_logging

        hf_logging.disable_progress_bar()
        ckpt = checkpoint.resolve(run)
        state = checkpoint.read_state(ckpt)
        if not (ckpt / checkpoint.ACTION_TOKENIZER).is_file():
            raise ConfigError(f"checkpoint has no {checkpoint.ACTION_TOKENIZER} (a stage-{state.get('stage')} run "
                              "does not act; train --stage instruct on it)", ckpt)
        loaded = models.load(str(ckpt))
        return cls(loaded, ActionTokenizer.load(ckpt / checkpoint.ACTION_TOKENIZER),
                   SampleOptions(**state["sample_options"]), state["prompt_style"], device)

    @property
    def chunk(self) -> int:
        return self.options.chunk

    @property
    def cameras(self) -> tuple[str, ...]:
        """The cameras an observation must hold, in the order the model was trained on."""
        return self.options.observation_cameras

    @property
    def action_dim(self) -> int:
        return self.action_tokenizer.dim

    def prompt(self, observation: dict, instruction: Sequence[Segment]) -> list:
        views = []
        for key in self.cameras:
            if key not in observation or np.asarray(observation[key]).ndim != 3:
                raise ConfigError(f"observation needs camera '{key}' as an (H, W, 3) uint8 image "
                                  f"(the policy was trained on {', '.join(self.cameras)})")
            views.append(np.asarray(observation[key], np.uint8))
        obs = observation_images(views, self.options.observation)
        parts = []
        for seg in instruction:
            if isinstance(seg, (bytes, bytearray)):
                from oe_data.images import decode

                seg = decode(bytes(seg))
            parts.append(seg if isinstance(seg, str) else np.asarray(seg, np.uint8))
        return instruction_prompt(obs, parts)

    def _generate(self, inputs: list[dict]) -> np.ndarray:
        """(batch, chunk, dim) action-token ids; prompts are left-padded so that generation starts together."""
        import torch
        from transformers import LogitsProcessorList

        length = max(len(x["input_ids"]) for x in inputs)
        ids = np.full((len(inputs), length), self.encoder.end_id, dtype=np.int64)
        mask = np.zeros((len(inputs), length), dtype=np.int64)
        for row, x in enumerate(inputs):
            n = len(x["input_ids"])
            ids[row, length - n:], mask[row, length - n:] = x["input_ids"], 1
        kwargs = {"input_ids": torch.from_numpy(ids).to(self.device), "attention_mask": torch.from_numpy(mask).to(self.device)}
        pixels = [x["pixel_values"] for x in inputs if x["pixel_values"] is not None]
        if pixels:
            kwargs["pixel_values"] = torch.from_numpy(np.concatenate(pixels)).to(self.device, self.model.dtype)
        n = self.chunk * self.action_tokenizer.dim
        with torch.no_grad():
            out = self.model.generate(**kwargs, max_new_tokens=n, min_new_tokens=n, do_sample=False, num_beams=1,
                                      logits_processor=LogitsProcessorList([self._only_actions]),
                                      pad_token_id=self.encoder.end_id, eos_token_id=None)
        return out[:, length:].cpu().numpy().reshape(len(inputs), self.chunk, self.action_tokenizer.dim)

    def act_tokens(self, observation: dict, instruction: Sequence[Segment]) -> np.ndarray:
        """(chunk, dim) generated action-token ids."""
        return self._generate([self.encoder.prompt_inputs(self.prompt(observation, instruction))])[0]

    def act(self, observation: dict, instruction: Sequence[Segment]) -> np.ndarray:
        """(chunk, action_dim) float64 actions, in the dataset's units, for the observation (camera name -> image)
        and the instruction (text, images and encoded images in order)."""
        return self.action_tokenizer.decode(self.act_tokens(observation, instruction))

    def act_batch(self, observations: Sequence[dict], instructions: Sequence[Sequence[Segment]]) -> list[np.ndarray]:
        """act() for several (observation, instruction) pairs in one generate call."""
        inputs = [self.encoder.prompt_inputs(self.prompt(o, i)) for o, i in zip(observations, instructions)]
        return [self.action_tokenizer.decode(t) for t in self._generate(inputs)]
