"""PGND (Zhang et al., RSS 2025: particle-grid neural dynamics), adapted to 3D point track
completion.

A PointNet turns every particle's state into a feature; the cells of a sparse
grid around the object particles average the features of the particles within a
radius; a positionally encoded MLP turns each cell's position and feature into a
velocity; quadratic B-splines carry the grid velocities back to the particles,
which move by x += dt v and are clamped to the box. One :meth:`PGND.step` is one
step of the rollout (:mod:`baselines.rollout`), following kywind/pgnd:

1. Positions go into the simulation box: u = 0.5 + ``box_scale`` * x, with x in
   the loader's normalized units (the object's 99th-percentile radius is 1) and u
   in the original's box of ``grid_size`` cells of ``dx`` (50 cells of 0.02, a unit
   box). Every length of the config (``dx``, ``radius``, ``cond_radius``) is in box
   units, as in the original.
2. Per particle (object and conditioning): its position, velocity and
   ``history_steps - 1`` history frames (position and velocity), positions
   centred on the particles' mean, velocities (box units per ``dt``) times
   ``input_scale``. Velocities come from displacements: an object particle's
   velocity at frame t is its displacement t-1 -> t over dt (zero before frame
   0: the benchmark gives no motion history); a conditioning particle's is its
   given displacement t -> t + 1 over dt (the original's gripper velocity).
3. A PointNet with an input transform (a 3x3 transform of the positions predicted
   from all channels), per-point layers 64, 128, ``feature_dim`` with batch norm.
4. The cells read by the object particles (the 3 x 3 x 3 B-spline stencil of
   each) average the features of the particles within ``radius``
   (:func:`average_features`), or all take the max-pooled global feature when
   ``radius <= 0``.
5. An MLP of the positional encoding of the cell's position and its feature
   (``decoder_layers`` layers of width ``hidden``, then ``hidden / 2``) outputs
   the cell's velocity.
6. Cells within ``wall_cells`` of a box face lose their velocity into it; cells
   within ``cond_radius`` of a conditioning particle take its velocity (the
   original's gripper override).
7. Grid to particles by quadratic B-spline weights (:func:`bspline_weights`),
   x += dt v, clamped ``clip_cells`` cells inside the box; with
   ``particle_forcing``, object particles within ``cond_radius`` of a
   conditioning particle move with it (the original's gripper forcing).

Conditioning particles are both appended particles with their velocities (in the
PointNet and the cell averages) and grid-velocity overrides; the rollout keeps
them on their tracks. Trained with the original's loss: 100 x the mean squared
position error in box units, summed over the rollout steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import nn

from baselines.entry import BaselineEntry, make_baseline_entry
from baselines.losses import position_mse
from baselines.rollout import ROLE_CONDITIONING, ParticleConfig, ParticleDynamics, StepInput
from baselines.task import BaselineRunConfig, BaselineTask

__all__ = ["PGND", "PGNDConfig", "PGNDRunConfig", "PGNDTask", "average_features",
           "bspline_weights", "make_entry", "near_conditioning", "override_velocities",
           "positional_encoding", "stencil", "touched_cells", "wall_velocities"]

#: the original's margin of the particle clamp [box units]
_CLAMP_EPS = 1e-7
#: the original's guard of the cell average's division
_COUNT_EPS = 1e-5


@dataclass
class PGNDConfig(ParticleConfig):
    """The PGND network, its grid and its loss (``[model]`` of its TOML). Lengths in box
    units (the original's unit box) unless a comment says otherwise."""

    #: object particles P (the original: 1000; 256 keeps a CPU step affordable)
    num_particles: int = 256
    #: displacements each particle carries: its velocity and history_steps - 1 history
    #: frames (the original's 2 history frames: 3)
    history_steps: int = 3
    #: box units per normalized unit: u = 0.5 + box_scale * x (0.15: an object of radius 1
    #: spans 15 of the 50 cells, and the box holds |x| < 3.3)
    box_scale: float = 0.15
    #: grid cells per axis
    grid_size: int = 50
    #: cell size
    dx: float = 0.02
    #: time step of x += dt v (one frame)
    dt: float = 0.1
    #: cells average the features of particles within this radius (<= 0: the global feature)
    radius: float = 0.2
    #: PointNet feature width
    feature_dim: int = 64
    #: widest layer of the input transform (its head: width / 2, width / 4)
    stn_width: int = 1024
    #: width of the grid-velocity MLP
    hidden: int = 64
    #: layers of width ``hidden`` in the grid-velocity MLP (at most 5)
    decoder_layers: int = 2
    #: frequencies of the positional encoding beyond int(log2(1 / dx))
    pe_extra: int = 0
    #: velocities into the PointNet are multiplied by this
    input_scale: float = 2.0
    #: grid velocities out of the MLP are multiplied by this
    output_scale: float = 1.0
    #: cells this close to a box face lose their velocity into it
    wall_cells: int = 3
    #: particles are clamped this many cells inside the box
    clip_cells: float = 1.5
    #: cells (and, with particle_forcing, object particles) within this distance of a
    #: conditioning particle move with it (the original's gripper radius)
    cond_radius: float = 0.04
    #: object particles within cond_radius of a conditioning particle move with it
    particle_forcing: bool = True
    #: the loss: this times the position MSE in box units, summed over rollout steps
    loss_weight: float = 100.0

    def validate(self) -> None:
        super().validate()
        if self.history_steps < 1:
            raise ValueError("history_steps must be >= 1 (the velocity is the last "
                             f"displacement), got {self.history_steps}")
        if self.grid_size < 4 or self.dx <= 0 or self.dt <= 0 or self.box_scale <= 0:
            raise ValueError("grid_size must be >= 4; dx, dt and box_scale > 0")
        if not 1 <= self.decoder_layers <= 5:
            raise ValueError("decoder_layers must lie in 1..5 (the original's skip "
                             f"connection starts at 6), got {self.decoder_layers}")
        if self.stn_width < 4 or self.feature_dim < 1 or self.hidden < 2:
            raise ValueError("stn_width must be >= 4, feature_dim >= 1, hidden >= 2")
        if not 0 <= self.clip_cells < self.grid_size / 2 or self.wall_cells < 0:
            raise ValueError("clip_cells must lie in [0, grid_size / 2), wall_cells >= 0")
        if self.cond_radius < 0 or self.loss_weight <= 0 or self.pe_extra < 0:
            raise ValueError("cond_radius and pe_extra must be >= 0, loss_weight > 0")

    @property
    def pe_frequencies(self) -> int:
        """Frequencies of the positional encoding (the original: int(log2(1 / dx)))."""
        return int(math.log2(1.0 / self.dx)) + self.pe_extra


# ------------------------------------------------------------------- grid pieces
def bspline_weights(p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Quadratic B-spline stencil of positions p (..., 3) in cell units (node i at i).

    Returns:
        base (..., 3) int64, the first of the 3 nodes per axis (base = floor(p - 0.5));
        weights (..., 3, 3) [axis, node base + j], summing to 1 per axis, with
        sum_j w_j (base + j) = p (linear fields are reproduced).
    """
    base = torch.floor(p - 0.5)
    f = p - base  # (..., 3) in [0.5, 1.5)
    w = torch.stack([0.5 * (1.5 - f) ** 2, 0.75 - (f - 1.0) ** 2, 0.5 * (f - 0.5) ** 2], dim=-1)
    return base.long(), w


_OFFSETS = torch.stack(torch.meshgrid(*[torch.arange(3)] * 3, indexing="ij"), -1).reshape(27, 3)


def stencil(base: torch.Tensor, w: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The 27 nodes of each stencil: indices (..., 27, 3) int64 and weights (..., 27)
    (the product of the three axes' weights)."""
    off = _OFFSETS.to(base.device)  # (27, 3)
    idx = base[..., None, :] + off  # (..., 27, 3)
    wx, wy, wz = (w[..., a, :] for a in range(3))  # (..., 3) each
    weight = wx[..., off[:, 0]] * wy[..., off[:, 1]] * wz[..., off[:, 2]]  # (..., 27)
    return idx, weight


def touched_cells(idx: torch.Tensor, n: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The distinct cells of each batch row's stencils.

    Args:
        idx: node indices (B, P, S, 3) in 0..n-1 (S nodes per particle).
        n: cells per axis.

    Returns:
        cells (B, G, 3) int64, each row's distinct cells in lexicographic order, padded
        with cell (0, 0, 0); valid (B, G) bool, False for padding; slot (B, P, S) int64,
        where each node is in its row's cells.
    """
    B = idx.shape[0]
    lin = (idx[..., 0] * n + idx[..., 1]) * n + idx[..., 2]  # (B, P, S)
    rows = torch.arange(B, device=idx.device)[:, None, None]
    keys, inverse = torch.unique(lin + rows * n ** 3, sorted=True, return_inverse=True)
    row = keys // n ** 3  # (U,)
    counts = torch.bincount(row, minlength=B)  # (B,)
    start = counts.cumsum(0) - counts
    pos = torch.arange(keys.numel(), device=idx.device) - start[row]  # (U,) place in its row
    G = int(counts.max())
    cell_lin = torch.zeros(B, G, dtype=torch.long, device=idx.device)
    cell_lin[row, pos] = keys % n ** 3
    valid = torch.zeros(B, G, dtype=torch.bool, device=idx.device)
    valid[row, pos] = True
    cells = torch.stack([cell_lin // (n * n), (cell_lin // n) % n, cell_lin % n], dim=-1)
    return cells, valid, pos[inverse].reshape(lin.shape)


def _sq_dist(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Exact squared distances (B, Q, S) of a (B, Q, 3) and b (B, S, 3) in fp32, axis by
    axis (no |a|^2 + |b|^2 - 2ab cancellation; on a GPU far faster than ``torch.cdist``'s
    direct kernel, which took 20 ms a call at the GPU config's 32 x ~5000 x 1000)."""
    a, b = a.float(), b.float()
    d = (a[..., 0, None] - b[:, None, :, 0]).square()
    for axis in (1, 2):
        d += (a[..., axis, None] - b[:, None, :, axis]).square()
    return d


def average_features(cell_pos: torch.Tensor, cell_valid: torch.Tensor, pos: torch.Tensor,
                     valid: torch.Tensor, feat: torch.Tensor, radius: float) -> torch.Tensor:
    """Each cell's mean feature of the valid particles closer than ``radius`` (0 if none).

    Args:
        cell_pos: cell positions (B, G, 3); cell_valid: (B, G) bool.
        pos: particle positions (B, M, 3), the same units; valid: (B, M) bool.
        feat: particle features (B, M, C).
        radius: the neighbourhood radius.

    Returns:
        (B, G, C): sum_j [d_gj < r] f_j / (count_g + 1e-5) (the original's average).
    """
    near = _sq_dist(cell_pos, pos) < radius * radius  # (B, G, M)
    near = near & valid[:, None, :] & cell_valid[:, :, None]
    w = near.float()
    count = w.sum(dim=-1, keepdim=True)  # (B, G, 1)
    return (w @ feat) / (count + _COUNT_EPS)  # (B, G, C); the sum under autocast in bf16


def wall_velocities(v: torch.Tensor, cells: torch.Tensor, n: int, wall: int) -> torch.Tensor:
    """Grid velocities (B, G, 3) with the components into a face removed in the cells
    (B, G, 3) near it: index < wall moving down, index > n - wall moving up (the
    original's frictionless walls)."""
    into = ((cells < wall) & (v < 0)) | ((cells > n - wall) & (v > 0))
    return v.masked_fill(into, 0.0)


def override_velocities(v: torch.Tensor, cell_pos: torch.Tensor, cond_pos: torch.Tensor,
                        cond_vel: torch.Tensor, cond_valid: torch.Tensor,
                        radius: float) -> torch.Tensor:
    """Cells within ``radius`` of a valid conditioning particle take its velocity (the
    nearest one's when several are that close).

    Args:
        v: grid velocities (B, G, 3); cell_pos: (B, G, 3).
        cond_pos, cond_vel: conditioning particles' positions and velocities (B, K, 3).
        cond_valid: (B, K) bool.
        radius: the override radius, the units of the positions.

    Returns:
        the velocities (B, G, 3).
    """
    hit, nearest = near_conditioning(cell_pos, cond_pos, cond_valid, radius)
    given = torch.gather(cond_vel, 1, nearest[..., None].expand(-1, -1, 3))  # (B, G, 3)
    return torch.where(hit[..., None], given.to(v.dtype), v)


def near_conditioning(x: torch.Tensor, cond_pos: torch.Tensor, cond_valid: torch.Tensor,
                      radius: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Which points x (B, Q, 3) lie within ``radius`` of a valid conditioning particle
    (B, Q) bool, and the nearest one's index (B, Q) int64."""
    B, Q, _ = x.shape
    if cond_pos.shape[1] == 0:  # (no host read of cond_valid: an all-invalid row hits none)
        return (torch.zeros(B, Q, dtype=torch.bool, device=x.device),
                torch.zeros(B, Q, dtype=torch.long, device=x.device))
    d = torch.cdist(x.float(), cond_pos.float(), compute_mode="donot_use_mm_for_euclid_dist")
    d = d.masked_fill(~cond_valid[:, None, :], float("inf"))  # (B, Q, K)
    dmin, nearest = d.min(dim=-1)
    return dmin < radius, nearest


def positional_encoding(x: torch.Tensor, num_freqs: int) -> torch.Tensor:
    """[x, sin(2^k x), cos(2^k x) for k < num_freqs] of x (..., 3): (..., 3 + 6 num_freqs)."""
    out = [x]
    for k in range(num_freqs):
        out += [torch.sin(x * 2.0 ** k), torch.cos(x * 2.0 ** k)]
    return torch.cat(out, dim=-1)


# ---------------------------------------------------------------------- networks
def _layer(d_in: int, d_out: int, *, relu: bool = True) -> list[nn.Module]:
    """A per-point (1x1 conv) or fully connected layer with batch norm."""
    return [nn.Linear(d_in, d_out), nn.BatchNorm1d(d_out)] + ([nn.ReLU()] if relu else [])


def _masked_max(h: torch.Tensor, valid: torch.Tensor,
                where: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
    """Max over each row's valid points of packed features h (V, C): (B, C); ``where`` is
    ``valid.nonzero(as_tuple=True)`` when the caller has it (one host read fewer)."""
    full = h.new_full((*valid.shape, h.shape[-1]), float("-inf"))
    full[where if where is not None else valid] = h
    return full.amax(dim=1)


class InputTransform(nn.Module):
    """PointNet's input transform: a 3x3 matrix per sample from all input channels.

    Per-point layers 64, 128, ``width`` (batch norm, ReLU), a max over the valid
    points, layers width / 2, width / 4 and a linear map to 9 numbers added to the
    identity.
    """

    def __init__(self, channels: int, width: int):
        super().__init__()
        self.points = nn.Sequential(*_layer(channels, 64), *_layer(64, 128), *_layer(128, width))
        self.head = nn.Sequential(*_layer(width, width // 2), *_layer(width // 2, width // 4),
                                  nn.Linear(width // 4, 9))

    def forward(self, h: torch.Tensor, valid: torch.Tensor,
                where: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
        """Packed per-point inputs h (V, C) of the valid rows of (B, M): (B, 3, 3)."""
        pooled = _masked_max(self.points(h), valid, where)  # (B, width)
        eye = torch.eye(3, device=h.device, dtype=pooled.dtype).reshape(1, 9)
        return (self.head(pooled) + eye).reshape(-1, 3, 3)


class PointNetEncoder(nn.Module):
    """PointNet with an input transform on the first 3 channels (the positions).

    Batch norm runs over the valid points only (they are packed before the
    per-point layers), so padded conditioning slots change nothing.
    """

    def __init__(self, channels: int, feature_dim: int, stn_width: int, *, global_feat: bool):
        super().__init__()
        self.global_feat = global_feat
        self.stn = InputTransform(channels, stn_width)
        self.points = nn.Sequential(*_layer(channels, 64), *_layer(64, 128),
                                    *_layer(128, feature_dim, relu=False))

    def forward(self, x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """Inputs x (B, M, C) -> per-point features (B, M, F) (0 at invalid rows), or the
        global feature (B, F)."""
        where = valid.nonzero(as_tuple=True)  # the one host read of the packing
        h = x[where]  # (V, C)
        trans = self.stn(h, valid, where)  # (B, 3, 3)
        xyz = torch.bmm(h[:, None, :3], trans[where[0]].to(h.dtype))[:, 0]  # (V, 3)
        f = self.points(torch.cat([xyz, h[:, 3:]], dim=-1))  # (V, F)
        if self.global_feat:
            return _masked_max(f, valid, where)
        out = f.new_zeros(*valid.shape, f.shape[-1])
        out[where] = f
        return out


class GridDecoder(nn.Module):
    """The positionally encoded MLP from a cell's (encoded position, feature) to its
    velocity: a linear layer, ``layers - 1`` ReLU layers of the same width, a ReLU
    layer of half the width and a linear output (the original's CondNeRFModel)."""

    def __init__(self, d_pos: int, d_feat: int, width: int, layers: int):
        super().__init__()
        mods: list[nn.Module] = [nn.Linear(d_pos + d_feat, width)]
        for _ in range(layers - 1):
            mods += [nn.Linear(width, width), nn.ReLU()]
        mods += [nn.Linear(width, width // 2), nn.ReLU(), nn.Linear(width // 2, 3)]
        self.net = nn.Sequential(*mods)

    def forward(self, pos_enc: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([pos_enc, feat], dim=-1))


class PGND(ParticleDynamics):
    """Particles -> PointNet features -> sparse grid velocities -> B-spline G2P -> x += dt v."""

    def __init__(self, cfg: PGNDConfig):
        super().__init__(cfg)
        self.cfg: PGNDConfig = cfg
        channels = 6 * cfg.history_steps  # position + velocity, now and per history frame
        self.encoder = PointNetEncoder(channels, cfg.feature_dim, cfg.stn_width,
                                       global_feat=cfg.radius <= 0)
        self.decoder = GridDecoder(3 + 6 * cfg.pe_frequencies, cfg.feature_dim, cfg.hidden,
                                   cfg.decoder_layers)
        self._init_weights()

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.kaiming_uniform_(m.weight, a=math.sqrt(5))  # torch's default
                nn.init.zeros_(m.bias)
        out = self.decoder.net[-1]
        nn.init.zeros_(out.weight)  # a fresh model predicts no motion
        nn.init.zeros_(out.bias)
        stn_out = self.encoder.stn.head[-1]
        nn.init.zeros_(stn_out.weight)  # a fresh input transform is the identity
        nn.init.zeros_(stn_out.bias)

    # ----------------------------------------------------------- the state
    def to_box(self, x: torch.Tensor) -> torch.Tensor:
        """Normalized units -> box units."""
        return 0.5 + self.cfg.box_scale * x

    def inputs(self, inp: StepInput, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """PointNet inputs (B, M, 6 history_steps) and the particles' mean (B, 1, 3), box
        units: centred position, velocity x input_scale, then per history frame (newest
        first) centred position and velocity x input_scale; zero rows where invalid."""
        c = self.cfg
        H = c.history_steps
        cond = (inp.role == ROLE_CONDITIONING)[..., None, None]  # (B, M, 1, 1)
        # displacements, newest first: given t -> t+1, then t-1 -> t, ..., t-H -> t-H+1
        d = c.box_scale * torch.cat([inp.history, inp.motion[:, :, None]], dim=2).float().flip(2)
        # velocities: an object's from its last displacement, a conditioning particle's
        # from its given one (the original's gripper velocity)
        vel = torch.where(cond, d[:, :, :H], d[:, :, 1:]) / c.dt  # (B, M, H, 3)
        past = u[:, :, None] - d[:, :, 1:H].cumsum(dim=2)  # (B, M, H - 1, 3) x_{t-1}, ...
        w = inp.valid[..., None].float()
        center = (u * w).sum(1, keepdim=True) / w.sum(1, keepdim=True)  # (B, 1, 3)
        past = (past - center[:, :, None]).detach().flatten(2)  # the original detaches history
        vel_past = (vel[:, :, 1:] * c.input_scale).detach().flatten(2)
        x = torch.cat([u - center, vel[:, :, 0] * c.input_scale, past, vel_past], dim=-1)
        return x * w, center

    # ------------------------------------------------------------ one step
    def step(self, inp: StepInput) -> torch.Tensor:
        c = self.cfg
        n, dx, P = c.grid_size, c.dx, inp.num_object
        u = self.to_box(inp.pos.float())  # (B, M, 3) box units
        x, center = self.inputs(inp, u)
        feat = self.encoder(x, inp.valid)  # (B, M, F) or (B, F)

        lo, hi = c.clip_cells * dx + _CLAMP_EPS, n * dx - c.clip_cells * dx - _CLAMP_EPS
        obj = u[:, :P].clamp(lo, hi)  # (B, P, 3); a particle outside is put on the wall
        base, w1d = bspline_weights(obj / dx)
        idx, weight = stencil(base.clamp(0, n - 3), w1d)  # (B, P, 27, 3), (B, P, 27)
        cells, cell_valid, slot = touched_cells(idx, n)  # (B, G, 3), (B, G), (B, P, 27)
        cell_pos = cells.float() * dx  # (B, G, 3)
        if c.radius > 0:
            cell_feat = average_features(cell_pos, cell_valid, u, inp.valid, feat, c.radius)
        else:
            cell_feat = feat[:, None].expand(-1, cells.shape[1], -1)
        pe = positional_encoding(cell_pos - center, c.pe_frequencies)
        v = self.decoder(pe.to(cell_feat.dtype), cell_feat).float() * c.output_scale  # (B, G, 3)

        v = wall_velocities(v, cells, n, c.wall_cells)
        cond_pos, cond_valid = u[:, P:], inp.valid[:, P:]
        cond_disp = c.box_scale * inp.motion[:, P:].float()  # (B, K, 3) box units
        v = override_velocities(v, cell_pos, cond_pos, cond_disp / c.dt, cond_valid,
                                c.cond_radius)

        B = v.shape[0]
        v_nodes = torch.gather(v, 1, slot.reshape(B, -1, 1).expand(-1, -1, 3))  # (B, P*27, 3)
        v_p = (v_nodes.reshape(B, P, 27, 3) * weight[..., None]).sum(dim=2)  # (B, P, 3)
        new = (obj + c.dt * v_p).clamp(lo, hi)
        if c.particle_forcing:
            hit, nearest = near_conditioning(u[:, :P], cond_pos, cond_valid, c.cond_radius)
            given = torch.gather(cond_disp, 1, nearest[..., None].expand(-1, -1, 3))
            new = torch.where(hit[..., None], u[:, :P] + given, new)
        disp = (new - u[:, :P]) / c.box_scale  # (B, P, 3) normalized units
        return torch.cat([disp, disp.new_zeros(B, u.shape[1] - P, 3)], dim=1)

    def loss(self, pred: torch.Tensor, target: torch.Tensor,
             particles: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The original's loss: ``loss_weight`` x the mean squared coordinate error in box
        units per step, summed over the steps of (B, S, P, 3); ``mse`` is the position
        MSE in normalized units (as the other baselines log it)."""
        c = self.cfg
        err = c.box_scale * (pred.float() - target.float())
        loss = c.loss_weight * err.square().mean(dim=(0, 2, 3)).sum()
        return loss, {"mse": position_mse(pred, target)}


@dataclass
class PGNDRunConfig(BaselineRunConfig):
    """A PGND run: ``pz train --config baselines/configs/pgnd.toml``."""

    #: run folder: checkpoints/, tb/ (TensorBoard), train.log
    out_dir: str = "runs/pgnd"
    #: the task this run trains
    task: str = "pgnd"
    #: the PGND network, grid and loss
    model: PGNDConfig = field(default_factory=PGNDConfig)

    def validate(self) -> None:
        super().validate()
        if self.batch_size < 2:
            raise ValueError("batch_size must be >= 2: the batch norm of PGND's input "
                             f"transform needs 2 samples per process, got {self.batch_size}")


class PGNDTask(BaselineTask):
    """``task = "pgnd"``."""

    name = "pgnd"
    config_cls = PGNDRunConfig
    model_cls = PGND
    description = ("PGND (Zhang et al. 2025): PointNet features on a sparse grid, MLP grid "
                   "velocities, B-spline grid-to-particle, x += dt v, 100 x position MSE; "
                   "adapted to condition on partial point tracks")


def make_entry() -> BaselineEntry:
    """Entry point ``pgnd``: the checkpoint of ``PZ_CHECKPOINT_PGND``."""
    return make_baseline_entry(PGNDTask)
