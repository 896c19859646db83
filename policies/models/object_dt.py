"""The object-centric MTGC-DT: one network for scenes of any number of cubes (up to ``MAX_CUBES``).

Per macro step the state is a set of tokens (``policies.core.objects``): a header (task, tool
centre point, gripper, holding), one token per cube and one per slot, absent ones masked. Nothing
in a token says where in the list it stands or which colour it has: a cube is its pose, its
support and goal kinds, and *relations* — the token it rests on and the token its goal points at
enter as those tokens' embeddings (``support_at`` / ``goal_at`` pointers times the object
embeddings). The previous macro-action enters the same way: its primitive on the header, a marker
on the object it targeted. So relisting the objects relists the outputs and nothing else
(``policies.core.objects.permute_objects``; the tests check it).

    step t:   [header, cube_0 .. cube_5, slot_0 .. slot_5] --set encoder (masked, no order)--> o_t
    episode:  summary_t = o_t[header] + time_t + context   --causal Transformer over t--> z_t
              (``history=False``: z_t = o_t[header] + context, each decision from its own state)
    logits:   pick(i), place_on(i) = MLP([z_t, o_t[cube i]]);  place_in(k) = MLP([z_t, o_t[slot k]]);
              put_down = Linear(z_t);  absent objects -inf

The context (task embedding plus a goal embedding: the masked mean over the scene's cubes of each
cube's goal kind and goal target) is added to every token of both encoders, as the paper adds
task and goal to every token. The action logits come in the *padded* layout
(``macro_actions.POINTER_ACTIONS`` = 3 ``MAX_CUBES`` + 1): pick 0..5, place_on 0..5, place_in
0..5, put_down; ``macro_actions.to_padded`` / ``from_padded`` map a scene's own vocabulary to it
and back. The weights do not depend on N: one checkpoint serves every scene size.

**Layouts.** ``ObjectModelConfig.layout`` names the token layout it reads
(``policies.core.objects.TokenLayout``, one per layout module): ``objects`` above (every checkpoint
made before layouts existed reads it, bitwise as before), or ``rearrange``
(``rearrange_observation.REARRANGE_LAYOUT``): 10 cube tokens that also carry the camera's
``seen`` / ``known`` flags (their pose is the last-seen estimate, their support ``unknown`` when
hidden), 6 place tokens (centre, occupied) in the slot tokens' role, a header without a task id
(one task: no task embedding). Its padded actions are pick 0..9, place_on 0..9, place_at 0..5,
put_down (27), scored the same way: pick / place_on per cube token, place_at per place token.

Shapes: ``states`` (B, T, OBJECT_STATE_DIM) float32, ``actions`` (B, T) int64 in the padded
layout (a_t; the model shifts them itself), ``timesteps`` (B, T) int64, ``mask`` (B, T) bool,
``segments`` (B, T) int64 or None (packed episodes, as ``MTGCDT``). Output (B, T, POINTER_ACTIONS).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from policies.core.geometry import CUBE_HALF_SIZE
from policies.core.macro_actions import (
    PLACE_IN,
    PRIMITIVES,
    PUT_DOWN,
)
from policies.core.objects import (
    CUBE_FIELDS,
    MAX_CUBES,
    MAX_SLOTS,
    OBJECT_LAYOUT,
    SUPPORT_KINDS,
    TokenLayout,
)
from policies.core.rearrange import MAX_TOWER_HEIGHT
from policies.core.token_layouts import LAYOUT_NAMES, token_layout
from policies.models.mtgc_dt import Block, check_architecture, packed_causal_mask, padded_causal_mask, right_padded

OBJECT_VARIANTS = ("goal", "goal_pel")
START = len(PRIMITIVES)
"""The previous-action primitive before an episode's first step."""
PLACE_IN_BLOCK = PRIMITIVES.index(PLACE_IN)
_TOKENS = 1 + MAX_CUBES + MAX_SLOTS  # header, cubes, slots
OWN_CUBE_DIM = sum(CUBE_FIELDS[f].stop - CUBE_FIELDS[f].start for f in ("pose", "support", "goal")) + 3
"""``cube_features`` with absolute heights: pose, support and goal kinds, offset from the TCP."""
HEIGHTS = ("absolute", "relative")
_HELD = SUPPORT_KINDS.index("held")
OWN_SLOT_DIM = 2 + 2 + 1  # centre, centre relative to the TCP, has a container


@dataclass
class ObjectModelConfig:
    """Architecture of the object-centric MTGC-DT (field names as ``ModelConfig`` where shared,
    so the Transformer blocks are the fixed model's own).

    Attributes:
        variant: ``goal`` or ``goal_pel`` (the loss; the network is the same).
        embed_dim, heads: width and attention heads of both encoders.
        set_layers: depth of the per-step set encoder; layers: of the causal encoder over time.
        max_steps: longest episode the timestep embedding covers.
        dropout, attention_dropout: as ``ModelConfig``.
        task_embedding: add the task embedding to every token (False only for an ablation).
    """

    variant: str = "goal_pel"
    embed_dim: int = 64
    set_layers: int = 2
    layers: int = 2
    heads: int = 4
    max_steps: int = 64
    dropout: float = 0.1
    attention_dropout: float = 0.0
    task_embedding: bool = True
    history: bool = True
    """False: no causal Transformer over time, no previous action, no timestep: each decision sees
    its own state only (the memoryless baseline: is the Transformer over time needed?)."""
    previous_action: bool = True
    """False: the Transformer over time reads the states only, not the previous macro-action (the
    six-cube test: the model with it repeats an inapplicable action aimed at its last target)."""
    heights: str = "absolute"
    """``absolute``: a cube token reads its height over the table and under the TCP, the header the
    TCP's (a tower taller than any trained on gives heights never seen). ``relative``: a cube's
    height over what it rests on (the cube below; the TCP when held; the table otherwise) and only
    horizontal offsets to the TCP, no TCP height: the same values at every tower height."""
    settled: bool = False
    """Add a flag per cube: it and everything under it rest where their goals say (the stacking
    order's progress, which otherwise takes one set layer per level to read off the pointers)."""
    layout: str = "objects"
    """The token layout it reads (``policies.core.token_layouts.token_layout``): ``objects`` (6 cube and
    6 slot tokens: stacking and sorting; every checkpoint made before layouts existed) or
    ``rearrange`` (``rearrange_observation``: 10 cube tokens with the camera's seen / known flags,
    6 place tokens; the rearrangement family)."""

    reverse_relations: bool = False
    """Every object token (cube, slot or place) also reads the embeddings of the cubes that rest on
    it and of the cubes whose goal points at it (the pointers read backwards): a place or cube
    knows which cubes must go there (the held one among them) without a set layer to find out."""
    action_mask: bool = False
    """``rearrange`` layout only: the logits of the macro-actions whose preconditions the observation
    itself rules out (``observed_available``: the camera's ``observed_action_mask``) are -inf, in
    training and in decoding alike. The mask is a function of the policy's own input, so it is
    equal information only if every contender it is compared with gets the same mask."""

    def __post_init__(self):
        check_architecture(self, OBJECT_VARIANTS)
        if self.heights not in HEIGHTS:
            raise ValueError(f"heights must be one of {', '.join(HEIGHTS)}, not {self.heights!r}")
        if self.layout not in LAYOUT_NAMES:
            raise ValueError(f"layout must be one of {', '.join(LAYOUT_NAMES)}, not {self.layout!r}")
        if self.action_mask and self.layout != "rearrange":
            raise ValueError("action_mask reads the rearrange layout's observation (the camera's preconditions); "
                             f"the {self.layout} layout has none")

    @property
    def token_layout(self) -> TokenLayout:
        return token_layout(self.layout)

    @property
    def own_cube_dim(self) -> int:
        """Features a cube token's own embedding reads (``cube_features``)."""
        lay = self.token_layout
        extra = _field_size(lay, "support") - _field_size(OBJECT_LAYOUT, "support") + len(lay.cube_flags)
        return OWN_CUBE_DIM + extra - (self.heights == "relative") + self.settled

    @property
    def reads_previous_action(self) -> bool:
        """Whether a step's tokens carry the previous macro-action (only with the history)."""
        return self.history and self.previous_action

    @property
    def tokens_per_step(self) -> int:
        """Tokens per macro step the set encoder reads (header, cubes, slots: padding included)."""
        return self.token_layout.num_tokens

    def to_dict(self) -> dict:
        return asdict(self)


def _field_size(layout: TokenLayout, name: str) -> int:
    field = layout.cube_fields[name]
    return field.stop - field.start


def settled_cubes(cubes: torch.Tensor, layout: TokenLayout = OBJECT_LAYOUT) -> torch.Tensor:
    """(..., C) 1.0 where a cube and every cube under it rest where their goals say (a cube
    without a requirement counts as settled), else 0.0; ``cubes`` (..., C, cube token) of ``layout``
    (C its cube tokens)."""
    fields, c = layout.cube_fields, layout.max_cubes
    support, goal = cubes[..., fields["support"]], cubes[..., fields["goal"]]
    support_at, goal_at = cubes[..., fields["support_at"]], cubes[..., fields["goal_at"]]
    same_kind = (support[..., :3] * goal[..., :3]).sum(-1)  # table, cube, slot
    same_target = ((support_at * goal_at).sum(-1) + goal[..., 0]).clamp(max=1.0)  # the table has no pointer
    in_place = goal[..., 3] + same_kind * same_target  # the 'any' goal holds anywhere
    on_cube, below = goal[..., 1], goal_at[..., :c]  # (..., C, C): the goal's cube
    settled = in_place
    for _ in range(c - 1):  # one level of the tallest tower per pass
        settled = in_place * (1.0 - on_cube + on_cube * (below @ settled.unsqueeze(-1)).squeeze(-1))
    return settled


def cube_features(cubes: torch.Tensor, tcp: torch.Tensor, heights: str = "absolute", settled: bool = False,
                  layout: TokenLayout = OBJECT_LAYOUT) -> torch.Tensor:
    """What a cube token's own embedding reads, (..., C, F): its pose, support and goal kinds
    and its offset from the TCP (``ObjectModelConfig.heights`` says which heights), then the
    layout's ``cube_flags`` (the camera's seen / known), with ``settled_cubes`` last if ``settled``.
    ``cubes`` (..., C, cube token) of ``layout``, ``tcp`` (..., 3)."""
    fields = layout.cube_fields
    pose = cubes[..., fields["pose"]]
    if heights == "absolute":
        parts = [pose, cubes[..., fields["support"]], cubes[..., fields["goal"]],
                 pose[..., :3] - tcp.unsqueeze(-2)]
    else:
        z = pose[..., 2]
        under = (cubes[..., fields["support_at"]][..., :layout.max_cubes] @ z.unsqueeze(-1)).squeeze(-1)
        under = under + cubes[..., fields["support"]][..., _HELD] * tcp[..., 2:3]
        parts = [pose[..., :2], (z - under).unsqueeze(-1), pose[..., 3:], cubes[..., fields["support"]],
                 cubes[..., fields["goal"]], pose[..., :2] - tcp[..., None, :2]]
    parts += [cubes[..., fields[flag]] for flag in layout.cube_flags]
    if settled:
        parts.append(settled_cubes(cubes, layout).unsqueeze(-1))
    return torch.cat(parts, -1)


def _mlp(inp: int, d: int, out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inp, d), nn.GELU(), nn.Linear(d, out))


class ObjectDT(nn.Module):
    """The object-centric high-level policy network (see the module docstring)."""

    def __init__(self, cfg: ObjectModelConfig):
        super().__init__()
        self.cfg = cfg
        self.layout = lay = cfg.token_layout
        d = cfg.embed_dim
        self.header_embed = nn.Linear(lay.header_dim, d)
        self.cube_embed = _mlp(cfg.own_cube_dim, d, d)
        self.slot_embed = _mlp(OWN_SLOT_DIM, d, d)
        self.token_type = nn.Embedding(3, d)  # header, cube, slot
        self.support_rel = nn.Linear(d, d, bias=False)  # the embedding of the token a cube rests on
        self.goal_rel = nn.Linear(d, d, bias=False)  # ... of the token its goal points at
        if cfg.reverse_relations:  # only then: the keys of every checkpoint without them stay as they were
            self.support_rev = nn.Linear(d, d, bias=False)  # the cubes resting on a token
            self.goal_rev = nn.Linear(d, d, bias=False)  # the cubes whose goal is a token
        self.prev_primitive = nn.Embedding(len(PRIMITIVES) + 1, d)  # on the header; + the start
        self.prev_target = nn.Embedding(len(PRIMITIVES), d)  # on the object the previous action targeted
        # one task per layout without a task field (rearrange): its task embedding would be a constant
        self.task_embed = nn.Linear(2, d) if cfg.task_embedding and "task" in lay.header_fields else None
        self.goal_kind = nn.Linear(_field_size(lay, "goal"), d)
        self.goal_target = nn.Linear(d, d, bias=False)
        self.time_embed = nn.Embedding(cfg.max_steps, d)
        self.drop = nn.Dropout(cfg.dropout)
        self.set_blocks = nn.ModuleList(Block(cfg) for _ in range(cfg.set_layers))
        self.ln_set = nn.LayerNorm(d)
        self.blocks = nn.ModuleList(Block(cfg) for _ in range(cfg.layers if cfg.history else 0))
        self.ln_f = nn.LayerNorm(d)
        self.object_head = _mlp(2 * d, d, 3)  # pick, place_on (cube tokens); place_in (slot tokens)
        self.put_down_head = nn.Linear(d, 1)
        self.apply(self._init)

    @staticmethod
    def _init(m: nn.Module) -> None:
        if isinstance(m, (nn.Linear, nn.Embedding)):
            nn.init.normal_(m.weight, std=0.02)
            if isinstance(m, nn.Linear) and m.bias is not None:
                nn.init.zeros_(m.bias)

    def _tokens(self, states: torch.Tensor, prev: torch.Tensor):
        """Per-step input tokens (B, T, _TOKENS, d), their mask (B, T, _TOKENS) bool and the context
        (B, T, d); ``prev`` (B, T) the previous action, padded layout, -1 at an episode start
        (read as -1 everywhere by a model without it, whatever a caller passes)."""
        b, t, _ = states.shape
        lay = self.layout
        c = lay.max_cubes
        if not self.cfg.reads_previous_action:
            prev = torch.full_like(prev, -1)
        header = states[..., :lay.header_dim]
        cubes = states[..., lay.cubes_start:lay.slots_start].reshape(b, t, c, lay.cube_token_dim)
        slots = states[..., lay.slots_start:].reshape(b, t, lay.max_slots, lay.slot_token_dim)
        tcp = header[..., lay.header_fields["tcp"]]
        cube_present, slot_present = cubes[..., 0] > 0.5, slots[..., 0] > 0.5
        own_cube = cube_features(cubes, tcp, self.cfg.heights, self.cfg.settled, lay)
        slot_xy = slots[..., lay.slot_fields["xy"]]
        flag = slots[..., lay.slot_fields[lay.slot_flag]][..., :1]  # has a container; or the place is occupied
        if lay.slot_flag_inverted:
            flag = 1.0 - flag
        own_slot = torch.cat([slot_xy, slot_xy - tcp[..., None, :2], flag], -1)
        cube_base = self.cube_embed(own_cube) * cube_present.unsqueeze(-1)
        slot_base = self.slot_embed(own_slot) * slot_present.unsqueeze(-1)
        objects = torch.cat([cube_base, slot_base], -2)  # (B, T, pointer size, d): what pointers point at
        support_at, goal_at = cubes[..., lay.cube_fields["support_at"]], cubes[..., lay.cube_fields["goal_at"]]
        goal_of = goal_at @ objects  # (B, T, C, d): the embedding of each cube's goal target
        cube_tok = cube_base + self.support_rel(support_at @ objects) + self.goal_rel(goal_of)
        slot_tok = slot_base
        if self.cfg.reverse_relations:  # (B, T, pointer size, d): per object, the cubes pointing at it
            back = (self.support_rev(support_at.transpose(-1, -2) @ cube_base)
                    + self.goal_rev(goal_at.transpose(-1, -2) @ cube_base))
            cube_tok, slot_tok = cube_tok + back[..., :c, :], slot_base + back[..., c:, :]
        # the previous action: its primitive on the header, a marker on the object it targeted
        start = prev < 0
        put_down = lay.put_down_index
        primitive = torch.where(start, torch.full_like(prev, START),
                                torch.where(prev == put_down, torch.full_like(prev, PRIMITIVES.index(PUT_DOWN)),
                                            prev.clamp(min=0) // c))
        if self.cfg.heights == "relative":  # no TCP height either
            z = lay.header_fields["tcp"].start + 2
            header = torch.cat([header[..., :z], torch.zeros_like(header[..., z:z + 1]), header[..., z + 1:]], -1)
        head_tok = self.header_embed(header) + self.prev_primitive(primitive)
        on_object = ~start & (prev != put_down)
        block, index = prev.clamp(min=0) // c, prev.clamp(min=0) % c
        pointer = torch.where(block == PLACE_IN_BLOCK, c + index, index)
        pointer = torch.where(on_object, pointer, 0)  # put_down's index is no object's (it is 26 // 10 = 2 in rearrange)
        target = torch.zeros(b, t, lay.pointer_size, device=states.device, dtype=states.dtype)
        target.scatter_(-1, pointer.unsqueeze(-1), on_object.unsqueeze(-1).to(states.dtype))
        marker = self.prev_target(primitive.clamp(max=len(PRIMITIVES) - 1))  # (B, T, d)
        obj_tok = torch.cat([cube_tok, slot_tok], -2) + target.unsqueeze(-1) * marker.unsqueeze(-2)
        tokens = torch.cat([head_tok.unsqueeze(-2), obj_tok], -2)
        tokens = tokens + self.token_type(torch.tensor([0] + [1] * c + [2] * lay.max_slots, device=states.device))
        present = torch.cat([torch.ones_like(cube_present[..., :1]), cube_present, slot_present], -1)
        # context: task + goal (each cube's goal kind and target, mean over the scene's cubes)
        per_cube = self.goal_kind(cubes[..., lay.cube_fields["goal"]]) + self.goal_target(goal_of)
        weight = cube_present.to(states.dtype).unsqueeze(-1)
        context = (per_cube * weight).sum(-2) / weight.sum(-2).clamp(min=1)
        if self.task_embed is not None:
            context = context + self.task_embed(header[..., lay.header_fields["task"]])
        return tokens, present, context

    def encode_steps(self, states: torch.Tensor, prev: torch.Tensor, set_tokens: int | None = None
                     ) -> dict[str, torch.Tensor]:
        """The per-step half: every step's set encoding, independent of the other steps.
        ``states`` (B, T, OBJECT_STATE_DIM), ``prev`` (B, T) the previous action (padded layout, -1
        at an episode start). Returns {"objects" (B, T, 13, d), "present" (B, T, 13) bool,
        "context" (B, T, d), "allowed" (B, T, POINTER_ACTIONS) bool: the actions the head may
        score, ``available`` and, with ``action_mask``, ``observed_available``}: what ``decide``
        reads (a policy caches it step by step).

        ``set_tokens`` k < 13: encode each step's present tokens only, moved to the front of a
        k-token set (training: a 3-cube scene has 7 of 13, so the set encoder, most of the
        compute, costs about half); every step must have at most k (``max_set_tokens``). The
        present tokens come out as with all 13 (no token sees an absent one); absent ones as 0,
        which nothing reads (their actions are -inf)."""
        b, t, _ = states.shape
        n_tokens = self.layout.num_tokens
        tokens, present, context = self._tokens(states, prev)
        x = (tokens + context.unsqueeze(-2)).reshape(b * t, n_tokens, -1)
        keys = present.reshape(b * t, n_tokens)
        compact = set_tokens is not None and set_tokens < n_tokens
        if compact:  # (B T, k) positions of the present tokens, in list order (the header first)
            order = torch.argsort((~keys).to(torch.uint8), dim=-1, stable=True)[:, :set_tokens]
            x = x.gather(1, order.unsqueeze(-1).expand(-1, -1, x.shape[-1]))
            keys = keys.gather(1, order)
        x = self.drop(x)
        set_mask = keys.view(b * t, 1, 1, -1)  # attend to the scene's tokens only (header always)
        for block in self.set_blocks:
            x = block(x, set_mask)
        x = self.ln_set(x)
        if compact:
            x = x.new_zeros(b * t, n_tokens, x.shape[-1]).scatter(1, order.unsqueeze(-1).expand_as(x), x)
        allowed = available(present[..., 1:], self.layout)
        if self.cfg.action_mask:
            observed = observed_available(states, self.layout)
            allowed = torch.where(observed.any(-1, keepdim=True), allowed & observed, allowed)  # never all -inf
        return {"objects": x.view(b, t, n_tokens, -1), "present": present, "context": context, "allowed": allowed}

    def decide(self, steps: dict[str, torch.Tensor], timesteps: torch.Tensor, mask: torch.Tensor,
               segments: torch.Tensor | None = None, last_only: bool = False) -> torch.Tensor:
        """The episode half: the causal Transformer over ``encode_steps``' summaries and the pointer
        head; (B, T, POINTER_ACTIONS) logits, or (B, POINTER_ACTIONS) of the last step only."""
        objects, allowed, context = steps["objects"], steps["allowed"], steps["context"]
        if self.cfg.history:
            summary = objects[:, :, 0] + self.time_embed(timesteps.clamp(0, self.cfg.max_steps - 1)) + context
            z = self.drop(summary)
            if segments is not None:
                attn_mask = packed_causal_mask(mask, segments, 1)
            else:
                attn_mask = None if right_padded(mask) else padded_causal_mask(mask, 1)
            for block in self.blocks:
                z = block(z, attn_mask)
        else:
            z = objects[:, :, 0] + context
        if last_only:
            return self._head(z[:, -1:], objects[:, -1:], allowed[:, -1:])[:, 0]
        return self._head(z, objects, allowed)

    def _head(self, z: torch.Tensor, objects: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
        """The pointer head: (B, T, POINTER_ACTIONS) logits from the time encoder's ``z`` (B, T, d)
        and the set encoder's ``objects`` (B, T, 13, d); -inf where ``allowed`` (B, T,
        POINTER_ACTIONS) bool is False (absent objects; with ``action_mask`` the observed preconditions)."""
        z = self.ln_f(z)
        # object_head on [z, object] for every object, its first layer split in the z half
        # (once per step) and the object half: no (B, T, 12, 2d) concatenation
        first, activation, last = self.object_head
        d = z.shape[-1]
        hidden = F.linear(z, first.weight[:, :d], first.bias).unsqueeze(-2) + F.linear(objects[:, :, 1:], first.weight[:, d:])
        scores = last(activation(hidden))  # (B, T, pointer size, 3)
        c = self.layout.max_cubes
        cube_scores, slot_scores = scores[:, :, :c], scores[:, :, c:]
        logits = torch.cat([cube_scores[..., 0], cube_scores[..., 1], slot_scores[..., 2], self.put_down_head(z)], -1)
        return logits.masked_fill(~allowed, float("-inf"))

    def decide_next(self, step: dict[str, torch.Tensor], timestep: int, caches: list | None) -> tuple[torch.Tensor, list]:
        """``decide``'s last-step logits (B, POINTER_ACTIONS) for one new step (``encode_steps``
        of it, T = 1) at ``timestep`` after the steps whose keys and values ``caches`` holds (one
        entry per time layer; None at an episode's start); returns them with the updated caches.
        Inference only (no dropout); the same logits as ``decide`` over the whole history."""
        objects, allowed, context = step["objects"], step["allowed"], step["context"]
        caches = caches or [None] * len(self.blocks)
        if self.cfg.history:
            z = objects[:, :, 0] + self.time_embed.weight[min(timestep, self.cfg.max_steps - 1)] + context
            for i, block in enumerate(self.blocks):
                z, caches[i] = block.step(z, caches[i])
        else:
            z = objects[:, :, 0] + context
        return self._head(z, objects, allowed)[:, 0], caches

    def forward(self, states: torch.Tensor, actions: torch.Tensor, timesteps: torch.Tensor, mask: torch.Tensor,
                segments: torch.Tensor | None = None, set_tokens: int | None = None) -> torch.Tensor:
        t = states.shape[1]
        if t > self.cfg.max_steps and segments is None:
            raise ValueError(f"{t} steps exceed the model's max_steps {self.cfg.max_steps}")
        prev = torch.full_like(actions, -1)  # a model without the previous action blanks it in _tokens
        prev[:, 1:] = actions[:, :-1]
        prev = prev.masked_fill(~mask | (timesteps == 0), -1)
        return self.decide(self.encode_steps(states, prev, set_tokens), timesteps, mask, segments)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())


def max_set_tokens(states: torch.Tensor, layout: TokenLayout = OBJECT_LAYOUT) -> int:
    """The most tokens (header, present cubes and slots) a step of ``states`` (..., state width of
    ``layout``) has: the smallest ``set_tokens`` those steps can be encoded with."""
    lay = layout
    cubes = states[..., lay.cubes_start:lay.slots_start].reshape(*states.shape[:-1], lay.max_cubes, lay.cube_token_dim)
    slots = states[..., lay.slots_start:].reshape(*states.shape[:-1], lay.max_slots, lay.slot_token_dim)
    present = (cubes[..., 0] > 0.5).sum(-1) + (slots[..., 0] > 0.5).sum(-1)
    return 1 + int(present.max()) if present.numel() else 1


def available(objects_present: torch.Tensor, layout: TokenLayout = OBJECT_LAYOUT) -> torch.Tensor:
    """(..., padded actions) bool: the padded actions a scene has, from (..., pointer size) the
    presence of its cube tokens then slot tokens (put_down always)."""
    c = layout.max_cubes
    cubes, slots = objects_present[..., :c], objects_present[..., c:]
    return torch.cat([cubes, cubes, slots, torch.ones_like(cubes[..., :1])], -1)


def observed_available(states: torch.Tensor, layout: TokenLayout) -> torch.Tensor:
    """(..., padded actions) bool: the macro-actions whose preconditions hold as the observation
    shows them, from ``states`` (..., state width) of the ``rearrange`` layout: batched torch of
    ``rearrange_observation.observed_action_mask`` (``mask_of``, the one definition of the rule;
    ``tests/test_object_dt.py`` checks the two agree on recorded camera and true states). With the
    hand empty: pick a seen cube that is on the board and has nothing on it; holding: place it on
    another such cube whose level is below the height cap, at a place no known cube stands at, or
    down on the table (put_down)."""
    c, p = layout.max_cubes, layout.max_slots
    f, sf = layout.cube_fields, layout.slot_fields
    cubes = states[..., layout.cubes_start:layout.slots_start].reshape(*states.shape[:-1], c, layout.cube_token_dim)
    places = states[..., layout.slots_start:].reshape(*states.shape[:-1], p, layout.slot_token_dim)
    present = cubes[..., f["present"].start] > 0.5
    support = cubes[..., f["support"]]
    clear = present & (cubes[..., f["seen"].start] > 0.5) & (support[..., layout.support_kinds.index("off")] <= 0.5)
    on_cube = (cubes[..., f["support_at"]][..., :c] > 0.5) & present.unsqueeze(-1)  # (..., i, j): i rests on j
    clear = clear & ~on_cube.any(-2)
    holding = (states[..., layout.header_fields["holding"].start] > 0.5).unsqueeze(-1)
    held = present & (support[..., layout.support_kinds.index("held")] > 0.5)
    held = held & (held.cumsum(-1) == 1)  # the first cube seen in the hand, as read_observation's
    z = cubes[..., f["pose"].start + 2].double()
    level = torch.round((z - CUBE_HALF_SIZE) / (2 * CUBE_HALF_SIZE))
    place_on = clear & (level + 1 < MAX_TOWER_HEIGHT) & ~held
    place_at = (places[..., sf["present"].start] > 0.5) & (places[..., sf["occupied"].start] <= 0.5)
    pick = clear & ~holding
    return torch.cat([pick, place_on & holding, place_at & holding, holding], -1)
