"""Crowd encoders: observation (robot + N agents, T frames) -> per-agent and robot features.

Both encoders take the robot-centric observation of `navidiff.envs.transforms`, either as a
history window (``history = T >= 1``: robot (*b, T, 9), agents (*b, T, N, 7), mask and is_static
(*b, T, N)) or flat (``history = 0``: robot (*b, 9), agents (*b, N, 7), mask (*b, N), read as
T = 1). Any number of leading batch dims ``*b`` is accepted (GAE runs critics on (envs, steps)).

Outputs: ``agent_feat`` (*b, N+1, d), robot first (row 0), rows of padded agents (mask False at
the current frame) are exactly 0; ``robot_feat`` (*b, d).

The inputs of padded agent slots are zeroed before anything else, so no output depends on their
values; attention masks keep them out of every other token's keys. The robot token is always valid,
and a token always attends to itself, so no attention row is empty (no NaN, no -inf tricks).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

ROBOT_TYPE, HUMAN_TYPE, STATIC_TYPE = 0, 1, 2


def as_frames(
    robot: Tensor, agents: Tensor, mask: Tensor, is_static: Tensor, history: int
) -> tuple[tuple[int, ...], Tensor, Tensor, Tensor]:
    """Flattens leading batch dims and adds T = 1 for flat inputs (``history == 0``).

    Returns:
        the batch shape, robot (B, T, R), agent tokens (B, T, N, A + 1) = ``[agents, is_static]``
        with padded slots zeroed, and mask (B, T, N) bool.
    """
    lead = 1 if history == 0 else 2  # trailing non-batch dims of `robot`
    batch = tuple(robot.shape[:-lead])
    if history == 0:
        robot, agents, mask, is_static = (x.unsqueeze(len(batch)) for x in (robot, agents, mask, is_static))
    t, n = agents.shape[-3], agents.shape[-2]
    robot = robot.reshape(-1, t, robot.shape[-1])
    b = robot.shape[0]  # explicit: with N = 0 agent slots a -1 in the reshapes below would be ambiguous
    mask = mask.reshape(b, t, n).bool()
    static = is_static.reshape(b, t, n, 1).to(agents.dtype)
    tokens = torch.cat([agents.reshape(b, t, n, agents.shape[-1]), static], dim=-1)
    tokens = torch.where(mask.unsqueeze(-1), tokens, torch.zeros_like(tokens))
    return batch, robot, tokens, mask


class AttentionBlock(nn.Module):
    """Pre-LN transformer layer (self-attention + ReLU FFN), no dropout.

    Written out instead of `nn.TransformerEncoderLayer` so that train/eval and grad/no-grad run the
    same kernels (the PyTorch fast path would change the numbers and break PPO's ratio = 1).
    """

    def __init__(self, d_model: int, heads: int, ffn: int) -> None:
        super().__init__()
        self.heads = heads
        self.ln1, self.ln2 = nn.LayerNorm(d_model), nn.LayerNorm(d_model)
        self.qkv = nn.Linear(d_model, 3 * d_model)
        self.proj = nn.Linear(d_model, d_model)
        self.ffn = nn.Sequential(nn.Linear(d_model, ffn), nn.ReLU(), nn.Linear(ffn, d_model))

    def forward(self, x: Tensor, allowed: Tensor, last_only: bool = False, queries: slice | None = None) -> Tensor:
        """x (S, L, d), allowed bool (S, 1, L, L)-broadcastable (query, key) -> (S, L, d).

        ``last_only``: only the last position is a query -> (S, 1, d) (saves the FFN on the others).
        ``queries``: only these positions are queries -> (S, Q, d); their q projection alone is computed
        (the fast path's fusion layer, which needs the robot's two tokens only).
        """
        s, l, d = x.shape
        if queries is not None:
            h = self.ln1(x)
            w_q, w_kv = self.qkv.weight.split([d, 2 * d])
            b_q, b_kv = self.qkv.bias.split([d, 2 * d])
            k, v = F.linear(h, w_kv, b_kv).view(s, l, 2, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
            x = x[:, queries]
            q = F.linear(h[:, queries], w_q, b_q).view(s, x.shape[1], self.heads, d // self.heads).transpose(1, 2)
            allowed = allowed[..., queries, :]
        else:
            q, k, v = self.qkv(self.ln1(x)).view(s, l, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
            if last_only:
                q, allowed, x = q[:, :, -1:], allowed[..., -1:, :], x[:, -1:]
        a = F.scaled_dot_product_attention(q, k, v, attn_mask=allowed)
        x = x + self.proj(a.transpose(1, 2).reshape(s, x.shape[1], d))
        return x + self.ffn(self.ln2(x))

    def last_frame_query(self, x: Tensor, allowed: Tensor) -> Tensor:
        """Causal attention of the last frame over all frames, in the (B, T, M, d) layout: no transposes.

        x (B, T, M, d), allowed (B, T, M) bool (key (t, m) takes part; the query's own key always does)
        -> (B, M, d); equals ``forward`` on ``x.transpose(1, 2)`` sequences with ``last_only=True``.
        The single-query attention is written as broadcast products (cheaper than SDPA with one query).
        """
        b, t, m, d = x.shape
        hd = d // self.heads
        h = self.ln1(x)
        (w_q, w_k, w_v), (b_q, b_k, b_v) = self.qkv.weight.split(d), self.qkv.bias.split(d)
        q = F.linear(h[:, -1], w_q, b_q).view(b, 1, m, self.heads, hd)
        k = F.linear(h, w_k, b_k).view(b, t, m, self.heads, hd)  # separate products: contiguous k and v
        v = F.linear(h, w_v, b_v).view(b, t, m, self.heads, hd)
        score = (k * q).sum(-1) * hd ** -0.5  # (B, T, M, heads)
        own = torch.zeros(t, 1, dtype=torch.bool, device=x.device)
        own[-1] = True
        score = score.masked_fill(~(allowed | own).unsqueeze(-1), float("-inf"))
        a = (torch.softmax(score, dim=1).unsqueeze(-1) * v).sum(1)  # (B, M, heads, hd)
        y = x[:, -1] + self.proj(a.reshape(b, m, d))
        return y + self.ffn(self.ln2(y))


class AttentionStack(nn.Module):
    """``layers`` `AttentionBlock` s and a final LayerNorm (pre-LN convention)."""

    def __init__(self, d_model: int, heads: int, ffn: int, layers: int) -> None:
        super().__init__()
        self.blocks = nn.ModuleList(AttentionBlock(d_model, heads, ffn) for _ in range(layers))
        self.norm = nn.LayerNorm(d_model)

    def forward(self, x: Tensor, allowed: Tensor, last_only: bool = False, queries: slice | None = None) -> Tensor:
        """x (S, L, d), allowed (S, 1, L, L)-broadcastable -> (S, L, d), or (S, 1, d) if ``last_only``, or
        (S, Q, d) for ``queries`` (both apply to the last layer only)."""
        for i, block in enumerate(self.blocks):
            last = i == len(self.blocks) - 1
            x = block(x, allowed, last_only and last, queries if last else None)
        return self.norm(x)


def key_mask(valid: Tensor) -> Tensor:
    """valid (S, L) -> allowed (S, 1, L, L): a key takes part if valid or if it is the query itself."""
    eye = torch.eye(valid.shape[-1], dtype=torch.bool, device=valid.device)
    return (valid[:, None, None, :] | eye).contiguous()


class SpatialTemporalEncoder(nn.Module):
    """Spatial-temporal transformer over (agent, frame) tokens (model_design.md section 2.3).

    One token per (agent, frame), M = N + 1 agents: the robot from ``robot_rc`` (R = 9), agents
    from ``[agents_rc, is_static]`` (A + 1 = 8); type-specific Linear->ReLU to d, plus learned type
    (robot / human / static) and time embeddings. Then

    * spatial block ``Y_S``: per frame, attention over the M tokens (padded agents masked as keys);
    * temporal block ``Y_T``: per agent, causal attention over the T frames (frames where the
      agent is padded are masked as keys). ``stacked=True``: over ``Y_S`` (NaviSTAR's order,
      interactions of past frames reach the present); ``stacked=False``: over the embedded tokens,
      parallel to the spatial block, which then only runs on the last frame (about 2x cheaper);
    * fusion ``Y_F``: one attention layer over the 2M tokens ``{Y_S, Y_T}`` of a frame (with a
      learned source embedding), then Linear(2d -> d) per agent; padded agents' rows are 0.

    ``forward`` returns ``agent_feat = Y_F`` of the last frame (*b, M, d) and
    ``robot_feat = agent_feat[..., 0, :]`` (*b, d); ``frames`` returns ``Y_F`` at every frame
    (*b, T, M, d), where frame t depends on frames <= t only (``frames(...)[..., -1, :, :]`` equals
    ``forward(...)[0]``).
    """

    def __init__(
        self,
        n_agents: int,
        robot_dim: int,
        agent_dim: int,
        history: int,
        d_model: int = 64,
        heads: int = 4,
        ffn: int = 256,
        spatial_layers: int = 2,
        temporal_layers: int = 1,
        fusion_layers: int = 1,
        stacked: bool = False,
        fast: bool = True,
    ) -> None:
        super().__init__()
        if d_model % heads:
            raise ValueError(f"encoder.d_model={d_model} must be divisible by encoder.heads={heads}")
        self.n_agents, self.history, self.d_model, self.stacked = n_agents, history, d_model, bool(stacked)
        self.fast = bool(fast)  # the fast path (`robot_features`, layout-preserving temporal attention); False: reference
        self.robot_embed = nn.Sequential(nn.Linear(robot_dim, d_model), nn.ReLU())
        self.agent_embed = nn.Sequential(nn.Linear(agent_dim + 1, d_model), nn.ReLU())
        self.type_embed = nn.Embedding(3, d_model)
        self.time_embed = nn.Embedding(max(history, 1), d_model)
        self.source_embed = nn.Embedding(2, d_model)  # tells Y_S from Y_T tokens in the fusion layer
        self.spatial = AttentionStack(d_model, heads, ffn, spatial_layers)
        self.temporal = AttentionStack(d_model, heads, ffn, temporal_layers)
        self.fusion = AttentionStack(d_model, heads, ffn, fusion_layers)
        self.out = nn.Linear(2 * d_model, d_model)
        for emb in (self.type_embed, self.time_embed, self.source_embed):
            nn.init.normal_(emb.weight, std=0.02)

    def _embed(self, robot: Tensor, agents: Tensor, mask: Tensor, is_static: Tensor) -> tuple:
        """Inputs -> (batch shape, tokens x (B, T, M, d), valid (B, T, M) with the robot always valid)."""
        batch, robot, tokens, mask = as_frames(robot, agents, mask, is_static, self.history)
        b, t, n, _ = tokens.shape
        if t != self.time_embed.num_embeddings:
            raise ValueError(f"SpatialTemporalEncoder built for T={self.time_embed.num_embeddings} frames, got {t}")
        valid = torch.cat([mask.new_ones(b, t, 1), mask], dim=-1)
        if self.fast:  # the same rows as the lookup below, selected without an index tensor
            e = self.type_embed.weight
            agent = torch.where(tokens[..., -1:] > 0.5, e[STATIC_TYPE], e[HUMAN_TYPE])
            x = torch.cat([(self.robot_embed(robot) + e[ROBOT_TYPE]).unsqueeze(2), self.agent_embed(tokens) + agent], 2)
            return batch, x + self.time_embed.weight[:, None, :], valid
        kind = torch.cat([tokens.new_full((b, t, 1), ROBOT_TYPE), HUMAN_TYPE + tokens[..., -1]], -1)
        x = torch.cat([self.robot_embed(robot).unsqueeze(2), self.agent_embed(tokens)], dim=2)
        return batch, x + self.type_embed(kind.long()) + self.time_embed.weight[:, None, :], valid

    def _spatial(self, x: Tensor, valid: Tensor) -> Tensor:
        """x (B, T', M, d), valid (B, T', M) -> Y_S (B, T', M, d), each frame on its own."""
        b, t, m, d = x.shape
        return self.spatial(x.reshape(b * t, m, d), key_mask(valid.reshape(b * t, m))).view(b, t, m, d)

    def _temporal(self, x: Tensor, valid: Tensor, last_only: bool) -> Tensor:
        """x (B, T, M, d), valid (B, T, M) -> Y_T (B, T, M, d), or (B, 1, M, d) if ``last_only``."""
        if last_only and self.fast and len(self.temporal.blocks) == 1:
            return self.temporal.norm(self.temporal.blocks[0].last_frame_query(x, valid)).unsqueeze(1)
        b, t, m, d = x.shape
        causal = torch.ones(t, t, dtype=torch.bool, device=x.device).tril()
        allowed = key_mask(valid.transpose(1, 2).reshape(b * m, t)) & causal
        y = self.temporal(x.transpose(1, 2).reshape(b * m, t, d), allowed, last_only)
        return y.view(b, m, -1, d).transpose(1, 2)

    def _fuse(self, y_s: Tensor, y_t: Tensor, valid: Tensor, robot_only: bool = False) -> Tensor:
        """Y_S, Y_T (S, M, d), valid (S, M) -> Y_F (S, M, d), zero rows where not valid; (S, d) of the
        robot only if ``robot_only`` (the last fusion layer then has the robot's two tokens as its only queries)."""
        m = y_s.shape[1]
        z = torch.cat([y_s + self.source_embed.weight[0], y_t + self.source_embed.weight[1]], dim=1)
        allowed = key_mask(torch.cat([valid, valid], dim=1))
        if robot_only:  # tokens 0 (Y_S of the robot) and m (Y_T of the robot)
            z = self.fusion(z, allowed, queries=slice(0, m + 1, m))
            return self.out(torch.cat([z[:, 0], z[:, 1]], dim=-1))
        z = self.fusion(z, allowed)
        y_f = self.out(torch.cat([z[:, :m], z[:, m:]], dim=-1))
        return y_f * valid.unsqueeze(-1).to(y_f.dtype)

    def _last_frame(self, x: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
        """Embedded tokens -> Y_S, Y_T (B, M, d) of the last frame."""
        if self.stacked:
            y_s = self._spatial(x, valid)
            return y_s[:, -1], self._temporal(y_s, valid, last_only=True)[:, -1]
        return self._spatial(x[:, -1:], valid[:, -1:])[:, 0], self._temporal(x, valid, last_only=True)[:, -1]

    def robot_features(self, robot: Tensor, agents: Tensor, mask: Tensor, is_static: Tensor) -> Tensor:
        """-> robot_feat (*b, d) alone (= ``forward(...)[1]``), for heads that read no other agent's row.

        Fast path: the last fusion layer computes the robot's two queries only (of 2M); the reference
        (``fast=False``) runs ``forward``.
        """
        if not self.fast:
            return self.forward(robot, agents, mask, is_static)[1]
        batch, x, valid = self._embed(robot, agents, mask, is_static)
        y_s, y_t = self._last_frame(x, valid)
        return self._fuse(y_s, y_t, valid[:, -1], robot_only=True).reshape(*batch, self.d_model)

    def forward(self, robot: Tensor, agents: Tensor, mask: Tensor, is_static: Tensor) -> tuple[Tensor, Tensor]:
        """-> agent_feat (*b, N+1, d), robot_feat (*b, d) at the last frame."""
        batch, x, valid = self._embed(robot, agents, mask, is_static)
        y_f = self._fuse(*self._last_frame(x, valid), valid[:, -1])
        return y_f.reshape(*batch, *y_f.shape[1:]), y_f[:, 0].reshape(*batch, self.d_model)

    def frames(self, robot: Tensor, agents: Tensor, mask: Tensor, is_static: Tensor) -> Tensor:
        """-> Y_F at every frame (*b, T, N+1, d); frame t depends on frames <= t only."""
        batch, x, valid = self._embed(robot, agents, mask, is_static)
        y_s = self._spatial(x, valid)
        y_t = self._temporal(y_s if self.stacked else x, valid, last_only=False)
        b, t, m, d = x.shape
        y_f = self._fuse(y_s.reshape(b * t, m, d), y_t.reshape(b * t, m, d), valid.reshape(b * t, m))
        return y_f.view(*batch, t, m, d)


class MLPEncoder(nn.Module):
    """Deep-set encoder on the current (last) frame: fast, for tests, demos and baselines.

    Robot MLP on ``robot_rc`` -> e_r (d); per-agent MLP on ``[agents_rc, is_static]`` -> e_i (d),
    padded agents zeroed; masked mean and max pooling over agents;
    ``robot_feat = ReLU(Linear([e_r, mean, max]))`` (d); ``agent_feat = [e_r, e_1 .. e_N]``
    (B, N+1, d). Max pooling of ReLU features over zeroed padding equals the max over real agents
    and is 0 when there are none.
    """

    def __init__(
        self, n_agents: int, robot_dim: int, agent_dim: int, history: int, d_model: int = 64, hidden: int = 128
    ) -> None:
        super().__init__()
        self.n_agents, self.history, self.d_model = n_agents, history, d_model

        def mlp(i: int) -> nn.Sequential:
            return nn.Sequential(nn.Linear(i, hidden), nn.ReLU(), nn.Linear(hidden, d_model), nn.ReLU())

        self.robot_mlp, self.agent_mlp = mlp(robot_dim), mlp(agent_dim + 1)
        self.pool = nn.Sequential(nn.Linear(3 * d_model, d_model), nn.ReLU())

    def forward(self, robot: Tensor, agents: Tensor, mask: Tensor, is_static: Tensor) -> tuple[Tensor, Tensor]:
        """-> agent_feat (*b, N+1, d), robot_feat (*b, d) from the last frame."""
        batch, robot, tokens, mask = as_frames(robot, agents, mask, is_static, self.history)
        robot, tokens, mask = robot[:, -1], tokens[:, -1], mask[:, -1]
        e_r = self.robot_mlp(robot)
        m = mask.unsqueeze(-1).to(e_r.dtype)
        e_a = self.agent_mlp(tokens) * m
        mean = e_a.sum(1) / m.sum(1).clamp_min(1.0)
        robot_feat = self.pool(torch.cat([e_r, mean, e_a.amax(1) if e_a.shape[1] else torch.zeros_like(e_r)], -1))
        agent_feat = torch.cat([e_r.unsqueeze(1), e_a], dim=1)
        return agent_feat.reshape(*batch, *agent_feat.shape[1:]), robot_feat.reshape(*batch, self.d_model)


def count_parameters(module: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)

