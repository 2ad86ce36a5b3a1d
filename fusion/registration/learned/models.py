"""The two networks (torch): DeepGMR-style (Yuan et al., ECCV 2020) and RPM-Net-style (Yew &
Lee, CVPR 2020), written from the papers' descriptions.

All tensors are batched: points ``(B, N, 3)`` float32 in the *normalised* frames (centroid at
the origin, unit robust radius, see :mod:`.common`). Both models return the similarity
``T_target_source`` (normalised frames) as ``scale (B,)``, ``R (B, 3, 3)``, ``t (B, 3)``.

This module imports torch at the top: import it only after
``optional_import("torch", "learned", ...)``.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from fusion.registration.learned.hparams import DeepGmrHParams, RpmNetHParams

_EPS = 1e-8


def mlp(channels: list[int], *, last_relu: bool = True) -> nn.Sequential:
    """Linear layers with ReLU between them (applied on the last axis)."""
    layers: list[nn.Module] = []
    for i in range(len(channels) - 1):
        layers.append(nn.Linear(channels[i], channels[i + 1]))
        if i < len(channels) - 2 or last_relu:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def knn(x: Tensor, k: int) -> Tensor:
    """(B, N, k) indices of each point's k nearest other points in ``x`` (B, N, 3)."""
    d = torch.cdist(x, x)
    k = min(k, x.shape[1] - 1)
    return d.topk(k + 1, dim=2, largest=False).indices[:, :, 1:]


def gather(x: Tensor, idx: Tensor) -> Tensor:
    """(B, N, k, C) rows of ``x`` (B, N, C) at ``idx`` (B, N, k)."""
    B, N, k = idx.shape
    flat = idx.reshape(B, N * k, 1).expand(-1, -1, x.shape[2])
    return x.gather(1, flat).reshape(B, N, k, x.shape[2])


def weighted_similarity(
    src: Tensor, dst: Tensor, w: Tensor, *, with_scale: bool = True
) -> tuple[Tensor, Tensor, Tensor]:
    """Weighted least-squares similarity with ``dst ≈ s R src + t`` (weighted Umeyama).

    Args:
        src, dst: (B, K, 3) corresponding points.
        w: (B, K) non-negative weights.
    Returns: scale (B,), R (B, 3, 3) with det +1, t (B, 3).
    """
    w = w / (w.sum(dim=1, keepdim=True) + _EPS)
    mu_s = (w[..., None] * src).sum(1)
    mu_d = (w[..., None] * dst).sum(1)
    xs, xd = src - mu_s[:, None], dst - mu_d[:, None]
    cov = torch.einsum("bk,bki,bkj->bij", w, xd, xs)
    cov = cov + 1e-7 * torch.eye(3, dtype=cov.dtype, device=cov.device)
    U, S, Vh = torch.linalg.svd(cov)
    det = torch.det(U) * torch.det(Vh)
    D = torch.ones_like(S)
    D = torch.cat([D[:, :2], det.sign()[:, None]], dim=1)
    R = U @ torch.diag_embed(D) @ Vh
    if with_scale:
        var_s = (w * (xs**2).sum(-1)).sum(1)
        s = (S * D).sum(1) / (var_s + _EPS)
    else:
        s = torch.ones_like(S[:, 0])
    t = mu_d - s[:, None] * torch.einsum("bij,bj->bi", R, mu_s)
    return s, R, t


def apply(s: Tensor, R: Tensor, t: Tensor, x: Tensor) -> Tensor:
    """``s R x + t`` of (B, N, 3) points."""
    return s[:, None, None] * x @ R.transpose(1, 2) + t[:, None]


Truths = tuple[Tensor, Tensor, Tensor]
"""Each pair's K equivalent truths (the object's self-symmetries, see
:meth:`fusion.registration.learned.data.Pair.truths`): scale (B, K), R (B, K, 3, 3), t (B, K, 3);
or one truth each: (B,), (B, 3, 3), (B, 3)."""


def nearest_truth_loss(
    against: Callable[[tuple[Tensor, Tensor, Tensor]], Tensor], truths: Truths
) -> Tensor:
    """(B,) the least of ``against(truth)`` (a (B,) loss) over each pair's equivalent truths:
    a symmetric object's pairs are not penalised for landing on a twin of the truth, which
    no network (nor any method) can tell from it."""
    s, R, t = truths
    if s.dim() == 1:
        return against((s, R, t))
    per_truth = [against((s[:, k], R[:, k], t[:, k])) for k in range(s.shape[1])]
    return torch.stack(per_truth, dim=0).min(dim=0).values


# --------------------------------------------------------------------------- DeepGMR


def local_shape(x: Tensor, idx: Tensor) -> tuple[Tensor, Tensor]:
    """Normalised covariance eigenvalues (B, N, 3), ascending, summing to 1, and unoriented
    normals (B, N, 3) of points ``x`` (B, N, 3) from their neighbours ``idx`` (B, N, k)."""
    q = gather(x, idx)
    c = q - q.mean(dim=2, keepdim=True)
    val, vec = torch.linalg.eigh(c.transpose(2, 3) @ c)
    val = val.clamp_min(0)
    return val / (val.sum(-1, keepdim=True) + 1e-12), vec[..., 0]


def standardise(f: Tensor, dims: tuple[int, ...]) -> Tensor:
    """``f`` with zero mean and unit deviation over ``dims`` per channel (last axis): an
    instance normalisation over one cloud's points (invariant, same for source and target)."""
    return (f - f.mean(dim=dims, keepdim=True)) / (f.std(dim=dims, keepdim=True) + 1e-5)


def _abs_cos(a: Tensor, b: Tensor) -> Tensor:
    return ((a * b).sum(-1) / (a.norm(dim=-1) * b.norm(dim=-1) + 1e-8)).abs()


class DeepGMR(nn.Module):
    """Soft assignment of each cloud's points to J Gaussian components from rotation-invariant
    features; the mixtures (weights π, means μ, covariances Σ) of both clouds in closed form;
    the similarity from their means by Procrustes weighted with the components' weights.

    Rotation-invariant inputs (RRI-like; invariant to any rotation about the centroid): per
    point its radius ``|p|``, the local covariance spectrum and ``|cos∠(normal, p)|`` at two
    neighbourhood sizes; per neighbour q its ``|q|``, ``cos∠(p, q)``, the offset length (in
    mean neighbour spacings) and PPF-style angles between normals and the offset. A shared
    MLP + max over neighbours, one edge convolution over the wider neighbourhood, a global
    max-pool for context, then J logits per point.
    """

    def __init__(self, hp: DeepGmrHParams) -> None:
        super().__init__()
        self.hp = hp
        w = hp.width
        self.point_in = mlp([9, w // 2, w])
        self.local = mlp([6, w // 2, w])
        self.fuse = mlp([2 * w, w])
        self.edge = mlp([2 * w, w])
        self.point = mlp([2 * w, 2 * w])
        self.head = nn.Sequential(mlp([4 * w, 2 * w, w]), nn.Linear(w, hp.components))
        self.entropy_weight = 1.0
        self.compact_weight = 1.0

    def logits(self, x: Tensor) -> Tensor:
        """(B, N, J) assignment logits of the points ``x`` (B, N, 3)."""
        k = self.hp.neighbours
        idx2 = knn(x, 3 * k)  # nearest first: its first k are the k nearest
        idx = idx2[..., :k]
        with torch.no_grad():
            ev, n = local_shape(x, idx)
            ev2, n2 = local_shape(x, idx2)
        r = x.norm(dim=-1, keepdim=True)
        f0 = torch.cat([r, ev, _abs_cos(n, x)[..., None], ev2, _abs_cos(n2, x)[..., None]], -1)
        q, nq = gather(x, idx), gather(n, idx)
        p = x[:, :, None, :].expand_as(q)
        d = q - p
        dn = d.norm(dim=-1)
        spacing = dn.mean(dim=(1, 2), keepdim=True) + 1e-8
        cos_pq = (p * q).sum(-1) / (p.norm(dim=-1) * q.norm(dim=-1) + 1e-6)
        npp = n[:, :, None, :].expand_as(q)
        f1 = torch.stack(
            [
                q.norm(dim=-1),
                cos_pq,
                dn / spacing,
                _abs_cos(npp, d),
                _abs_cos(nq, d),
                _abs_cos(npp, nq),
            ],
            dim=-1,
        )
        f0, f1 = standardise(f0, (1,)), standardise(f1, (1, 2))
        h = self.fuse(torch.cat([self.point_in(f0), self.local(f1).max(dim=2).values], -1))
        h = standardise(h, (1,))
        e = standardise(self._edge_max(h, idx2), (1,))
        h2 = self.point(torch.cat([h, e], -1))
        g = h2.max(dim=1).values[:, None].expand_as(h2)
        return self.head(torch.cat([h, e, g], dim=-1))

    def _edge_max(self, h: Tensor, idx: Tensor) -> Tensor:
        """max over neighbours j of ReLU(W [h_i, h_j − h_i] + b), the edge convolution, as
        ReLU((W₁ − W₂) h_i + b + max_j W₂ h_j) (exact: one linear layer, and ReLU commutes
        with the max), without the (N, k, 2·width) edge tensor."""
        lin = self.edge[0]
        assert isinstance(lin, nn.Linear)
        w1, w2 = lin.weight[:, : h.shape[-1]], lin.weight[:, h.shape[-1] :]
        own = F.linear(h, w1 - w2, lin.bias)
        others = gather(F.linear(h, w2), idx).max(dim=2).values
        return F.relu(own + others)

    @staticmethod
    def mixture(x: Tensor, gamma: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Closed-form mixture of (B, N, 3) points under assignments ``gamma`` (B, N, J):
        weights π (B, J), means μ (B, J, 3), covariances Σ (B, J, 3, 3)."""
        n_j = gamma.sum(1) + _EPS
        pi = n_j / x.shape[1]
        mu = gamma.transpose(1, 2) @ x / n_j[..., None]
        d = x[:, None] - mu[:, :, None]
        cov = torch.einsum("bnj,bjni,bjnk->bjik", gamma, d, d) / n_j[..., None, None]
        return pi, mu, cov

    def forward(self, xs: Tensor, xt: Tensor, *, with_scale: bool = True) -> dict[str, Tensor]:
        """Register source (B, N, 3) onto target (B, M, 3): s, R, t and both mixtures
        (``with_scale`` false: s = 1, the clouds' normalisation gives the scale)."""
        gs, gt = self.logits(xs).softmax(-1), self.logits(xt).softmax(-1)
        ps, mus, covs = self.mixture(xs, gs)
        pt, mut, covt = self.mixture(xt, gt)
        w = 0.5 * (ps + pt)
        s, R, t = weighted_similarity(mus, mut, w, with_scale=with_scale)
        return {
            "s": s,
            "R": R,
            "t": t,
            "pi_s": ps,
            "mu_s": mus,
            "pi_t": pt,
            "mu_t": mut,
            "cov_s": covs,
            "cov_t": covt,
            "w": w,
            "gamma_s": gs,
            "gamma_t": gt,
        }

    def loss(self, out: dict[str, Tensor], xs: Tensor, xt: Tensor, truths: Truths) -> Tensor:
        """Mean over the batch of each pair's loss against the nearest of its equivalent
        truths (:func:`nearest_truth_loss`): RMS distance between the source mapped by the
        estimate and by the truth (clamped: a wrong alignment costs the same however wrong),
        plus the weighted distance of the truly mapped source means to the target means,
        plus the assignment consistency of each source point with its true nearest target
        point, plus confident, balanced assignments (low per-point, high per-cloud entropy),
        plus compact components (their weighted covariance traces, both clouds: without it
        the consistent partitions it learns are spread over the whole cloud, and their means
        carry little rotation; in 200 s training runs it took the median rotation error at
        full overlap from 18° to 11-13°)."""
        gs, gt = out["gamma_s"], out["gamma_t"]
        moved = apply(out["s"], out["R"], out["t"], xs)

        def against(T_gt: tuple[Tensor, Tensor, Tensor]) -> Tensor:
            truth = apply(*T_gt, xs)
            rmse = ((moved - truth) ** 2).sum(-1).mean(1).add(1e-12).sqrt().clamp(max=1.5)
            mu_true = apply(*T_gt, out["mu_s"])
            comp = (out["w"] * ((mu_true - out["mu_t"]) ** 2).sum(-1)).sum(1)
            nn_idx = torch.cdist(truth, xt).argmin(2)
            gt_nn = gt.gather(1, nn_idx[..., None].expand(-1, -1, gt.shape[2]))
            cons = ((gs - gt_nn) ** 2).sum(-1).mean(1)
            return rmse + comp + cons

        ent = -(gs * gs.clamp_min(1e-9).log()).sum(-1).mean(1)
        pi = out["pi_s"]
        ent_pi = -(pi * pi.clamp_min(1e-9).log()).sum(-1)
        compact = sum(
            (out[f"pi_{c}"] * out[f"cov_{c}"].diagonal(dim1=2, dim2=3).sum(-1)).sum(1)
            for c in ("s", "t")
        )
        regular = self.entropy_weight * (ent - ent_pi) + self.compact_weight * compact
        return (nearest_truth_loss(against, truths) + regular).mean()


# --------------------------------------------------------------------------- RPM-Net


def pca_normals(x: Tensor, idx: Tensor) -> Tensor:
    """(B, N, 3) unit normals (unoriented) of points ``x`` (B, N, 3) from their neighbours."""
    q = gather(x, idx)
    c = q - q.mean(dim=2, keepdim=True)
    cov = c.transpose(2, 3) @ c
    _, vec = torch.linalg.eigh(cov)
    return vec[..., 0]


def sinkhorn(log_a: Tensor, iterations: int) -> Tensor:
    """Approximately doubly stochastic (B, N, M) matrix from affinities ``log_a`` (B, N, M),
    with a slack row and column that absorb outliers (rows, then columns, normalised in turn;
    the slack row / column are not).

    With gradients it runs in log space (stable gradients); without, as the equivalent
    Sinkhorn-Knopp scaling ``P = diag(u) K diag(v)`` of the linear kernel ``K = exp(log_a)``
    (two matrix-vector products an iteration instead of two passes over the matrix: several
    times faster on the CPU), overwriting ``log_a``. Each row is shifted by its largest
    affinity ``c_i`` so nothing overflows; its scale absorbs the shift.
    """
    if torch.is_grad_enabled():
        # Affinities more than 50 below their row's best (or the slack's 0) are raised to
        # that (e^−50 is nothing next to the row's 1): the exponentials inside logsumexp and
        # its gradient would otherwise be subnormal once β has sharpened the matches: a
        # training step took 0.88 s instead of 0.33 s.
        floor = log_a.detach().amax(dim=2, keepdim=True).clamp(min=0.0) - 50.0
        x = F.pad(torch.maximum(log_a, floor), (0, 1, 0, 1), value=0.0)
        for _ in range(iterations):
            x = x - F.pad(x[:, :-1].logsumexp(2, keepdim=True), (0, 0, 0, 1))
            x = x - F.pad(x[:, :, :-1].logsumexp(1, keepdim=True), (0, 1))
        return x[:, :-1, :-1].exp()
    # With E = K e^{-c_i} and ũ_i = u_i e^{c_i}: a row's sum is e^{c_i} ((E v)_i + e^{-c_i})
    # (the slack column: ones, scale 1) and a column's (Eᵀ ũ)_j + 1 (the slack row).
    c = log_a.amax(dim=2, keepdim=True)
    slack = torch.exp((-c[..., 0]).clamp(max=80.0))
    # In place: each (N, M) temporary costs more than the arithmetic. Exponents below −80
    # are raised to it: e^−80 is nothing next to the row's 1, and subnormal floats (e^−88
    # and less) make every later product on them many times slower.
    E = log_a.sub_(c).clamp_(min=-80.0).exp_()
    v = E.new_ones(E.shape[0], E.shape[2])
    u = slack
    for _ in range(iterations):
        u = 1.0 / ((E @ v[..., None])[..., 0] + slack)
        v = 1.0 / ((u[:, None] @ E)[:, 0] + 1.0)
    return E.mul_(u[..., None]).mul_(v[:, None])


class RPMNet(nn.Module):
    """Iterated soft matching: hybrid features (xyz, offsets to neighbours, PPF-style angles
    between unoriented normals and offsets) per point, affinities
    ``exp(−β (‖F_s − F_t‖² − α))`` with β, α predicted from the current clouds, annealed
    Sinkhorn normalisation with slack, then a weighted SVD (with scale) on the soft targets."""

    def __init__(self, hp: RpmNetHParams) -> None:
        super().__init__()
        self.hp = hp
        w = hp.width
        self.local = mlp([10, w // 2, w])
        self.out = mlp([w, w], last_relu=False)
        self.param_point = mlp([4, 32, 64, 128])
        self.param_head = nn.Sequential(mlp([128, 64]), nn.Linear(64, 2))

    def features(self, x: Tensor, n: Tensor, idx: Tensor) -> Tensor:
        """(B, N, width) features of points ``x`` with normals ``n`` and neighbours ``idx``."""
        q, nq = gather(x, idx), gather(n, idx)
        p = x[:, :, None, :].expand_as(q)
        npp = n[:, :, None, :].expand_as(q)
        d = q - p
        dn = d.norm(dim=-1, keepdim=True)
        du = d / (dn + 1e-8)
        ppf = torch.cat(
            [
                dn,
                (npp * du).sum(-1, keepdim=True).abs(),
                (nq * du).sum(-1, keepdim=True).abs(),
                (npp * nq).sum(-1, keepdim=True).abs(),
            ],
            dim=-1,
        )
        h = self.local(torch.cat([p, d, ppf], dim=-1)).max(dim=2).values
        return self.out(h)

    def anneal(self, xs: Tensor, xt: Tensor) -> tuple[Tensor, Tensor]:
        """β (B,) > 0 and α (B,) > 0 from the current source and the target."""
        ind_s = torch.zeros_like(xs[..., :1])
        both = torch.cat([torch.cat([xs, ind_s], -1), torch.cat([xt, 1 + 0 * xt[..., :1]], -1)], 1)
        g = self.param_point(both).max(dim=1).values
        raw = self.param_head(g)
        return F.softplus(raw[:, 0] + 2.0), F.softplus(raw[:, 1] - 1.0)

    def forward(
        self, xs: Tensor, xt: Tensor, iterations: int, *, detach: bool = True
    ) -> list[dict[str, Tensor]]:
        """Register source (B, N, 3) onto target (B, M, 3); one dict (s, R, t, perm, beta,
        alpha) per iteration, each transform absolute (normalised source → target)."""
        k, d = self.hp.neighbours, self.hp.dilation
        idx_s, idx_t = knn(xs, k * d)[..., ::d], knn(xt, k * d)[..., ::d]
        with torch.no_grad():
            ns, nt = pca_normals(xs, idx_s), pca_normals(xt, idx_t)
        ft = self.features(xt, nt, idx_t)
        B = xs.shape[0]
        s = torch.ones(B, dtype=xs.dtype, device=xs.device)
        R = torch.eye(3, dtype=xs.dtype, device=xs.device).expand(B, 3, 3)
        t = torch.zeros(B, 3, dtype=xs.dtype, device=xs.device)
        outs: list[dict[str, Tensor]] = []
        for _ in range(iterations):
            if detach:
                s, R, t = s.detach(), R.detach(), t.detach()
            xs_i = apply(s, R, t, xs)
            ns_i = ns @ R.transpose(1, 2)
            fs = self.features(xs_i, ns_i, idx_s)
            beta, alpha = self.anneal(xs_i, xt)
            b_, a_ = beta[:, None, None], alpha[:, None, None]
            if torch.is_grad_enabled():
                log_a = -b_ * (torch.cdist(fs, ft) ** 2 - a_)
            else:  # the same, without (N, M) temporaries
                log_a = torch.cdist(fs, ft).square_().sub_(a_).mul_(-b_)
            perm = sinkhorn(log_a, self.hp.sinkhorn_iterations)
            w = perm.sum(2)
            y = perm @ xt / (w[..., None] + _EPS)
            s, R, t = weighted_similarity(xs, y, w)
            outs.append({"s": s, "R": R, "t": t, "perm": perm, "beta": beta, "alpha": alpha})
        return outs

    def loss(
        self,
        outs: list[dict[str, Tensor]],
        xs: Tensor,
        truths: Truths,
        inlier_weight: float = 0.01,
    ) -> Tensor:
        """Discounted (0.5 per earlier iteration) mean distance between the source mapped by
        each iteration's estimate and by the truth, the equivalent truth that makes this least
        (:func:`nearest_truth_loss`), plus the inlier term (matched mass)."""
        n = len(outs)
        moved = [apply(o["s"], o["R"], o["t"], xs) for o in outs]

        def against(T_gt: tuple[Tensor, Tensor, Tensor]) -> Tensor:
            truth = apply(*T_gt, xs)
            return sum(  # type: ignore[return-value]
                0.5 ** (n - 1 - i) * (m - truth).norm(dim=-1).mean(1) for i, m in enumerate(moved)
            )

        inlier = xs.new_zeros(())
        for i, o in enumerate(outs):
            p = o["perm"]
            inl = (1 - p.sum(2)).mean() + (1 - p.sum(1)).mean()
            inlier = inlier + 0.5 ** (n - 1 - i) * inlier_weight * inl
        return nearest_truth_loss(against, truths).mean() + inlier


def build_model(hp: DeepGmrHParams | RpmNetHParams) -> nn.Module:
    """The (untrained) network of the hyper-parameters ``hp``."""
    if isinstance(hp, DeepGmrHParams):
        return DeepGMR(hp)
    return RPMNet(hp)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
