"""Controllers that run library policies in a building (the runner's ``Controller`` protocol).

A controller is called at the start of every 15-minute step with the per-zone states ``[Z, 6]`` (zone order of
``runner.zones``) and a :class:`~bsel.sim.runner.StepInfo`, and returns the per-zone minimum fractions ``[Z]``.

- :class:`AssignmentController`: one library policy per zone (the output of a selection), deterministic actions
  (the actor mean through each policy's action map, :mod:`bsel.spaces`), all zones in one batched forward pass per
  step (per-policy observations ``[Z, 1, 6]``).
  Zones without a policy keep the model's own minimum (``info.default_action``).
- :class:`EnsembleController`: several policies per zone (e.g. the top-k of a selection) whose deterministic
  actions are combined by their mean, their median, or a vote over action bins (METHOD.md 7, beyond the thesis).
- :class:`UCB1` and :class:`UCBController`: a per-zone UCB1 bandit over k arms (the top-k policies), switching
  arms every ``interval_steps`` steps (a day by default) in the running building and scoring each arm by the
  zone's energy per HVAC-on step while it was active. The bandit's state persists across runs, so one object
  can be carried through consecutive periods (e.g. the months of a year).

:func:`resolve_assignment` turns a :class:`~bsel.selection.Selection` or an :class:`~bsel.selection.Assignment`
into per-zone indices of a :class:`~bsel.policies.PolicyBank`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from bsel.policies.bank import PolicyBank
from bsel.selection import Assignment, Selection
from bsel.selection.assignment import fixed_fraction, fixed_id
from bsel.sim.runner import StepInfo
from bsel.spaces import ACTION_HIGH, ACTION_LOW, STATE_DIM

__all__ = [
    "UCB1",
    "AssignmentController",
    "EnsembleController",
    "UCBController",
    "resolve_assignment",
    "resolve_fixed",
]

REDUCTIONS = ("mean", "median", "vote")


def _bank_ids(bank_or_library) -> tuple[PolicyBank, list[str]]:
    bank = getattr(bank_or_library, "bank", bank_or_library)
    if not isinstance(bank, PolicyBank):
        raise TypeError(f"expected a PolicyBank or PolicyLibrary, got {type(bank_or_library).__name__}")
    return bank, list(bank.ids)


def resolve_assignment(
    bank_or_library, selection: Selection | Assignment, zones: Sequence[str], *, strict: bool = True
) -> list[int | None]:
    """Per-zone bank indices of a selection, in the order of ``zones``.

    Parameters
    ----------
    bank_or_library : the :class:`~bsel.policies.PolicyBank` (or :class:`~bsel.policies.PolicyLibrary`) whose
        indices are returned.
    selection : a :class:`~bsel.selection.Selection` or an :class:`~bsel.selection.Assignment`; policies are
        resolved by ``policy_id`` (indices differ between libraries), zones by name without case.
    zones : the building's zones, in the runner's order.
    strict : raise ``KeyError`` for a zone of the selection that is not a zone of the building, or a policy id
        that is not in the bank; otherwise such entries are ignored.

    Returns
    -------
    list of int or None
        ``None`` for a zone the selection leaves to the default controller.
    """
    if not isinstance(selection, Selection | Assignment):
        raise TypeError(f"selection must be a Selection or an Assignment, got {type(selection).__name__}")
    _, ids = _bank_ids(bank_or_library)
    index_of = {pid: i for i, pid in enumerate(ids)}
    by_lower = {z.lower(): z for z in zones}
    out: dict[str, int | None] = {}
    for zone, pid in selection.assignment().items():
        name = by_lower.get(str(zone).lower())
        if name is None:
            if strict:
                raise KeyError(f"selection names zone {zone!r}, which is not a VAV zone of this building")
            continue
        if pid is None or fixed_fraction(pid) is not None:  # constants: resolve_fixed
            out[name] = None
        elif pid in index_of:
            out[name] = index_of[pid]
        elif strict:
            raise KeyError(f"zone {zone}: policy {pid!r} is not in the policy library")
    return [out.get(z) for z in zones]


def resolve_fixed(selection: Selection | Assignment, zones: Sequence[str]) -> list[float | None]:
    """Per-zone constant fractions (``"fixed:F"`` ids) of a selection or assignment, in the order of ``zones``
    (``None`` where the zone runs a policy or the default controller)."""
    by_lower = {str(z).lower(): f for z, p in selection.assignment().items() if (f := fixed_fraction(p)) is not None}
    return [by_lower.get(z.lower()) for z in zones]


class AssignmentController:
    """One policy (or one constant fraction) per zone, deterministic actions, one batched forward pass per step.

    Parameters
    ----------
    bank : the policies (a :class:`~bsel.policies.PolicyBank` or a library; ``None`` when no zone runs one).
    assignment : ``[Z]`` bank index per zone, in the runner's zone order; ``None`` (or a negative index) leaves
        the zone to the model's own minimum.
    fixed : optional ``[Z]`` constant minimum fraction per zone (``None``: not fixed); a zone with a constant
        must not also have a policy.
    """

    def __init__(self, bank, assignment: Sequence[int | None], fixed: Sequence[float | None] | None = None):
        fixed = list(fixed) if fixed is not None else [None] * len(assignment)
        if len(fixed) != len(assignment):
            raise ValueError(f"fixed has {len(fixed)} entries for {len(assignment)} zones")
        clash = [i for i, (a, f) in enumerate(zip(assignment, fixed, strict=True)) if f is not None and a is not None]
        if clash:
            raise ValueError(f"zones {clash} have both a policy and a constant fraction")
        self._fixed_index = np.array([i for i, f in enumerate(fixed) if f is not None], dtype=np.int64)
        self._fixed_value = np.array([f for f in fixed if f is not None], dtype=float)
        if bank is None and all(a is None or int(a) < 0 for a in assignment):  # constants and defaults only
            bank, ids = None, []
        else:
            bank, ids = _bank_ids(bank)
        self.assignment = [None if a is None or int(a) < 0 else int(a) for a in assignment]
        self.n_zones = len(self.assignment)
        self._controlled = np.array([i for i, a in enumerate(self.assignment) if a is not None], dtype=np.int64)
        picks = [a for a in self.assignment if a is not None]
        for a in picks:
            if a >= len(ids):
                raise IndexError(f"policy index {a} outside the bank of {len(ids)} policies")
        self._bank = bank.subset(picks) if picks else None
        self._actor = self._bank.row_actor() if picks else None
        self.policy_ids: list[str | None] = [
            fixed_id(f) if f is not None else (None if a is None else ids[a])
            for a, f in zip(self.assignment, fixed, strict=True)
        ]

    @classmethod
    def from_selection(cls, bank_or_library, selection: Selection | Assignment, zones: Sequence[str]):
        """The controller of a selection (see :func:`resolve_assignment`, :func:`resolve_fixed`) for a runner's
        ``zones``."""
        return cls(
            bank_or_library,
            resolve_assignment(bank_or_library, selection, zones),
            resolve_fixed(selection, zones),
        )

    def actions(self, states: np.ndarray) -> np.ndarray:
        """Deterministic actions ``[Zc]`` of the controlled zones for states ``[Z, 6]`` (NumPy,
        :class:`~bsel.policies.bank.RowActor`: one observation per policy is too small a batch for torch)."""
        return self._actor(np.asarray(states, dtype=float)[self._controlled].reshape(-1, STATE_DIM))

    def __call__(self, states: np.ndarray, info: StepInfo) -> np.ndarray:
        out = np.array(info.default_action, dtype=float, copy=True)
        if self._bank is not None:
            out[self._controlled] = self.actions(states)
        out[self._fixed_index] = self._fixed_value
        return out


class EnsembleController:
    """Several policies per zone; their deterministic actions are combined per zone.

    Parameters
    ----------
    bank : the policies (a :class:`~bsel.policies.PolicyBank` or a library).
    members : per zone (runner order), the bank indices of its ensemble; an empty sequence or ``None`` leaves
        the zone to the model's own minimum.
    reduce : ``"mean"`` or ``"median"`` of the members' actions, or ``"vote"``: the action range is cut into
        ``bins`` equal bins, the bin chosen by most members wins (ties: the bin of the best-ranked member,
        i.e. the first listed) and the action is the mean of the members' actions in it.
    bins : number of vote bins over [0.1, 1].
    """

    def __init__(self, bank, members: Sequence[Sequence[int] | None], reduce: str = "mean", bins: int = 9):
        if reduce not in REDUCTIONS:
            raise ValueError(f"reduce must be one of {REDUCTIONS}, got {reduce!r}")
        if bins < 1:
            raise ValueError(f"bins must be >= 1, got {bins}")
        bank, ids = _bank_ids(bank)
        self.reduce = reduce
        self.bins = int(bins)
        self.members = [list(m) if m is not None else [] for m in members]
        flat, owner = [], []
        for z, m in enumerate(self.members):
            for i in m:
                if not 0 <= int(i) < len(ids):
                    raise IndexError(f"zone {z}: policy index {i} outside the bank of {len(ids)} policies")
                flat.append(int(i))
                owner.append(z)
        self._owner = np.array(owner, dtype=np.int64)
        self._bank = bank.subset(flat) if flat else None
        self.policy_ids = [[ids[int(i)] for i in m] for m in self.members]
        # start of each zone's block in the flat member list
        self._bounds = np.cumsum([0] + [len(m) for m in self.members])

    def combine(self, actions: np.ndarray) -> np.ndarray:
        """Per-zone combined action ``[Z]`` (NaN for zones without members) from flat member actions ``[M]``."""
        out = np.full(len(self.members), np.nan)
        edges = np.linspace(ACTION_LOW, ACTION_HIGH, self.bins + 1)
        for z in range(len(self.members)):
            a = actions[self._bounds[z] : self._bounds[z + 1]]
            if len(a) == 0:
                continue
            if self.reduce == "mean":
                out[z] = a.mean()
            elif self.reduce == "median":
                out[z] = np.median(a)
            else:
                b = np.clip(np.searchsorted(edges, a, side="right") - 1, 0, self.bins - 1)
                counts = np.bincount(b, minlength=self.bins)
                best = counts.max()
                winner = next(bb for bb in b if counts[bb] == best)  # first-listed (best-ranked) member's bin
                out[z] = a[b == winner].mean()
        return out

    def __call__(self, states: np.ndarray, info: StepInfo) -> np.ndarray:
        out = np.array(info.default_action, dtype=float, copy=True)
        if self._bank is None:
            return out
        obs = torch.as_tensor(np.asarray(states, dtype=np.float32)[self._owner]).reshape(-1, 1, STATE_DIM)
        with torch.no_grad():
            acts = self._bank.deterministic_action(obs)[:, 0].numpy().astype(float)
        combined = self.combine(acts)
        has = ~np.isnan(combined)
        out[has] = combined[has]
        return out


class UCB1:
    """UCB1 over ``k`` arms with rewards scaled by their observed spread.

    The index of arm ``i`` after ``t`` pulls in all is ``mean_i + c * s * sqrt(2 ln t / n_i)``, with ``s`` the
    standard deviation of every reward observed so far (rewards of different zones differ by orders of
    magnitude, so the exploration bonus is in the reward's own units). Arms never pulled come first, in
    ``prior`` order (best prior score first) when one is given, else in arm order. Ties go to the lower arm.

    Parameters
    ----------
    k : number of arms.
    c : exploration weight.
    prior : optional ``[k]`` scores (higher = better), e.g. OPE estimates, that order the initial pulls.
    """

    def __init__(self, k: int, c: float = 1.0, prior: Sequence[float] | None = None):
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        if c < 0:
            raise ValueError(f"c must be >= 0, got {c}")
        self.k = int(k)
        self.c = float(c)
        self.counts_ = np.zeros(self.k, dtype=np.int64)
        self.sums_ = np.zeros(self.k)
        self._rewards: list[float] = []
        if prior is not None:
            prior = np.asarray(prior, dtype=float)
            if prior.shape != (self.k,):
                raise ValueError(f"prior must have shape ({self.k},), got {prior.shape}")
            self._order = [int(i) for i in np.argsort(-np.nan_to_num(prior, nan=-np.inf), kind="stable")]
        else:
            self._order = list(range(self.k))

    @property
    def means_(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.counts_ > 0, self.sums_ / np.maximum(self.counts_, 1), np.nan)

    def select(self) -> int:
        """The arm to pull next."""
        for i in self._order:
            if self.counts_[i] == 0:
                return i
        t = int(self.counts_.sum())
        scale = float(np.std(self._rewards)) if len(self._rewards) > 1 else 0.0
        bonus = self.c * scale * np.sqrt(2.0 * math.log(max(t, 1)) / self.counts_)
        return int(np.argmax(self.means_ + bonus))

    def update(self, arm: int, reward: float) -> None:
        """Record a reward of ``arm``."""
        self.counts_[arm] += 1
        self.sums_[arm] += float(reward)
        self._rewards.append(float(reward))

    def best(self) -> int:
        """The arm with the best mean reward (most pulled on ties; arm 0 before any pull)."""
        if not self.counts_.any():
            return self._order[0]
        means = np.nan_to_num(self.means_, nan=-np.inf)
        top = np.flatnonzero(means == means.max())
        return int(top[np.argmax(self.counts_[top])])


class UCBController:
    """A UCB1 bandit per zone over that zone's candidate policies, played in the running building.

    Every ``interval_steps`` steps (96 = one day) each zone's bandit picks an arm (policy) that controls the
    zone until the next switch; at the switch the interval's reward of the arm that ran is minus the zone's
    energy (reheat, plus its air loop's cooling for ``reward="heating+cooling"``) per HVAC-on step. Intervals
    without any HVAC-on step (nights, weekends) give no reward and the arm keeps running. The bandits persist
    across runs: reuse the object for consecutive periods and the learning carries on (each run starts a new
    interval).

    Parameters
    ----------
    bank : the policies.
    arms : per zone (runner order), the bank indices of its arms (e.g. a selection's top-k); empty or ``None``
        leaves the zone to the model's own minimum.
    c : exploration weight of :class:`UCB1`.
    interval_steps : steps between arm switches.
    reward : ``"heating"`` (reward 3.1) or ``"heating+cooling"`` (3.2).
    priors : optional per-zone ``[k]`` scores ordering the first pulls (warm start with OPE estimates).

    Attributes
    ----------
    history : list of dicts ``{interval, zone, arm, policy_id, reward, on_steps}``, one per finished interval
        and zone.
    """

    def __init__(
        self,
        bank,
        arms: Sequence[Sequence[int] | None],
        c: float = 1.0,
        interval_steps: int = 96,
        reward: str = "heating",
        priors: Sequence[Sequence[float] | None] | None = None,
    ):
        if reward not in ("heating", "heating+cooling"):
            raise ValueError(f"reward must be 'heating' or 'heating+cooling', got {reward!r}")
        if interval_steps < 1:
            raise ValueError(f"interval_steps must be >= 1, got {interval_steps}")
        bank, ids = _bank_ids(bank)
        self.bank = bank
        self.arms = [list(a) if a is not None else [] for a in arms]
        self.reward = reward
        self.interval_steps = int(interval_steps)
        priors = list(priors) if priors is not None else [None] * len(self.arms)
        self.bandits = [UCB1(len(a), c, p) if a else None for a, p in zip(self.arms, priors, strict=True)]
        self.ids = ids
        self.history: list[dict[str, Any]] = []
        self._interval = 0
        self._energy = np.zeros(len(self.arms))
        self._on = np.zeros(len(self.arms), dtype=np.int64)
        self._current = [b.select() if b is not None else None for b in self.bandits]
        self._build()

    def _build(self) -> None:
        assignment = [a[i] if i is not None else None for a, i in zip(self.arms, self._current, strict=True)]
        self._controller = AssignmentController(self.bank, assignment)

    def current_policy_ids(self) -> list[str | None]:
        """The policy each zone runs now."""
        return list(self._controller.policy_ids)

    def best_policy_ids(self) -> list[str | None]:
        """Per zone, the arm with the best mean reward so far."""
        return [a[b.best()] if b is not None else None for a, b in zip(self.arms, self.bandits, strict=True)]

    def best_assignment(self) -> list[int | None]:
        """Per zone, the bank index of the arm with the best mean reward so far."""
        return [a[b.best()] if b is not None else None for a, b in zip(self.arms, self.bandits, strict=True)]

    def _close_interval(self) -> None:
        for z, bandit in enumerate(self.bandits):
            if bandit is None or self._on[z] == 0:
                continue
            arm = self._current[z]
            reward = -self._energy[z] / self._on[z]
            bandit.update(arm, reward)
            self.history.append(
                {
                    "interval": self._interval,
                    "zone": z,
                    "arm": arm,
                    "policy_id": self.ids[self.arms[z][arm]],
                    "reward": reward,
                    "on_steps": int(self._on[z]),
                }
            )
            self._current[z] = bandit.select()
        self._interval += 1
        self._energy[:] = 0.0
        self._on[:] = 0
        self._build()

    def __call__(self, states: np.ndarray, info: StepInfo) -> np.ndarray:
        if info.step == 0:
            # a new run: the previous run's last step was never reported; start a fresh interval
            self._energy[:] = 0.0
            self._on[:] = 0
        else:
            on = np.asarray(info.hvac_on, dtype=bool)
            energy = np.asarray(info.reheat_kwh, dtype=float)
            if self.reward == "heating+cooling":
                energy = energy + np.asarray(info.cooling_kwh, dtype=float)
            self._energy += np.where(on, energy, 0.0)
            self._on += on
            if info.step % self.interval_steps == 0:
                self._close_interval()
        return self._controller(states, info)
