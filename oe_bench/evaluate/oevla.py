"""The trained OE-VLA run as an evaluator policy: oe_train.OEVLAPolicy (imported lazily), with batched inference."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from oe_data.errors import ConfigError


def load_run_policy(run_dir: str, device: str | None = None) -> "OEVLAAdapter":
    try:
        from oe_train.policy import OEVLAPolicy
        from oe_train.spec import CALVIN_ACTION, CALVIN_ACTION_DIM
    except ImportError as exc:
        raise ConfigError(f"a run directory policy needs the trainer ({exc}): pip install 'oe-vla[train]'") from None
    policy = OEVLAPolicy.load(run_dir, device=device)
    tok = policy.action_tokenizer
    if (tok.action, tok.dim) != (CALVIN_ACTION, CALVIN_ACTION_DIM):  # the simulator steps on CALVIN's relative actions
        raise ConfigError(f"the run acts in '{tok.action}' ({tok.dim} dims); the CALVIN evaluator needs a run "
                          f"trained on CALVIN's {CALVIN_ACTION} ({CALVIN_ACTION_DIM})", run_dir)
    return OEVLAAdapter(policy)


class OEVLAAdapter:
    """reset / act / act_batch over an OEVLAPolicy, whose act_batch decodes left-padded prompts in one generate."""

    action_space = "rel"  # the trainer learns CALVIN rel_actions

    def __init__(self, inner):
        self.inner = inner

    def reset(self) -> None:
        reset = getattr(self.inner, "reset", None)
        if reset is not None:
            reset()

    def act(self, observation: dict, instruction: Sequence) -> np.ndarray:
        return self.inner.act(observation, instruction)

    def act_batch(self, observations: Sequence[dict], instructions: Sequence[Sequence]) -> list[np.ndarray]:
        return list(self.inner.act_batch(observations, instructions))
