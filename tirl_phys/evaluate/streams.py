"""Random streams of an evaluation: one Generator per case, so a batch equals a per-case loop.

Seeding (documented contract): case ``k`` of the setting with map shape ``H x W`` and ``N``
agents, evaluated with seed ``s``, gets its own stream
``np.random.default_rng([s, H, W, N, k])`` and nothing else.  The reference per-case loop
(:func:`tirl_phys.rollout.rollout` with ``rng=case_rng(s, (H, W), N, k)``) therefore draws exactly
the numbers the batched evaluator draws for that case, whatever else is in the batch, whether the
run was split over workers, chunked, or resumed after an interruption.

The batched evaluator calls ``policy.act`` ONCE per step for all active cases.  It passes a
:class:`SplitGenerator`: a ``numpy.random.Generator`` whose draws with the robots on the leading
axis (``rng.random((B, 5))``, ``rng.gumbel(size=q.shape)``, ``rng.integers(0, 5, B)``, ...) are
served piecewise from the cases' own generators, N robots each, in batch order.  Any other use
(a scalar draw, ``spawn``, ``shuffle``, a leading axis that is not the robots) raises
:class:`SplitUnsupported` before drawing anything; :class:`BatchActor` then restores the
streams and falls back to one ``act`` call per case, which is slower but identical.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..observation import Observation
from ..rollout import decide


def case_rng(seed: int, shape: tuple[int, int], agents: int, case: int) -> np.random.Generator:
    """The stream of one case (see the module docstring)."""
    H, W = shape
    return np.random.default_rng([int(seed), int(H), int(W), int(agents), int(case)])


class SplitUnsupported(RuntimeError):
    """A draw that cannot be attributed to the cases of a batch robot by robot."""


_ALLOWED = frozenset(
    ("random", "uniform", "integers", "gumbel", "normal", "standard_normal", "exponential", "standard_exponential")
    + ("choice",)
)


class SplitGenerator(np.random.Generator):
    """Serves per-robot draws for a batch of cases from the cases' own generators.

    ``gens[b]`` is case b's generator; every case has ``agents_per_case`` robots, stacked in
    batch order on the leading axis of the policy's input.
    """

    def __init__(self, gens: Sequence[np.random.Generator], agents_per_case: int) -> None:
        # the base stream is never used: every allowed method is overridden, everything else refuses
        super().__init__(np.random.PCG64(0))
        self._gens = list(gens)
        self._n = int(agents_per_case)
        self._total = self._n * len(self._gens)

    def __getattribute__(self, name: str):
        if name.startswith("_") or name in _ALLOWED:
            return super().__getattribute__(name)
        raise SplitUnsupported(f"Generator.{name} cannot be split per case")

    def _split(self, size, arrays: dict, draw):
        """Shape checks first (so a refusal consumes nothing), then one draw per case, concatenated."""
        if size is None:
            shapes = [np.shape(v) for v in arrays.values() if np.ndim(v) > 0]
            if not shapes:
                raise SplitUnsupported("a scalar draw cannot be attributed to one case")
            shape = np.broadcast_shapes(*shapes)
        else:
            shape = tuple(int(s) for s in np.atleast_1d(size))
        if len(shape) == 0 or shape[0] != self._total:
            raise SplitUnsupported(f"draw of shape {shape}: the leading axis must be the {self._total} robots")
        parts = []
        for b, g in enumerate(self._gens):
            lo, hi = b * self._n, (b + 1) * self._n
            # an argument aligned with the draw (same rank, robots first) is split with it; others broadcast
            kw = {
                k: (v[lo:hi] if np.ndim(v) == len(shape) and np.shape(v)[0] == self._total else v)
                for k, v in arrays.items()
            }
            parts.append(np.asarray(draw(g, (self._n,) + shape[1:], **kw)))
        return np.concatenate(parts, axis=0)

    # ----------------------------------------------------------- the per-robot draws
    def random(self, size=None, dtype=np.float64, out=None):
        if out is not None:
            raise SplitUnsupported("random(out=...) cannot be split")
        return self._split(size, {}, lambda g, s: g.random(s, dtype))

    def uniform(self, low=0.0, high=1.0, size=None):
        return self._split(size, {"low": low, "high": high}, lambda g, s, low, high: g.uniform(low, high, s))

    def integers(self, low, high=None, size=None, dtype=np.int64, endpoint=False):
        return self._split(
            size, {"low": low, "high": high}, lambda g, s, low, high: g.integers(low, high, s, dtype, endpoint)
        )

    def gumbel(self, loc=0.0, scale=1.0, size=None):
        return self._split(size, {"loc": loc, "scale": scale}, lambda g, s, loc, scale: g.gumbel(loc, scale, s))

    def normal(self, loc=0.0, scale=1.0, size=None):
        return self._split(size, {"loc": loc, "scale": scale}, lambda g, s, loc, scale: g.normal(loc, scale, s))

    def standard_normal(self, size=None, dtype=np.float64, out=None):
        if out is not None:
            raise SplitUnsupported("standard_normal(out=...) cannot be split")
        return self._split(size, {}, lambda g, s: g.standard_normal(s, dtype))

    def exponential(self, scale=1.0, size=None):
        return self._split(size, {"scale": scale}, lambda g, s, scale: g.exponential(scale, s))

    def standard_exponential(self, size=None, dtype=np.float64, method="zig", out=None):
        if out is not None:
            raise SplitUnsupported("standard_exponential(out=...) cannot be split")
        return self._split(size, {}, lambda g, s: g.standard_exponential(s, dtype, method))

    def choice(self, a, size=None, replace=True, p=None, axis=0, shuffle=True):
        if not replace or size is None:
            raise SplitUnsupported("only choice(a, size=(robots, ...), replace=True) can be split")
        # a and p describe the options, never the robots: they are not split
        return self._split(size, {}, lambda g, s: g.choice(a, s, replace, p, axis, shuffle))


class BatchActor:
    """Calls a policy once per step for a batch of cases, each case drawing from its own stream.

    ``gens`` is None for a run without randomness (the policy gets ``rng=None``, as in
    :func:`~tirl_phys.rollout.rollout` without an rng).
    """

    def __init__(self, policy, gens: Sequence[np.random.Generator] | None, agents_per_case: int) -> None:
        self.policy = policy
        self.gens = None if gens is None else list(gens)
        self.n = int(agents_per_case)
        self.split_ok = True  # cleared for good once the policy draws in a way that cannot be split
        self.calls = 0  # policy.act calls, for the tests and the benchmark

    def act(self, obs: Observation, cases: np.ndarray, joint=None) -> np.ndarray:
        """obs flat [A*N, ...] of the active cases ``cases`` (indices into gens, batch order) -> int[A*N].

        ``joint``: (positions [A, N, 2], goals [A, N, 2], obstacles [A, H, W], state) of those cases for a
        policy that decides from the joint state (the collision shield); the state's rows are ``cases``.
        """
        robots = len(cases) * self.n
        full = None if joint is None else (*joint, cases)
        if self.gens is None:
            self.calls += 1
            return decide(self.policy, obs, None, robots, full)
        gens = [self.gens[b] for b in cases.tolist()]
        if self.split_ok:
            saved = [g.bit_generator.state for g in gens]
            try:
                self.calls += 1
                return decide(self.policy, obs, SplitGenerator(gens, self.n), robots, full)
            except SplitUnsupported:
                for g, s in zip(gens, saved):
                    g.bit_generator.state = s
                self.split_ok = False
        out = []
        for j, g in enumerate(gens):
            sl = slice(j * self.n, (j + 1) * self.n)
            self.calls += 1
            one = None if joint is None else (*(x[j : j + 1] for x in joint[:3]), joint[3], cases[j : j + 1])
            out.append(decide(self.policy, obs.take(sl), g, self.n, one))
        return np.concatenate(out)
