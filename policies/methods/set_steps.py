"""The memoryless set-encoder network that BC and CQL put on a token layout (``--network objects``).

The rearrangement family's observation (629 floats: 10 cube and 6 place tokens, the camera's
estimate) does not fit a fixed-size MLP, and its vocabulary (2 N + P + 1 macro-actions) changes
with the scene. So BC and CQL read it through the object-centric MTGC-DT's own network
(``policies.models.object_dt.ObjectDT``), memoryless (``history=False``: no Transformer over time,
no previous action, no timestep), the configuration of MTGC-DT's memoryless twin (``--no-history``):
the same set encoder, the same pointer head (per-cube scores for pick / place_on, per-place scores
for place_at, one for put_down, in the padded layout of ``TokenLayout.padded_table``), absent
objects -inf. Only the loss differs between the three. Nothing here is a second set encoder.

- BC takes the head's logits; CQL takes ``Q = -softplus(logit)`` (:class:`BoundedObjectCritic`,
  ``Q <= 0`` as HAC's ``QNet`` bounds its critic; absent actions stay -inf).
- :class:`PerStepScores` scores a batch of single states, (B, state_dim) -> (B, padded actions),
  what the losses read; the greedy policy is the object model's (``ObjectDTPolicy``: it maps the
  padded scores to the scene's own vocabulary, at any N the layout holds).
- :func:`rearrange_steps` is BC's data: every training step of the family's sequences (hindsight
  relabelling and the detour of ``policies.data.sequences``), its action in the padded layout.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from policies.core.token_layouts import token_layout
from policies.data.batching import MAX_STEPS
from policies.data.dataset import MacroDataset
from policies.data.sequences import object_sequences, rearrange_sequences
from policies.methods.registry import setting
from policies.models.object_dt import ObjectDT, ObjectModelConfig, max_set_tokens
from policies.models.policy import ObjectDTPolicy

NETWORK = "objects"
"""The ``network`` setting's value that selects this network in BC and CQL."""
LAYOUT = "rearrange"
"""The one token layout this network is trained on so far (the rearrangement family's)."""


OBJECT_OPTIONS = ("reverse_relations", "action_mask", "settled")
"""The object model's options BC, CQL and HAC pass on unchanged (``ObjectModelConfig``'s fields, the
``mtgc_dt --architecture objects`` settings of the same names): the same meaning for every contender."""


@dataclass
class ObjectNetworkConfig:
    """The set-encoder network's settings, one definition for every method that offers
    ``--network objects`` (BC, CQL, HAC online): each config inherits these fields, so their flags,
    defaults and help are the same everywhere. They apply only with ``network == "objects"``
    (:func:`check_object_options` refuses the options otherwise; the sizes are then unused)."""

    embed_dim: int = setting(64, "objects: width of the set encoder", check="positive")
    set_layers: int = setting(2, "objects: depth of the set encoder", check="positive")
    heads: int = setting(4, "objects: attention heads", check="positive")
    reverse_relations: bool = setting(False, "objects: each object token also reads the cubes resting on it and the "
                                      "cubes whose goal it is (the pointers read backwards; as mtgc_dt's)")
    action_mask: bool = setting(False, "objects: -inf on the macro-actions the observation rules out (the camera's "
                                "observed preconditions), in training and decoding (as mtgc_dt's)")
    settled: bool = setting(False, "objects: flag each cube that rests, with everything under it, where the goal "
                            "says (as mtgc_dt's)")

    def object_model_config(self, dropout: float) -> ObjectModelConfig:
        """:func:`set_encoder_config` of these settings with ``dropout``."""
        return set_encoder_config(self.embed_dim, self.set_layers, self.heads, dropout, **object_options(self))


def set_encoder_config(embed_dim: int, set_layers: int, heads: int, dropout: float, *,
                       reverse_relations: bool = False, action_mask: bool = False,
                       settled: bool = False) -> ObjectModelConfig:
    """The memoryless object model over the ``rearrange`` token layout (``history=False``; the
    timestep range as MTGC-DT's, unused without history), with the ``OBJECT_OPTIONS`` as given
    (``action_mask``: -inf on the actions the observation rules out, in training and decoding alike,
    since the model applies it to its own logits)."""
    return ObjectModelConfig(variant="goal", embed_dim=embed_dim, set_layers=set_layers, layers=1, heads=heads,
                             max_steps=2 * MAX_STEPS, dropout=dropout, history=False, previous_action=False,
                             layout=LAYOUT, reverse_relations=reverse_relations, action_mask=action_mask,
                             settled=settled)


def object_options(cfg) -> dict:
    """The ``OBJECT_OPTIONS`` of a BC, CQL or HAC config (keyword arguments of :func:`set_encoder_config`)."""
    return {name: getattr(cfg, name) for name in OBJECT_OPTIONS}


def check_object_options(cfg) -> None:
    """ValueError where a BC, CQL or HAC config sets an ``OBJECT_OPTIONS`` entry without ``--network objects``."""
    used = [name for name in OBJECT_OPTIONS if getattr(cfg, name)]
    if used and cfg.network != NETWORK:
        flags = ", ".join("--" + name.replace("_", "-") for name in used)
        raise ValueError(f"{flags}: options of the object model, only with --network {NETWORK}")


def check_layout(data: MacroDataset, path: str, network: str) -> None:
    """One-line ValueError where ``network`` cannot read the dataset ``data`` (file ``path``): the
    set encoder here reads the rearrangement layout only, the MLP not that one."""
    if network == NETWORK and data.state_layout != LAYOUT:
        raise ValueError(f"{path}: --network {NETWORK} trains on rearrangement datasets (dthrl collect --task "
                         f"rearrange); this one holds the {data.state_layout} layout: use --network mlp")
    if network != NETWORK and data.state_layout == LAYOUT:
        raise ValueError(f"{path} holds {data.state_layout} states ({data.states.shape[1]} floats), not the 66-float "
                         f"3-cube state the MLP reads: train them with --network {NETWORK}")


class BoundedObjectCritic(ObjectDT):
    """The object model whose scores are Q-values: ``-softplus(logit)`` <= 0 on the scene's actions,
    -inf on the absent ones (so a max or a logsumexp over the padded actions is over the scene's)."""

    @staticmethod
    def bounded(logits: torch.Tensor) -> torch.Tensor:
        return torch.where(torch.isfinite(logits), -F.softplus(logits), logits)

    def decide(self, *args, **kwargs) -> torch.Tensor:
        return self.bounded(super().decide(*args, **kwargs))

    def decide_next(self, *args, **kwargs):
        logits, caches = super().decide_next(*args, **kwargs)
        return self.bounded(logits), caches


class PerStepScores(nn.Module):
    """(B, state_dim) single states -> (B, padded actions) scores of ``model`` (each state a
    one-step episode; memoryless, so that is all it reads). ``set_tokens``: the set encoder's
    (``ObjectDT.encode_steps``), at least the fullest state's token count."""

    def __init__(self, model: ObjectDT, set_tokens: Optional[int] = None):
        super().__init__()
        self.model = model
        self.set_tokens = set_tokens

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        b = states.shape[0]
        zeros = torch.zeros(b, 1, dtype=torch.long, device=states.device)
        ones = torch.ones(b, 1, dtype=torch.bool, device=states.device)
        return self.model(states[:, None], zeros, zeros, ones, None, self.set_tokens)[:, 0]


def training_set_tokens(states: np.ndarray) -> int:
    """The fewest set tokens that hold every one of the (N, state_dim) ``states`` (``max_set_tokens``)."""
    return max_set_tokens(torch.as_tensor(states), token_layout(LAYOUT))


def build_network(model_config: ObjectModelConfig, critic: bool = False) -> ObjectDT:
    """A fresh network (draws from torch's global generator): the object model, or its bounded critic."""
    return (BoundedObjectCritic if critic else ObjectDT)(model_config)


def policy_from_weights(model_config: dict, weights: dict, critic: bool = False) -> ObjectDTPolicy:
    """The greedy policy of a stored network (``ObjectModelConfig`` as a dict, its ``state_dict``)."""
    model = build_network(ObjectModelConfig(**model_config), critic)
    model.load_state_dict(weights)
    return ObjectDTPolicy(model.eval())


@dataclass
class Steps:
    """Single training steps: ``states`` (N, state_dim) float32 (the camera's, goal possibly
    relabelled), ``actions`` (N,) int64 in the padded layout, ``detour`` (N,) float32; ``episodes``:
    how many training sequences they come from."""

    states: np.ndarray
    actions: np.ndarray
    detour: np.ndarray
    episodes: int


def rearrange_steps(data: MacroDataset, relabel: bool, distance: str, failures: str) -> Steps:
    """Every step of the rearrangement dataset ``data``'s training sequences (``rearrange_sequences``:
    failed episodes relabelled in hindsight with ``relabel``, detours with ``distance``), flattened."""
    seq = object_sequences(rearrange_sequences(data, relabel=relabel, distance=distance, failures=failures))
    return Steps(seq.states[seq.mask], seq.actions[seq.mask], seq.detour[seq.mask], len(seq))
