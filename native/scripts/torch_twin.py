#!/usr/bin/env python3
"""PyTorch twin of ReGen's default World Action Model (the candle `CandleWam`).

The network is written from the Rust sources, which are the specification:

* `core/src/wam/dit.rs`       the flow-matching transformer (`Dit`), `patchify` / `unpatchify`;
* `core/src/wam/tokenizer.rs` the frozen convolutional image autoencoder (`ImageTokenizer`);
* `core/src/wam/model.rs`     the rectified-flow loss, the Euler sampler, `decode_sample`, `Trainer::step`;
* `core/src/wam/config.rs`    the JSON config (`WamConfig`) and the per-entry loss weights;
* `core/src/wam/checkpoint.rs` the checkpoint: `dit.<name>` / `tokenizer.<name>` tensors in one
  safetensors file, the `WamConfig` under `"wam"` in the JSON.

Parameter names equal the candle variable names, so a checkpoint loads with `load_state_dict`.

Subcommands:

    torch_twin.py parity --dump DIR [--steps 5]
        Checks the twin against `regen bench parity --out DIR` (loss, every gradient, tokenizer
        latents, a sampled prediction and its decoded frames); exits 1 when a check fails.

    torch_twin.py bench --config model.json --what train|infer [--batch 32] [--iters 10]
                        [--warmup 3] [--threads 1] [--steps 5] [--compile]
        Samples/s of a training step or of a prediction, the work of `regen bench train|infer`.

    torch_twin.py export-onnx --dump DIR --out FILE.onnx [--steps 5] [--opset 17]
        The prediction of `regen_core::wam::FixedPrediction` (tokenizer encode, `steps` Euler steps,
        decode) on the dump's inputs as one ONNX graph, for onnxruntime-web
        (`web/tests/bench_vs_ort.sh`); reports the twin's and onnxruntime's differences.

All print one JSON object as the last line of stdout. A missing file is a one-line error (exit 2).
"""

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors.torch import load_file

# `core/src/wam/mod.rs`.
ACTION_DIM = 7
PROPRIO_DIM = 9

# `TrainConfig::default()` in `core/src/wam/config.rs` and the betas/eps of `AdamWParams::default()`
# in `core/src/wam/optim.rs` (the trainer overrides only the learning rate and the weight decay).
LR = 3e-4
WEIGHT_DECAY = 1e-4
BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8
GRAD_CLIP = 1.0

# Parity tolerances.
TOL_LOSS_REL = 1e-4
TOL_GRAD_REL = 1e-3
TOL_LATENTS = 1e-4
TOL_ACTIONS = 1e-4


def die(msg):
    """One-line error and exit status 2."""
    print(f"torch_twin: error: {msg}", file=sys.stderr)
    sys.exit(2)


def need_file(path):
    path = Path(path)
    if not path.is_file():
        die(f"missing file {path}")
    return path


def load_config(path):
    """The `WamConfig` of a checkpoint JSON (which wraps it under `"wam"`) or of a bare config."""
    try:
        cfg = json.loads(need_file(path).read_text())
    except json.JSONDecodeError as e:
        die(f"{path} is not JSON: {e}")
    return cfg.get("wam", cfg)


# ----------------------------------------------------------------------------------------------
# Layout of the flat target vector `[actions | latents (agentview, wrist) | proprio | value]`.


@dataclass(frozen=True)
class Layout:
    chunk: int
    tokens: int  # latent tokens per camera
    token_dim: int  # features per latent token, C * patch^2
    patch: int
    channels: int  # latent channels C
    side: int  # latent side L

    @staticmethod
    def of(cfg):
        tok = cfg["tokenizer"]
        side = tok["res"] // tok["downsample"]
        p = cfg["patch"]
        c = tok["latent_channels"]
        return Layout(cfg["chunk"], (side // p) ** 2, c * p * p, p, c, side)

    @property
    def action_len(self):
        return self.chunk * ACTION_DIM

    @property
    def latent_len(self):
        return 2 * self.tokens * self.token_dim

    @property
    def proprio_offset(self):
        return self.action_len + self.latent_len

    @property
    def value_offset(self):
        return self.proprio_offset + PROPRIO_DIM

    @property
    def len(self):
        return self.value_offset + 1


def patchify(x, p):
    """Latents `[B, C, L, L]` to tokens `[B, (L/p)^2, C p p]`."""
    b, c, h, w = x.shape
    x = x.reshape(b, c, h // p, p, w // p, p).permute(0, 2, 4, 1, 3, 5)
    return x.reshape(b, (h // p) * (w // p), c * p * p)


def unpatchify(x, p, channels, side):
    """Inverse of `patchify`: tokens `[B, (L/p)^2, C p p]` to `[B, C, L, L]`."""
    b = x.shape[0]
    g = side // p
    x = x.reshape(b, g, g, channels, p, p).permute(0, 3, 1, 4, 2, 5)
    return x.reshape(b, channels, side, side)


def condition_tokens(layout, z):
    """Encoded images `[2B, C, L, L]` (agentview, wrist per sample) to condition tokens `[B, 2n, td]`."""
    return patchify(z, layout.patch).reshape(z.shape[0] // 2, 2 * layout.tokens, layout.token_dim)


# ----------------------------------------------------------------------------------------------
# The transformer.


def norm(x):
    """Layer norm over the last dimension without affine parameters, eps 1e-6 (`ops::layer_norm`)."""
    return F.layer_norm(x, x.shape[-1:], eps=1e-6)


def modulate(x, shift, scale):
    return x * (1 + scale) + shift


class Block(nn.Module):
    """Pre-norm block: joint self-attention and a SiLU MLP, adaLN-modulated by the caller's `m`."""

    def __init__(self, d, heads, mlp):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(d, 3 * d)
        self.proj = nn.Linear(d, d)
        self.fc1 = nn.Linear(d, mlp)
        self.fc2 = nn.Linear(mlp, d)

    def forward(self, x, m):
        """`m` `[B, 6, d]`: shift, scale, gate of the attention, then of the MLP."""
        b, s, d = x.shape
        h = self.heads
        y = modulate(norm(x), m[:, 0:1], m[:, 1:2])
        q, k, v = self.qkv(y).reshape(b, s, 3, h, d // h).permute(2, 0, 3, 1, 4)
        # softmax(q k^T / sqrt(dh)) v
        y = F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(b, s, d)
        x = x + self.proj(y) * m[:, 2:3]
        y = modulate(norm(x), m[:, 3:4], m[:, 4:5])
        return x + self.fc2(F.silu(self.fc1(y))) * m[:, 5:6]


def shared_cell_embedding(grid, d, chunk):
    """`[1, S, d]`: the fixed 2-D sin-cos embedding of every latent cell (row in the first half of the
    features, column in the second, alternating sin and cos of the position times 100^(-k/(d/4))),
    the same for a cell's current and future token and for both cameras; zeros elsewhere."""
    n = grid * grid
    seq = 2 * n + 2 + chunk + 2 * n + 2
    quarter = max(d // 4, 1)
    out = torch.zeros(seq, d)
    k = torch.arange(quarter, dtype=torch.float32)
    freq = 1.0 / torch.pow(torch.tensor(100.0), k / quarter)
    target = 2 * n + 2 + chunk
    for i in range(n):
        e = torch.zeros(d)
        for half, pos in ((0, i // grid), (1, i % grid)):
            a = pos * freq
            base = half * (d // 2) + 2 * k.long()
            keep = base + 1 < d
            e[base[keep]] = torch.sin(a[keep])
            e[base[keep] + 1] = torch.cos(a[keep])
        for cam in range(2):
            out[cam * n + i] = e
            out[target + cam * n + i] = e
    return out.reshape(1, seq, d)


class Dit(nn.Module):
    """The flow-matching transformer: velocity `[B, F]` of noisy targets `x` at flow times `t`.

    Sequence per sample: condition tokens (latents of both cameras, proprio, instruction) then target
    tokens (actions, future latents of both cameras, future proprio, value), plus a learned `pos`.
    """

    def __init__(self, cfg):
        super().__init__()
        self.layout = lay = Layout.of(cfg)
        d, n, pd = cfg["d_model"], lay.tokens, lay.token_dim
        self.d = d
        half = cfg["time_freq_dim"] // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32) / half)
        self.register_buffer("freqs", freqs.reshape(1, half), persistent=False)
        self.time1 = nn.Linear(2 * half, d)
        self.time2 = nn.Linear(d, d)
        self.text = nn.Linear(cfg["text"]["dim"], d)
        self.cond_latent = nn.Linear(pd, d)
        self.cond_proprio = nn.Linear(PROPRIO_DIM, d)
        self.in_action = nn.Linear(ACTION_DIM, d)
        self.in_latent = nn.Linear(pd, d)
        self.in_proprio = nn.Linear(PROPRIO_DIM, d)
        self.in_value = nn.Linear(1, d)
        seq = (2 * n + 2) + (lay.chunk + 2 * n + 2)
        self.pos = nn.Parameter(0.02 * torch.randn(1, seq, d))
        fixed = shared_cell_embedding(lay.side // lay.patch, d, lay.chunk) if cfg.get("shared_pos_2d") else None
        self.register_buffer("pos_fixed", fixed, persistent=False)
        self.modulation = nn.Linear(d, (6 * cfg["layers"] + 2) * d)
        mlp = d * cfg["mlp_ratio"]
        self.blocks = nn.ModuleList(Block(d, cfg["heads"], mlp) for _ in range(cfg["layers"]))
        self.out_action = nn.Linear(d, ACTION_DIM)
        self.out_latent = nn.Linear(d, pd)
        self.out_proprio = nn.Linear(d, PROPRIO_DIM)
        self.out_value = nn.Linear(d, 1)

    def forward(self, cond_latents, cond_proprio, cond_text, x, t):
        lay, b = self.layout, x.shape[0]
        # Conditioning vector: sinusoidal time embedding (sin then cos) + instruction.
        args = t.reshape(b, 1) * (self.freqs * 1000.0)
        temb = self.time2(F.silu(self.time1(torch.cat([args.sin(), args.cos()], 1))))
        text = self.text(cond_text)
        c = F.silu(temb + text)
        m = self.modulation(c).reshape(b, 6 * len(self.blocks) + 2, self.d)
        # Tokens.
        actions = x[:, : lay.action_len].reshape(b, lay.chunk, ACTION_DIM)
        latents = x[:, lay.action_len : lay.proprio_offset].reshape(b, 2 * lay.tokens, lay.token_dim)
        proprio = x[:, lay.proprio_offset : lay.value_offset].unsqueeze(1)
        value = x[:, lay.value_offset :].unsqueeze(1)
        tokens = [
            self.cond_latent(cond_latents),
            self.cond_proprio(cond_proprio.unsqueeze(1)),
            text.unsqueeze(1),
            self.in_action(actions),
            self.in_latent(latents),
            self.in_proprio(proprio),
            self.in_value(value),
        ]
        h = torch.cat(tokens, 1) + self.pos
        if self.pos_fixed is not None:
            h = h + self.pos_fixed
        for i, block in enumerate(self.blocks):
            h = block(h, m[:, 6 * i : 6 * i + 6])
        last = 6 * len(self.blocks)
        h = modulate(norm(h), m[:, last : last + 1], m[:, last + 1 : last + 2])
        # Output heads of the target tokens.
        start = 2 * lay.tokens + 2
        lat0 = start + lay.chunk
        tail = lat0 + 2 * lay.tokens
        parts = [
            self.out_action(h[:, start:lat0]),
            self.out_latent(h[:, lat0:tail]),
            self.out_proprio(h[:, tail : tail + 1]),
            self.out_value(h[:, tail + 1 : tail + 2]),
        ]
        return torch.cat([p.flatten(1) for p in parts], 1)


# ----------------------------------------------------------------------------------------------
# The image tokenizer.


class ImageTokenizer(nn.Module):
    """Conv autoencoder: `[B, 3, R, R]` images in [0, 1] <-> `[B, C, R/f, R/f]` latents in (-1, 1).

    Encoder: pixel unshuffle by `patch`, 3x3 conv, one stride-2 3x3 conv per 2x stage, `blocks`
    residual convs per resolution, SiLU everywhere, 3x3 conv to the latents, tanh. Decoder: the mirror
    with sub-pixel (pixel shuffle) upsampling and a sigmoid. `ops::pixel_shuffle` / `pixel_unshuffle`
    use torch's channel order (output pixel `(y r + i, x r + j)` of channel `c` is input channel
    `c r r + i r + j`).
    """

    def __init__(self, tc):
        super().__init__()
        self.patch, self.blocks = tc["patch"], tc["blocks"]
        self.stages = n = (tc["downsample"] // max(tc["patch"], 1)).bit_length() - 1
        ch = [tc["hidden"] << min(s, 2) for s in range(n + 1)]
        lc, p2 = tc["latent_channels"], 3 * tc["patch"] ** 2

        def conv(c_in, c_out, stride=1):
            return nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1)

        self.enc = nn.ModuleDict({"in": conv(p2, ch[0]), "out": conv(ch[n], lc)})
        self.dec = nn.ModuleDict({"in": conv(lc, ch[n]), "out": conv(ch[0], p2)})
        for s in range(1, n + 1):
            self.enc[f"down{s}"] = conv(ch[s - 1], ch[s], stride=2)
            self.dec[f"up{s}"] = conv(ch[s], 4 * ch[s - 1])
        for s in range(n + 1):
            for k in range(self.blocks):
                self.enc[f"block{s}_{k}"] = conv(ch[s], ch[s])
                self.dec[f"block{s}_{k}"] = conv(ch[s], ch[s])

    def _residual(self, convs, stage, x):
        for k in range(self.blocks):
            x = x + F.silu(convs[f"block{stage}_{k}"](x))
        return x

    def encode(self, images):
        x = images * 2 - 1
        if self.patch > 1:
            x = F.pixel_unshuffle(x, self.patch)
        x = self._residual(self.enc, 0, F.silu(self.enc["in"](x)))
        for s in range(1, self.stages + 1):
            x = self._residual(self.enc, s, F.silu(self.enc[f"down{s}"](x)))
        return torch.tanh(self.enc["out"](x))

    def decode(self, latents):
        x = F.silu(self.dec["in"](latents))
        for s in range(self.stages, 0, -1):
            x = self._residual(self.dec, s, x)
            x = F.silu(F.pixel_shuffle(self.dec[f"up{s}"](x), 2))
        x = self.dec["out"](self._residual(self.dec, 0, x))
        if self.patch > 1:
            x = F.pixel_shuffle(x, self.patch)
        return torch.sigmoid(x)


# ----------------------------------------------------------------------------------------------
# Flow matching (`core/src/wam/model.rs`).


def loss_entry_weights(cfg, b):
    """`[1, F]` weights such that `sum(w * err^2)` is the weighted mean of the per-part MSEs."""
    lay, lw = Layout.of(cfg), cfg["loss_weights"]
    w = torch.tensor([lw["action"], lw["latent"], lw["proprio"], lw["value"]], dtype=torch.float32)
    lens = [lay.action_len, lay.latent_len, PROPRIO_DIM, 1]
    total = w.sum().clamp_min(torch.finfo(torch.float32).tiny) * max(b, 1)
    per_entry = w / (torch.tensor(lens, dtype=torch.float32) * total)
    return torch.repeat_interleave(per_entry, torch.tensor(lens)).reshape(1, -1)


def flow_loss(dit, weights, cond, x1, x0, t):
    """Rectified flow: `x_t = t x1 + (1 - t) x0`, regress the velocity `x1 - x0` (weighted)."""
    tc = t.reshape(-1, 1)
    xt = x1 * tc + x0 * (1 - tc)
    v = dit(*cond, xt, t)
    return ((v - (x1 - x0)) ** 2 * weights).sum()


def integrate(dit, cond, noise, steps):
    """`steps` Euler steps `x += v(x, k dt) dt` from `t = 0`."""
    x, dt = noise, 1.0 / max(steps, 1)
    for k in range(max(steps, 1)):
        t = torch.full((x.shape[0],), k * dt, dtype=torch.float32)
        x = x + dit(*cond, x, t) * dt
    return x


def time_alpha(cfg):
    """The `alpha` of a `noisy_beta` flow-time distribution, or None for uniform times."""
    ts = cfg.get("time_sampling", "uniform")
    return ts["noisy_beta"]["alpha"] if isinstance(ts, dict) and "noisy_beta" in ts else None


def residual_scale(cfg):
    """The divisor of a residual future-latent target, or None for absolute targets."""
    target = cfg.get("future_target", "absolute")
    return target["residual"]["scale"] if isinstance(target, dict) and "residual" in target else None


def decode_sample(decode, layout, x, cond_latents, scale):
    """Future frames `[2B, 3, R, R]` of flat predictions made under condition tokens `cond_latents`:
    a residual prediction (`scale` not None) is added to the current tokens, then the latents are
    clamped to [-1, 1] and decoded (`decode` is the tokenizer's, possibly compiled)."""
    b = x.shape[0]
    lat = x[:, layout.action_len : layout.proprio_offset].reshape(b, 2 * layout.tokens, layout.token_dim)
    if scale is not None:
        lat = cond_latents + lat * scale
    lat = lat.reshape(2 * b, layout.tokens, layout.token_dim).clamp(-1, 1)
    return decode(unpatchify(lat, layout.patch, layout.channels, layout.side))


# ----------------------------------------------------------------------------------------------
# parity


def max_abs(a, b):
    return (a - b).abs().max().item()


def load_dump(dump):
    """The config, the transformer and the tokenizer of `regen bench parity`'s `model.*` in `dump`,
    and the number of transformer tensors in the file."""
    cfg = load_config(dump / "model.json")
    weights = load_file(need_file(dump / "model.safetensors"))
    split = {"dit": {}, "tokenizer": {}}
    for name, tensor in weights.items():
        prefix, _, rest = name.partition(".")
        if prefix not in split:
            die(f"unexpected tensor `{name}` in {dump / 'model.safetensors'}")
        split[prefix][rest] = tensor.float()
    dit, tokenizer = Dit(cfg), ImageTokenizer(cfg["tokenizer"])
    for module, tensors, what in [(dit, split["dit"], "dit"), (tokenizer, split["tokenizer"], "tokenizer")]:
        try:
            module.load_state_dict(tensors, strict=True)
        except RuntimeError as e:
            die(f"{what} tensors do not match the twin: {' '.join(str(e).split())}")
    tokenizer.requires_grad_(False)
    return cfg, dit, tokenizer, sum(t.numel() for t in split["dit"].values())


def parity(args):
    dump = Path(args.dump)
    torch.manual_seed(0)
    torch.use_deterministic_algorithms(True)
    cfg, dit, tokenizer, dump_params = load_dump(dump)
    inputs = load_file(need_file(dump / "inputs.safetensors"))
    expected = load_file(need_file(dump / "expected.safetensors"))
    lay = dit.layout

    results, ok = {}, True

    def check(name, value, tol, note=""):
        nonlocal ok
        verdict = "" if tol is None else ("PASS" if value <= tol else "FAIL")
        ok = ok and verdict != "FAIL"
        bound = "" if tol is None else f" (<= {tol:.0e})"
        print(f"{name:<24} {value:.3e}{bound} {verdict}{note}")
        results[name] = value

    twin_params = sum(p.numel() for p in dit.parameters())
    same = twin_params == dump_params
    ok = ok and same
    print(f"{'parameters':<24} twin {twin_params}, dump {dump_params} {'PASS' if same else 'FAIL'}")
    results["parameters"] = twin_params

    # Loss and gradients of the fixed flow batch.
    cond = (inputs["cond_latents"], inputs["cond_proprio"], inputs["cond_text"])
    x1 = inputs["x1"]
    loss = flow_loss(dit, loss_entry_weights(cfg, x1.shape[0]), cond, x1, inputs["x0"], inputs["t"])
    loss.backward()
    ref_loss = expected["loss"].reshape(()).item()
    check("loss_rel", abs(loss.item() - ref_loss) / abs(ref_loss), TOL_LOSS_REL,
          f"  (twin {loss.item():.7g}, candle {ref_loss:.7g})")
    worst, worst_name = 0.0, None
    for name, p in dit.named_parameters():
        ref = expected.get(f"grad.{name}")
        if ref is None:
            die(f"{dump / 'expected.safetensors'} lacks `grad.{name}`")
        err = max_abs(p.grad, ref) / max(ref.abs().max().item(), torch.finfo(torch.float32).tiny)
        if worst_name is None or err > worst:
            worst, worst_name = err, name
    names = {n for n, _ in dit.named_parameters()}
    extra = sorted({k[len("grad."):] for k in expected if k.startswith("grad.")} - names)
    if extra:
        die(f"the dump has gradients of variables the twin lacks: {', '.join(extra)}")
    check("grad_worst_rel", worst, TOL_GRAD_REL, f"  ({worst_name})")
    results["grad_worst_name"] = worst_name

    # Tokenizer, then a prediction on the encoded condition and its decoded frames.
    with torch.no_grad():
        z = tokenizer.encode(inputs["images"])
        check("latents", max_abs(z, expected["latents"]), TOL_LATENTS)
        cond = (condition_tokens(lay, z), inputs["pred_proprio"], inputs["pred_text"])
        sample = integrate(dit, cond, inputs["noise"], args.steps)
        ref = expected["sample"]
        parts = {
            "sample_action": slice(0, lay.action_len),
            "sample_latent": slice(lay.action_len, lay.proprio_offset),
            "sample_proprio": slice(lay.proprio_offset, lay.value_offset),
            "sample_value": slice(lay.value_offset, lay.len),
        }
        for name, cols in parts.items():
            check(name, max_abs(sample[:, cols], ref[:, cols]), TOL_ACTIONS if name == "sample_action" else None)
        frames = decode_sample(tokenizer.decode, lay, sample, cond[0], residual_scale(cfg))
        check("frames", max_abs(frames, expected["frames"]), None)

    results["pass"] = ok
    print("PARITY PASS" if ok else "PARITY FAIL")
    print(json.dumps(results))
    return 0 if ok else 1


# ----------------------------------------------------------------------------------------------
# bench


def bench(args):
    cfg = load_config(args.config)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    dit, tokenizer = Dit(cfg), ImageTokenizer(cfg["tokenizer"])
    tokenizer.requires_grad_(False)
    lay, b = dit.layout, args.batch
    out = {
        "what": args.what,
        "threads": args.threads,
        "batch": b,
        "iters": args.iters,
        "parameters": sum(p.numel() for p in dit.parameters()),
        "compiled": args.compile,
    }
    # Random data of the right shapes, generated once; `text` stands for the frozen instruction
    # features (the Rust side hashes the instruction strings, a negligible cost).
    text = torch.randn(b, cfg["text"]["dim"])
    proprio = torch.randn(b, PROPRIO_DIM)
    try:
        if args.what == "train":
            step = train_step(cfg, dit, args.compile, b, text, proprio)
        else:
            step = predict_step(cfg, dit, tokenizer, args.compile, b, text, proprio, args.steps)
        for _ in range(args.warmup):
            step()
        start = time.perf_counter()
        for _ in range(args.iters):
            step()
        elapsed = time.perf_counter() - start
    except Exception as e:  # torch.compile failures surface at the first call
        if not args.compile:
            raise
        out["error"] = f"{type(e).__name__}: {str(e).strip().splitlines()[0] if str(e).strip() else ''}"[:300]
        print(json.dumps(out))
        return 0
    out["samples_per_s"] = b * args.iters / elapsed
    out["ms_per_iter"] = elapsed * 1e3 / args.iters
    print(json.dumps(out))
    return 0


def train_step(cfg, dit, compile_, b, text, proprio):
    """One `Trainer::step`: loss, backward, global grad-norm clipping, AdamW (constant learning rate:
    the Rust warm-up schedule does not change the cost), EMA update. Fresh noise and times per step,
    times drawn as the config's `time_sampling` says."""
    lay = dit.layout
    cond = (torch.rand(b, 2 * lay.tokens, lay.token_dim) * 2 - 1, proprio, text)
    x1 = torch.rand(b, lay.len) * 2 - 1
    weights = loss_entry_weights(cfg, b)
    model = torch.compile(dit) if compile_ else dit
    opt = torch.optim.AdamW(dit.parameters(), lr=LR, betas=BETAS, eps=ADAM_EPS, weight_decay=WEIGHT_DECAY)

    params = [p for p in dit.parameters() if p.requires_grad]
    ema = [p.detach().clone() for p in params]
    alpha = time_alpha(cfg)
    updates = 0

    def step():
        nonlocal updates
        u = torch.rand(b)
        t = u if alpha is None else 1 - (1 - u).pow(1 / alpha)
        loss = flow_loss(model, weights, cond, x1, torch.randn(b, lay.len), t)
        if not math.isfinite(loss.item()):
            raise RuntimeError(f"non-finite loss {loss.item()}")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(dit.parameters(), GRAD_CLIP)
        opt.step()
        # EMA of the weights, as the Rust trainer keeps (decay warm-up 1 - (1 + k)^-0.75).
        decay = min(0.9999, 1 - (1 + updates) ** -0.75)
        with torch.no_grad():
            torch._foreach_lerp_(ema, params, 1 - decay)
        updates += 1

    return step


def predict_step(cfg, dit, tokenizer, compile_, b, text, proprio, steps):
    """One `CandleWam::predict` of `b` observations: RGB8 images to tensors, tokenizer encode of both
    cameras, `steps` Euler steps from fresh noise, decode of the predicted frames back to RGB8."""
    lay, res = dit.layout, cfg["tokenizer"]["res"]
    images = torch.randint(0, 256, (2 * b, res, res, 3), dtype=torch.uint8)
    model = torch.compile(dit) if compile_ else dit
    encode = torch.compile(tokenizer.encode) if compile_ else tokenizer.encode
    decode = torch.compile(tokenizer.decode) if compile_ else tokenizer.decode

    @torch.inference_mode()
    def step():
        z = encode(images.permute(0, 3, 1, 2).float() / 255)
        cond = (condition_tokens(lay, z), proprio, text)
        x = integrate(model, cond, torch.randn(b, lay.len), steps)
        frames = decode_sample(decode, lay, x, cond[0], residual_scale(cfg))
        rgb8 = (frames.clamp(0, 1) * 255).round().to(torch.uint8).permute(0, 2, 3, 1).contiguous()
        return rgb8, x.tolist()

    return step


# ----------------------------------------------------------------------------------------------
# export-onnx


class FixedPrediction(nn.Module):
    """`regen_core::wam::FixedPrediction::run` as one graph: images `[2B, 3, R, R]` in [0, 1],
    normalised proprio, text features and noise to the flat sample `[B, F]` after `steps` Euler steps
    and the decoded future frames `[2B, 3, R, R]`."""

    def __init__(self, cfg, dit, tokenizer, steps):
        super().__init__()
        self.dit, self.tokenizer, self.steps = dit, tokenizer, steps
        self.scale = residual_scale(cfg)

    def forward(self, images, proprio, text, noise):
        lay = self.dit.layout
        cond = (condition_tokens(lay, self.tokenizer.encode(images)), proprio, text)
        x = integrate(self.dit, cond, noise, self.steps)
        return x, decode_sample(self.tokenizer.decode, lay, x, cond[0], self.scale)


def export_onnx(args):
    """Writes the ONNX graph of the dump's prediction (batch and shapes of the dumped inputs), checks
    the twin against the dumped Rust outputs and, when onnxruntime is installed, the graph against
    the twin."""
    dump = Path(args.dump)
    cfg, dit, tokenizer, _ = load_dump(dump)
    inputs = load_file(need_file(dump / "inputs.safetensors"))
    expected = load_file(need_file(dump / "expected.safetensors"))
    model = FixedPrediction(cfg, dit, tokenizer, args.steps).eval()
    feed = {k: inputs[v].float().contiguous() for k, v in
            [("images", "images"), ("proprio", "pred_proprio"), ("text", "pred_text"), ("noise", "noise")]}
    with torch.inference_mode():
        sample, frames = model(*feed.values())
    out = {
        "onnx": str(args.out),
        "batch": feed["noise"].shape[0],
        "flow_steps": args.steps,
        "twin_vs_regen_sample": max_abs(sample, expected["sample"]),
        "twin_vs_regen_frames": max_abs(frames, expected["frames"]),
    }
    tmp = Path(f"{args.out}.tmp")
    with torch.no_grad():
        torch.onnx.export(model, tuple(feed.values()), str(tmp), input_names=list(feed),
                          output_names=["sample", "frames"], opset_version=args.opset, dynamo=False)
    tmp.replace(args.out)
    out["onnx_bytes"] = Path(args.out).stat().st_size
    try:
        import onnxruntime as ort
    except ImportError:
        out["onnxruntime"] = None
    else:
        session = ort.InferenceSession(str(args.out), providers=["CPUExecutionProvider"])
        got = session.run(None, {k: v.numpy() for k, v in feed.items()})
        out["onnxruntime"] = ort.__version__
        out["ort_vs_twin_sample"] = float(abs(got[0] - sample.numpy()).max())
        out["ort_vs_twin_frames"] = float(abs(got[1] - frames.numpy()).max())
    print(json.dumps(out))
    return 0


# ----------------------------------------------------------------------------------------------


def positive(text):
    n = int(text)
    if n <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text}")
    return n


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("parity", help="check the twin against `regen bench parity --out DIR`")
    p.add_argument("--dump", required=True, help="folder written by `regen bench parity`")
    p.add_argument("--steps", type=positive, default=5, help="Euler steps of the dumped prediction")
    p = sub.add_parser("bench", help="samples/s of a training step or a prediction")
    p.add_argument("--config", required=True, help="checkpoint JSON or WamConfig JSON")
    p.add_argument("--what", choices=["train", "infer"], required=True)
    p.add_argument("--batch", type=positive, default=32)
    p.add_argument("--iters", type=positive, default=10)
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--threads", type=positive, default=1)
    p.add_argument("--steps", type=positive, default=5, help="Euler steps of a prediction")
    p.add_argument("--compile", action="store_true", help="wrap the modules with torch.compile")
    p = sub.add_parser("export-onnx", help="ONNX graph of the prediction on `regen bench parity`'s inputs")
    p.add_argument("--dump", required=True, help="folder written by `regen bench parity`")
    p.add_argument("--out", required=True, help="the .onnx file to write")
    p.add_argument("--steps", type=positive, default=5, help="Euler steps of the prediction")
    p.add_argument("--opset", type=positive, default=17)
    args = ap.parse_args()
    return {"parity": parity, "bench": bench, "export-onnx": export_onnx}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
