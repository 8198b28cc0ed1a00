"""Point Transformer V3 (Wu et al., CVPR 2024) as a next-step dynamics model.

PTv3 is a U-Net of Transformer blocks over a serialized point cloud. Here it
predicts, for every particle (object and conditioning), its displacement to the
next frame; the shared rollout (:mod:`baselines.rollout`) applies it T - 1 times
and puts the conditioning particles back on their tracks every step.

One step, on the M = P + K particles of each scene (padded conditioning slots
left out; the scenes of a batch are flattened into one list with a scene index,
as PTv3's offsets do):

1. **Features** per particle: position, motion / ``motion_scale`` (the given
   displacement t -> t + 1 for conditioning particles, 0 for object particles),
   the last ``history_steps`` displacements / ``motion_scale``, a role flag
   (1 conditioning, 0 object) and the scene's category one-hot.
2. **Grid quantization**: cell = floor((x - min over the scene) / grid_size),
   grid depth = bit length of the largest cell coordinate.
3. **Serialization**: each cell's code along the z-order and Hilbert curves,
   each also with x and y swapped (:mod:`baselines.curves`), the scene index in
   the bits above; sorting by a code is one order of the cloud.
4. **Stem**: a sparse 5 x 5 x 5 convolution (``stem_kernel``), LayerNorm, GELU.
5. **Encoder**: stages of blocks; stage s > 0 starts with **serialized pooling**
   of stride 2 (the cells of code >> 3, i.e. 2 x 2 x 2 parent cells; features
   projected, max-reduced, LayerNorm, GELU). A **block** is
   x += CPE(x); x += Attn(LN(x)); x += MLP(LN(x)) (pre-norm, drop path), where
   CPE is the conditional positional encoding, a sparse 3 x 3 x 3 convolution +
   Linear + LayerNorm, and Attn is multi-head self-attention within **patches**
   of ``patch_size`` consecutive points of one serialization order (torch SDPA;
   the last patch of a scene takes the last ``patch_size`` points, as PTv3 pads
   it; a scene with fewer points is one patch). Block g of the network uses
   order ``orders[(g + t) % len(orders)]`` at rollout step t: the orders rotate
   across blocks and across steps.
6. **Decoder**: per stage, **unpooling** (coarse features projected and copied to
   their children, plus the projected skip features; Linear, LayerNorm, GELU on
   each) and blocks.
7. **Head**: LayerNorm and a zero-initialized linear layer (a fresh model
   predicts no motion), times ``motion_scale``.

The sparse convolutions are voxel-hash point convolutions in pure torch: the
points of one cell are averaged, each of the k^3 neighbour offsets of a cell is
looked up among the occupied cells of the scene (sorted keys, ``searchsorted``),
and the neighbours' features are combined with the offsets' weights; each point
adds a linear map of its own features, so that points sharing a cell stay
distinct (with one point per cell this is exactly a submanifold convolution,
PTv3's ``SubMConv3d``). Two ways compute the same sum (``model.sparse_conv``):

- ``"gather"`` (the default): every cell's k^3 neighbour features (zeros where a
  neighbour is empty) are gathered into one (V, k^3 C_in) matrix and multiplied
  by all offsets' weights at once: one matrix product per convolution, whatever
  the occupancy, at the memory of V k^3 C_in values (the im2col of dense
  convolutions, on the occupied cells only);
- ``"offsets"``: per kernel offset the occupied (cell, neighbour) pairs are
  gathered, multiplied by that offset's weight and added to their cells (gather,
  matrix product, scatter, as sparse convolution libraries do): the work follows
  the occupied pairs, but it takes one matrix product per offset (up to k^3 per
  convolution, 125 for the 5 x 5 x 5 stem) and reads the offsets' pair counts on
  the host.

Trained on position MSE of multi-step rollouts (the default loss of
:class:`baselines.rollout.ParticleDynamics`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated, NamedTuple

import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.attention import SDPBackend, sdpa_kernel
from torch.profiler import record_function

from baselines.curves import MAX_DEPTH, ORDERS, encode
from baselines.entry import BaselineEntry, make_baseline_entry
from baselines.rollout import ParticleConfig, ParticleDynamics, StepInput
from baselines.task import BaselineRunConfig, BaselineTask
from pz_dataset.config import POSITIVE
from pz_dataset.loader import CATEGORY_INDEX

#: the ways the sparse convolutions compute (``PTv3Config.sparse_conv``)
SPARSE_CONVS = ("gather", "offsets")
#: the SDPA kernels the patch attention may use (``PTv3Config.sdpa``): "no-cudnn" every
#: one of torch's but cuDNN's, "auto" torch's choice (cuDNN first on recent GPUs)
SDPA_CHOICES = {"no-cudnn": (SDPBackend.FLASH_ATTENTION, SDPBackend.EFFICIENT_ATTENTION,
                             SDPBackend.MATH),
                "auto": None}

__all__ = ["ConvTable", "PTv3", "PTv3Config", "PTv3RunConfig", "PTv3Task", "SerializedLevel",
           "SPARSE_CONVS", "make_entry", "patch_attention", "pool", "serialize"]


@dataclass
class PTv3Config(ParticleConfig):
    """The PTv3 network (``[model]`` of its TOML); defaults: the CPU-sized model."""

    #: object particles P per scene (PTv3 runs on many points; the GPU config predicts
    #: every one of the loader's 2048 points)
    num_particles: int = 512
    #: previous displacements per particle (PTv3 is rolled out as PGND is: 2)
    history_steps: int = 2
    #: cell size of the finest grid [normalized units]
    grid_size: float = 0.05
    #: serialization orders, used in rotation by the blocks
    orders: tuple[str, ...] = ORDERS
    #: blocks per encoder stage (the original: 2, 2, 2, 6, 2)
    enc_depths: tuple[int, ...] = (1, 1, 1, 2, 1)
    #: channels per encoder stage (the original: 32, 64, 128, 256, 512)
    enc_channels: Annotated[tuple[int, ...], POSITIVE] = (16, 32, 64, 128, 256)
    #: attention heads per encoder stage (the original: 2, 4, 8, 16, 32)
    enc_heads: tuple[int, ...] = (1, 2, 4, 8, 16)
    #: points per attention patch per encoder stage (the original: 1024)
    enc_patch_size: tuple[int, ...] = (64, 64, 64, 64, 64)
    #: blocks per decoder stage, finest first (the original: 2, 2, 2, 2)
    dec_depths: tuple[int, ...] = (1, 1, 1, 1)
    #: channels per decoder stage, finest first (the original: 64, 64, 128, 256)
    dec_channels: Annotated[tuple[int, ...], POSITIVE] = (32, 32, 64, 128)
    #: attention heads per decoder stage (the original: 4, 4, 8, 16)
    dec_heads: tuple[int, ...] = (2, 2, 4, 8)
    #: points per attention patch per decoder stage (the original: 1024)
    dec_patch_size: tuple[int, ...] = (64, 64, 64, 64)
    #: MLP hidden size as a multiple of the channels
    mlp_ratio: float = 4.0
    #: largest drop-path rate (linear in the block index; the original: 0.3)
    drop_path: float = 0.0
    #: side of the stem convolution (the original: 5)
    stem_kernel: int = 5
    #: side of the conditional positional encoding's convolution (the original: 3)
    cpe_kernel: int = 3
    #: typical per-step displacement [normalized units]: motion inputs are divided by
    #: it, the head's output multiplied
    motion_scale: float = 0.05
    #: how the sparse convolutions compute: "gather" (one matrix product over every
    #: cell's k^3 neighbours) or "offsets" (one per occupied kernel offset); the same
    #: sums (see the module docstring)
    sparse_conv: str = "gather"
    #: the attention kernels: "no-cudnn" (flash, memory-efficient or math) or "auto"
    #: (torch's choice, cuDNN's first on an H100: its host-side work took 3-4 ms a call
    #: there, as the patch counts change every step; docs/baselines.md)
    sdpa: str = "no-cudnn"

    def validate(self) -> None:
        super().validate()
        enc = (self.enc_depths, self.enc_channels, self.enc_heads, self.enc_patch_size)
        dec = (self.dec_depths, self.dec_channels, self.dec_heads, self.dec_patch_size)
        stages = len(self.enc_depths)
        if stages < 1 or any(len(v) != stages for v in enc):
            raise ValueError("enc_depths, enc_channels, enc_heads and enc_patch_size must "
                             f"have one entry per stage, got lengths {[len(v) for v in enc]}")
        if any(len(v) != stages - 1 for v in dec):
            raise ValueError(f"dec_depths, dec_channels, dec_heads and dec_patch_size need "
                             f"{stages - 1} entries (one per encoder stage but the last), "
                             f"got lengths {[len(v) for v in dec]}")
        for name, ch, hd in (("enc", self.enc_channels, self.enc_heads),
                             ("dec", self.dec_channels, self.dec_heads)):
            for s, (c, h) in enumerate(zip(ch, hd, strict=True)):
                if h < 1 or c % h:
                    raise ValueError(f"{name}_channels[{s}] = {c} is not divisible by "
                                     f"{name}_heads[{s}] = {h}")
        if min(self.enc_depths) < 1 or min(self.dec_depths, default=1) < 0:
            raise ValueError("enc_depths must be >= 1 and dec_depths >= 0")
        if min(*self.enc_patch_size, *self.dec_patch_size) < 1:
            raise ValueError("patch sizes must be >= 1")
        if not self.orders or any(o not in ORDERS for o in self.orders):
            raise ValueError(f"orders must be a non-empty list of {list(ORDERS)}, "
                             f"got {list(self.orders)}")
        for name in ("stem_kernel", "cpe_kernel"):
            k = getattr(self, name)
            if k < 1 or k % 2 == 0:
                raise ValueError(f"{name} must be odd and >= 1, got {k}")
        if self.grid_size <= 0 or self.motion_scale <= 0 or self.mlp_ratio <= 0:
            raise ValueError("grid_size, motion_scale and mlp_ratio must be > 0")
        if not 0 <= self.drop_path < 1:
            raise ValueError(f"drop_path must lie in [0, 1), got {self.drop_path}")
        if self.sdpa not in SDPA_CHOICES:
            raise ValueError(f"sdpa must be one of {list(SDPA_CHOICES)}, got {self.sdpa!r}")
        if self.sparse_conv not in SPARSE_CONVS:
            raise ValueError(f"sparse_conv must be one of {list(SPARSE_CONVS)}, "
                             f"got {self.sparse_conv!r}")


# --------------------------------------------------------------------- point levels
class Patches(NamedTuple):
    """Attention patches of one order: (num_patches, K) point indices, which slots are
    real keys (a scene shorter than K pads its one patch), which slots write their
    point's output (each point exactly once), whether any slot is padding, and for
    each point (N,) its writing slot in the flattened (num_patches K) slots."""

    index: torch.Tensor
    valid: torch.Tensor
    primary: torch.Tensor
    padded: bool
    slot: torch.Tensor


class ConvPairs(NamedTuple):
    """The occupied (cell, neighbour) pairs of a :class:`ConvTable`, ``dst``, ``src``
    (E,), grouped by kernel offset, with ``taps`` = (offset, pairs) per offset that
    has any (the ``"offsets"`` convolution's; reading the counts syncs the host)."""

    dst: torch.Tensor
    src: torch.Tensor
    taps: tuple[tuple[int, int], ...]


class ConvTable(NamedTuple):
    """The voxel hash of one level for a k^3 convolution: the cell of each point
    ``inv`` (N,), the neighbour cells of each cell ``nbr`` (V, k^3; V = none), the
    points per cell (V,), V, and whether every point has a cell of its own."""

    inv: torch.Tensor
    nbr: torch.Tensor
    per_cell: torch.Tensor
    num_cells: int
    one_per_cell: bool

    def pairs(self) -> ConvPairs:
        """The occupied pairs, offset by offset (computed on each call)."""
        V, k3 = self.nbr.shape
        found = self.nbr < V
        dst, off = found.nonzero(as_tuple=True)  # cell-major; regroup offset by offset
        by_off = torch.sort(off, stable=True).indices
        dst, off = dst[by_off], off[by_off]
        counts = torch.bincount(off, minlength=k3).tolist()
        taps = tuple((o, n) for o, n in enumerate(counts) if n)
        return ConvPairs(dst, self.nbr[dst, off], taps)


class SerializedLevel:
    """The points of one U-Net stage: cells, scene index, serialization, caches.

    Args:
        cells: grid cell of each point (N, 3) int64 in ``[0, 2**depth)``.
        batch: scene of each point (N,) int64, non-decreasing is not required.
        depth: grid depth (cells per side ``2**depth``); 0 once one cell is left.
        codes: one code per order (n_orders, N) int64, the scene in the top bits.
        num_scenes: B.
        unique_cells: every point has a cell of its own (the coarse levels of
            :func:`pool`): the voxel hash then needs no ``torch.unique``.
    """

    def __init__(self, cells: torch.Tensor, batch: torch.Tensor, depth: int,
                 codes: torch.Tensor, num_scenes: int, *, unique_cells: bool = False):
        self.cells, self.batch, self.depth, self.codes = cells, batch, depth, codes
        self.num_scenes, self.unique_cells = num_scenes, unique_cells
        self.order = torch.sort(codes, dim=1, stable=True).indices  # (n_orders, N)
        self.counts = torch.bincount(batch, minlength=num_scenes)  # (B,)
        self._patches: dict[int, Patches] = {}  # by patch size, index (n_orders, Pt, K)
        self._conv: dict[int, ConvTable] = {}
        self._pairs: dict[int, ConvPairs] = {}

    @property
    def num_points(self) -> int:
        return self.batch.shape[0]

    def patches(self, order_index: int, patch_size: int) -> Patches:
        """The patches of order ``order_index`` (cached)."""
        if patch_size not in self._patches:  # every order's at once: one set of host reads
            with record_function("pz.ptv3.tables"):
                self._patches[patch_size] = _patch_index(self.order, self.counts, patch_size)
        every = self._patches[patch_size]
        return every._replace(index=every.index[order_index], slot=every.slot[order_index])

    def conv_table(self, kernel: int) -> ConvTable:
        """The voxel hash of a ``kernel``^3 convolution (cached)."""
        if kernel not in self._conv:
            with record_function("pz.ptv3.tables"):
                self._conv[kernel] = _conv_table(self.cells, self.batch, self.depth, kernel,
                                                 unique_cells=self.unique_cells)
        return self._conv[kernel]

    def conv_pairs(self, kernel: int) -> ConvPairs:
        """The occupied pairs of the ``kernel``^3 table, offset by offset (cached)."""
        if kernel not in self._pairs:
            self._pairs[kernel] = self.conv_table(kernel).pairs()
        return self._pairs[kernel]


def _scene_prefix(codes: torch.Tensor, batch: torch.Tensor, depth: int) -> torch.Tensor:
    return (batch << (3 * depth)) | codes


def serialize(pos: torch.Tensor, batch: torch.Tensor, num_scenes: int, grid_size: float,
              orders: tuple[str, ...]) -> SerializedLevel:
    """Grid quantization and serialization of the finest level.

    Args:
        pos: point positions (N, 3) [normalized units].
        batch: scene of each point (N,) int64 in ``[0, num_scenes)``.
        num_scenes: B.
        grid_size: cell size [normalized units].
        orders: serialization orders (:data:`baselines.curves.ORDERS`).

    Raises:
        ValueError: the scenes are too large for a 16-level grid at this cell size.
    """
    p = pos.detach().float()
    lo = torch.full((num_scenes, 3), math.inf, device=p.device)
    lo = lo.scatter_reduce(0, batch[:, None].expand(-1, 3), p, "amin")
    cells = torch.floor((p - lo[batch]) / grid_size).long()  # (N, 3)
    top = int(cells.max()) if cells.numel() else 0
    depth = max(top.bit_length(), 1)
    if depth > MAX_DEPTH or 3 * depth + max(num_scenes - 1, 1).bit_length() > 63:
        raise ValueError(f"PTv3 serialization: a scene spans {top + 1} cells of "
                         f"{grid_size} per side (depth {depth}); at most 2**{MAX_DEPTH} "
                         "fit a code; increase model.grid_size")
    return SerializedLevel(cells, batch, depth, _codes(cells, batch, depth, orders),
                           num_scenes, unique_cells=False)


def _codes(cells: torch.Tensor, batch: torch.Tensor, depth: int,
           orders: tuple[str, ...]) -> torch.Tensor:
    """The codes (n_orders, N) of ``orders``, the scene in the top bits: one encoding per
    curve, of the cells and their x/y-swapped copies stacked (the same codes as
    :func:`baselines.curves.encode` order by order, in fewer operations)."""
    codes: dict[str, torch.Tensor] = {}
    for curve in dict.fromkeys(o.removesuffix("-trans") for o in orders):
        variants = [o for o in orders if o.removesuffix("-trans") == curve]
        stacked = torch.stack([cells[:, [1, 0, 2]] if o.endswith("-trans") else cells
                               for o in variants])  # (n, N, 3)
        for o, c in zip(variants, encode(stacked, depth, curve).unbind(0), strict=True):
            codes[o] = c
    return _scene_prefix(torch.stack([codes[o] for o in orders]), batch, depth)


def pool(level: SerializedLevel) -> tuple[SerializedLevel, torch.Tensor]:
    """Stride-2 serialized pooling: the points of one 2 x 2 x 2 parent cell (code >> 3)
    become one point. Returns the coarse level and each fine point's coarse index (N,).
    At depth 0 (one cell per scene) the level is kept as it is."""
    shift = 1 if level.depth > 0 else 0
    key = level.codes[0] >> (3 * shift)
    uniq, cluster = torch.unique(key, sorted=True, return_inverse=True)
    n = level.num_points
    head = torch.full((uniq.shape[0],), n, dtype=torch.long, device=key.device)
    head = head.scatter_reduce(0, cluster, torch.arange(n, device=key.device), "amin")
    coarse = SerializedLevel(level.cells[head] >> shift, level.batch[head],
                             level.depth - shift, level.codes[:, head] >> (3 * shift),
                             level.num_scenes, unique_cells=True)
    return coarse, cluster


def _patch_index(order: torch.Tensor, counts: torch.Tensor, patch_size: int) -> Patches:
    """Patches of ``patch_size`` consecutive points of ``order`` (N,) or of each of
    several orders (n_orders, N) (then ``index`` is (n_orders, Pt, K)), scene by scene
    (the scenes are contiguous in ``order``, scene 0 first: codes carry the scene in
    their top bits). A scene of n > K points has ceil(n / K) patches, the last one the
    last K points (its extra slots repeat points of the previous patch, whose outputs
    are not written); a scene of n <= K points is one patch with K - n padded slots."""
    dev = order.device
    K = max(1, min(patch_size, int(counts.max())))
    starts = torch.cumsum(counts, 0) - counts  # (B,)
    per_scene = (counts + K - 1) // K  # (B,)
    scene = torch.repeat_interleave(torch.arange(counts.shape[0], device=dev), per_scene)
    first = torch.cumsum(per_scene, 0) - per_scene
    j = torch.arange(scene.shape[0], device=dev) - first[scene]  # patch within its scene
    pos = j[:, None] * K + torch.arange(K, device=dev)  # (Pt, K)
    n = counts[scene][:, None]
    over = pos >= n
    borrow = over & (n > K)
    pad = over & (n <= K)
    pos = torch.where(borrow, pos - K, pos).masked_fill(pad, 0)
    index = order[..., starts[scene][:, None] + pos]
    primary = ~over
    written = primary.reshape(-1).nonzero().squeeze(1)  # (N,) slots that write, in order
    points = index.reshape(*index.shape[:-2], -1)[..., written]  # their points
    slot = torch.empty_like(points).scatter_(-1, points, written.expand_as(points))
    return Patches(index, ~pad, primary, bool(pad.any()), slot)


def _conv_table(cells: torch.Tensor, batch: torch.Tensor, depth: int, kernel: int, *,
                unique_cells: bool = False) -> ConvTable:
    dev = cells.device
    side = 1 << depth

    def key(c: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        return ((b * side + c[..., 0]) * side + c[..., 1]) * side + c[..., 2]

    n = cells.shape[0]
    if unique_cells:  # a sort gives what unique would, without reading V on the host
        uniq, head = torch.sort(key(cells, batch))
        inv = torch.empty_like(head).scatter_(0, head, torch.arange(n, device=dev))
        V = n
    else:
        uniq, inv = torch.unique(key(cells, batch), sorted=True, return_inverse=True)
        V = uniq.shape[0]
        head = torch.full((V,), n, dtype=torch.long, device=dev)
        head = head.scatter_reduce(0, inv, torch.arange(n, device=dev), "amin")
    r = kernel // 2
    ax = torch.arange(-r, r + 1, device=dev)
    offsets = torch.stack(torch.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3)
    nb = cells[head][:, None] + offsets[None]  # (V, k^3, 3)
    inside = ((nb >= 0) & (nb < side)).all(-1)
    nkey = key(nb.clamp(0, side - 1), batch[head][:, None])
    at = torch.searchsorted(uniq, nkey).clamp_max(V - 1)
    found = inside & (uniq[at] == nkey)
    nbr = torch.where(found, at, V)  # V: no neighbour
    per_cell = torch.bincount(inv, minlength=V)
    return ConvTable(inv, nbr, per_cell, V, V == n)


# --------------------------------------------------------------------------- layers
class VoxelConv(nn.Module):
    """Sparse ``kernel``^3 convolution over the occupied cells of a level, plus a linear
    map of each point's own features (see the module docstring).

    Args:
        c_in, c_out: channels.
        kernel: odd side of the kernel.
        bias: a bias term.
        impl: ``"gather"`` or ``"offsets"`` (:data:`SPARSE_CONVS`, the module docstring).
    """

    def __init__(self, c_in: int, c_out: int, kernel: int, *, bias: bool = True,
                 impl: str = "gather"):
        super().__init__()
        if impl not in SPARSE_CONVS:
            raise ValueError(f"impl must be one of {list(SPARSE_CONVS)}, got {impl!r}")
        self.kernel, self.impl = kernel, impl
        bound = 1.0 / math.sqrt(kernel ** 3 * c_in)  # nn.Linear's default over the fan-in
        self.weight = nn.Parameter(torch.empty(kernel ** 3, c_in, c_out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(c_out).uniform_(-bound, bound)) if bias else None
        self.self_weight = nn.Linear(c_in, c_out, bias=False)

    def forward(self, x: torch.Tensor, level: SerializedLevel) -> torch.Tensor:
        table = level.conv_table(self.kernel)
        V = table.num_cells
        if table.one_per_cell:  # the cells are the points, in the order of inv
            cell = x.new_zeros(V, x.shape[1]).index_copy_(0, table.inv, x)
        else:
            cell = x.new_zeros(V, x.shape[1]).index_add_(0, table.inv, x)  # (V, C): sums
            cell = cell / table.per_cell[:, None].to(x.dtype)
        if self.impl == "gather":
            dt = (torch.get_autocast_dtype(x.device.type)
                  if torch.is_autocast_enabled(x.device.type) else cell.dtype)
            out = _GatherConv.apply(cell.to(dt), self.weight.to(dt), table.nbr)
        else:
            w = self.weight.to(cell.dtype)
            # gather, multiply, scatter: the occupied pairs only, one product per offset
            pr = level.conv_pairs(self.kernel)
            pairs = cell[pr.src].split([n for _, n in pr.taps])
            ws = w.unbind(0)  # one backward op, not one per offset
            y = torch.cat([p @ ws[o] for p, (o, _) in zip(pairs, pr.taps, strict=True)])
            out = y.new_zeros(V, y.shape[1]).index_add_(0, pr.dst, y)
        if self.bias is not None:
            out = out + self.bias.to(out.dtype)
        return out.index_select(0, table.inv) + self.self_weight(x)


class _GatherConv(torch.autograd.Function):
    """The ``"gather"`` convolution of cell features (V, C_in) by weights (k^3, C_in, C_out)
    over the neighbour table ``nbr`` (V, k^3; V = none): out = [f_nbr(v, 0) .. f_nbr(v, k^3-1)]
    @ [W_0; ..; W_{k^3-1}], with a zero row for empty neighbours.

    Its input gradient is the same kind of gather, not a scatter: the table is symmetric
    (cell b is cell a's neighbour at offset o exactly when a is b's at -o, index
    k^3 - 1 - o), so dL/df_b = sum_o g_nbr(b, o) W_{k^3-1-o}^T. A scatter (the gradient
    of ``index_select``) would add every empty neighbour's gradient into the one zero
    row: atomics on one address, 97 ms a training step on an H100.
    """

    @staticmethod
    def forward(ctx, cell: torch.Tensor, weight: torch.Tensor, nbr: torch.Tensor) -> torch.Tensor:
        V, c_in = cell.shape
        padded = torch.cat([cell, cell.new_zeros(1, c_in)])
        nb = padded.index_select(0, nbr.reshape(-1)).view(V, -1)  # (V, k^3 C_in)
        ctx.save_for_backward(nb, weight, nbr)
        return nb @ weight.reshape(-1, weight.shape[2])

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        nb, weight, nbr = ctx.saved_tensors
        grad = grad.to(nb.dtype)
        grad_cell = grad_w = None
        if ctx.needs_input_grad[1]:
            grad_w = (nb.t() @ grad).view_as(weight)
        if ctx.needs_input_grad[0]:
            V, c_out = grad.shape
            padded = torch.cat([grad, grad.new_zeros(1, c_out)])
            gn = padded.index_select(0, nbr.reshape(-1)).view(V, -1)  # (V, k^3 C_out)
            w_t = weight.flip(0).transpose(1, 2).reshape(-1, weight.shape[1])  # W_{-o}^T
            grad_cell = gn @ w_t
        return grad_cell, grad_w, None


class DropPath(nn.Module):
    """Stochastic depth per scene: in training, drop a branch for a whole scene with
    probability p and scale the kept ones by 1 / (1 - p)."""

    def __init__(self, p: float):
        super().__init__()
        self.p = p

    def forward(self, x: torch.Tensor, level: SerializedLevel) -> torch.Tensor:
        if not self.training or self.p == 0.0:
            return x
        keep = (torch.rand(level.num_scenes, device=x.device) >= self.p).to(x.dtype)
        return x * (keep / (1.0 - self.p))[level.batch][:, None]


def patch_attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, patches: Patches,
                    sdpa: str = "no-cudnn") -> torch.Tensor:
    """Multi-head attention within patches: q, k, v (N, H, d) -> (N, H, d).

    Each point attends to the keys of its patch (:class:`Patches`); padded slots are
    masked out. With one patch per scene this is full attention within each scene.
    ``sdpa`` picks the kernels (:data:`SDPA_CHOICES`).
    """
    N, H, d = q.shape
    return _attend(torch.stack([q, k, v], 1), patches, sdpa).view(N, H, d)


def _attend(qkv: torch.Tensor, patches: Patches, sdpa: str = "no-cudnn") -> torch.Tensor:
    """:func:`patch_attention` of packed queries, keys and values (N, 3, H, d) -> (N, H d):
    one gather of the patches' slots, one SDPA call, one gather of each point's
    writing slot (gathers by ``index_select``, whose gradient is an ``index_add``)."""
    N, _, H, d = qkv.shape
    Pt, K = patches.index.shape
    g = qkv.reshape(N, -1).index_select(0, patches.index.reshape(-1))
    q, k, v = g.view(Pt, K, 3, H, d).permute(2, 0, 3, 1, 4).unbind(0)  # (Pt, H, K, d)
    mask = patches.valid[:, None, None, :] if patches.padded else None
    backends = SDPA_CHOICES[sdpa]
    if backends is None:
        o = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)  # (Pt, H, K, d)
    else:
        with sdpa_kernel(list(backends)):
            o = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
    return o.transpose(1, 2).reshape(Pt * K, H * d).index_select(0, patches.slot)


class SerializedAttention(nn.Module):
    def __init__(self, channels: int, heads: int, patch_size: int, sdpa: str = "no-cudnn"):
        super().__init__()
        self.heads, self.patch_size, self.sdpa = heads, patch_size, sdpa
        self.qkv = nn.Linear(channels, 3 * channels)
        self.proj = nn.Linear(channels, channels)

    def forward(self, x: torch.Tensor, level: SerializedLevel, order_index: int) -> torch.Tensor:
        N, C = x.shape
        qkv = self.qkv(x).view(N, 3, self.heads, C // self.heads)
        return self.proj(_attend(qkv, level.patches(order_index, self.patch_size), self.sdpa))


class Block(nn.Module):
    """x += CPE(x); x += Attn(LN(x)); x += MLP(LN(x)), the last two with drop path."""

    def __init__(self, channels: int, heads: int, patch_size: int, mlp_ratio: float,
                 drop_path: float, cpe_kernel: int, sparse_conv: str = "gather",
                 sdpa: str = "no-cudnn"):
        super().__init__()
        self.cpe = VoxelConv(channels, channels, cpe_kernel, impl=sparse_conv)
        self.cpe_out = nn.Sequential(nn.Linear(channels, channels), nn.LayerNorm(channels))
        self.norm1 = nn.LayerNorm(channels)
        self.attn = SerializedAttention(channels, heads, patch_size, sdpa)
        self.norm2 = nn.LayerNorm(channels)
        hidden = int(channels * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(channels, hidden), nn.GELU(),
                                 nn.Linear(hidden, channels))
        self.drop_path = DropPath(drop_path)

    def forward(self, x: torch.Tensor, level: SerializedLevel, order_index: int) -> torch.Tensor:
        # the labels name the host time of each part in a torch.profiler trace
        # (tools.perf.baselines_profile); a table built on first use counts in its own
        with record_function("pz.ptv3.cpe"):
            x = x + self.cpe_out(self.cpe(x, level))
        with record_function("pz.ptv3.attention"):
            x = x + self.drop_path(self.attn(self.norm1(x), level, order_index), level)
        with record_function("pz.ptv3.mlp"):
            return x + self.drop_path(self.mlp(self.norm2(x)), level)


def _proj(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(c_in, c_out), nn.LayerNorm(c_out), nn.GELU())


class Pooling(nn.Module):
    """Serialized pooling's features: Linear, max over the children, LayerNorm, GELU."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.proj = nn.Linear(c_in, c_out)
        self.norm = nn.Sequential(nn.LayerNorm(c_out), nn.GELU())

    def forward(self, x: torch.Tensor, cluster: torch.Tensor, num_coarse: int) -> torch.Tensor:
        h = self.proj(x)
        out = h.new_zeros(num_coarse, h.shape[1]).scatter_reduce(
            0, cluster[:, None].expand_as(h), h, "amax", include_self=False)
        return self.norm(out)


class Unpooling(nn.Module):
    """Serialized unpooling: proj(coarse)[children] + proj_skip(skip)."""

    def __init__(self, c_in: int, c_skip: int, c_out: int):
        super().__init__()
        self.proj = _proj(c_in, c_out)
        self.proj_skip = _proj(c_skip, c_out)

    def forward(self, x: torch.Tensor, skip: torch.Tensor, cluster: torch.Tensor) -> torch.Tensor:
        return self.proj_skip(skip) + self.proj(x)[cluster]


class Stage(nn.Module):
    """Optional pooling or unpooling followed by blocks of one width."""

    def __init__(self, channels: int, heads: int, patch_size: int, depth: int,
                 drop_paths: list[float], cfg: PTv3Config, *, down: Pooling | None = None,
                 up: Unpooling | None = None):
        super().__init__()
        self.down, self.up = down, up
        self.blocks = nn.ModuleList(
            Block(channels, heads, patch_size, cfg.mlp_ratio, drop_paths[i], cfg.cpe_kernel,
                  cfg.sparse_conv, cfg.sdpa)
            for i in range(depth))


class PTv3(ParticleDynamics):
    """Serialized-attention U-Net over the particles -> next-step displacement."""

    def __init__(self, cfg: PTv3Config):
        super().__init__(cfg)
        self.cfg: PTv3Config = cfg
        c = cfg
        S = len(c.enc_depths)
        self.in_channels = 3 + 3 * (1 + c.history_steps) + 1 + len(CATEGORY_INDEX)
        self.stem = VoxelConv(self.in_channels, c.enc_channels[0], c.stem_kernel, bias=False,
                              impl=c.sparse_conv)
        self.stem_out = nn.Sequential(nn.LayerNorm(c.enc_channels[0]), nn.GELU())
        enc_dp = torch.linspace(0, c.drop_path, sum(c.enc_depths)).tolist()
        self.enc = nn.ModuleList()
        for s in range(S):
            dp = enc_dp[sum(c.enc_depths[:s]):sum(c.enc_depths[:s + 1])]
            down = Pooling(c.enc_channels[s - 1], c.enc_channels[s]) if s > 0 else None
            self.enc.append(Stage(c.enc_channels[s], c.enc_heads[s], c.enc_patch_size[s],
                                  c.enc_depths[s], dp, c, down=down))
        dec_dp = torch.linspace(0, c.drop_path, max(sum(c.dec_depths), 1)).tolist()
        widths = (*c.dec_channels, c.enc_channels[-1])
        self.dec = nn.ModuleList()  # dec[s] goes from stage s + 1 to stage s
        for s in range(S - 1):
            dp = dec_dp[sum(c.dec_depths[:s]):sum(c.dec_depths[:s + 1])][::-1]
            up = Unpooling(widths[s + 1], c.enc_channels[s], widths[s])
            self.dec.append(Stage(widths[s], c.dec_heads[s], c.dec_patch_size[s],
                                  c.dec_depths[s], dp, c, up=up))
        out = widths[0] if S > 1 else c.enc_channels[0]
        self.norm = nn.LayerNorm(out)
        self.head = nn.Linear(out, 3)
        nn.init.zeros_(self.head.weight)  # a fresh model predicts no motion
        nn.init.zeros_(self.head.bias)

    def features(self, inp: StepInput) -> torch.Tensor:
        """Input features (B, M, in_channels) of every particle."""
        B, M, _ = inp.pos.shape
        s = self.cfg.motion_scale
        onehot = F.one_hot(inp.category, len(CATEGORY_INDEX)).to(inp.pos.dtype)
        return torch.cat([inp.pos, inp.motion / s, inp.history.reshape(B, M, -1) / s,
                          inp.role[..., None].to(inp.pos.dtype),
                          onehot[:, None].expand(B, M, -1)], dim=-1)

    def step(self, inp: StepInput) -> torch.Tensor:
        c = self.cfg
        B, M, _ = inp.pos.shape
        b, m = inp.valid.nonzero(as_tuple=True)  # the real particles, scene by scene
        with torch.no_grad(), record_function("pz.ptv3.tables"):
            levels = [serialize(inp.pos[b, m], b, B, c.grid_size, tuple(c.orders))]
        x = self.stem_out(self.stem(self.features(inp)[b, m], levels[0]))  # (N, C0)
        n_orders = len(c.orders)
        g = inp.t  # block counter: the order rotates across blocks and steps
        skips, clusters = [], []
        for s, stage in enumerate(self.enc):
            if stage.down is not None:
                with torch.no_grad(), record_function("pz.ptv3.tables"):
                    coarse, cluster = pool(levels[-1])
                x = stage.down(x, cluster, coarse.num_points)
                levels.append(coarse)
                clusters.append(cluster)
            for blk in stage.blocks:
                x = blk(x, levels[s], g % n_orders)
                g += 1
            skips.append(x)
        for s in reversed(range(len(self.dec))):
            stage = self.dec[s]
            x = stage.up(x, skips[s], clusters[s])
            for blk in stage.blocks:
                x = blk(x, levels[s], g % n_orders)
                g += 1
        d = self.head(self.norm(x)) * c.motion_scale  # (N, 3)
        out = d.new_zeros(B, M, 3)
        out[b, m] = d
        return out


@dataclass
class PTv3RunConfig(BaselineRunConfig):
    """A PTv3 run: ``pz train --config baselines/configs/ptv3.toml``."""

    #: run folder: checkpoints/, tb/ (TensorBoard), train.log
    out_dir: str = "runs/ptv3"
    #: the task this run trains
    task: str = "ptv3"
    #: the PTv3 network
    model: PTv3Config = field(default_factory=PTv3Config)


class PTv3Task(BaselineTask):
    """``task = "ptv3"``."""

    name = "ptv3"
    config_cls = PTv3RunConfig
    model_cls = PTv3
    description = ("Point Transformer V3 (Wu et al. 2024): serialized patch attention U-Net "
                   "over the particles (z-order and Hilbert orders), next-step "
                   "displacements rolled out, position MSE; adapted to condition on "
                   "partial point tracks")


def make_entry() -> BaselineEntry:
    """Entry point ``ptv3``: the checkpoint of ``PZ_CHECKPOINT_PTV3``."""
    return make_baseline_entry(PTv3Task)
