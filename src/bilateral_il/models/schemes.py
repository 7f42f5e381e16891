"""What a model reads and predicts (paper §II-C to §II-E, §III): the F2L, FL2FL and F2FL schemes and the upper
layers of the hierarchy, as channel maps on the step vector s_t = [F_t, L_t] (F, L = θ, ω, τ per joint,
interleaved j1.pos, j1.vel, j1.torque, …)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Scheme:
    name: str
    inputs: tuple[int, ...]
    """Channels of s_t fed at step t."""
    targets: tuple[tuple[int, int], ...]
    """(horizon h, channel c): output j predicts s_{t+h}[c]."""
    feedback: tuple[tuple[int, int], ...]
    """(output j, input slot i): between ground-truth steps, input slot i at t takes output j of t−1."""
    n_joints: int

    @property
    def d_in(self) -> int:
        return len(self.inputs)

    @property
    def d_out(self) -> int:
        return len(self.targets)

    @property
    def max_horizon(self) -> int:
        return max(h for h, _ in self.targets)

    def follower_base(self) -> tuple[list[int], list[int]]:
        """For each target, the input slot of the follower's same channel and its sign: +1, but −1 for a leader
        torque (4ch control drives τ_l to −τ_f). The residual option's starting point."""
        n3 = 3 * self.n_joints
        slots, signs = [], []
        for _, c in self.targets:
            k = c % n3
            slots.append(self.inputs.index(k))
            signs.append(-1 if c >= n3 and k % 3 == 2 else 1)
        return slots, signs


def _channels(n_joints: int) -> tuple[list[int], list[int], list[int]]:
    f = list(range(3 * n_joints))
    return f, [3 * n_joints + c for c in f], f[0::3]  # F, L, θ_f


def make_scheme(name: str, n_joints: int) -> Scheme:
    F, L, theta = _channels(n_joints)
    if name == "f2l":  # F_t → L_{t+1}; teacher forcing only: the output is not in the input's space
        return Scheme(name, tuple(F), tuple((1, c) for c in L), (), n_joints)
    if name == "fl2fl":  # [F_t, L_t] → [F_{t+1}, L_{t+1}], the whole prediction fed back
        return Scheme(name, tuple(F + L), tuple((1, c) for c in F + L), tuple((i, i) for i in range(len(F + L))), n_joints)
    if name == "f2fl":  # F_t → [F_{t+1}, L_{t+1}], only F̂ fed back
        return Scheme(name, tuple(F), tuple((1, c) for c in F + L), tuple((i, i) for i in range(len(F))), n_joints)
    if name == "upper1":  # Proposed I upper: F_t → F_{t+20} on the 20-step grid, fed back
        return Scheme(name, tuple(F), tuple((1, c) for c in F), tuple((i, i) for i in range(len(F))), n_joints)
    if name == "upper2":  # Proposed II upper: θ_f(t) → θ_f(t+10), …, θ_f(t+40) on the 10-step grid; θ̂_f(t+10) fed back
        return Scheme(name, tuple(theta), tuple((h, c) for h in (1, 2, 3, 4) for c in theta),
                      tuple((i, i) for i in range(len(theta))), n_joints)
    raise ValueError(f"unknown scheme {name!r}: expected f2l, fl2fl, f2fl, upper1 or upper2")


@dataclass(frozen=True)
class GoalSpec:
    """The lower layer's extra input: the upper layer's target, refreshed every `period` model steps."""

    kind: str
    """"state" (Proposed I: F at the next 20-step mark) or "angles" (Proposed II: θ_f at +10, +20, +30, +40)."""
    period: int

    def channels_and_offsets(self, n_joints: int) -> tuple[list[int], list[int]]:
        F, _, theta = _channels(n_joints)
        if self.kind == "state":
            return F, [self.period]
        return theta, [self.period * h for h in (1, 2, 3, 4)]

    def dim(self, n_joints: int) -> int:
        ch, offs = self.channels_and_offsets(n_joints)
        return len(ch) * len(offs)


GOALS = {"prop1": GoalSpec("state", 20), "prop2": GoalSpec("angles", 10)}
UPPER = {"prop1": ("upper1", 20), "prop2": ("upper2", 10)}  # scheme, grid period in model steps
