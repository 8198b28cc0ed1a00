"""Batched, certified, exact Earth Mover's Distance in torch (GPU or CPU).

EMD(X, Y) = min over permutations s of (1/N) sum_i |x_i - y_s(i)| (Euclidean, not
squared) for B independent pairs of equal-size point sets at once. The solver is
Bertsekas' forward auction, min-cost form, with epsilon scaling, run Jacobi-style
so that one round is a few vectorized steps over the whole batch:

- a person (a point of X) holds at most one object (a point of Y); in a round every
  unassigned person of every problem finds the best and second-best value of
  ``c_ij + p_j`` over its whole dense row and bids for the best object j, offering
  the price ``p_j + (second - best) + eps``;
- each object takes its highest bid (ties: the bidder of highest index), its price
  becomes that bid and its previous owner is unassigned and bids next round. A
  phase ends when every person holds an object; then each match is within eps of
  its person's best value (eps-complementary slackness);
- costs and prices are float32; on CUDA with Triton, two fused kernels do a round
  (distances computed on the fly, bids resolved with 64-bit atomics, the bidders of
  the next round pushed to a queue on the device) and the host looks in only every
  few rounds; elsewhere the same round is done by torch operations on a dense
  float32 cost matrix kept per problem.

Certificate. Any prices give feasible duals u_i = min_j (c_ij + p_j), v_j = -p_j of
the assignment LP, so

    lower = (1/N) sum_i min_j (c_ij + p_j) - (1/N) sum_j p_j  <=  EMD  <=  value,

``value`` being the mean distance of the permutation found. Both are computed in
float64 from the input's coordinates over all N^2 pairs at the end of each phase,
whatever rounding the auction saw; ``lower`` is lowered by a margin for float64
rounding (1e-12 relative). A problem whose gap ``value - lower`` is within
``rel_tol * value`` stops; the others go on with a smaller eps, keeping the persons
that already meet the new eps-slackness (a warm start) and all prices. A problem
that cannot be certified (out of phases or rounds, or eps at the float32 floor)
keeps its best permutation and bound; the gap says so and a warning is logged.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass

import torch

from benchmarks.errors import MetricInputError

try:
    import triton
    import triton.language as tl
except ImportError:  # CPU-only installs: the torch rounds serve
    triton = None

__all__ = ["EMDBatchResult", "emd_batched", "triton_available"]

log = logging.getLogger(__name__)

#: epsilon-scaling factor between auction phases
_THETA = 8.0
#: first epsilon, as a fraction of the mean nearest-neighbour distance
_EPS0 = 1.0
_F32_EPS = float(torch.finfo(torch.float32).eps)
#: a bid raises its object's price p to at least p * _UP + _TINY (a float32 step up)
_UP = 1.0 + 2 * _F32_EPS
_TINY = 1e-30
#: relative margin taken off the float64 lower bound for its own rounding
_F64_MARGIN = 1e-12


@dataclass
class EMDBatchResult:
    """Per-problem assignments and certificates of :func:`emd_batched`.

    Attributes:
        value: mean matched distance of ``perm`` [input units], shape (B,), float64,
            on the input's device.
        lower: proven lower bound of the optimal mean distance [input units], (B,).
        perm: ``perm[b, i]`` is the point of ``y[b]`` matched to ``x[b, i]``, shape
            (B, N), int64.
        phases: epsilon phases each problem ran, shape (B,), int64.
        rounds: bidding rounds run, all chunks together.
    """

    value: torch.Tensor
    lower: torch.Tensor
    perm: torch.Tensor
    phases: torch.Tensor
    rounds: int

    @property
    def gap(self) -> torch.Tensor:
        """Certified relative gap ``(value - lower) / value``, shape (B,); 0 where
        value is 0 (then lower is 0 too)."""
        pos = self.value > 0
        safe = torch.where(pos, self.value, torch.ones_like(self.value))
        return torch.where(pos, ((self.value - self.lower) / safe).clamp_min(0), 0.0)


def _interpreting() -> bool:
    """Whether Triton runs its kernels in its CPU interpreter (``TRITON_INTERPRET=1``,
    set before triton is imported): the kernels then run, slowly, on CPU tensors,
    which is how the test suite checks them without a GPU."""
    return triton is not None and os.environ.get("TRITON_INTERPRET") == "1"


def triton_available(device: torch.device | str) -> bool:
    """Whether the fused Triton rounds can run on ``device`` (CUDA with Triton, or
    the CPU under Triton's interpreter)."""
    kind = torch.device(device).type
    return triton is not None and (kind == "cuda" or (kind == "cpu" and _interpreting()))


def _validate(x: torch.Tensor, y: torch.Tensor) -> None:
    for name, a in (("x", x), ("y", y)):
        if not isinstance(a, torch.Tensor):
            raise MetricInputError(f"{name} must be a torch tensor, got {type(a).__name__}")
        if a.dim() != 3 or a.shape[-1] != 3:
            raise MetricInputError(f"{name} must have shape (B, N, 3), got {tuple(a.shape)}")
        if a.shape[1] == 0:
            raise MetricInputError(f"{name} has no points (N = 0)")
        if not a.is_floating_point():
            raise MetricInputError(f"{name} must be a floating-point tensor, got {a.dtype}")
    if x.shape != y.shape:
        raise MetricInputError(f"x {tuple(x.shape)} and y {tuple(y.shape)} differ in shape; "
                           "the EMD matches equal-size point sets")
    if x.device != y.device:
        raise MetricInputError(f"x is on {x.device} and y on {y.device}")
    for name, a in (("x", x), ("y", y)):
        if not bool(torch.isfinite(a).all()):
            raise MetricInputError(f"{name} holds NaN or infinite values")


def emd_batched(x: torch.Tensor, y: torch.Tensor, *, rel_tol: float = 1e-4,
                kernel: str = "auto", max_phases: int = 20, max_rounds: int = 500_000,
                theta: float = _THETA, batch_chunk: int | None = None,
                check_every: int = 32, cuda_graph: bool = True, return_result: bool = False,
                ) -> tuple[torch.Tensor, torch.Tensor] | EMDBatchResult:
    """Certified EMD of B pairs of equal-size point sets, on their device.

    Args:
        x, y: point sets, shape (B, N, 3), any float dtype, one device [input units,
            meters in our data]. The auction runs in float32 on coordinates centred
            per problem; the value and the certificate are float64.
        rel_tol: target certified relative gap: each problem ends with ``value -
            lower <= rel_tol * value`` unless it could not be certified (a warning
            is logged; the gap says by how much).
        kernel: ``"triton"`` (fused rounds, CUDA only), ``"torch"`` (dense cost
            matrices, any device) or ``"auto"`` (Triton where available).
        max_phases: epsilon phases per problem before it is given up.
        max_rounds: bidding rounds per chunk before its unfinished problems are given
            up (their partial matchings completed in index order).
        theta: epsilon-scaling factor between phases.
        batch_chunk: problems solved together. Default: what fits a quarter of the
            free GPU memory (about 0.3 MB a problem for Triton, 4 N^2 bytes more for
            torch's cost matrices), or 256 MiB of cost matrices on the CPU.
        check_every: Triton rounds between two looks of the host at the queue.
        cuda_graph: launch those rounds as one captured CUDA graph (Triton only).
        return_result: return an :class:`EMDBatchResult` (with the permutations)
            instead of ``(value, lower)``.

    Returns:
        ``(value, lower)``, shape (B,) each, float64 on the input's device: the mean
        distance of a real permutation and a proven lower bound of the optimum.

    Raises:
        MetricInputError: shapes that differ or are not (B, N, 3), N = 0, NaN or
            infinity, tensors on two devices.
    """
    _validate(x, y)
    if not rel_tol > 0:
        raise ValueError(f"rel_tol must be positive, got {rel_tol}")
    if kernel not in ("auto", "triton", "torch"):
        raise ValueError(f"kernel must be 'auto', 'triton' or 'torch', got {kernel!r}")
    use_triton = triton_available(x.device) if kernel == "auto" else kernel == "triton"
    if use_triton and not triton_available(x.device):
        raise ValueError("kernel='triton' needs a CUDA device and the triton package")
    b, n, _ = x.shape
    dev = x.device
    per = 200 * n + (0 if use_triton else 4 * n * n)  # bytes of state per problem
    if batch_chunk is None:
        budget = torch.cuda.mem_get_info(dev)[0] // 4 if dev.type == "cuda" else 256 << 20
        batch_chunk = max(1, min(int(budget // per), (1 << 27) // n))
    value = torch.empty(b, dtype=torch.float64, device=dev)
    lower = torch.empty_like(value)
    perm = torch.empty(b, n, dtype=torch.int64, device=dev)
    phases = torch.zeros(b, dtype=torch.int64, device=dev)
    rounds = 0
    for s in range(0, b, batch_chunk):
        sl = slice(s, s + batch_chunk)
        if n == 1:
            value[sl] = (x[sl, 0].double() - y[sl, 0].double()).norm(dim=-1)
            lower[sl] = value[sl]
            perm[sl] = 0
            continue
        try:
            auc = _Auction(x[sl], y[sl], rel_tol, theta, max_phases, use_triton, cuda_graph)
            rounds += auc.run(max_rounds, check_every)
        except Exception as err:
            if not (use_triton and kernel == "auto"):
                raise
            # the fused kernels failed (compilation, driver): the torch rounds, with
            # chunks sized for their cost matrices, solve what is left
            log.warning("emd_batched: Triton rounds failed (%s: %s); using torch rounds",
                        type(err).__name__, err)
            rest = emd_batched(x[s:], y[s:], rel_tol=rel_tol, kernel="torch",
                               max_phases=max_phases, max_rounds=max_rounds, theta=theta,
                               return_result=True)
            value[s:], lower[s:], perm[s:], phases[s:] = rest.value, rest.lower, rest.perm, \
                rest.phases
            rounds += rest.rounds
            break
        value[sl], lower[sl], perm[sl], phases[sl] = auc.best_v, auc.best_l, auc.best_a, \
            auc.phases
    res = EMDBatchResult(value, lower, perm, phases, rounds)
    bad = res.value - res.lower > rel_tol * res.value
    if bool(bad.any()):
        log.warning("emd_batched: %d of %d problems not certified to rel_tol %.1e "
                    "(worst gap %.2e)", int(bad.sum()), b, rel_tol, float(res.gap.max()))
    return res if return_result else (res.value, res.lower)


class _Auction:
    """State of the auctions of a chunk of B problems of N points (flat arrays: entry
    ``b * N + i`` is person / object i of problem b)."""

    def __init__(self, x: torch.Tensor, y: torch.Tensor, rel_tol: float, theta: float,
                 max_phases: int, use_triton: bool, use_graph: bool = True):
        b, n, _ = x.shape
        dev = x.device
        self.b, self.n, self.dev = b, n, dev
        self.rel_tol, self.theta, self.max_phases = rel_tol, theta, max_phases
        self.use_triton = use_triton
        self.use_graph = use_triton and use_graph and dev.type == "cuda"
        self._graph: torch.cuda.CUDAGraph | None = None
        self.block = min(1024, 1 << max(0, n - 1).bit_length())  # columns per kernel step
        self.x64, self.y64 = x.double().contiguous(), y.double().contiguous()  # (B, N, 3)
        centre = 0.5 * (self.x64.mean(1, keepdim=True) + self.y64.mean(1, keepdim=True))
        xc, yc = self.x64 - centre, self.y64 - centre  # a shared shift keeps distances
        if use_triton:
            self.xs = xc.float().contiguous()  # (B, N, 3)
            self.ys = yc.float().transpose(1, 2).contiguous()  # (B, 3, N)
            self.cost = None
        else:
            self.cost = torch.cdist(xc, yc, compute_mode="donot_use_mm_for_euclid_dist"
                                    ).float().view(b * n, n)  # (B*N, N) float32
        total = b * n
        i32 = dict(dtype=torch.int32, device=dev)
        self.prices = torch.zeros(total, dtype=torch.float32, device=dev)
        self.assign = torch.full((total,), -1, **i32)  # person -> object (local) or -1
        self.owner = torch.full((total,), -1, **i32)  # object -> person (local) or -1
        self.top = torch.zeros(total, dtype=torch.int64, device=dev)  # best bid key
        self.unassigned = torch.full((b,), n, **i32)
        self.queue = torch.arange(total, **i32)  # flat ids of the persons to bid
        self.count = torch.tensor([total], **i32)
        self.queue2 = torch.empty(total, **i32)
        self.count2 = torch.zeros(1, **i32)
        self.bid_obj = torch.empty(total, **i32)
        self.bid_key = torch.empty(total, dtype=torch.int64, device=dev)
        self.running = torch.ones(b, dtype=torch.bool, device=dev)
        self.phases = torch.zeros(b, dtype=torch.int64, device=dev)
        self.best_v = torch.full((b,), math.inf, dtype=torch.float64, device=dev)
        self.best_l = torch.zeros(b, dtype=torch.float64, device=dev)
        self.best_a = torch.zeros(b, n, dtype=torch.int64, device=dev)
        self.arange_n = torch.arange(n, device=dev)
        near = self._row_min(torch.arange(b, device=dev), torch.zeros(b, n, device=dev))
        scale = near.mean(1).clamp_min(1e-30)  # (B,) mean nearest-neighbour distance
        self.eps = (_EPS0 * scale).float()
        # float32 resolution: the values c_ij + p_j that bids compare are at most the
        # largest nearest-neighbour distance plus the largest price; an epsilon under
        # a few of their ulps would make no progress
        self.near_max = near.amax(1)
        self.floor = (8 * _F32_EPS * self.near_max).float()

    # -- the rounds -------------------------------------------------------------
    def run(self, max_rounds: int, check_every: int) -> int:
        """Bid until every problem is certified or given up; returns the rounds run.

        Problems whose phase has ended wait for the next look of the host; their
        phases are ended together once enough of them wait (each look costs a few
        dozen small operations), or when nobody else bids."""
        rounds = 0
        waited = 0
        while True:
            pending = int(self.count.item())
            if pending:
                if rounds >= max_rounds:
                    self._give_up()
                    return rounds
                rounds += self._rounds(check_every if self.use_triton else 1)
            fin = (self.running & (self.unassigned == 0)).nonzero().squeeze(1)
            waited += 1
            enough = len(fin) * 64 >= int(self.running.sum()) or waited >= 8
            if len(fin) and (enough or not pending or not self.use_triton):
                self._end_phase(fin)
                waited = 0
            elif not pending and not len(fin):
                if bool(self.running.any()):  # pragma: no cover - bookkeeping bug
                    raise RuntimeError("auction: problems running with nobody to bid")
                return rounds

    def _rounds(self, k: int) -> int:
        """Run k rounds (Triton: an even number, replayed from a CUDA graph once
        captured, so that launching them costs one call); returns how many."""
        if not self.use_triton:
            self._round()
            return 1
        k += k % 2  # the queue buffers swap every round: even counts restore them
        if self.use_graph and self._graph is None:
            for _ in range(2):  # compiles the kernels (real rounds) before capture
                self._round()
            bufs = (self.queue, self.queue2, self.count, self.count2)
            try:  # capturing runs nothing: the state is as before if it fails
                graph = torch.cuda.CUDAGraph()
                with torch.cuda.graph(graph):
                    for _ in range(k):
                        self._round()
                self._graph = graph
            except Exception as err:  # pragma: no cover - depends on driver and Triton
                log.warning("emd_batched: no CUDA graph (%s); launching rounds one by one",
                            err)
                self.queue, self.queue2, self.count, self.count2 = bufs
                self.use_graph = False
            return 2
        if self._graph is not None:
            self._graph.replay()
            return k
        for _ in range(k):
            self._round()
        return k

    def _round(self) -> None:
        if self.use_triton:
            self._round_triton()
        else:
            self._round_torch()
        self.queue, self.queue2 = self.queue2, self.queue
        self.count, self.count2 = self.count2, self.count

    def _round_torch(self) -> None:
        n = self.n
        a = int(self.count.item())
        rows = self.queue[:a].long()  # (A,) flat persons
        pb = rows // n
        vals = self.cost.index_select(0, rows)  # (A, N)
        vals += self.prices.view(self.b, n).index_select(0, pb)
        w, j1 = vals.min(1)
        vals.scatter_(1, j1[:, None], math.inf)
        s2 = vals.min(1).values
        obj = pb * n + j1
        pj = self.prices[obj]
        # at least one float32 step up, whatever epsilon: bids always raise prices
        bid = torch.maximum(pj + (s2 - w) + self.eps[pb], pj * _UP + _TINY)
        key = (bid.view(torch.int32).long() << 32) | (rows - pb * n)
        self.top.scatter_reduce_(0, obj, key, "amax")
        win = self.top[obj] == key
        self.top[obj] = 0
        wo, wr, wp = obj[win], rows[win], pb[win]
        old = self.owner[wo].long()
        self.owner[wo] = (wr - wp * n).int()
        self.assign[wr] = j1[win].int()
        self.prices[wo] = bid[win]
        disp = old >= 0
        self.assign[(wp * n + old)[disp]] = -1
        self.unassigned.scatter_add_(0, wp[~disp], torch.full_like(wp[~disp], -1).int())
        nxt = torch.cat([rows[~win], (wp * n + old)[disp]]).int()
        self.queue2[:len(nxt)] = nxt
        self.count2.fill_(len(nxt))

    def _round_triton(self) -> None:
        grid = (_programs(self.dev),)
        _bid_kernel[grid](self.queue, self.count, self.count2, self.xs, self.ys,
                          self.prices, self.eps, self.top, self.bid_obj, self.bid_key,
                          self.n, UP=_UP, TINY=_TINY, BLOCK=self.block, num_warps=4)
        _resolve_kernel[grid](self.queue, self.count, self.queue2, self.count2,
                              self.bid_obj, self.bid_key, self.top, self.owner,
                              self.assign, self.prices, self.unassigned, self.n,
                              BLOCK=512, num_warps=4)

    # -- certificates and phases ---------------------------------------------------
    def _row_min(self, probs: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
        """min_j (c_ij + p_j) in float64 over all pairs, shape (F, N), for problems
        ``probs`` (F,) with prices ``p`` (F, N)."""
        p = p.double().contiguous()
        x, y = self.x64[probs], self.y64[probs]
        if self.use_triton:
            out = torch.empty_like(p)
            _rowmin_kernel[(x.shape[0] * self.n,)](x, y, p, out, self.n, BLOCK=self.block,
                                                   num_warps=4)
            return out
        out = torch.empty_like(p)
        step = max(1, (128 << 20) // (8 * self.n * self.n))
        for s in range(0, len(probs), step):
            d = torch.cdist(x[s:s + step], y[s:s + step],
                            compute_mode="donot_use_mm_for_euclid_dist")  # (c, N, N)
            d += p[s:s + step, None, :]
            out[s:s + step] = d.min(2).values
        return out

    def _end_phase(self, fin: torch.Tensor) -> None:
        """Certify the problems ``fin`` (F,) whose persons all hold objects; stop the
        certified or hopeless ones, start the next phase of the others."""
        n, f = self.n, len(fin)
        ids = (fin[:, None] * n + self.arange_n).view(-1)  # (F*N,) flat ids
        a = self.assign[ids].view(f, n).long()
        # every object of these problems owned by the person that holds it: a permutation
        own = self.owner[(fin[:, None] * n + a).view(-1)].view(f, n)
        if not bool((own == self.arange_n).all()):  # pragma: no cover - a bug, loudly
            raise RuntimeError("emd_batched: the auction's matching is not a permutation")
        p = self.prices[ids].view(f, n).double()
        x, y = self.x64[fin], self.y64[fin]
        matched = (x - torch.gather(y, 1, a[..., None].expand(-1, -1, 3))).norm(dim=-1)
        best = self._row_min(fin, p)  # (F, N)
        v = matched.mean(1)
        lo = (best.sum(1) - p.sum(1)) / n
        lo = lo - _F64_MARGIN * (best.abs().mean(1) + p.abs().mean(1))
        lo = torch.minimum(lo.clamp_min(0.0), v)
        slack = (matched + torch.gather(p, 1, a) - best).clamp_min(0.0)  # (F, N)
        better = v < self.best_v[fin]
        self.best_a[fin] = torch.where(better[:, None], a, self.best_a[fin])
        self.best_v[fin] = torch.minimum(self.best_v[fin], v)
        self.best_l[fin] = torch.maximum(self.best_l[fin], lo)
        self.phases[fin] += 1
        bv, bl = self.best_v[fin], self.best_l[fin]
        ok = bv - bl <= self.rel_tol * bv
        # the next epsilon: theta times smaller, but no smaller than the float32 floor
        # nor than what certifies (the gap is at most eps); persons whose slack is
        # over it bid again, and while nobody is, epsilon keeps shrinking
        eps, floor = self.eps[fin].double(), self.floor[fin].double()
        floor = torch.maximum(floor, 8 * _F32_EPS * (self.near_max[fin] + p.amax(1)))
        target = 0.5 * self.rel_tol * bv
        mslack = slack.amax(1)
        ph = self.phases[fin].clone()
        for _ in range(self.max_phases):
            e = torch.maximum(eps / self.theta, floor)
            e = torch.where(target < eps, torch.maximum(e, target), e)
            move = (e < eps) & (mslack <= e) & ~ok
            if not bool(move.any()):
                break
            eps = torch.where(move, e, eps)
            ph += move.long()
        e = torch.maximum(eps / self.theta, floor)
        e = torch.where(target < eps, torch.maximum(e, target), e)
        drop = slack > e[:, None]  # (F, N)
        stop = ok | (ph >= self.max_phases) | ~(e < eps) | ~drop.any(1)
        self.phases[fin] = ph
        self.running[fin[stop]] = False
        go = ~stop
        if not bool(go.any()):
            return
        g, e, drop = fin[go], e[go], drop[go]
        self.eps[g] = e.float()
        gid = (g[:, None] * n + self.arange_n)  # (G, N)
        pg = self.prices[gid.view(-1)].view(len(g), n)
        self.prices[gid.view(-1)] = (pg - pg.min(1, keepdim=True).values).view(-1)
        dp = gid[drop]  # flat persons that bid again
        self.owner[g[:, None].expand_as(drop)[drop] * n + a[go][drop]] = -1
        self.assign[dp] = -1
        self.unassigned[g] = drop.sum(1).int()
        c = int(self.count.item())
        self.queue[c:c + len(dp)] = dp.int()
        self.count.fill_(c + len(dp))

    def _give_up(self) -> None:
        """Complete the matchings of the problems still running (free persons to free
        objects in index order) and keep their certificates as they stand."""
        n = self.n
        idx = self.running.nonzero().squeeze(1)
        log.warning("emd_batched: %d problems out of rounds", len(idx))
        for g in idx.tolist():
            a = self.assign[g * n:(g + 1) * n].long().clone()
            o = self.owner[g * n:(g + 1) * n]
            a[a < 0] = (o < 0).nonzero().squeeze(1)
            p = self.prices[g * n:(g + 1) * n].double()[None]
            best = self._row_min(torch.tensor([g], device=self.dev), p)
            v = (self.x64[g] - self.y64[g][a]).norm(dim=-1).mean()
            lo = ((best.sum() - p.sum()) / n).clamp_min(0.0)
            lo = torch.minimum(lo - _F64_MARGIN * (best.abs().mean() + p.abs().mean()), v)
            if bool(v < self.best_v[g]):
                self.best_v[g] = v
                self.best_a[g] = a
            self.best_l[g] = torch.maximum(self.best_l[g], lo.clamp_min(0.0))
        self.running[idx] = False
        self.count.zero_()


def _programs(dev: torch.device) -> int:
    """Programs of the persistent Triton kernels: a few per multiprocessor (four in
    the interpreter, which runs them one after another)."""
    if dev.type != "cuda":
        return 4
    return 8 * torch.cuda.get_device_properties(dev).multi_processor_count


if triton is not None:

    @triton.jit
    def _bid_kernel(queue, count_ptr, next_count_ptr, xs, ys, prices, eps, top, bid_obj,
                    bid_key, n, UP: tl.constexpr, TINY: tl.constexpr, BLOCK: tl.constexpr):
        """Bids of the queued persons: best object, second-best value, bid key
        ``(float bits of the price offered) << 32 | person`` max-ed into ``top``.

        xs (B, N, 3) and ys (B, 3, N) float32 centred points, prices (B*N,) float32,
        eps (B,) float32, queue (count,) int32 flat persons."""
        pid = tl.program_id(0)
        if pid == 0:
            tl.store(next_count_ptr, 0)  # the resolve step pushes the next queue
        count = tl.load(count_ptr)
        cols = tl.arange(0, BLOCK)
        for q in range(pid, count, tl.num_programs(0)):
            r = tl.load(queue + q)
            pb = r // n
            x0 = tl.load(xs + r * 3)
            x1 = tl.load(xs + r * 3 + 1)
            x2 = tl.load(xs + r * 3 + 2)
            yb = ys + pb * 3 * n
            pr = prices + pb * n
            best = tl.full((BLOCK,), float("inf"), tl.float32)
            second = tl.full((BLOCK,), float("inf"), tl.float32)
            arg = tl.zeros((BLOCK,), tl.int32)
            for j0 in range(0, n, BLOCK):
                j = j0 + cols
                m = j < n
                d0 = tl.load(yb + j, mask=m, other=0.0) - x0
                d1 = tl.load(yb + n + j, mask=m, other=0.0) - x1
                d2 = tl.load(yb + 2 * n + j, mask=m, other=0.0) - x2
                v = tl.sqrt(d0 * d0 + d1 * d1 + d2 * d2) + tl.load(pr + j, mask=m, other=0.0)
                v = tl.where(m, v, float("inf"))
                lt = v < best
                second = tl.where(lt, best, tl.minimum(second, v))
                arg = tl.where(lt, j, arg)
                best = tl.where(lt, v, best)
            w = tl.min(best, 0)
            jb = tl.min(tl.where(best == w, arg, 2147483647), 0)
            s2 = tl.min(tl.where(arg == jb, second, best), 0)
            pj = tl.load(pr + jb)
            bid = tl.maximum(pj + (s2 - w) + tl.load(eps + pb), pj * UP + TINY)
            key = (bid.to(tl.int32, bitcast=True).to(tl.int64) << 32) | (r - pb * n).to(
                tl.int64)
            tl.atomic_max(top + pb * n + jb, key)
            tl.store(bid_obj + q, jb)
            tl.store(bid_key + q, key)

    @triton.jit
    def _resolve_kernel(queue, count_ptr, next_queue, next_count_ptr, bid_obj, bid_key,
                        top, owner, assign, prices, unassigned, n, BLOCK: tl.constexpr):
        """Each bid-for object goes to its top bid; losers and displaced owners are
        pushed to the next queue."""
        count = tl.load(count_ptr)
        lanes = tl.arange(0, BLOCK)
        for q0 in range(tl.program_id(0) * BLOCK, count, tl.num_programs(0) * BLOCK):
            q = q0 + lanes
            m = q < count
            r = tl.load(queue + q, mask=m, other=0)
            j = tl.load(bid_obj + q, mask=m, other=0)
            key = tl.load(bid_key + q, mask=m, other=0)
            pb = r // n
            obj = pb * n + j
            t = tl.load(top + obj, mask=m, other=0)
            win = m & (t == key)
            old = tl.load(owner + obj, mask=win, other=-1)
            tl.store(owner + obj, r - pb * n, mask=win)
            tl.store(assign + r, j, mask=win)
            tl.store(prices + obj, (key >> 32).to(tl.int32).to(tl.float32, bitcast=True),
                     mask=win)
            tl.store(top + obj, tl.zeros_like(key), mask=win)
            disp = win & (old >= 0)
            tl.store(assign + pb * n + old, tl.full((BLOCK,), -1, tl.int32), mask=disp)
            tl.atomic_add(unassigned + pb, tl.full((BLOCK,), -1, tl.int32),
                          mask=win & (old < 0))
            push = (m & ~win) | disp
            who = tl.where(win, pb * n + old, r)
            pi = push.to(tl.int32)
            total = tl.sum(pi, 0)
            base = tl.atomic_add(next_count_ptr, total)
            tl.store(next_queue + base + tl.cumsum(pi, 0) - 1, who, mask=push)

    @triton.jit
    def _rowmin_kernel(x, y, p, out, n, BLOCK: tl.constexpr):
        """out[f, i] = min_j (|x_fi - y_fj| + p_fj), float64; one program per row."""
        r = tl.program_id(0).to(tl.int64)
        f = r // n
        x0 = tl.load(x + r * 3)
        x1 = tl.load(x + r * 3 + 1)
        x2 = tl.load(x + r * 3 + 2)
        yb = y + f * 3 * n
        best = tl.full((BLOCK,), float("inf"), tl.float64)
        cols = tl.arange(0, BLOCK)
        for j0 in range(0, n, BLOCK):
            j = j0 + cols
            m = j < n
            d0 = tl.load(yb + j * 3, mask=m, other=0.0) - x0
            d1 = tl.load(yb + j * 3 + 1, mask=m, other=0.0) - x1
            d2 = tl.load(yb + j * 3 + 2, mask=m, other=0.0) - x2
            v = tl.sqrt(d0 * d0 + d1 * d1 + d2 * d2) + tl.load(p + f * n + j, mask=m,
                                                                  other=0.0)
            best = tl.minimum(best, tl.where(m, v, float("inf")))
        tl.store(out + r, tl.min(best, 0))
