"""Q-networks of the TIRL policy and its ablations, selected by name from one registry.

Every network maps one robot's local observation to 5 Q-values (the rules' action
numbering: 0 stay, 1 up, 2 down, 3 left, 4 right):

    forward(field float[B, C, 9, 9], prev_action float[B, 5], position float[B, 2]) -> q float[B, 5]

with C = ``in_channels``: 6 (DHC's view), 7 for ``tirl_p`` (the view + the right-of-way channel), 14 for
``tirl_m`` (the view + 4 motion channels + 4 cost-to-go channels).

Names (``NETWORKS``):

- ``"tirl"``: the paper's network.  The 9x9x6 view is cut into nine 3x3x6 patches
  (row-major over the 3x3 patch grid), each flattened in (channel, dy, dx) order to 54
  values and linearly projected to ``dim``.  A learnable [action] token is prepended,
  learnable positional embeddings (10 x dim) are added, ``depth`` pre-norm encoder
  blocks follow (LN -> multi-head self-attention -> residual, LN -> MLP -> residual),
  then a final LN and an MLP head on the action token's output give the 5 Q-values.
- ``"tirl_p"``: TIRL-P (beyond the paper): TIRL with a 7th input channel, the robots in view that
  outrank the observer (a lower index: the rules' right of way; :func:`tirl_phys.observation.outranking`),
  trained on labels that give way in the same order (:mod:`tirl_phys.experts.priority`).
- ``"tirl_m"``: TIRL-M (issue 18): TIRL with 8 more channels that a robot sees without any message: the last
  move of each robot in view (:func:`tirl_phys.observation.motion`) and its own goal's cost-to-go window
  (:func:`tirl_phys.observation.cost_to_go`).
- ``"tirl_wide"`` / ``"tirl_deep"``: TIRL scaled up (issue 18's curve e): ~0.5M parameters (dim 128, depth 3) and
  ~2M (dim 192, depth 5); the same inputs and maths, only the defaults of the config differ.
- ``"tirl_pe"``: TIRL/PE ablation, identical but without positional embeddings.
- ``"res2"``: Res-2 ablation, a ResNet-like CNN in place of the Transformer.
- ``"dhc_cnn"``: DHC's observation encoder without its communication block and GRU
  (a stateless baseline): unpadded conv, residual blocks, 1x1 bottleneck, dueling head.

Previous action and position (the paper's Fig. 2 inputs): the one-hot previous action
(5) and the position divided by ``pos_scale`` (2; [row, col] / 80 puts every map of
10-80 cells into [0, 1)) are concatenated into a 7-vector and linearly projected.  In
the Transformers the projection is *added to the [action] token*, so the token that
carries the decision also carries the robot's own state and attends to the view with
it; the patch tokens stay purely perceptual.  The CNNs add (res2) or concatenate
(dhc_cnn) it to the flattened image features before the head.

Defaults (``TirlConfig``): dim 64, depth 2, 4 heads, FFN 256, head 64 -> 109k
parameters.  The 2-CPU feasibility probe trained this size at ~4.8k samples/s on two
threads and reached its accuracy plateau (~0.915 expert-action accuracy) after ~0.5M
samples; dim 128 / depth 3 trains at 1.3k samples/s (3.7x slower) and was not needed,
so the budget goes to data coverage, DAgger and the RL term instead.  4 heads of 16
keep each head's key space meaningful at dim 64.  The last block evaluates its query,
attention output and MLP for the [action] token only (the other tokens' outputs are
never read), which is exact and cuts the multiply-adds from 1.04M to 0.66M per robot.
No dropout: the model is small and the data (expert demos, replay) is plentiful.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from ..errors import InputError
from ..observation import CHANNELS, FOV
from ..rules import NUM_ACTIONS

PATCH = 3
NUM_PATCHES = (FOV // PATCH) ** 2  # 9
PATCH_DIM = CHANNELS * PATCH * PATCH  # 54
AUX_DIM = NUM_ACTIONS + 2  # one-hot previous action + normalised [row, col]
DEFAULT_POS_SCALE = 80.0  # largest benchmark map side: positions land in [0, 1)


def _check_positive(config: Any, *names: str) -> None:
    for n in names:
        v = getattr(config, n)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v <= 0:
            raise ValueError(f"{type(config).__name__}.{n} must be a positive number, got {v!r}")


# --------------------------------------------------------------------------- configs


@dataclass(frozen=True)
class TirlConfig:
    """TIRL Transformer (also TIRL/PE).  See the module docstring for why these defaults."""

    dim: int = 64  # token width D
    depth: int = 2  # encoder blocks L
    heads: int = 4  # attention heads (dim % heads == 0)
    ffn: int = 256  # hidden width of each block's MLP
    head_hidden: int = 64  # hidden width of the Q head MLP
    pos_scale: float = DEFAULT_POS_SCALE  # position [row, col] is divided by this

    def __post_init__(self) -> None:
        _check_positive(self, "dim", "depth", "heads", "ffn", "head_hidden", "pos_scale")
        if self.dim % self.heads:
            raise ValueError(f"TirlConfig.dim ({self.dim}) must be divisible by heads ({self.heads})")


@dataclass(frozen=True)
class TirlWideConfig(TirlConfig):
    """TIRL-wide (issue 18 curve e): the TIRL Transformer at ~0.5M parameters (~4.7x TIRL's).

    Twice the token width and one more block than TIRL (dim 128, depth 3, 8 heads of 16, FFN 384 = 3x dim, head
    128): the width first, because at dim 64 every patch of 54 inputs is squeezed into 64 numbers.
    """

    dim: int = 128
    depth: int = 3
    heads: int = 8
    ffn: int = 384
    head_hidden: int = 128


@dataclass(frozen=True)
class TirlDeepConfig(TirlConfig):
    """TIRL-deep (issue 18 curve e): wider and deeper, ~2M parameters (the size of MAPF-GPT's smallest good model).

    dim 192, depth 5, 8 heads of 24, FFN 576 (3x dim), head 192.
    """

    dim: int = 192
    depth: int = 5
    heads: int = 8
    ffn: int = 576
    head_hidden: int = 192


@dataclass(frozen=True)
class Res2Config:
    """Res-2: a ResNet-like CNN in place of the Transformer (full 9x9 resolution, no normalisation layers).

    Defaults are compute-matched to TIRL's (~0.9M vs ~0.6M multiply-adds per robot; 32 channels
    would cost 3.2M, i.e. ~4x TIRL's inference and training time on these CPUs): 57k parameters.
    """

    channels: int = 16  # conv width
    blocks: int = 2  # residual blocks (two 3x3 convs each)
    bottleneck: int = 8  # 1x1 conv channels before flattening (8 x 81 = 648 features)
    dim: int = 64  # feature width after the flatten projection
    head_hidden: int = 64
    pos_scale: float = DEFAULT_POS_SCALE

    def __post_init__(self) -> None:
        _check_positive(self, "channels", "blocks", "bottleneck", "dim", "head_hidden", "pos_scale")


@dataclass(frozen=True)
class DhcCnnConfig:
    """DHC-style CNN without communication (DHC used 128 channels and a GRU; scaled down for 2 CPUs).

    Defaults: ~0.6M multiply-adds per robot, like TIRL (32 channels: 2.0M); 113k parameters.
    """

    channels: int = 16
    blocks: int = 2
    bottleneck: int = 16  # DHC's 1x1 conv width (16 x 7 x 7 = 784 features)
    hidden: int = 128
    pos_scale: float = DEFAULT_POS_SCALE

    def __post_init__(self) -> None:
        _check_positive(self, "channels", "blocks", "bottleneck", "hidden", "pos_scale")


# --------------------------------------------------------------------------- shared parts


class QNetwork(nn.Module):
    """Base of every registered network: knows its registry ``name`` and ``config``."""

    name: str = ""
    #: input channels of ``field``: the 6 of the observation, 7 with the right-of-way channel (tirl_p)
    in_channels: int = CHANNELS

    def __init__(self, config: Any) -> None:
        super().__init__()
        self.config = config

    def aux(self, prev_action: torch.Tensor, position: torch.Tensor) -> torch.Tensor:
        """[B, 7]: one-hot previous action and position / pos_scale."""
        return torch.cat([prev_action, position * (1.0 / self.config.pos_scale)], dim=-1)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def _init_weights(self) -> None:
        # small normal init (GPT/ViT practice): keeps the residual stream and initial Q-values near zero
        for m in self.modules():
            if isinstance(m, (nn.Linear, nn.Conv2d)):
                if isinstance(m, nn.Conv2d):
                    nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
                else:
                    nn.init.normal_(m.weight, std=0.02)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)


def _mlp_head(dim: int, hidden: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, NUM_ACTIONS))


def patchify(field: torch.Tensor) -> torch.Tensor:
    """[B, C, 9, 9] -> [B, 9, C*9]: 3x3 patches row-major, each flattened as (channel, dy, dx)."""
    B, C = field.shape[:2]
    x = field.reshape(B, C, 3, PATCH, 3, PATCH)  # [B, c, pr, dy, pc, dx]
    return x.permute(0, 2, 4, 1, 3, 5).reshape(B, NUM_PATCHES, C * PATCH * PATCH)


# --------------------------------------------------------------------------- TIRL


def attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """softmax(q k^T / sqrt(dh)) v for q [B, H, Tq, dh], k and v [B, H, T, dh] -> [B, H, Tq, dh].

    With 10 tokens on CPU the fused ``scaled_dot_product_attention`` is slow for a full block
    (measured 8.0 vs 5.1 us per robot, 1 thread: its softmax over rows of 10 dominates), but the
    faster one for the single-query last block (1.3 vs 2.5 us).  So the softmax is written out
    for many queries on CPU, and the fused kernel is used otherwise (and on GPUs).  Same maths.
    """
    if q.device.type != "cpu" or q.shape[-2] == 1:
        return F.scaled_dot_product_attention(q, k, v)
    s = torch.matmul(q, k.transpose(-1, -2)) * (q.shape[-1] ** -0.5)  # [B, H, Tq, T]
    s = (s - s.amax(dim=-1, keepdim=True)).exp()  # max-shifted: no overflow
    return torch.matmul(s / s.sum(dim=-1, keepdim=True), v)


class EncoderBlock(nn.Module):
    """Pre-norm Transformer block: x + MHSA(LN(x)), then x + MLP(LN(x))."""

    def __init__(self, dim: int, heads: int, ffn: int) -> None:
        super().__init__()
        self.heads = heads
        self.ln1 = nn.LayerNorm(dim)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.ln2 = nn.LayerNorm(dim)
        self.mlp = nn.Sequential(nn.Linear(dim, ffn), nn.GELU(), nn.Linear(ffn, dim))

    def forward(self, x: torch.Tensor, first_only: bool = False) -> torch.Tensor:
        """x [B, T, D] -> [B, T, D], or [B, 1, D] (token 0 only) when ``first_only``."""
        B, T, D = x.shape
        H = self.heads
        h = self.ln1(x)
        if first_only:
            # keys/values need every token, the query only the [action] token: same result for token 0
            w_q, w_kv = self.qkv.weight.split([D, 2 * D])
            b_q, b_kv = self.qkv.bias.split([D, 2 * D])
            q = F.linear(h[:, :1], w_q, b_q).view(B, 1, H, D // H).transpose(1, 2)  # [B, H, 1, dh]
            kv = F.linear(h, w_kv, b_kv).view(B, T, 2, H, D // H).permute(2, 0, 3, 1, 4)  # [2, B, H, T, dh]
            k, v = kv[0], kv[1]
            x = x[:, :1]
        else:
            qkv = self.qkv(h).view(B, T, 3, H, D // H).permute(2, 0, 3, 1, 4)  # [3, B, H, T, dh]
            q, k, v = qkv[0], qkv[1], qkv[2]
        a = attention(q, k, v)  # [B, H, Tq, dh]
        a = a.transpose(1, 2).reshape(B, q.shape[2], D)  # [B, Tq, D]
        x = x + self.proj(a)
        return x + self.mlp(self.ln2(x))


class TirlNet(QNetwork):
    """TIRL: patch tokens + [action] token (+ previous action and position) -> pre-norm Transformer -> Q head."""

    name = "tirl"
    positional = True

    def __init__(self, config: TirlConfig | None = None) -> None:
        config = config or TirlConfig()
        super().__init__(config)
        D = config.dim
        self.patch_embed = nn.Linear(self.in_channels * PATCH * PATCH, D)
        self.action_token = nn.Parameter(torch.zeros(1, 1, D))
        self.aux_embed = nn.Linear(AUX_DIM, D)
        self.pos_embed = nn.Parameter(torch.zeros(1, 1 + NUM_PATCHES, D)) if self.positional else None
        self.blocks = nn.ModuleList(EncoderBlock(D, config.heads, config.ffn) for _ in range(config.depth))
        self.ln_f = nn.LayerNorm(D)
        self.head = _mlp_head(D, config.head_hidden)
        self._init_weights()
        nn.init.normal_(self.action_token, std=0.02)
        if self.pos_embed is not None:
            nn.init.normal_(self.pos_embed, std=0.02)

    def tokens(self, field: torch.Tensor, prev_action: torch.Tensor, position: torch.Tensor) -> torch.Tensor:
        """Input tokens [B, 10, D]: the [action] token (with the robot's own state) then the 9 patches."""
        patches = self.patch_embed(patchify(field))  # [B, 9, D]
        act = self.action_token + self.aux_embed(self.aux(prev_action, position)).unsqueeze(1)  # [B, 1, D]
        x = torch.cat([act, patches], dim=1)  # [B, 10, D]
        return x + self.pos_embed if self.pos_embed is not None else x

    def encode(self, field: torch.Tensor, prev_action: torch.Tensor, position: torch.Tensor) -> torch.Tensor:
        """Every token's output [B, 10, D] (all blocks computed in full; for inspection and tests)."""
        x = self.tokens(field, prev_action, position)
        for blk in self.blocks:
            x = blk(x)
        return self.ln_f(x)

    def forward(self, field: torch.Tensor, prev_action: torch.Tensor, position: torch.Tensor) -> torch.Tensor:
        x = self.tokens(field, prev_action, position)
        last = len(self.blocks) - 1
        for i, blk in enumerate(self.blocks):
            x = blk(x, first_only=i == last)
        return self.head(self.ln_f(x[:, 0]))  # [B, 5]


class TirlWideNet(TirlNet):
    """TIRL-wide: the TIRL network with :class:`TirlWideConfig`'s defaults (~0.5M parameters)."""

    name = "tirl_wide"

    def __init__(self, config: TirlConfig | None = None) -> None:
        super().__init__(config or TirlWideConfig())


class TirlDeepNet(TirlNet):
    """TIRL-deep: the TIRL network with :class:`TirlDeepConfig`'s defaults (~2M parameters)."""

    name = "tirl_deep"

    def __init__(self, config: TirlConfig | None = None) -> None:
        super().__init__(config or TirlDeepConfig())


class TirlPeNet(TirlNet):
    """TIRL/PE ablation: TIRL without positional embeddings (the patches become an unordered set)."""

    name = "tirl_pe"
    positional = False


class TirlPNet(TirlNet):
    """TIRL-P: TIRL whose patches also carry the right-of-way channel (7 x 3 x 3 = 63 values each)."""

    name = "tirl_p"
    in_channels = CHANNELS + 1


class TirlMNet(TirlNet):
    """TIRL-M: TIRL whose patches also carry what on-board perception gives without a message (14 x 3 x 3 each).

    Beside the 6 DHC channels: the move each robot in view made in its last step (4 displacement channels, from
    two consecutive frames) and a thermometer-coded, clipped window of the robot's own cost-to-go relative to its
    cell (4 channels; obstacles coded apart).  No neighbour goals (not observable).
    """

    name = "tirl_m"
    in_channels = CHANNELS + 8


# --------------------------------------------------------------------------- CNNs


class ResBlock(nn.Module):
    """Two same-size 3x3 convs with an identity skip: relu(x + conv(relu(conv(x))))."""

    def __init__(self, channels: int, act: Callable[[torch.Tensor], torch.Tensor]) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)
        self.act = act

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(x + self.conv2(self.act(self.conv1(x))))


class Res2Net(QNetwork):
    """Res-2: stem conv, residual blocks at 9x9, 1x1 bottleneck, flatten + own state -> MLP head."""

    name = "res2"

    def __init__(self, config: Res2Config | None = None) -> None:
        config = config or Res2Config()
        super().__init__(config)
        C = config.channels
        self.stem = nn.Conv2d(self.in_channels, C, 3, padding=1)
        self.blocks = nn.Sequential(*(ResBlock(C, F.relu) for _ in range(config.blocks)))
        self.reduce = nn.Conv2d(C, config.bottleneck, 1)
        self.fc = nn.Linear(config.bottleneck * FOV * FOV, config.dim)
        self.aux_embed = nn.Linear(AUX_DIM, config.dim)
        self.head = _mlp_head(config.dim, config.head_hidden)
        self._init_weights()

    def forward(self, field: torch.Tensor, prev_action: torch.Tensor, position: torch.Tensor) -> torch.Tensor:
        x = self.blocks(F.relu(self.stem(field)))  # [B, C, 9, 9]
        x = F.relu(self.reduce(x)).flatten(1)  # [B, bottleneck * 81]
        e = F.relu(self.fc(x) + self.aux_embed(self.aux(prev_action, position)))  # [B, dim]
        return self.head(e)  # [B, 5]


class DhcCnnNet(QNetwork):
    """DHC's encoder without communication: conv (9->7), residual blocks, 1x1 conv, + own state, dueling head."""

    name = "dhc_cnn"

    def __init__(self, config: DhcCnnConfig | None = None) -> None:
        config = config or DhcCnnConfig()
        super().__init__(config)
        C = config.channels
        self._act = lambda t: F.leaky_relu(t, 0.2)
        self.stem = nn.Conv2d(self.in_channels, C, 3)  # no padding: 9x9 -> 7x7
        self.blocks = nn.Sequential(*(ResBlock(C, self._act) for _ in range(config.blocks)))
        self.reduce = nn.Conv2d(C, config.bottleneck, 1)
        side = FOV - 2
        self.fc = nn.Linear(config.bottleneck * side * side + AUX_DIM, config.hidden)
        self.advantage = nn.Linear(config.hidden, NUM_ACTIONS)
        self.value = nn.Linear(config.hidden, 1)
        self._init_weights()

    def forward(self, field: torch.Tensor, prev_action: torch.Tensor, position: torch.Tensor) -> torch.Tensor:
        x = self.blocks(self._act(self.stem(field)))  # [B, C, 7, 7]
        x = self._act(self.reduce(x)).flatten(1)  # [B, bottleneck * 49]
        h = self._act(self.fc(torch.cat([x, self.aux(prev_action, position)], dim=1)))  # [B, hidden]
        adv = self.advantage(h)  # [B, 5]
        return self.value(h) + adv - adv.mean(dim=1, keepdim=True)  # dueling: Q = V + A - mean(A)


# --------------------------------------------------------------------------- registry


@dataclass(frozen=True)
class NetworkEntry:
    """One registered network: its class, its config dataclass and a one-line description."""

    name: str
    cls: type[QNetwork]
    config_cls: type
    description: str


NETWORKS: dict[str, NetworkEntry] = {
    e.name: e
    for e in (
        NetworkEntry("tirl", TirlNet, TirlConfig, "TIRL: Transformer over nine 3x3x6 patches + [action] token"),
        NetworkEntry(
            "tirl_p", TirlPNet, TirlConfig, "TIRL-P: TIRL + a right-of-way channel (robots in view with a lower index)"
        ),
        NetworkEntry(
            "tirl_m",
            TirlMNet,
            TirlConfig,
            "TIRL-M: TIRL + the last move of every robot in view and its own cost-to-go window (14 channels)",
        ),
        NetworkEntry(
            "tirl_wide", TirlWideNet, TirlWideConfig, "TIRL-wide: TIRL at ~0.5M parameters (dim 128, depth 3)"
        ),
        NetworkEntry("tirl_deep", TirlDeepNet, TirlDeepConfig, "TIRL-deep: TIRL at ~2M parameters (dim 192, depth 5)"),
        NetworkEntry("tirl_pe", TirlPeNet, TirlConfig, "TIRL/PE ablation: TIRL without positional embeddings"),
        NetworkEntry("res2", Res2Net, Res2Config, "Res-2 ablation: ResNet-like CNN in place of the Transformer"),
        NetworkEntry("dhc_cnn", DhcCnnNet, DhcCnnConfig, "DHC-style CNN without communication (dueling head)"),
    )
}


def network_names() -> tuple[str, ...]:
    return tuple(NETWORKS)


def _entry(name: str) -> NetworkEntry:
    try:
        return NETWORKS[name]
    except KeyError:
        raise InputError(f"unknown network {name!r} (known: {', '.join(NETWORKS)})") from None


def make_config(name: str, config: Any = None, **overrides: Any) -> Any:
    """The config dataclass of network ``name`` from None (defaults), a dict or an instance, plus overrides.

    Unknown fields or invalid values raise :class:`InputError` naming them.
    """
    entry = _entry(name)
    if isinstance(config, entry.config_cls):
        values = dataclasses.asdict(config)
    elif config is None:
        values = {}
    elif isinstance(config, dict):
        values = dict(config)
    else:
        raise InputError(f"network {name!r} takes a {entry.config_cls.__name__} or a dict, got {type(config).__name__}")
    values.update(overrides)
    known = {f.name for f in dataclasses.fields(entry.config_cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise InputError(
            f"network {name!r} config: unknown field(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})"
        )
    try:
        return entry.config_cls(**values)
    except (TypeError, ValueError) as exc:
        raise InputError(f"network {name!r} config: {exc}") from None


def build_network(name: str, config: Any = None, seed: int | None = None, **overrides: Any) -> QNetwork:
    """A freshly initialised network from the registry (weights seeded by ``seed`` when given)."""
    entry = _entry(name)
    cfg = make_config(name, config, **overrides)
    if seed is None:
        return entry.cls(cfg)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return entry.cls(cfg)


def config_dict(net: QNetwork) -> dict[str, Any]:
    """The network's config as a plain dict (what checkpoints and model cards store)."""
    return dataclasses.asdict(net.config)


def count_parameters(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())


__all__ = [
    "NETWORKS",
    "DhcCnnConfig",
    "DhcCnnNet",
    "EncoderBlock",
    "NetworkEntry",
    "QNetwork",
    "Res2Config",
    "Res2Net",
    "TirlConfig",
    "TirlDeepConfig",
    "TirlDeepNet",
    "TirlNet",
    "TirlMNet",
    "TirlPeNet",
    "TirlWideConfig",
    "TirlWideNet",
    "build_network",
    "config_dict",
    "count_parameters",
    "make_config",
    "network_names",
    "patchify",
]
