"""Zone credits: which per-step reward a zone's OPE is scored on under a whole-building objective.

Two credits (:data:`CREDITS`):

- ``"share"`` (the default, :data:`DEFAULT_CREDIT`): the zone's reward of :func:`bsel.ope.compute_rewards`, minus
  its *share* of every carrier group's HVAC energy (own reheat plus a share of the shared air-loop and plant
  energy, :mod:`bsel.sim.attribution`) minus the comfort weight times its own discomfort. Shares add up to the
  building, but a zone's share is not its effect on the building.
- ``"building"``: the *whole building's* objective of the step, ``R_t = sum_k r_{t,k}`` (the zone shares add up to
  the building's metered HVAC energy, and the comfort term to the building's), used with the zone's own
  importance weight. When the logged actions are randomised independently per zone (``bsel logs generate
  --explore``), ``E_b[w_{t,z} R_t] = E[R_t | zone z follows the policy, the others keep the logged behaviour]``:
  the credit's expectation is the zone's effect on the building, the one-zone question.

The building credit is noisy (every zone's and the weather's variation is in ``R_t``), so by default a control
variate is subtracted: a per-step baseline ``b_{t,z}`` that does not depend on zone z's action,

    credit_{t,z} = R_t - b_{t,z},    b_{t,z} = f(context_t) + sum_{k != z} g_k(a_{t,k}) + mean(g_z),

with ``f`` linear in the step's context (weather, hour of day, weekend, occupancy, every zone's temperature at the
start of the step, the building's and the zones' rewards of the previous steps: :func:`context_features`) and
``g_k(a) = beta_k a + gamma_k a^2``, fitted by ridge regression of ``R_t`` on all of them over the logs
(:class:`BuildingCredit`). Zone z's own terms are left out of its baseline (leave-zone-out; their mean over the
fit's steps stays in), so what remains is zone z's part about its mean plus noise. The fit is cross-fitted
(``n_folds``; :func:`zone_credits` deals the logged days to the folds in turn): the baseline of a step comes from a
fit on the other folds, so ``b_{t,z}`` never sees ``a_{t,z}``.
Because ``b`` is a function of what is known before the step and of the other zones' actions only, and ``a_{t,z}``
is drawn independently of them, ``E_b[w_{t,z} b_{t,z}] = E[b_{t,z}]`` for every policy: the baseline shifts every
policy's expectation in a zone by the same amount and leaves the ranking's expectation unchanged
(``tests/ope/test_credit.py`` checks both properties on a synthetic building).

What the credit assumes: the steps are treated as a contextual bandit (a zone's action also moves later states;
that carry-over is in neither credit), and without exploration in the logs (the building's own controller) the
other zones' actions are a function of the state, so nothing separates zone z's effect; no credit ranks there.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from bsel.objective import get_objective

__all__ = [
    "CREDITS",
    "DEFAULT_CREDIT",
    "BuildingCredit",
    "BuildingSteps",
    "building_steps",
    "canonical_credit",
    "context_features",
    "zone_credits",
]

#: Every zone credit, the default first.
CREDITS: tuple[str, ...] = ("share", "building")
#: The credit OPE uses for whole-building objectives when none is asked for (docs/CREDIT.md measures the choice).
DEFAULT_CREDIT = "share"


def canonical_credit(credit: str) -> str:
    """``credit`` lower-cased if it is one of :data:`CREDITS`; ``ValueError`` otherwise."""
    key = str(credit).strip().lower()
    if key not in CREDITS:
        raise ValueError(f"unknown zone credit {credit!r}; choose one of {', '.join(CREDITS)}")
    return key


class BuildingCredit:
    """Per-step zone credits from the building's objective, with a leave-zone-out control variate.

    Parameters
    ----------
    control_variate : subtract the cross-fitted leave-zone-out baseline (``False``: the credit is ``R_t`` itself).
    n_folds : contiguous blocks of steps for cross-fitting (``>= 2``).
    ridge : ridge penalty per step on the standardised features (the penalty is ``ridge * N``; the intercept is not
        penalised).

    Attributes (after :meth:`fit`)
    ------------------------------
    credit_ : ``[N, Z]`` float64, the credit of each step for each zone.
    baseline_ : ``[N, Z]`` float64, the baseline subtracted (zeros without the control variate).
    r2_ : float, the share of the variance of ``R`` the full (in-sample) regression explains (``nan`` without the
        control variate).
    residual_std_ : ``[Z]``, the standard deviation of each zone's credit.
    """

    def __init__(self, control_variate: bool = True, n_folds: int = 5, ridge: float = 0.03):
        self.control_variate = control_variate
        self.n_folds = n_folds
        self.ridge = ridge

    def _validate(self) -> None:
        if not isinstance(self.control_variate, bool | np.bool_):
            raise ValueError(f"control_variate must be True or False, got {self.control_variate!r}")
        if isinstance(self.n_folds, bool) or not isinstance(self.n_folds, int | np.integer) or self.n_folds < 2:
            raise ValueError(f"n_folds must be an integer >= 2, got {self.n_folds!r}")
        if not (isinstance(self.ridge, int | float) and np.isfinite(self.ridge) and self.ridge >= 0):
            raise ValueError(f"ridge must be a finite number >= 0, got {self.ridge!r}")

    def fit(
        self,
        building: np.ndarray,
        actions: np.ndarray,
        context: np.ndarray | None = None,
        groups: np.ndarray | None = None,
        outcomes: np.ndarray | None = None,
    ) -> BuildingCredit:
        """Fit on the logged steps.

        Parameters
        ----------
        building : ``[N]`` the building's objective value of each step (higher is better, e.g. minus kWh).
        actions : ``[N, Z]`` every zone's logged action in the step (fraction of air flow).
        context : ``[N, F]`` features of the step that no zone's action of the step changes (weather, hour,
            zone temperatures at the start of the step, earlier steps' rewards; :func:`context_features`), or
            ``None``.
        groups : ``[N]`` labels of the cross-fitting (e.g. the day of each step): the distinct labels, in sorted
            order, are dealt to the folds in turn, so that every fold spans the period. ``None``: ``n_folds``
            contiguous blocks of steps.
        outcomes : ``[N, Z, Q]`` per-zone outcomes of the step to use like the actions (linear terms of each zone,
            left out of that zone's own baseline), or ``None``. They are valid only where zone z's action does not
            move the *other* zones' outcomes (see :func:`zone_credits`, ``others="outcomes"``).
        """
        self._validate()
        r = np.asarray(building, dtype=np.float64)
        a = np.asarray(actions, dtype=np.float64)
        if r.ndim != 1:
            raise ValueError(f"building must be [N], got shape {r.shape}")
        if a.ndim != 2 or a.shape[0] != len(r):
            raise ValueError(f"actions must be [N, Z] with N = {len(r)}, got shape {a.shape}")
        n, z = a.shape
        c = np.zeros((n, 0)) if context is None else np.asarray(context, dtype=np.float64)
        if c.ndim != 2 or c.shape[0] != n:
            raise ValueError(f"context must be [N, F] with N = {n}, got shape {c.shape}")
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(a)) and np.all(np.isfinite(c))):
            raise ValueError("building, actions and context must be finite")
        if not self.control_variate:
            self.baseline_ = np.zeros((n, z))
            self.r2_ = float("nan")
        else:
            if n < 2 * self.n_folds:
                raise ValueError(f"{n} steps are too few for {self.n_folds}-fold cross-fitting")
            x_zone = np.stack([a, a**2], axis=2)  # [N, Z, 2 + Q]
            if outcomes is not None:
                o = np.asarray(outcomes, dtype=np.float64)
                if o.ndim != 3 or o.shape[:2] != (n, z) or not np.all(np.isfinite(o)):
                    raise ValueError(f"outcomes must be finite [N, Z, Q] with N, Z = {n}, {z}, got shape {o.shape}")
                x_zone = np.concatenate([x_zone, o], axis=2)
            x_ctx, width = c, x_zone.shape[2]
            x = np.concatenate([x_ctx, x_zone.reshape(n, width * z)], axis=1)
            self.baseline_ = np.empty((n, z))
            folds = _folds(n, self.n_folds, groups)
            for test in folds:
                train = np.setdiff1d(np.arange(n), test)
                coef, icpt = _ridge(x[train], r[train], float(self.ridge))
                beta_ctx, beta_zone = coef[: c.shape[1]], coef[c.shape[1] :].reshape(z, width)
                full = icpt + x_ctx[test] @ beta_ctx + np.einsum("nzk,zk->nz", x_zone[test], beta_zone).sum(1)
                # each zone's own terms [n_test, Z], centred on the training rows' mean: the credit is then zone z's
                # effect about its mean plus noise (a constant in it would only add variance to IPW)
                own = np.einsum("nzk,zk->nz", x_zone[test], beta_zone)
                own -= np.einsum("nzk,zk->nz", x_zone[train], beta_zone).mean(axis=0)
                self.baseline_[test] = full[:, None] - own
            coef, icpt = _ridge(x, r, float(self.ridge))
            fitted = icpt + x @ coef
            var = float(np.var(r))
            self.r2_ = float(1.0 - np.var(r - fitted) / var) if var > 0 else float("nan")
        self.credit_ = r[:, None] - self.baseline_
        self.residual_std_ = self.credit_.std(axis=0)
        return self

    def credit(self, zone: int) -> np.ndarray:
        """``[N]`` the credit of zone index ``zone`` (after :meth:`fit`)."""
        return self.credit_[:, int(zone)]


def _folds(n: int, n_folds: int, groups) -> list[np.ndarray]:
    """Row indices of each fold (see :meth:`BuildingCredit.fit`)."""
    if groups is None:
        return np.array_split(np.arange(n), n_folds)
    g = np.asarray(groups)
    if g.shape != (n,):
        raise ValueError(f"groups must be [N] with N = {n}, got shape {g.shape}")
    labels, index = np.unique(g, return_inverse=True)
    if len(labels) < n_folds:
        raise ValueError(f"{len(labels)} distinct groups are too few for {n_folds}-fold cross-fitting")
    fold_of = index % n_folds
    return [np.flatnonzero(fold_of == k) for k in range(n_folds)]


def _ridge(x: np.ndarray, y: np.ndarray, ridge: float) -> tuple[np.ndarray, float]:
    """``(coef [F], intercept)`` of ridge regression on standardised columns (constant columns get 0)."""
    mu, sd = x.mean(0), x.std(0)
    keep = sd > 0
    xs = (x[:, keep] - mu[keep]) / sd[keep]
    y0 = y.mean()
    k = xs.shape[1]
    gram = xs.T @ xs + ridge * len(y) * np.eye(k)
    beta_s = np.linalg.solve(gram, xs.T @ (y - y0)) if k else np.zeros(0)
    coef = np.zeros(x.shape[1])
    coef[keep] = beta_s / sd[keep]
    return coef, float(y0 - mu @ coef)


def context_features(states: np.ndarray, timestamps: np.ndarray, zone_rewards: np.ndarray) -> np.ndarray:
    """``[N, F]`` context of the control variate, all known before the step's actions act: outdoor temperature and
    its square, direct solar, one column per hour of day, a weekend flag, whether any zone is occupied, every zone's
    temperature at the start of the step, and the rewards of the previous steps (the building's at ``t-1`` and
    ``t-2``, each zone's at ``t-1``; 0 before the first step).

    Parameters
    ----------
    states : ``[N, Z, 6]`` every zone's state (:data:`bsel.spaces.STATE_NAMES` order).
    timestamps : ``[N]`` datetime64, the steps' starts, consecutive steps in order.
    zone_rewards : ``[N, Z]`` each zone's reward in each step (the shares; their sum is the building's).
    """
    s = np.asarray(states, dtype=np.float64)
    r = np.asarray(zone_rewards, dtype=np.float64)
    t, solar = s[:, 0, 0], s[:, 0, 1]
    hours = (s[:, 0, 2].astype(np.int64)[:, None] == np.arange(24)[None, :]).astype(np.float64)
    day = np.asarray(timestamps, dtype="datetime64[D]").astype(np.int64)
    weekend = ((day + 3) % 7 >= 5).astype(np.float64)  # 1970-01-01 was a Thursday: (day + 3) % 7 is 0 on Mondays
    occupied = (s[:, :, 5] > 0).any(axis=1).astype(np.float64)
    building = r.sum(axis=1)
    lag1, lag2, zone_lag = np.zeros_like(building), np.zeros_like(building), np.zeros_like(r)
    lag1[1:], lag2[2:], zone_lag[1:] = building[:-1], building[:-2], r[:-1]
    return np.column_stack([t, t**2, solar, hours, weekend, occupied, s[:, :, 4], lag1, lag2, zone_lag])


@dataclass(frozen=True)
class BuildingSteps:
    """The logs as one row per step: what :class:`BuildingCredit` is fitted on.

    Attributes
    ----------
    zones : the Z zones, in column order.
    timestamps : ``[N]`` datetime64[ns], every logged step.
    building : ``[N]`` the building's objective value of the step (sum of the zones' rewards; minus kWh-eq.).
    actions : ``[N, Z]`` logged actions.
    context : ``[N, F]`` :func:`context_features`.
    hvac_on : ``[N, Z]`` whether each zone's air loop ran in the step.
    outcomes : ``[N, Z, 2]`` each zone's own outcomes of the step: ``reheat_kwh`` and discomfort (K*h; zeros when
        the logs have no setpoints and the objective prices no comfort).
    """

    zones: tuple[str, ...]
    timestamps: np.ndarray
    building: np.ndarray
    actions: np.ndarray
    context: np.ndarray
    hvac_on: np.ndarray
    outcomes: np.ndarray


def building_steps(logs, objective) -> BuildingSteps:
    """:class:`BuildingSteps` of a :class:`~bsel.logs.LogTable` under a whole-building objective (name or
    :class:`~bsel.objective.Objective`). Every zone must be logged at every timestamp; an
    :class:`~bsel.objective.ObjectiveError` names a missing column, a ``ValueError`` a thesis objective."""
    from bsel.logs.loader import to_arrays
    from bsel.ope.rewards import compute_rewards

    obj = get_objective(objective)
    if obj.is_thesis:
        raise ValueError(
            f"the building credit needs a whole-building objective (site, source, cost, carbon), got {obj.name!r}"
        )
    zones = tuple(logs.zones)
    arrays = [to_arrays(logs, zone, include_hvac_off=True) for zone in zones]
    ts = arrays[0].timestamps
    for zone, arr in zip(zones, arrays, strict=True):
        if len(arr.timestamps) != len(ts) or not np.array_equal(arr.timestamps, ts):
            raise ValueError(
                f"{logs.source}: zone {zone!r} is not logged at the same timestamps as {zones[0]!r}; the building "
                "credit needs every zone at every step"
            )
    rewards = np.column_stack([compute_rewards(arr, obj) for arr in arrays])
    states = np.stack([arr.states for arr in arrays], axis=1)  # [N, Z, 6]
    context = context_features(states, ts, rewards)
    return BuildingSteps(
        zones=zones,
        timestamps=ts,
        building=rewards.sum(axis=1),
        actions=np.column_stack([arr.actions for arr in arrays]),
        context=context,
        hvac_on=np.column_stack([arr.hvac_on for arr in arrays]),
        outcomes=np.stack(
            [np.column_stack([arr.reheat_kwh, arr.columns.get("discomfort_kh", np.zeros(len(ts)))]) for arr in arrays],
            axis=1,
        ),
    )


def zone_credits(
    logs,
    objective="site",
    *,
    control_variate: bool = True,
    include_hvac_off: bool = False,
    zones: Sequence[str] | None = None,
    n_folds: int = 5,
    ridge: float = 0.03,
    others: str = "actions",
) -> Mapping[str, np.ndarray]:
    """The building credit of every zone of ``logs``: zone -> ``[N_z]`` float64, aligned with the rows of
    ``to_arrays(logs, zone, include_hvac_off=include_hvac_off)`` (pass it as ``credit=`` to
    :func:`bsel.ope.compute_rewards` / :func:`bsel.ope.score_policies`).

    The baseline is fitted on the steps in which some zone's air loop ran (an all-off step carries no action
    information), cross-fitted by day (the logged days dealt to ``n_folds`` folds in turn; with 5 folds each fold of
    a fortnight mixes weekdays and weekend days; logs of fewer days than folds: contiguous blocks of steps); see
    :class:`BuildingCredit` for the other parameters.

    ``others`` says what of the other zones the baseline uses besides the context: ``"actions"`` (the default: their
    logged actions, which zone z's action cannot move, so the credit stays unbiased), or ``"outcomes"``: their
    actions and their own outcomes of the step too (each zone's ``reheat_kwh`` and discomfort), which removes the
    comfort spikes and reheat of the rest of the building from zone z's credit. That is unbiased only as far as zone
    z's action does not move the other zones' own reheat and comfort within the step; what zone z moves through
    the shared air loop and plant (fans, air-loop heating and cooling) stays in its credit either way."""
    steps = building_steps(logs, objective)
    wanted = list(steps.zones) if zones is None else list(zones)
    unknown = [z for z in wanted if z not in steps.zones]
    if unknown:
        raise KeyError(f"zone(s) {unknown} not in the logs ({', '.join(steps.zones)})")
    fit_rows = steps.hvac_on.any(axis=1) if not include_hvac_off else np.ones(len(steps.building), bool)
    model = BuildingCredit(control_variate=control_variate, n_folds=n_folds, ridge=ridge)
    day = np.asarray(steps.timestamps, dtype="datetime64[D]")[fit_rows]
    groups = day if len(np.unique(day)) >= n_folds else None  # fewer days than folds: contiguous blocks of steps
    if others not in ("actions", "outcomes"):
        raise ValueError(f"others must be 'actions' or 'outcomes', got {others!r}")
    outcomes = steps.outcomes[fit_rows] if others == "outcomes" else None
    model.fit(steps.building[fit_rows], steps.actions[fit_rows], steps.context[fit_rows], groups, outcomes)
    credit = np.full((len(steps.building), len(steps.zones)), np.nan)
    credit[fit_rows] = model.credit_
    out = {}
    for zone in wanted:
        j = steps.zones.index(zone)
        rows = np.ones(len(credit), bool) if include_hvac_off else steps.hvac_on[:, j]
        out[zone] = credit[rows, j]
    return out
