"""MTGC-DT: the multi-task goal-conditioned Decision Transformer over macro-actions.

A small causal Transformer of our own on ``F.scaled_dot_product_attention``. Per macro step t
the sequence holds a previous-action token (``a_{t-1}``, a start token at t = 0), in the ``rtg``
variant a return-to-go token, and a state token (the abstract state without its task and goal
blocks; in the ``rtg`` variant with ``rtg_sees_goal`` the goal block too, so that ablation differs
from ``goal`` in how the goal enters, return-to-go vs goal embedding, not in whether it is seen);
each token gets a learned timestep embedding, and a context bias — the task embedding
(task id through a learned layer) plus, in the goal variants, the goal embedding (the desired
objective state, ``state[42:66]``, through a learned layer) — is added to EVERY token. The
action logits for step t are read at the state token of step t, which by the causal mask sees
only steps <= t.

    tokens (goal variants):  [a_{-1}, s_0, a_0, s_1, a_1, s_2, ...]     predict a_t at s_t
    tokens (rtg variant):    [a_{-1}, R_0, s_0, a_0, R_1, s_1, ...]

Shapes: ``states`` (B, T, STATE_DIM) float32, ``actions`` (B, T) int64 (a_t; the model shifts
them itself), ``rtg`` (B, T) float32, ``timesteps`` (B, T) int64 (the step within its episode),
``mask`` (B, T) bool (True on real steps). Output: logits (B, T, NUM_MACRO_ACTIONS).

A row holds one episode (right-padded), or, in training, several episodes packed one after the
other (``segments`` (B, T) int64 numbers them within the row): attention then stays inside each
episode, an episode's first previous-action token is the start token, and the context bias comes
from each step's own task and goal blocks (constant within an episode), so a packed row computes
exactly what the episodes would compute alone, with no padding in between.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from policies.core.macro_actions import NUM_MACRO_ACTIONS
from policies.core.state import NUM_TASKS, STATE_SLICES
from policies.models.mlp import LengthScale

VARIANTS = ("rtg", "goal", "goal_pel")
"""The paper's ablation: (1) task emb + return-to-go, (2) task + goal emb, (3) (2) + path-efficiency loss."""

_GOAL = STATE_SLICES["goal"]
OBSERVED = slice(STATE_SLICES["task"].stop, STATE_SLICES["goal"].start)  # cubes, robot, containers
OBSERVED_DIM = OBSERVED.stop - OBSERVED.start
GOAL_DIM = _GOAL.stop - _GOAL.start
START_TOKEN = NUM_MACRO_ACTIONS  # the "previous action" before the first step


@dataclass
class ModelConfig:
    """Architecture of an MTGC-DT.

    Attributes:
        variant: one of ``VARIANTS``.
        embed_dim, layers, heads: width, depth and attention heads.
        max_steps: longest macro-level episode the timestep embedding covers.
        dropout: on the embeddings and on the attention and MLP outputs during training.
        attention_dropout: on the attention probabilities; 0 (the default) lets SDPA use its
            fused kernel, which has no dropout on the CPU (~30 % faster training there).
        task_embedding: add the task embedding (False only for the ablation).
        rtg_sees_goal: the ``rtg`` variant's state token also reads the goal block (training
            sets it; False only in checkpoints made before, whose ``rtg`` was goal-blind).
        normalized: the state token reads lengths in cube edges (``policies.models.mlp.LengthScale``,
            as the normalized MLP does) instead of metres, where resting on a cube is 0.04 in z.
    """

    variant: str = "goal_pel"
    embed_dim: int = 128
    layers: int = 3
    heads: int = 4
    max_steps: int = 32
    dropout: float = 0.1
    task_embedding: bool = True
    attention_dropout: float = 0.0
    rtg_sees_goal: bool = False
    normalized: bool = False

    def __post_init__(self):
        check_architecture(self, VARIANTS)

    @property
    def uses_goal(self) -> bool:
        return self.variant != "rtg"

    @property
    def state_token_slice(self) -> slice:
        """What of the abstract state the state token reads: cubes, robot, containers (+ goal)."""
        return slice(OBSERVED.start, _GOAL.stop) if self.variant == "rtg" and self.rtg_sees_goal else OBSERVED

    @property
    def tokens_per_step(self) -> int:
        return 3 if self.variant == "rtg" else 2

    def to_dict(self) -> dict:
        return asdict(self)


def check_architecture(cfg, variants: tuple) -> None:
    """ValueError unless ``cfg.variant`` is one of ``variants`` and the width splits into heads."""
    if cfg.variant not in variants:
        raise ValueError(f"variant must be one of {variants}, got {cfg.variant!r}")
    if cfg.embed_dim % cfg.heads:
        raise ValueError(f"embed_dim {cfg.embed_dim} is not divisible by heads {cfg.heads}")


class CausalSelfAttention(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.heads = cfg.heads
        self.qkv = nn.Linear(cfg.embed_dim, 3 * cfg.embed_dim)
        self.proj = nn.Linear(cfg.embed_dim, cfg.embed_dim)
        self.dropout = cfg.attention_dropout
        self.resid_drop = nn.Dropout(cfg.dropout)

    def forward(self, x: torch.Tensor, attn_mask: torch.Tensor | None) -> torch.Tensor:
        """``attn_mask`` (B, 1, L, L) bool, or None for the plain causal mask."""
        b, n, d = x.shape
        q, k, v = self.qkv(x).view(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=attn_mask, is_causal=attn_mask is None,
                                           dropout_p=self.dropout if self.training else 0.0)
        return self.resid_drop(self.proj(y.transpose(1, 2).reshape(b, n, d)))

    def step(self, x: torch.Tensor, cache: tuple | None) -> tuple[torch.Tensor, tuple]:
        """One new token ``x`` (B, 1, d) after the ``cache``d keys and values of the tokens
        before it ((B, H, L, d / H) each, or None): its output and the cache with it added
        (inference: what ``forward`` gives the last token of the whole sequence)."""
        b, _, d = x.shape
        q, k, v = self.qkv(x).view(b, 1, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        if cache is not None:
            k, v = torch.cat([cache[0], k], 2), torch.cat([cache[1], v], 2)
        y = F.scaled_dot_product_attention(q, k, v)  # the new token sees every earlier one and itself
        return self.proj(y.transpose(1, 2).reshape(b, 1, d)), (k, v)


class Block(nn.Module):
    """Pre-norm Transformer block."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.ln1, self.ln2 = nn.LayerNorm(cfg.embed_dim), nn.LayerNorm(cfg.embed_dim)
        self.attn = CausalSelfAttention(cfg)
        self.mlp = nn.Sequential(
            nn.Linear(cfg.embed_dim, 4 * cfg.embed_dim), nn.GELU(), nn.Linear(4 * cfg.embed_dim, cfg.embed_dim),
            nn.Dropout(cfg.dropout),
        )

    def forward(self, x: torch.Tensor, attn_mask: torch.Tensor | None) -> torch.Tensor:
        x = x + self.attn(self.ln1(x), attn_mask)
        return x + self.mlp(self.ln2(x))

    def step(self, x: torch.Tensor, cache: tuple | None) -> tuple[torch.Tensor, tuple]:
        """``forward`` for one new token with the attention's key-value cache (``CausalSelfAttention.step``)."""
        y, cache = self.attn.step(self.ln1(x), cache)
        x = x + y
        return x + self.mlp(self.ln2(x)), cache


class MTGCDT(nn.Module):
    """The high-level policy network (see the module docstring)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.embed_dim
        self._state_token = cfg.state_token_slice
        self.state_embed = nn.Linear(self._state_token.stop - self._state_token.start, d)
        self.length_scale = LengthScale() if cfg.normalized else None
        self.action_embed = nn.Embedding(NUM_MACRO_ACTIONS + 1, d)  # + the start token
        self.rtg_embed = nn.Linear(1, d) if cfg.variant == "rtg" else None
        self.time_embed = nn.Embedding(cfg.max_steps, d)
        self.task_embed = nn.Linear(NUM_TASKS, d) if cfg.task_embedding else None
        self.goal_embed = nn.Linear(GOAL_DIM, d) if cfg.uses_goal else None
        self.token_type = nn.Embedding(cfg.tokens_per_step, d)
        self.drop = nn.Dropout(cfg.dropout)
        self.blocks = nn.ModuleList(Block(cfg) for _ in range(cfg.layers))
        self.ln_f = nn.LayerNorm(d)
        self.head = nn.Linear(d, NUM_MACRO_ACTIONS)
        self.apply(self._init)

    @staticmethod
    def _init(m: nn.Module) -> None:
        if isinstance(m, (nn.Linear, nn.Embedding)):
            nn.init.normal_(m.weight, std=0.02)
            if isinstance(m, nn.Linear) and m.bias is not None:
                nn.init.zeros_(m.bias)

    def context(self, states: torch.Tensor) -> torch.Tensor:
        """(B, T, d) the context bias of every step: task embedding (+ goal embedding) from its state."""
        bias = torch.zeros(*states.shape[:2], self.cfg.embed_dim, device=states.device, dtype=states.dtype)
        if self.task_embed is not None:
            bias = bias + self.task_embed(states[..., STATE_SLICES["task"]])
        if self.goal_embed is not None:
            bias = bias + self.goal_embed(states[..., _GOAL])
        return bias

    def forward(
        self,
        states: torch.Tensor,
        actions: torch.Tensor,
        timesteps: torch.Tensor,
        mask: torch.Tensor,
        rtg: torch.Tensor | None = None,
        segments: torch.Tensor | None = None,
    ) -> torch.Tensor:
        b, t, _ = states.shape
        if t > self.cfg.max_steps and segments is None:
            raise ValueError(f"{t} steps exceed the model's max_steps {self.cfg.max_steps}")
        prev = torch.full_like(actions, START_TOKEN)
        prev[:, 1:] = actions[:, :-1]
        prev = prev.masked_fill(~mask | (timesteps == 0), START_TOKEN)
        time = self.time_embed(timesteps.clamp(0, self.cfg.max_steps - 1))
        parts = [self.action_embed(prev)]
        if self.rtg_embed is not None:
            if rtg is None:
                raise ValueError("the rtg variant needs return-to-go values")
            parts.append(self.rtg_embed(rtg.unsqueeze(-1)))
        read = states if self.length_scale is None else self.length_scale(states)
        parts.append(self.state_embed(read[..., self._state_token]))
        k = len(parts)
        tokens = torch.stack(parts, dim=2) + self.token_type.weight  # (B, T, k, d)
        tokens = tokens + (time + self.context(states)).unsqueeze(2)
        x = self.drop(tokens.reshape(b, t * k, -1))
        if segments is not None:
            attn_mask = packed_causal_mask(mask, segments, k)
        else:
            attn_mask = None if right_padded(mask) else padded_causal_mask(mask, k)
        for block in self.blocks:
            x = block(x, attn_mask)
        x = self.ln_f(x).view(b, t, k, -1)[:, :, -1]  # the state token of every step
        return self.head(x)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())


def right_padded(mask: torch.Tensor) -> bool:
    """True when every row of ``mask`` (B, T) is real steps then padding: the causal mask alone
    then keeps every real token from seeing padding (which only follows it), and SDPA can use its
    fused causal kernel instead of a materialised (B, L, L) mask."""
    return bool((mask[:, 1:] <= mask[:, :-1]).all())


def padded_causal_mask(mask: torch.Tensor, tokens_per_step: int) -> torch.Tensor:
    """(B, 1, L, L) bool: causal and not attending to padded tokens, for any padding pattern."""
    valid = mask.repeat_interleave(tokens_per_step, dim=1)  # (B, L)
    n = valid.shape[1]
    causal = torch.ones(n, n, dtype=torch.bool, device=mask.device).tril()
    return (causal[None] & valid[:, None, :])[:, None]


def packed_causal_mask(mask: torch.Tensor, segments: torch.Tensor, tokens_per_step: int) -> torch.Tensor:
    """(B, 1, L, L) bool: causal and within the same episode of the row (padding is a segment of
    its own, so real tokens never see it and no row of the mask is empty)."""
    seg = segments.masked_fill(~mask, -1).repeat_interleave(tokens_per_step, dim=1)  # (B, L)
    n = seg.shape[1]
    causal = torch.ones(n, n, dtype=torch.bool, device=mask.device).tril()
    return (causal[None] & (seg[:, :, None] == seg[:, None, :]))[:, None]


def path_efficiency_loss(
    logits: torch.Tensor, actions: torch.Tensor, excess: torch.Tensor, mask: torch.Tensor, growth: float = 0.5
) -> torch.Tensor:
    """The path-efficiency loss (PEL), see docs: the probability the policy gives to each taken
    action, weighted by how far that action takes the episode off a direct path.

    Args:
        logits: (B, T, A) action logits.
        actions: (B, T) the actions taken in the data.
        excess: (B, T) float, the per-step detour of step t (``policies.data.sequences.detours``):
            1 + d(s_{t+1}) - d(s_t), with d the distance to the goal in macro steps, clipped to
            [0, MAX_DETOUR]; 0 for a step along a shortest plan, > 0 for the step that wastes
            macro steps (each step is charged its own detour, not the episode's cumulative excess).
        mask: (B, T) bool, real steps.
        growth: the coefficient beta setting how fast the penalty grows with the detour.
    Returns:
        scalar: mean over real steps of  p(a_t) * (exp(beta * excess_t) - 1).
    """
    prob = logits.softmax(-1).gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    weight = torch.expm1(growth * excess.clamp(min=0))
    per_step = prob * weight
    return (per_step * mask).sum() / mask.sum().clamp(min=1)

