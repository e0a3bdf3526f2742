"""The PyTorch peer of FlowCorrect-rs: the bundled policy's own weights in PyTorch eager mode.

What this script does, in order (run it through `run.sh`, which sets up everything it needs):

1. Builds a PyTorch module that mirrors the Rust policy (trainer/src/policy/: the DP3-style
   pointwise encoder, the DiTX trunk, the MLP head) and loads `weights.safetensors` into it with
   `load_state_dict(strict=True)`, so every tensor must be there with its shape.
2. Parity: for fixed observations and starting noises x0 it runs one chunk (encoder, then N Euler
   steps of trunk + head) in PyTorch and the same chunk through the package's own ONNX graphs in
   ONNX Runtime, chained as inference/policy/src/runner.rs chains them. Any difference above the
   tolerance ends the script with an error. A negative control runs the same check on a copy of
   the model with one weight moved, and fails the script if the check does *not* catch it.
3. Chunk latency: p50/p99 of the PyTorch chunk (1 thread, after warm-up) beside ours, measured in
   the same run by `inference-bench --json` on the same package and thread count.
4. FlowCorrect stage 1: one epoch of the LoRA flow edit on the head (trainer/src/flowcorrect/
   flow_edit.rs) in PyTorch eager with autograd and torch.optim.Adam, beside ours timed by
   `trainer correct --no-gate` on recordings of the bundled policy, with the same sample count,
   batch size, rank, scale, learning rate and N.
5. Prints one small table: row, ours, PyTorch eager, ratio (PyTorch / ours).

Paths on the command line are relative to the repository root (run.sh runs from there).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import platform
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch
import torch.nn.functional as F
from safetensors.torch import load_file
from torch import nn

# Constants of the Rust model (trainer/src/policy/layers.rs, inference/policy/src/graphs.rs).
ENCODER_LN_EPS = 1e-5  # the encoder's affine LayerNorms
BLOCK_LN_EPS = 1e-6  # the DiTX blocks' non-affine pre-norms
RMS_EPS = 1e-6  # the head's RMSNorm
TIME_MAX_PERIOD = 10_000.0  # period base of the sinusoidal time embedding
MIN_RANGE = np.float32(1e-4)  # shm-types normalisation: narrower ranges are constant dims


# --------------------------------------------------------------------------------------------
# The model, mirroring trainer/src/policy/*.rs. Module names follow the safetensors names, so
# `load_state_dict(strict=True)` maps every tensor by name.
# --------------------------------------------------------------------------------------------


class LinearNorm(nn.Module):
    """`Linear → LayerNorm` (the encoder's per-point layers; ReLU is applied by the caller)."""

    def __init__(self, inp: int, out: int):
        super().__init__()
        self.linear = nn.Linear(inp, out)
        self.norm = nn.LayerNorm(out, eps=ENCODER_LN_EPS)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(self.linear(x))


class PointEncoder(nn.Module):
    """encoder.rs: every point of every frame is one condition token, with its frame's proprio
    feature concatenated. `points [B,K,M,3]`, `proprio [B,K,P]` → `cond [B,K·M,D_c]`."""

    def __init__(self, point_widths: list[int], point_feature_dim: int, proprio_dim: int,
                 proprio_widths: list[int]):
        super().__init__()
        layers: dict[str, nn.Module] = {}
        inp = 3
        for i, w in enumerate(point_widths):
            layers[str(i)] = LinearNorm(inp, w)
            inp = w
        layers["out"] = LinearNorm(inp, point_feature_dim)
        self.hidden_layers = len(point_widths)
        self.point = nn.ModuleDict(layers)
        h, o = proprio_widths
        self.proprio = nn.ModuleList([nn.Linear(proprio_dim, h), nn.Linear(h, o)])

    def forward(self, points: torch.Tensor, proprio: torch.Tensor) -> torch.Tensor:
        b, k, m, _ = points.shape
        x = points
        for i in range(self.hidden_layers):
            x = F.relu(self.point[str(i)](x))
        x = self.point["out"](x)  # Linear → LayerNorm, no ReLU
        p = self.proprio[1](F.relu(self.proprio[0](proprio)))  # [B,K,po]
        p = p.unsqueeze(2).expand(b, k, m, p.shape[-1])
        return torch.cat([x, p], dim=3).reshape(b, k * m, -1)


def sinusoidal(t: torch.Tensor, dim: int) -> torch.Tensor:
    """`[sin(t·f), cos(t·f)]`, `f_i = exp(−ln(P)·i/(dim/2))` (frequencies computed in f64 and
    rounded to f32, as layers.rs does). `t [B]` → `[B, dim]`."""
    half = dim // 2
    freqs = torch.tensor(
        [math.exp(-math.log(TIME_MAX_PERIOD) * i / half) for i in range(half)],
        dtype=torch.float32,
    )
    args = t.unsqueeze(1) * freqs.unsqueeze(0)
    return torch.cat([torch.sin(args), torch.cos(args)], dim=1)


class TimeEmbedding(nn.Module):
    """sinusoid(e) → Linear(e, 4e) → Mish → Linear(4e, d)."""

    def __init__(self, e: int, d: int):
        super().__init__()
        self.dim = e
        self.linear1 = nn.Linear(e, 4 * e)
        self.linear2 = nn.Linear(4 * e, d)

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return self.linear2(F.mish(self.linear1(sinusoidal(s, self.dim))))


class Attention(nn.Module):
    """Multi-head attention with four d×d projections: queries from `x`, keys/values from `ctx`."""

    def __init__(self, d: int, heads: int):
        super().__init__()
        self.heads = heads
        self.q, self.k, self.v, self.o = (nn.Linear(d, d) for _ in range(4))

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        b, s, d = x.shape
        return x.reshape(b, s, self.heads, d // self.heads).transpose(1, 2)

    def forward(self, x: torch.Tensor, ctx: torch.Tensor) -> torch.Tensor:
        b, s, d = x.shape
        q, k, v = self._split(self.q(x)), self._split(self.k(ctx)), self._split(self.v(ctx))
        # softmax(q kᵀ / √d_h) v per head (the default scale of scaled_dot_product_attention).
        y = F.scaled_dot_product_attention(q, k, v)
        return self.o(y.transpose(1, 2).reshape(b, s, d))


class DitxBlock(nn.Module):
    """trunk.rs: adaLN-Zero modulated self-attention, cross-attention and MLP, each pre-normed."""

    def __init__(self, d: int, heads: int, mlp_ratio: int):
        super().__init__()
        self.modulation = nn.Linear(d, 9 * d)
        self.self_attn = Attention(d, heads)
        self.cross_attn = Attention(d, heads)
        self.mlp1 = nn.Linear(d, mlp_ratio * d)
        self.mlp2 = nn.Linear(mlp_ratio * d, d)

    def forward(self, x: torch.Tensor, ctx: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        b, d = c.shape
        # shift, scale, gate for each of the three sub-layers: [B, 9, d] → nine [B, 1, d].
        m = self.modulation(F.silu(c)).reshape(b, 9, d).split(1, dim=1)

        def pre(y, shift, scale):
            return F.layer_norm(y, (d,), eps=BLOCK_LN_EPS) * (1 + scale) + shift

        h = pre(x, m[0], m[1])
        x = x + self.self_attn(h, h) * m[2]
        h = pre(x, m[3], m[4])
        x = x + self.cross_attn(h, ctx) * m[5]
        h = pre(x, m[6], m[7])
        return x + self.mlp2(F.gelu(self.mlp1(h), approximate="tanh")) * m[8]


class Trunk(nn.Module):
    """The DiTX trunk: `x [B,H,A]`, `t [B]`, `dt [B]`, `cond [B,T,D_c]` → `hidden [B,H,d]`."""

    def __init__(self, horizon: int, action_dim: int, cond_tokens: int, cond_dim: int, d: int,
                 e: int, blocks: int, heads: int, mlp_ratio: int):
        super().__init__()
        self.action_in = nn.Linear(action_dim, d)
        self.action_pos = nn.Parameter(torch.zeros(horizon, d))
        self.cond_in = nn.Linear(cond_dim, d)
        self.cond_pos = nn.Parameter(torch.zeros(cond_tokens, d))
        self.time = TimeEmbedding(e, d)
        self.step = TimeEmbedding(e, d)
        self.time_join = nn.Linear(2 * d, d)
        self.block = nn.ModuleList(DitxBlock(d, heads, mlp_ratio) for _ in range(blocks))

    def forward(self, x, t, dt, cond):
        c = self.time_join(torch.cat([self.time(t), self.step(dt)], dim=1))
        ctx = self.cond_in(cond) + self.cond_pos
        h = self.action_in(x) + self.action_pos
        for blk in self.block:
            h = blk(h, ctx, c)
        return h


class Head(nn.Module):
    """head.rs / graphs.rs: RMSNorm → Linear(d,d) → GELU(tanh) → Linear(d,A)."""

    def __init__(self, d: int, a: int):
        super().__init__()
        self.rms = nn.RMSNorm(d, eps=RMS_EPS)
        self.linear1 = nn.Linear(d, d)
        self.linear2 = nn.Linear(d, a)

    def forward(self, hidden: torch.Tensor) -> torch.Tensor:
        return self.linear2(F.gelu(self.linear1(self.rms(hidden)), approximate="tanh"))


class Policy(nn.Module):
    """The whole policy (model.rs), sized from the package's policy.toml."""

    def __init__(self, manifest: dict):
        super().__init__()
        dims, arch = manifest["dims"], manifest["training"]["architecture"]
        self.ode_steps = manifest["ode_steps"]
        self.encoder = PointEncoder(arch["point_widths"], arch["point_feature_dim"],
                                    dims["proprio_dim"], arch["proprio_widths"])
        self.trunk = Trunk(dims["horizon"], dims["action_dim"], dims["cond_tokens"],
                           dims["cond_dim"], dims["hidden_dim"], arch["time_embed_dim"],
                           arch["blocks"], arch["heads"], arch["mlp_ratio"])
        self.head = Head(dims["hidden_dim"], dims["action_dim"])

    def sample(self, cond: torch.Tensor, x0: torch.Tensor) -> torch.Tensor:
        """Euler `x_{n+1} = x_n + (1/N)·f(x_n, n/N, 1/N, c)` from x0, in f32 like runner.rs."""
        n = self.ode_steps
        b = x0.shape[0]
        dt = np.float32(1.0) / np.float32(n)
        dtt = torch.full((b,), float(dt))
        x = x0
        for step in range(n):
            t = torch.full((b,), float(np.float32(step) * dt))
            x = x + float(dt) * self.head(self.trunk(x, t, dtt, cond))
        return x


# --------------------------------------------------------------------------------------------
# The package: manifest, normalisation, weights, ONNX Runtime sessions.
# --------------------------------------------------------------------------------------------


class Normalizer:
    """shm-types/src/normalization.rs: per-dimension `[min, max]` → `[−1, 1]`, in f32; ranges
    below MIN_RANGE are constant dimensions (shifted by min only)."""

    def __init__(self, lo, hi):
        self.lo = np.asarray(lo, dtype=np.float32)
        self.hi = np.asarray(hi, dtype=np.float32)
        self.range = self.hi - self.lo
        self.scaled = self.range >= MIN_RANGE

    def normalize(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float32)
        two, one = np.float32(2), np.float32(1)
        r = np.where(self.scaled, self.range, np.float32(1))
        return np.where(self.scaled, two * (x - self.lo) / r - one, x - self.lo).astype(np.float32)

    def denormalize(self, y: np.ndarray) -> np.ndarray:
        y = np.asarray(y, dtype=np.float32)
        half, one = np.float32(0.5), np.float32(1)
        return np.where(self.scaled, (y + one) * half * self.range + self.lo,
                        y + self.lo).astype(np.float32)


class Package:
    """A policy package folder: policy.toml, weights.safetensors and the three ONNX graphs."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.manifest = tomllib.loads((folder / "policy.toml").read_text())
        self.dims = self.manifest["dims"]
        n = self.manifest["normalization"]
        self.actions = Normalizer(n["action_min"], n["action_max"])
        self.proprio = Normalizer(n["proprio_min"], n["proprio_max"])
        self.points = Normalizer(n["point_min"], n["point_max"])

    def torch_policy(self) -> Policy:
        model = Policy(self.manifest)
        weights = load_file(self.folder / self.manifest["training"]["weights_file"])
        model.load_state_dict(weights, strict=True)  # every tensor, by name and shape
        return model.eval()

    def ort_sessions(self, threads: int) -> dict[str, ort.InferenceSession]:
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1  # as policy::runtime::session_from_memory
        return {
            g: ort.InferenceSession(str(self.folder / self.manifest["files"][g]["file"]), opts,
                                    providers=["CPUExecutionProvider"])
            for g in ("encoder", "trunk", "head")
        }

    def normalized_observation(self, points: np.ndarray, proprio: np.ndarray):
        """Data-unit observation `points [K·M,3]`, `proprio [K,P]` → normalised
        `[1,K,M,3]`, `[1,K,P]` (what PolicyRunner::encode writes into the encoder's inputs)."""
        k, m = self.dims["obs_frames"], self.dims["points_per_frame"]
        p = self.points.normalize(points).reshape(1, k, m, 3)
        q = self.proprio.normalize(proprio).reshape(1, k, -1)
        return p, q

    def probe_observation(self):
        """policy::adapter_check::probe_observation: the fixed observation inference-bench times."""
        k, m = self.dims["obs_frames"], self.dims["points_per_frame"]
        lo, hi = self.points.lo, self.points.hi
        pts = np.zeros((k * m, 3), dtype=np.float32)
        for i in range(k * m):
            for c in range(3):
                u = np.float32(((i * (c + 3) * 7919) % 1000)) / np.float32(1000)
                pts[i, c] = lo[c] + u * (hi[c] - lo[c])
        pro = np.zeros((k, self.dims["proprio_dim"]), dtype=np.float32)
        for f in range(k):
            u = np.float32(0.4) + np.float32(0.2) * (np.float32(f) / np.float32(k))
            pro[f] = self.proprio.lo + u * (self.proprio.hi - self.proprio.lo)
        return pts, pro

    def random_observation(self, rng: np.random.Generator):
        """A random observation inside the normalisation box (data units)."""
        k, m = self.dims["obs_frames"], self.dims["points_per_frame"]
        pts = rng.uniform(self.points.lo, self.points.hi, size=(k * m, 3)).astype(np.float32)
        pro = rng.uniform(self.proprio.lo, self.proprio.hi,
                          size=(k, self.dims["proprio_dim"])).astype(np.float32)
        return pts, pro


def ort_chunk(pkg: Package, sess: dict, points, proprio, x0: np.ndarray):
    """One chunk through ONNX Runtime exactly as PolicyRunner::sample_with chains it without an
    adapter: the encoder once, then N steps of trunk → head with `x += dt·v` in f32."""
    p, q = pkg.normalized_observation(points, proprio)
    cond = sess["encoder"].run(["cond"], {"points": p, "proprio": q})[0]
    n = pkg.manifest["ode_steps"]
    dt = np.float32(1.0) / np.float32(n)
    x = x0.astype(np.float32).reshape(1, pkg.dims["horizon"], pkg.dims["action_dim"]).copy()
    for step in range(n):
        t = np.array([np.float32(step) * dt], dtype=np.float32)
        hidden = sess["trunk"].run(["hidden"], {"x": x, "t": t, "dt": np.array([dt]),
                                                "cond": cond})[0]
        v = sess["head"].run(["velocity"], {"hidden": hidden})[0]
        x = (x + dt * v).astype(np.float32)
    return cond[0], x[0], pkg.actions.denormalize(x[0])


@torch.inference_mode()
def torch_chunk(pkg: Package, model: Policy, points, proprio, x0: np.ndarray):
    """The same chunk in PyTorch eager: normalise, encode, N Euler steps, denormalise."""
    p, q = pkg.normalized_observation(points, proprio)
    cond = model.encoder(torch.from_numpy(p), torch.from_numpy(q))
    x0t = torch.from_numpy(np.ascontiguousarray(x0, dtype=np.float32)).reshape(
        1, pkg.dims["horizon"], pkg.dims["action_dim"])
    x = model.sample(cond, x0t)[0].numpy()
    return cond[0].numpy(), x, pkg.actions.denormalize(x)


# --------------------------------------------------------------------------------------------
# 2. Parity with ONNX Runtime.
# --------------------------------------------------------------------------------------------


def parity(pkg: Package, model: Policy, sess: dict, cases: int, seed: int) -> dict:
    """Largest |PyTorch − ONNX Runtime| over `cases` chunks (the probe observation first, then
    random observations), for the condition tokens, the normalised end point and the actions."""
    rng = np.random.default_rng(seed)
    h, a = pkg.dims["horizon"], pkg.dims["action_dim"]
    worst = {"cond": 0.0, "x_final": 0.0, "actions": 0.0}
    for i in range(cases):
        obs = pkg.probe_observation() if i == 0 else pkg.random_observation(rng)
        x0 = rng.standard_normal((h, a)).astype(np.float32)
        ours = ort_chunk(pkg, sess, *obs, x0)
        theirs = torch_chunk(pkg, model, *obs, x0)
        for key, o, t in zip(worst, ours, theirs):
            if not (np.all(np.isfinite(o)) and np.all(np.isfinite(t))):
                worst[key] = math.inf  # max() would skip a NaN
            else:
                worst[key] = max(worst[key], float(np.max(np.abs(o - t))))
    return worst


def check_parity(pkg: Package, model: Policy, sess: dict, tol: float, cases: int) -> float:
    """Fails the script unless PyTorch reproduces ONNX Runtime within `tol`, and unless the same
    check fails on a model with one weight moved (the check must be able to fail)."""
    worst = parity(pkg, model, sess, cases, seed=7)
    dev = max(worst.values())
    print(f"parity vs ONNX Runtime over {cases} chunks: max |Δ| cond {worst['cond']:.2e}, "
          f"end point (normalised) {worst['x_final']:.2e}, actions {worst['actions']:.2e} "
          f"(tolerance {tol:.0e})")
    if not dev <= tol:  # also catches NaN
        sys.exit(f"PARITY FAILED: PyTorch differs from ONNX Runtime by {dev:.3e} > {tol:.0e}")
    # Negative control: one weight of the trunk's first block moved by 1e-2.
    broken = copy.deepcopy(model)
    with torch.no_grad():
        broken.trunk.block[0].mlp2.bias[0] += 1e-2
    bad = max(parity(pkg, broken, sess, cases, seed=7).values())
    if bad <= tol:
        sys.exit(f"PARITY CHECK IS BLIND: a model with a moved weight passed ({bad:.3e})")
    print(f"negative control: one trunk bias moved by 1e-2 gives max |Δ| {bad:.2e}: caught")
    return dev


# --------------------------------------------------------------------------------------------
# 3. Chunk latency.
# --------------------------------------------------------------------------------------------


def nearest_rank(sorted_values: list[float], q: float) -> float:
    """shm_types::stats::nearest_rank, the quantile inference-bench reports."""
    rank = math.ceil(min(max(q, 0.0), 1.0) * len(sorted_values))
    return sorted_values[min(max(rank, 1), len(sorted_values)) - 1]


def torch_chunk_latency(pkg: Package, model: Policy, chunks: int, warmup: int) -> dict:
    """p50/p99 (µs) of whole chunks in PyTorch eager on the probe observation (as ours), each
    with a fresh Gaussian x0 drawn outside the timed region (as inference-bench does)."""
    obs = pkg.probe_observation()
    rng = np.random.default_rng(1)
    h, a = pkg.dims["horizon"], pkg.dims["action_dim"]
    lat = []
    for i in range(warmup + chunks):
        x0 = rng.standard_normal((h, a)).astype(np.float32)
        t0 = time.perf_counter_ns()
        torch_chunk(pkg, model, *obs, x0)
        us = (time.perf_counter_ns() - t0) / 1000.0
        if i >= warmup:
            lat.append(us)
    lat.sort()
    return {"p50_us": nearest_rank(lat, 0.5), "p99_us": nearest_rank(lat, 0.99),
            "chunks": chunks}


def ours_chunk_latency(args, env: dict, adapter: Path) -> dict:
    """inference-bench on the same package and thread count; its one JSON object on stdout.
    It also times the adapter (required with --policy: the one our FC run wrote), iceoryx2
    delivery and an adapter swap, kept short here."""
    cmd = [args.inference_bench, "--policy", args.policy, "--adapter", str(adapter),
           "--chunks", str(args.chunks), "--threads", str(args.threads), "--round-trips", "200",
           "--swaps", "1", "--json"]
    out = run(cmd, env)
    return json.loads(out.strip().splitlines()[-1])


# --------------------------------------------------------------------------------------------
# 4. FlowCorrect stage 1 (flow_edit.rs) in PyTorch.
# --------------------------------------------------------------------------------------------


class LoraHead(nn.Module):
    """The head with LoRA on both Linear layers, `W + s·B·A` (lora.rs, head.rs), in f64 like
    ours (faer): base weights frozen, A ~ N(0, 1/d), B = 0, so a fresh adapter is the base head."""

    def __init__(self, head: Head, rank: int, scale: float, gen: torch.Generator):
        super().__init__()
        d, a = head.linear1.in_features, head.linear2.out_features
        f64 = lambda t: t.detach().to(torch.float64).clone()  # noqa: E731
        self.register_buffer("gain", f64(head.rms.weight))
        self.register_buffer("w1", f64(head.linear1.weight))
        self.register_buffer("b1", f64(head.linear1.bias))
        self.register_buffer("w2", f64(head.linear2.weight))
        self.register_buffer("b2", f64(head.linear2.bias))
        std = 1.0 / math.sqrt(d)
        self.a1 = nn.Parameter(torch.randn(rank, d, generator=gen, dtype=torch.float64) * std)
        self.bb1 = nn.Parameter(torch.zeros(d, rank, dtype=torch.float64))
        self.a2 = nn.Parameter(torch.randn(rank, d, generator=gen, dtype=torch.float64) * std)
        self.bb2 = nn.Parameter(torch.zeros(a, rank, dtype=torch.float64))
        self.scale = scale

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        r = F.rms_norm(x, (x.shape[-1],), self.gain, eps=RMS_EPS)
        z1 = F.linear(r, self.w1, self.b1) + self.scale * F.linear(F.linear(r, self.a1), self.bb1)
        h = F.gelu(z1, approximate="tanh")
        return F.linear(h, self.w2, self.b2) + self.scale * F.linear(F.linear(h, self.a2),
                                                                      self.bb2)


def edit_samples(pkg: Package, model: Policy, corrections: int, anchors: int, seed: int):
    """Samples of the same number and kind as ours: condition tokens from the encoder on
    observations inside the normalisation box, Gaussian x0, and targets measured from the base
    ODE's own end point e (as trainer/src/flowcorrect/rebase.rs does): e for anchors, e moved
    by an offset for corrections. The values differ from our recordings; the work per epoch
    (shapes, sample count) is the same, and nothing in an epoch depends on the values."""
    rng = np.random.default_rng(seed)
    k, m, p = pkg.dims["obs_frames"], pkg.dims["points_per_frame"], pkg.dims["proprio_dim"]
    h, a = pkg.dims["horizon"], pkg.dims["action_dim"]
    s = corrections + anchors
    pts = rng.uniform(pkg.points.lo, pkg.points.hi, size=(s, k * m, 3)).astype(np.float32)
    pro = rng.uniform(pkg.proprio.lo, pkg.proprio.hi, size=(s, k, p)).astype(np.float32)
    pts = pkg.points.normalize(pts).reshape(s, k, m, 3)
    pro = pkg.proprio.normalize(pro)
    x0 = torch.from_numpy(rng.standard_normal((s, h, a)).astype(np.float32))
    with torch.inference_mode():
        cond = model.encoder(torch.from_numpy(pts), torch.from_numpy(pro))
        end = model.sample(cond, x0)  # also warms up the trunk on the whole batch
    # One nudge for every correction (a teacher's push at one place): 0.1 in normalised units
    # on the translation, as large as the bundled policy's corrections on the simulated clock.
    offset = torch.zeros(s, h, a)
    offset[:corrections, :, :3] = torch.tensor([0.1, -0.06, 0.05])
    anchor = torch.zeros(s, dtype=torch.bool)
    anchor[corrections:] = True
    return cond.clone(), x0, (end + offset).clone(), anchor


def torch_fc_epochs(pkg: Package, model: Policy, fc: dict, epochs: int, seed: int) -> dict:
    """`epochs` epochs of flow_edit.rs's train_flow_edit in PyTorch eager, timed together.

    Per batch: the N-step Euler ODE from x0 with the adapted head; at step n the target velocity
    `v* = (target − x_n)/((N − n)/N)`, weight `w_n = (n + 1)/N`, loss
    `Σ_i weight_i · w_n/(N·H) · ‖f(x_n) − v*‖²` (weights normalised to sum 1 in the batch,
    anchors weighted by the anchor weight); the trunk is frozen (no graph kept), gradients flow
    through the head only and not along x (as ours); one Adam step per batch."""
    cond, x0, target, anchor = edit_samples(pkg, model, fc["corrections"], fc["anchors"], seed)
    gen = torch.Generator().manual_seed(seed)
    head = LoraHead(model.head, fc["rank"], fc["scale"], gen)
    opt = torch.optim.Adam(head.parameters(), lr=fc["lr"], betas=(0.9, 0.999), eps=1e-8)
    n_steps = pkg.manifest["ode_steps"]
    horizon = pkg.dims["horizon"]
    nf = float(n_steps)
    dt = 1.0 / nf
    s = x0.shape[0]
    bs = s if fc["batch_size"] == 0 else min(fc["batch_size"], s)
    raw_w = torch.where(anchor, torch.tensor(fc["anchor_weight"], dtype=torch.float64),
                        torch.tensor(1.0, dtype=torch.float64))
    target64 = target.to(torch.float64)
    for p in model.trunk.parameters():
        p.requires_grad_(False)
    losses, epoch_s = [], []
    started = time.perf_counter()
    for _ in range(epochs):
        e0 = time.perf_counter()
        order = torch.randperm(s, generator=gen)
        total = 0.0
        for idx in order.split(bs):
            w = raw_w[idx] / raw_w[idx].sum()
            x, c, tgt = x0[idx], cond[idx], target64[idx]
            b = x.shape[0]
            loss = torch.zeros((), dtype=torch.float64)
            for n in range(n_steps):
                with torch.no_grad():
                    hidden = model.trunk(x, torch.full((b,), float(np.float32(n * dt))),
                                         torch.full((b,), float(np.float32(dt))), c)
                v = head(hidden.to(torch.float64))
                remaining = (nf - n) / nf
                target_v = (tgt - x.to(torch.float64)) / remaining
                coef = w * ((n + 1.0) / nf) / (nf * horizon)
                loss = loss + (coef * ((v - target_v) ** 2).sum(dim=(1, 2))).sum()
                x = x + (dt * v.detach()).to(torch.float32)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += loss.item() * b
        losses.append(total / s)
        epoch_s.append(time.perf_counter() - e0)
    wall = time.perf_counter() - started
    if not all(math.isfinite(v) for v in losses):
        sys.exit("PyTorch stage 1 loss is not finite")
    return {"epoch_s": wall / epochs, "first_epoch_s": epoch_s[0],
            "median_epoch_s": float(np.median(epoch_s)), "first_loss": losses[0],
            "last_loss": losses[-1], "samples": s, "batch": bs, "epochs": epochs}


def ours_fc_epochs(args, env: dict, work: Path) -> dict:
    """`trainer correct --no-gate` (stage 1 only) on the recordings; its adapter manifest gives
    the training's wall time (train_adapter alone: loading, conditioning and the replay check
    are outside it), the sample counts and the anchor weight it used."""
    cfg = work / "fc-config.toml"
    cfg.write_text(
        "# Written by tools/peers/pytorch/peer.py: stage 1 only, the peer's settings.\n"
        f"use_gate = false\nthreads = {args.threads}\n\n[flow_edit]\nrank = {args.fc_rank}\n"
        f"scale = 1.0\nepochs = {args.fc_epochs}\nlr = {args.fc_lr}\n"
        f"batch_size = {args.fc_batch}\n")
    out = work / "fc-adapter"
    run([args.trainer, "correct", "--config", str(cfg), "--data", args.episodes, "--base",
         args.policy, "--out", str(out)], env)
    manifest = tomllib.loads((out / "adapter.toml").read_text())
    t = manifest["training"]
    assert t["flow_edit_epochs"] == args.fc_epochs and not t["gate"], t
    return {"epoch_s": t["wall_seconds"] / t["flow_edit_epochs"], "wall_s": t["wall_seconds"],
            "corrections": t["corrections"], "anchors": t["anchors"],
            "anchor_weight": t["anchor_weight"], "final_loss": t["flow_edit_final_loss"],
            "rank": manifest["lora"]["rank"], "scale": manifest["lora"]["scale"],
            "epochs": t["flow_edit_epochs"], "adapter": out}


# --------------------------------------------------------------------------------------------
# Orchestration.
# --------------------------------------------------------------------------------------------


def run(cmd: list[str], env: dict) -> str:
    """Runs one of our binaries; its stderr is shown only when it fails."""
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        sys.stderr.write(p.stdout + p.stderr)
        sys.exit(f"{' '.join(cmd)}: exit code {p.returncode}")
    return p.stdout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--policy", default="policies/pick-place/base")
    ap.add_argument("--episodes", default="target/peers/pytorch/data/episodes",
                    help="recordings of the policy (corrected rollouts and anchors) for our FC run")
    ap.add_argument("--work", default="target/peers/pytorch", help="scratch folder")
    ap.add_argument("--inference-bench", default="target/release/inference-bench")
    ap.add_argument("--trainer", default="target/release/trainer")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--chunks", type=int, default=200)
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--tolerance", type=float, default=1e-4)
    ap.add_argument("--parity-cases", type=int, default=4)
    ap.add_argument("--fc-epochs", type=int, default=20)
    ap.add_argument("--fc-rank", type=int, default=4)
    ap.add_argument("--fc-lr", type=float, default=1e-2)
    ap.add_argument("--fc-batch", type=int, default=0, help="samples per Adam step, 0: all")
    ap.add_argument("--rounds", type=int, default=3, help="ours and PyTorch alternate this often")
    ap.add_argument("--parity-only", action="store_true", help="only the parity check")
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    torch.set_num_interop_threads(1)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    pkg = Package(Path(args.policy))
    model = pkg.torch_policy()
    sess = pkg.ort_sessions(args.threads)
    print(f"torch {torch.__version__} ({torch.get_num_threads()} thread), onnxruntime "
          f"{ort.__version__}, Python {platform.python_version()}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f}")
    dev = check_parity(pkg, model, sess, args.tolerance, args.parity_cases)
    if args.parity_only:
        return
    del sess

    # Our binaries: one thread for ONNX Runtime (--threads) and for faer/candle (rayon), and the
    # ONNX Runtime library of this venv's onnxruntime (the version tools/requirements.txt pins).
    env = dict(os.environ, RAYON_NUM_THREADS=str(args.threads))
    capi = Path(ort.__file__).parent / "capi"
    env.setdefault("ORT_DYLIB_PATH", str(next(iter(sorted(capi.glob("libonnxruntime.so.1*"))))))

    # Ours and PyTorch alternate, `--rounds` times; the table gives the median of the rounds
    # (on a shared machine a load change then hits both sides alike).
    per_round = []
    for r in range(args.rounds):
        print(f"round {r + 1}/{args.rounds}: FC stage 1 ours (trainer correct --no-gate), "
              "PyTorch; chunks ours (inference-bench --json), PyTorch", flush=True)
        ours_fc = ours_fc_epochs(args, env, work)
        fc = {"corrections": ours_fc["corrections"], "anchors": ours_fc["anchors"],
              "anchor_weight": ours_fc["anchor_weight"], "rank": ours_fc["rank"],
              "scale": ours_fc["scale"], "lr": args.fc_lr, "batch_size": args.fc_batch}
        torch_fc = torch_fc_epochs(pkg, model, fc, args.fc_epochs, seed=3)
        ours_chunk = ours_chunk_latency(args, env, ours_fc["adapter"])
        torch_lat = torch_chunk_latency(pkg, model, args.chunks, args.warmup)
        per_round.append({"ours_fc": {k: v for k, v in ours_fc.items() if k != "adapter"},
                          "torch_fc": torch_fc, "ours_chunk": ours_chunk,
                          "torch_chunk": torch_lat, "load_average": os.getloadavg()[0]})
        print(f"  ours: chunk p50 {ours_chunk['base_p50_us']} µs, p99 "
              f"{ours_chunk['base_p99_us']} µs, FC epoch {1000 * ours_fc['epoch_s']:.1f} ms; "
              f"PyTorch: chunk p50 {torch_lat['p50_us']:.0f} µs, p99 {torch_lat['p99_us']:.0f} "
              f"µs, FC epoch {1000 * torch_fc['epoch_s']:.1f} ms; load average "
              f"{os.getloadavg()[0]:.2f}", flush=True)

    def med(f):
        return float(np.median([f(x) for x in per_round]))

    samples = fc["corrections"] + fc["anchors"]
    batch = samples if args.fc_batch == 0 else min(args.fc_batch, samples)
    n = pkg.manifest["ode_steps"]
    rows = [
        (f"chunk p50, µs (N={n}, {args.threads} thread, {args.chunks} chunks)",
         med(lambda x: x["ours_chunk"]["base_p50_us"]), med(lambda x: x["torch_chunk"]["p50_us"])),
        ("chunk p99, µs", med(lambda x: x["ours_chunk"]["base_p99_us"]),
         med(lambda x: x["torch_chunk"]["p99_us"])),
        (f"FC stage-1 epoch, ms ({samples} samples, batch {batch}, rank {fc['rank']}, N={n})",
         med(lambda x: 1000 * x["ours_fc"]["epoch_s"]),
         med(lambda x: 1000 * x["torch_fc"]["epoch_s"])),
    ]
    print()
    print(f"{'row':<62} {'ours':>9} {'PyTorch eager':>14} {'ratio':>7}")
    for name, o, t in rows:
        print(f"{name:<62} {o:>9.1f} {t:>14.1f} {t / o:>6.2f}x")
    last = per_round[-1]
    print(f"\nmedians of {args.rounds} rounds; ratio = PyTorch / ours; parity max |Δ| {dev:.2e}; "
          f"FC: mean of {args.fc_epochs} epochs per round; stage-1 loss after them, ours "
          f"{last['ours_fc']['final_loss']:.3e} (on the recordings), PyTorch "
          f"{last['torch_fc']['first_loss']:.3e} → {last['torch_fc']['last_loss']:.3e} "
          "(its own samples of the same shapes)")
    results = {"parity_max_abs": dev, "rows": [{"row": r, "ours": o, "pytorch": t}
                                               for r, o, t in rows],
               "rounds": per_round, "threads": args.threads, "torch": torch.__version__,
               "onnxruntime": ort.__version__, "cpus": os.cpu_count()}
    (work / "results.json").write_text(json.dumps(results, indent=1))
    print(f"figures written to {work / 'results.json'}")


if __name__ == "__main__":
    main()
