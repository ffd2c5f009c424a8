"""Encoders of the learned crowd-navigation baselines: CADRL, SARL, RGL and DS-RNN (docs/baselines.md).

Each follows the encoder contract of `navidiff.models.encoder`: ``forward(robot, agents, mask,
is_static) -> (agent_feat (*b, N+1, d), robot_feat (*b, d))`` on a history window (``history = T``)
or flat inputs (``history = 0``, read as T = 1), robot row 0 of ``agent_feat`` equal to
``robot_feat``, rows of agents padded at the newest frame exactly 0, any leading batch dims. Inputs
go through `as_frames` first, so padded slots are zeros before any layer sees them; attention
weights of padded agents are exactly 0 (`masked_softmax`), so no output depends on their values.
CADRL, SARL and RGL read the newest frame only (as in their papers); DS-RNN runs over the window.

In their papers CADRL, SARL and RGL are value networks trained by value learning with a one-step
lookahead; here only their state encoders are kept, and navidiff's PPO trains them with the same
Gaussian head, critic, env and budget as the other policies.
"""
from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import Tensor, nn

from navidiff.models.encoder import as_frames
from navidiff.models.factory import _check_ints

__all__ = [
    "CADRLEncoder",
    "DSRNNEncoder",
    "RGLEncoder",
    "SARLEncoder",
    "make_cadrl_encoder",
    "make_dsrnn_encoder",
    "make_rgl_encoder",
    "make_sarl_encoder",
    "masked_softmax",
    "pair_mlp",
]


def mlp(sizes: Sequence[int], last_relu: bool = False) -> nn.Sequential:
    """Linear layers of widths ``sizes`` (input first) with ReLU between them (and after the last if asked)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if last_relu or i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def pair_mlp(seq: nn.Sequential, per_agent: Tensor, per_sample: Tensor, sample_first: bool) -> Tensor:
    """``seq(cat([per_sample expanded over agents, per_agent]))`` (``per_agent`` first if not ``sample_first``) without
    building the expanded input: the first Linear's columns of the per-sample part are applied once per sample and
    broadcast over the agents, which gives the same sum. (B, N, a), (B, s) -> (B, N, out)."""
    first, k = seq[0], per_sample.shape[-1]
    w_sample, w_agent = ((first.weight[:, :k], first.weight[:, k:]) if sample_first
                         else (first.weight[:, -k:], first.weight[:, :-k]))
    x = nn.functional.linear(per_agent, w_agent, first.bias) + nn.functional.linear(per_sample, w_sample).unsqueeze(1)
    for i in range(1, len(seq)):
        x = seq[i](x)
    return x


def masked_softmax(scores: Tensor, valid: Tensor, dim: int = -1) -> Tensor:
    """Softmax over the ``valid`` entries along ``dim``; invalid entries get exactly 0, all-invalid rows 0 (no NaN)."""
    filled = torch.where(valid, scores, torch.finfo(scores.dtype).min)
    return torch.softmax(filled, dim) * valid.to(scores.dtype)


def _newest(robot: Tensor, agents: Tensor, mask: Tensor, is_static: Tensor, history: int) -> tuple:
    """-> batch shape, robot (B, R), tokens (B, N, A + 1) (padded rows 0), mask (B, N) of the newest frame."""
    batch, robot, tokens, mask = as_frames(robot, agents, mask, is_static, history)
    return batch, robot[:, -1], tokens[:, -1], mask[:, -1]


def _out(batch: tuple[int, ...], agent_feat: Tensor, robot_feat: Tensor) -> tuple[Tensor, Tensor]:
    """(B, N+1, d), (B, d) -> (*b, N+1, d), (*b, d)."""
    return agent_feat.reshape(*batch, *agent_feat.shape[1:]), robot_feat.reshape(*batch, robot_feat.shape[-1])


class CADRLEncoder(nn.Module):
    """CADRL (Chen et al. 2017): a pairwise network on the robot and its nearest human.

    Newest frame only. The nearest agent is the real (mask True), non-static (unless
    ``include_static``) agent with the smallest centre distance ``|(px', py')|``;
    ``robot_feat = MLP([robot_rc, nearest agent's [agents_rc, is_static]])`` (d). With no such agent
    the agent half of the input is a learned vector ``empty`` (the network still sees the robot).
    ``agent_feat``: row 0 and the nearest agent's row are ``robot_feat``, every other row 0.
    `pair_features` gives the pair network on every agent instead (CrowdNav's ``cadrl.py`` scores a
    state with several humans by the minimum of the pair values: ``algo.pair_pooling=min``).
    """

    def __init__(self, n_agents: int, robot_dim: int, agent_dim: int, history: int, d_model: int = 32,
                 hidden: Sequence[int] = (64, 64), include_static: bool = False) -> None:
        super().__init__()
        self.n_agents, self.history, self.d_model, self.include_static = n_agents, history, d_model, bool(include_static)
        self.value = mlp([robot_dim + agent_dim + 1, *hidden, d_model])
        self.empty = nn.Parameter(0.1 * torch.randn(agent_dim + 1))

    def _eligible(self, tokens: Tensor, mask: Tensor) -> Tensor:
        """(B, N) the agents CADRL pairs the robot with: real, and non-static unless ``include_static``."""
        return mask if self.include_static else mask & (tokens[..., -1] == 0)

    def forward(self, robot: Tensor, agents: Tensor, mask: Tensor, is_static: Tensor) -> tuple[Tensor, Tensor]:
        """-> agent_feat (*b, N+1, d), robot_feat (*b, d) from the newest frame."""
        batch, robot, tokens, mask = _newest(robot, agents, mask, is_static, self.history)
        b, n = mask.shape
        eligible = self._eligible(tokens, mask)
        if n:
            dist = torch.linalg.vector_norm(tokens[..., 0:2], dim=-1)
            nearest = torch.where(eligible, dist, torch.inf).argmin(-1)  # (B,), arbitrary when none is eligible
            pick = nn.functional.one_hot(nearest, n).to(robot.dtype) * eligible.any(-1, keepdim=True)
        else:
            pick = robot.new_zeros(b, 0)
        found = pick.sum(-1, keepdim=True) > 0
        other = torch.where(found, torch.einsum("bn,bnf->bf", pick, tokens), self.empty.expand(b, -1))
        robot_feat = self.value(torch.cat([robot, other], dim=-1))
        rows = pick.unsqueeze(-1) * robot_feat.unsqueeze(1)
        return _out(batch, torch.cat([robot_feat.unsqueeze(1), rows], dim=1), robot_feat)

    def pair_features(self, robot: Tensor, agents: Tensor, mask: Tensor, is_static: Tensor
                      ) -> tuple[tuple[int, ...], Tensor, Tensor, Tensor]:
        """-> batch shape, pair features (B, N, d) of the robot with every agent, eligible (B, N) (the agents
        ``forward`` may pick as nearest), and the no-agent feature (B, d) (``empty`` as the agent half)."""
        batch, robot, tokens, mask = _newest(robot, agents, mask, is_static, self.history)
        eligible = self._eligible(tokens, mask)
        pairs = pair_mlp(self.value, tokens, robot, sample_first=True)  # value([robot_rc, agent_i]) for every i
        alone = self.value(torch.cat([robot, self.empty.expand(robot.shape[0], -1)], dim=-1))
        return batch, pairs, eligible, alone


class SARLEncoder(nn.Module):
    """SARL (Chen et al. 2019, CrowdNav): socially attentive pooling of robot-human pair embeddings.

    Newest frame only. Per agent ``i``: ``e_i = MLP1([robot_rc, agent_i])`` (ReLU output),
    ``h_i = MLP2(e_i)`` (d); score ``s_i = MLP3([e_i, mean_j e_j])`` (the mean over real agents,
    CrowdNav's ``with_global_state``), weights ``a = softmax(s)`` over real agents; crowd feature
    ``c = sum_i a_i h_i`` (0 without agents); ``robot_feat = MLP4([robot_rc, c])`` (d);
    ``agent_feat = [robot_feat, h_1 .. h_N]`` with padded rows 0.
    """

    def __init__(self, n_agents: int, robot_dim: int, agent_dim: int, history: int, d_model: int = 32,
                 mlp1: Sequence[int] = (64, 64), mlp2: Sequence[int] = (64,), attention: Sequence[int] = (64, 64),
                 mlp3: Sequence[int] = (64, 64)) -> None:
        super().__init__()
        self.n_agents, self.history, self.d_model = n_agents, history, d_model
        self.mlp1 = mlp([robot_dim + agent_dim + 1, *mlp1], last_relu=True)
        self.mlp2 = mlp([mlp1[-1], *mlp2, d_model])
        self.attention = mlp([2 * mlp1[-1], *attention, 1])
        self.attention[-1].bias = None  # a constant shift of all scores leaves the softmax unchanged: no gradient
        self.mlp3 = mlp([robot_dim + d_model, *mlp3, d_model])

    def forward(self, robot: Tensor, agents: Tensor, mask: Tensor, is_static: Tensor) -> tuple[Tensor, Tensor]:
        """-> agent_feat (*b, N+1, d), robot_feat (*b, d) from the newest frame."""
        batch, robot, tokens, mask = _newest(robot, agents, mask, is_static, self.history)
        m = mask.unsqueeze(-1).to(robot.dtype)
        e = pair_mlp(self.mlp1, tokens, robot, sample_first=True)  # mlp1([robot_rc, agent_i])
        h = self.mlp2(e) * m
        mean = (e * m).sum(1) / m.sum(1).clamp_min(1.0)
        scores = pair_mlp(self.attention, e, mean, sample_first=False).squeeze(-1)  # attention([e_i, mean])
        crowd = torch.einsum("bn,bnd->bd", masked_softmax(scores, mask), h)
        robot_feat = self.mlp3(torch.cat([robot, crowd], dim=-1))
        return _out(batch, torch.cat([robot_feat.unsqueeze(1), h], dim=1), robot_feat)


class RGLEncoder(nn.Module):
    """RGL (Chen et al. 2020): graph convolutions over a learned robot-crowd relation matrix.

    Newest frame only. Node features ``X`` (B, N+1, d): robot MLP on ``robot_rc``, human MLP on
    ``[agents_rc, is_static]``; relation matrix ``A = softmax_rows(X W_a X^T)`` over real nodes
    (RGL's embedded-Gaussian similarity; the robot is always real, so no row is empty), computed
    once; ``layers`` graph convolutions ``H' = ReLU(A H W_l)`` (``+ H`` if ``skip``, RGL's code and the default) from ``H = X``.
    ``agent_feat`` = the last ``H`` with padded rows 0; ``robot_feat`` = its robot row.
    """

    def __init__(self, n_agents: int, robot_dim: int, agent_dim: int, history: int, d_model: int = 32,
                 hidden: int = 64, layers: int = 2, skip: bool = True) -> None:
        super().__init__()
        self.n_agents, self.history, self.d_model, self.skip = n_agents, history, d_model, bool(skip)
        self.robot_mlp = mlp([robot_dim, hidden, d_model], last_relu=True)
        self.human_mlp = mlp([agent_dim + 1, hidden, d_model], last_relu=True)
        self.relation = nn.Linear(d_model, d_model, bias=False)
        self.gcn = nn.ModuleList(nn.Linear(d_model, d_model, bias=False) for _ in range(layers))

    def forward(self, robot: Tensor, agents: Tensor, mask: Tensor, is_static: Tensor) -> tuple[Tensor, Tensor]:
        """-> agent_feat (*b, N+1, d), robot_feat (*b, d) from the newest frame."""
        batch, robot, tokens, mask = _newest(robot, agents, mask, is_static, self.history)
        valid = torch.cat([mask.new_ones(mask.shape[0], 1), mask], dim=1)
        keep = valid.unsqueeze(-1).to(robot.dtype)
        x = torch.cat([self.robot_mlp(robot).unsqueeze(1), self.human_mlp(tokens)], dim=1) * keep
        adj = masked_softmax(self.relation(x) @ x.transpose(1, 2), valid.unsqueeze(1))
        h = x
        for layer in self.gcn:
            h = (torch.relu(adj @ layer(h)) + (h if self.skip else 0.0)) * keep
        return _out(batch, h, h[:, 0])


class DSRNNEncoder(nn.Module):
    """DS-RNN (Liu et al. 2021): spatial-edge, temporal-edge and node GRUs with robot-to-edge attention.

    Over the T frames of the window (one step for ``history = 0``), from zero states:

    * temporal edge: ``u_t = GRU_T(Emb_T(robot_rc_t), u_{t-1})`` (``edge_size``);
    * spatial edges (one per agent, shared weights): ``z_{i,t} = GRU_S(Emb_S([agents_rc, is_static]_{i,t}),
      z_{i,t-1})`` (``edge_size``); the state of an agent padded at frame t is reset to 0;
    * attention of the temporal edge over the spatial edges of frame t: scores
      ``<W_q u_t, W_k z_{i,t}> / sqrt(attention)`` softmaxed over agents real at t,
      ``s_t = sum_i a_i W_v z_{i,t}`` (d; 0 without agents);
    * node: ``g_t = GRU_N([Emb_N(robot_rc_t), Emb_E([u_t, s_t])], g_{t-1})`` (d).

    ``robot_feat = g_T``; ``agent_feat = [g_T, W_v z_{1,T} .. W_v z_{N,T}]`` with padded rows 0.
    """

    def __init__(self, n_agents: int, robot_dim: int, agent_dim: int, history: int, d_model: int = 32,
                 edge_size: int = 32, embed: int = 32, attention: int = 32) -> None:
        super().__init__()
        self.n_agents, self.history, self.d_model = n_agents, history, d_model
        self.temporal_embed = mlp([robot_dim, embed], last_relu=True)
        self.temporal_rnn = nn.GRUCell(embed, edge_size)
        self.spatial_embed = mlp([agent_dim + 1, embed], last_relu=True)
        self.spatial_rnn = nn.GRUCell(embed, edge_size)
        # no key bias: <q, b_k> is the same for every agent, a shift the softmax ignores (it would get no gradient)
        self.query, self.key = nn.Linear(edge_size, attention), nn.Linear(edge_size, attention, bias=False)
        self.value = nn.Linear(edge_size, d_model)
        self.node_embed = mlp([robot_dim, embed], last_relu=True)
        self.edge_embed = mlp([edge_size + d_model, embed], last_relu=True)
        self.node_rnn = nn.GRUCell(2 * embed, d_model)

    def forward(self, robot: Tensor, agents: Tensor, mask: Tensor, is_static: Tensor) -> tuple[Tensor, Tensor]:
        """-> agent_feat (*b, N+1, d), robot_feat (*b, d) after the last frame of the window."""
        batch, robot, tokens, mask = as_frames(robot, agents, mask, is_static, self.history)
        b, t, n, _ = tokens.shape
        keep = mask.unsqueeze(-1).to(robot.dtype)
        x_s = self.spatial_embed(tokens)  # (B, T, N, E), all frames at once; only the recurrences loop
        x_t, x_n = self.temporal_embed(robot), self.node_embed(robot)
        u = robot.new_zeros(b, self.temporal_rnn.hidden_size)
        z = robot.new_zeros(b * n, self.spatial_rnn.hidden_size)
        g = robot.new_zeros(b, self.d_model)
        for k in range(t):  # loop over the (<= T) frames of the window, never over envs or agents
            u = self.temporal_rnn(x_t[:, k], u)
            z = self.spatial_rnn(x_s[:, k].reshape(b * n, x_s.shape[-1]), z) * keep[:, k].reshape(b * n, 1)
            z_k = z.view(b, n, z.shape[-1])
            scores = torch.einsum("ba,bna->bn", self.query(u), self.key(z_k)) / math.sqrt(self.key.out_features)
            v = self.value(z_k) * keep[:, k]
            s = torch.einsum("bn,bnd->bd", masked_softmax(scores, mask[:, k]), v)
            g = self.node_rnn(torch.cat([x_n[:, k], self.edge_embed(torch.cat([u, s], dim=-1))], dim=-1), g)
        return _out(batch, torch.cat([g.unsqueeze(1), v], dim=1), g)


def _check_sizes(builder: str, **fields: int | Sequence[int]) -> None:
    """`_check_ints` on ints and on each entry of lists (named ``field[i]``); lists must not be empty."""
    flat: dict[str, int] = {}
    for name, value in fields.items():
        if isinstance(value, (list, tuple)):
            if not value:
                raise ValueError(f"{builder}: {name}=[]: needs at least one width")
            flat.update({f"{name}[{i}]": v for i, v in enumerate(value)})
        else:
            flat[name] = value
    _check_ints(builder, **flat)


def make_cadrl_encoder(*, n_agents: int, robot_dim: int, agent_dim: int, history: int, d_model: int = 32,
                       hidden: Sequence[int] = (64, 64), include_static: bool = False) -> CADRLEncoder:
    """`CADRLEncoder` (``model/encoder=cadrl``) on the newest frame."""
    _check_sizes("encoder(cadrl)", d_model=d_model, hidden=list(hidden))
    return CADRLEncoder(n_agents, robot_dim, agent_dim, history, d_model, tuple(hidden), include_static)


def make_sarl_encoder(*, n_agents: int, robot_dim: int, agent_dim: int, history: int, d_model: int = 32,
                      mlp1: Sequence[int] = (64, 64), mlp2: Sequence[int] = (64,),
                      attention: Sequence[int] = (64, 64), mlp3: Sequence[int] = (64, 64)) -> SARLEncoder:
    """`SARLEncoder` (``model/encoder=sarl``) on the newest frame."""
    _check_sizes("encoder(sarl)", d_model=d_model, mlp1=list(mlp1), mlp2=list(mlp2), attention=list(attention),
                 mlp3=list(mlp3))
    return SARLEncoder(n_agents, robot_dim, agent_dim, history, d_model, tuple(mlp1), tuple(mlp2), tuple(attention),
                       tuple(mlp3))


def make_rgl_encoder(*, n_agents: int, robot_dim: int, agent_dim: int, history: int, d_model: int = 32,
                     hidden: int = 64, layers: int = 2, skip: bool = True) -> RGLEncoder:
    """`RGLEncoder` (``model/encoder=rgl``) on the newest frame."""
    _check_sizes("encoder(rgl)", d_model=d_model, hidden=hidden, layers=layers)
    return RGLEncoder(n_agents, robot_dim, agent_dim, history, d_model, hidden, layers, skip)


def make_dsrnn_encoder(*, n_agents: int, robot_dim: int, agent_dim: int, history: int, d_model: int = 32,
                       edge_size: int = 32, embed: int = 32, attention: int = 32) -> DSRNNEncoder:
    """`DSRNNEncoder` (``model/encoder=dsrnn``) over the history window (one step for ``history`` 0)."""
    _check_sizes("encoder(dsrnn)", d_model=d_model, edge_size=edge_size, embed=embed, attention=attention)
    return DSRNNEncoder(n_agents, robot_dim, agent_dim, history, d_model, edge_size, embed, attention)
