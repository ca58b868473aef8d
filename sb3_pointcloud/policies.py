"""Dueling Q, quantile and categorical (C51) heads, and their SB3 policies.

Shape legend: B batch, A actions, Q quantiles, Z atoms, F features.

Every head computes Q = V + (A - mean_a A) per output channel, with spectral normalisation on
the first fully connected layer of both streams (the paper's iv), switchable).
"""

from __future__ import annotations

from contextlib import nullcontext
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib.qrdqn.policies import QRDQNPolicy, QuantileNetwork
from stable_baselines3.common.torch_layers import CombinedExtractor, FlattenExtractor, NatureCNN
from stable_baselines3.dqn.policies import DQNPolicy, QNetwork
from torch import nn

from .checks import check_bool, check_number
from .extractor import NeighbourCache, PointCloudExtractor

DEFAULT_NET_ARCH = [256]


class SpectralLinear(nn.Linear):
    """A linear layer whose weight is divided by its largest singular value.

    One power iteration per training forward, as in Miyato et al. 2018. The power-iteration
    vectors are buffers named ``running_u`` / ``running_v`` on purpose: SB3's DQN and QRDQN copy
    every ``running_*`` buffer into the target net at each target update, so the target gives
    exactly the online net's output after a sync (torch's own spectral_norm keeps ``_u``/``_v``,
    which SB3 does not copy: max |dQ| = 0.074 was measured after a hard sync).
    """

    def __init__(self, in_features: int, out_features: int, bias: bool = True, eps: float = 1e-12) -> None:
        super().__init__(in_features, out_features, bias)
        self.eps = eps
        g = th.Generator().manual_seed(0)
        self.register_buffer("running_u", nn.functional.normalize(th.randn(out_features, generator=g), dim=0, eps=eps))
        self.register_buffer("running_v", nn.functional.normalize(th.randn(in_features, generator=g), dim=0, eps=eps))

    def sigma(self) -> th.Tensor:
        if self.training:
            with th.no_grad():
                v = nn.functional.normalize(self.weight.T @ self.running_u, dim=0, eps=self.eps)
                u = nn.functional.normalize(self.weight @ v, dim=0, eps=self.eps)
                self.running_u.copy_(u)
                self.running_v.copy_(v)
        return th.dot(self.running_u, self.weight @ self.running_v)

    def forward(self, x: th.Tensor) -> th.Tensor:
        return nn.functional.linear(x, self.weight / self.sigma(), self.bias)


def _stream(features_dim: int, net_arch: list[int], n_out: int, activation_fn, spectral: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    last = features_dim
    for i, width in enumerate(net_arch):
        layers += [(SpectralLinear if spectral and i == 0 else nn.Linear)(last, width), activation_fn()]
        last = width
    layers.append(nn.Linear(last, n_out))
    return nn.Sequential(*layers)


class DuelingHead(nn.Module):
    """Value and advantage streams: (B, F) -> (B, A, n_out), Q = V + A - mean_a A.

    With ``dueling=False`` (the ablation) there is one stream and Q = A.
    """

    def __init__(self, features_dim: int, n_actions: int, n_out: int, net_arch: list[int], activation_fn,
                 spectral_norm: bool = True, dueling: bool = True) -> None:
        super().__init__()
        self.n_actions, self.n_out, self.dueling = n_actions, n_out, dueling
        self.value = _stream(features_dim, net_arch, n_out, activation_fn, spectral_norm) if dueling else None
        self.advantage = _stream(features_dim, net_arch, n_actions * n_out, activation_fn, spectral_norm)

    def forward(self, features: th.Tensor) -> th.Tensor:
        return self._combine(features, self.advantage(features))

    def _combine(self, features: th.Tensor, advantage: th.Tensor) -> th.Tensor:
        a = advantage.view(-1, self.n_actions, self.n_out)  # (B, A, n_out)
        if not self.dueling:
            return a
        v = self.value(features)[:, None, :]  # (B, 1, n_out)
        return v + a - a.mean(dim=1, keepdim=True)  # (B, A, n_out)


def _check_discrete(action_space) -> int:
    if not isinstance(action_space, spaces.Discrete):
        raise ValueError(f"the dueling heads need a Discrete action space, got {action_space}")
    return int(action_space.n)


class DuelingQNetwork(QNetwork):
    """SB3's QNetwork with a dueling head: forward gives (B, A) Q-values."""

    def __init__(self, *args, spectral_norm: bool = True, dueling: bool = True, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.spectral_norm, self.dueling = spectral_norm, dueling
        self.q_net = DuelingHead(self.features_dim, _check_discrete(self.action_space), 1, self.net_arch,
                                 self.activation_fn, spectral_norm, dueling)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        return self.q_net(self.extract_features(obs, self.features_extractor)).squeeze(-1)  # (B, A)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "spectral_norm": self.spectral_norm, "dueling": self.dueling}


class DuelingQuantileNetwork(QuantileNetwork):
    """sb3-contrib's QuantileNetwork with a dueling head: forward gives (B, Q, A)."""

    def __init__(self, *args, spectral_norm: bool = True, dueling: bool = True, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.spectral_norm, self.dueling = spectral_norm, dueling
        self.quantile_net = DuelingHead(self.features_dim, _check_discrete(self.action_space), self.n_quantiles,
                                        self.net_arch, self.activation_fn, spectral_norm, dueling)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        q = self.quantile_net(self.extract_features(obs, self.features_extractor))  # (B, A, Q)
        return q.transpose(1, 2)  # (B, Q, A)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "spectral_norm": self.spectral_norm, "dueling": self.dueling}


class C51Network(QNetwork):
    """A categorical dueling network: ``logits`` (B, A, Z); forward gives the expected Q (B, A).

    With ``aux_gain=True`` it also has a gain head on the same features: ``logits_and_gains``
    gives the logits and (B, A) predictions of log(1 + the reward each action would bring),
    trained as an auxiliary loss (Rainbow's ``aux_gain_coef``); acting never reads it.
    """

    def __init__(self, *args, n_atoms: int = 51, v_min: float = 0.0, v_max: float = 415.0,
                 spectral_norm: bool = True, dueling: bool = True, aux_gain: bool = False, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.dueling = dueling
        self.aux_gain = check_bool("aux_gain", aux_gain)
        check_number("n_atoms", n_atoms, 2, integer=True)
        check_number("v_min", v_min)
        check_number("v_max", v_max)
        if not v_max > v_min:
            raise ValueError(f"v_max must exceed v_min, got v_min={v_min}, v_max={v_max}")
        self.n_atoms, self.v_min, self.v_max, self.spectral_norm = n_atoms, float(v_min), float(v_max), spectral_norm
        self.q_net = DuelingHead(self.features_dim, _check_discrete(self.action_space), n_atoms, self.net_arch,
                                 self.activation_fn, spectral_norm, dueling)
        self.register_buffer("support", th.linspace(self.v_min, self.v_max, n_atoms))  # (Z,)
        self.gain_head = _stream(self.features_dim, self.net_arch, _check_discrete(self.action_space),
                                 self.activation_fn, spectral=False) if aux_gain else None

    def logits(self, obs: th.Tensor) -> th.Tensor:
        return self.q_net(self.extract_features(obs, self.features_extractor))  # (B, A, Z)

    def logits_and_gains(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """The logits (B, A, Z) and the gain head's (B, A), from one pass of the extractor."""
        if self.gain_head is None:
            raise ValueError("this network has no gain head: build it with aux_gain=True")
        features = self.extract_features(obs, self.features_extractor)
        return self.q_net(features), self.gain_head(features)

    def expected(self, logits: th.Tensor) -> th.Tensor:
        """The expected Q (B, A) of logits (B, A, Z)."""
        return (logits.softmax(dim=-1) * self.support).sum(-1)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        return self.expected(self.logits(obs))  # (B, A)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "n_atoms": self.n_atoms, "v_min": self.v_min,
                "v_max": self.v_max, "spectral_norm": self.spectral_norm, "dueling": self.dueling,
                "aux_gain": self.aux_gain}


class NeighbourPolicyMixin:
    """One neighbour cache for the online and the target extractor of a policy.

    ``with policy.shared_neighbours(): ...`` lets forwards of both nets on the same
    observation tensor share FPS and kNN (see :class:`NeighbourCache`); a policy whose
    extractor is not a point-cloud one gets a no-op.
    """

    _NETS = ("q_net", "q_net_target", "quantile_net", "quantile_net_target")

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        extractors = [getattr(self, n).features_extractor for n in self._NETS if getattr(self, n, None) is not None]
        extractors = [e for e in extractors if isinstance(e, PointCloudExtractor)]
        self._neighbour_cache = NeighbourCache() if extractors else None
        for e in extractors:
            e.neighbour_cache = self._neighbour_cache

    def shared_neighbours(self):
        return self._neighbour_cache.active() if self._neighbour_cache is not None else nullcontext()

    def _point_extractor(self) -> PointCloudExtractor | None:
        q_net = getattr(self, "q_net", None)
        if q_net is None:
            q_net = getattr(self, "quantile_net", None)
        extractor = getattr(q_net, "features_extractor", None)
        return extractor if isinstance(extractor, PointCloudExtractor) and extractor.caches_first_groups else None

    def neighbour_fn(self):
        """``observations (n, N, C) numpy -> (n, S, K) int16``: the first embedding block's
        neighbours, for a replay buffer to keep with each observation; None when the extractor
        cannot take them back (no point network, or FPS not a prefix)."""
        extractor = self._point_extractor()
        if extractor is None:
            return None

        def first_neighbours(observations: np.ndarray) -> np.ndarray:
            obs = th.as_tensor(np.asarray(observations, dtype=np.float32), device=self.device)
            with th.no_grad():
                return extractor.first_neighbours(obs).to(th.int16).cpu().numpy()

        return first_neighbours

    def give_neighbours(self, data) -> None:
        """Put a batch's stored neighbours (``data.neighbours`` / ``next_neighbours``) into the
        active cache (inside :meth:`shared_neighbours`), so its forwards skip the kNN."""
        extractor = self._point_extractor()
        if extractor is None or getattr(data, "neighbours", None) is None:
            return
        extractor.give_first_neighbours(data.observations, data.neighbours)
        extractor.give_first_neighbours(data.next_observations, data.next_neighbours)


def _defaults(kwargs: dict, **flags) -> dict:
    """Our policies' defaults, after checking what SB3 would only trip over deep inside torch."""
    for name, value in flags.items():
        check_bool(name, value)
    net_arch = kwargs.get("net_arch")
    if net_arch is not None and (not isinstance(net_arch, (list, tuple)) or not all(
            isinstance(w, int) and not isinstance(w, bool) and w >= 1 for w in net_arch)):
        raise ValueError(f"net_arch must be a list of layer widths (whole numbers >= 1), got {net_arch!r}")
    if "n_quantiles" in kwargs:
        check_number("n_quantiles", kwargs["n_quantiles"], 1, integer=True)
    kwargs.setdefault("features_extractor_class", PointCloudExtractor)
    kwargs.setdefault("net_arch", list(DEFAULT_NET_ARCH))
    kwargs.setdefault("normalize_images", False)
    return kwargs


class DuelingDQNPolicy(NeighbourPolicyMixin, DQNPolicy):
    """DQN policy with the point-cloud extractor and a dueling Q head (spectral norm on).

    :param spectral_norm: spectral norm on each stream's first layer
    :param dueling: value and advantage streams (False: one stream)
    :param kwargs: SB3's DQNPolicy arguments (``net_arch``, ``features_extractor_kwargs``, ...)
    """

    def __init__(self, *args, spectral_norm: bool = True, dueling: bool = True, **kwargs) -> None:
        self.spectral_norm, self.dueling = spectral_norm, dueling
        super().__init__(*args, **_defaults(kwargs, spectral_norm=spectral_norm, dueling=dueling))

    def make_q_net(self) -> DuelingQNetwork:
        net_args = self._update_features_extractor(self.net_args, features_extractor=None)
        return DuelingQNetwork(**net_args, spectral_norm=self.spectral_norm, dueling=self.dueling).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "spectral_norm": self.spectral_norm, "dueling": self.dueling}


class DuelingQRDQNPolicy(NeighbourPolicyMixin, QRDQNPolicy):
    """QR-DQN policy with the point-cloud extractor and a dueling quantile head.

    :param spectral_norm: spectral norm on each stream's first layer
    :param dueling: value and advantage streams (False: one stream)
    :param kwargs: sb3-contrib's QRDQNPolicy arguments (``n_quantiles``, ``net_arch``, ...)
    """

    def __init__(self, *args, spectral_norm: bool = True, dueling: bool = True, **kwargs) -> None:
        self.spectral_norm, self.dueling = spectral_norm, dueling
        super().__init__(*args, **_defaults(kwargs, spectral_norm=spectral_norm, dueling=dueling))

    def make_quantile_net(self) -> DuelingQuantileNetwork:
        net_args = self._update_features_extractor(self.net_args, features_extractor=None)
        return DuelingQuantileNetwork(**net_args, spectral_norm=self.spectral_norm, dueling=self.dueling).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "spectral_norm": self.spectral_norm, "dueling": self.dueling}


class C51Policy(NeighbourPolicyMixin, DQNPolicy):
    """Categorical (C51) dueling policy over the point-cloud extractor.

    :param n_atoms: atoms of the return distribution
    :param v_min: the support's lower end (paper: 0)
    :param v_max: the support's upper end (paper: 415)
    :param spectral_norm: spectral norm on each stream's first layer
    :param dueling: value and advantage streams (False: one stream)
    :param aux_gain: build the gain head (Rainbow sets it from ``aux_gain_coef``)
    :param kwargs: SB3's DQNPolicy arguments (``net_arch``, ``features_extractor_kwargs``, ...)
    """

    def __init__(self, *args, n_atoms: int = 51, v_min: float = 0.0, v_max: float = 415.0,
                 spectral_norm: bool = True, dueling: bool = True, aux_gain: bool = False, **kwargs) -> None:
        self.n_atoms, self.v_min, self.v_max, self.spectral_norm = n_atoms, v_min, v_max, spectral_norm
        self.dueling, self.aux_gain = dueling, aux_gain
        super().__init__(*args, **_defaults(kwargs, spectral_norm=spectral_norm, dueling=dueling, aux_gain=aux_gain))

    def make_q_net(self) -> C51Network:
        net_args = self._update_features_extractor(self.net_args, features_extractor=None)
        return C51Network(**net_args, n_atoms=self.n_atoms, v_min=self.v_min, v_max=self.v_max,
                          spectral_norm=self.spectral_norm, dueling=self.dueling,
                          aux_gain=self.aux_gain).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "n_atoms": self.n_atoms, "v_min": self.v_min,
                "v_max": self.v_max, "spectral_norm": self.spectral_norm, "dueling": self.dueling,
                "aux_gain": self.aux_gain}


class _GenericC51(C51Policy):
    """C51Policy with one of SB3's own extractors: Rainbow on any observation."""

    extractor: type = FlattenExtractor
    normalize: bool = False

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("features_extractor_class", self.extractor)
        kwargs.setdefault("net_arch", [64, 64])
        kwargs.setdefault("normalize_images", self.normalize)
        super().__init__(*args, **kwargs)


class C51MlpPolicy(_GenericC51):
    """Rainbow's ``"MlpPolicy"``: C51 dueling head over SB3's FlattenExtractor."""


class C51CnnPolicy(_GenericC51):
    """Rainbow's ``"CnnPolicy"``: C51 dueling head over SB3's NatureCNN (images scaled to [0, 1])."""

    extractor = NatureCNN
    normalize = True


class C51MultiInputPolicy(_GenericC51):
    """Rainbow's ``"MultiInputPolicy"``: C51 dueling head over SB3's CombinedExtractor (Dict spaces)."""

    extractor = CombinedExtractor
    normalize = True
