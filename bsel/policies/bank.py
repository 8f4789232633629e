"""A bank of P zone policies with stacked weights, evaluated together in batched matrix products.

Every method takes observations either shared by all policies, ``[N, 6]``, or per policy, ``[P, N, 6]`` (state
order of :mod:`bsel.spaces`), and returns ``[P, N]`` float32 tensors. With 2000 policies x 1500 states a full
actor pass is a few batched GEMMs (``torch.baddbmm``), well under a second on one core.

Per-policy gradients in one backward pass: :meth:`PolicyBank.parameters_for_grad` turns the stacked actor
weights into leaf tensors that require grad; because policy ``p`` only ever touches slice ``p`` of each
stacked tensor, the gradient of ``loss.sum()`` (a sum of independent per-policy losses) sliced at ``p`` is
exactly the gradient of policy ``p``'s own loss. GN*/SNIP* (METHOD.md 4) use this.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from bsel.policies.network import (
    OBS_CLIP,
    OBS_EPS,
    ZonePolicy,
    gaussian_log_prob,
    normalize_obs,
    pre_action_log_prob,
    rows_mlp,
)
from bsel.spaces import ACTION_LOW, ACTION_SPAN, STATE_DIM, box_action, log_jacobian, to_action, to_pre_action

__all__ = ["ACTOR_KEYS", "CLIPPED_KEY", "CRITIC_KEYS", "STACKED_KEYS", "PolicyBank", "RowActor"]

#: Stacked actor tensors: weights ``[P,64,6], [P,64,64], [P,1,64]`` and biases ``[P,64], [P,64], [P,1]``.
ACTOR_KEYS: tuple[str, ...] = ("actor_w1", "actor_b1", "actor_w2", "actor_b2", "actor_w3", "actor_b3")
#: Stacked critic tensors, same shapes as the actor's.
CRITIC_KEYS: tuple[str, ...] = ("critic_w1", "critic_b1", "critic_w2", "critic_b2", "critic_w3", "critic_b3")
#: Every key of :meth:`PolicyBank.to_state_dict`: also ``log_std [P]``, ``obs_mean [P,6]``, ``obs_var [P,6]``.
STACKED_KEYS: tuple[str, ...] = ACTOR_KEYS + CRITIC_KEYS + ("log_std", "obs_mean", "obs_var")
#: Optional key of a state dict: ``[P]`` float32, 1 for a policy with the ``clip`` action map (:mod:`bsel.spaces`),
#: 0 for ``sigmoid``. Written only when some policy is clipped, so a library of ``sigmoid`` policies reads and
#: digests as before the key existed.
CLIPPED_KEY = "clipped"

# ZonePolicy.state_dict() key for each stacked key (nn.Sequential indices 0, 2, 4 are the Linear layers).
_MODULE_KEY = {
    f"{net}_{kind}{i}": f"{net}.{2 * (i - 1)}.{'weight' if kind == 'w' else 'bias'}"
    for net in ("actor", "critic")
    for kind in ("w", "b")
    for i in (1, 2, 3)
}
#: Rows (policies x states) evaluated per chunk in :meth:`PolicyBank._forward`.
_CHUNK_ROWS = 8_000

_MODULE_KEY.update({"log_std": "log_std", "obs_mean": "obs_mean", "obs_var": "obs_var"})


class PolicyBank:
    """P zone policies held as stacked float32 tensors.

    Parameters
    ----------
    tensors : dict
        One tensor per key of :data:`STACKED_KEYS`, leading dimension P.
    ids : list of str, optional
        One identifier per policy (library ``policy_id``); defaults to ``"0", "1", ...``.
    clipped : bool sequence ``[P]``, optional
        Per policy, whether its action map is ``clip`` (:mod:`bsel.spaces`); defaults to ``tensors[CLIPPED_KEY]``
        when present, else every policy ``sigmoid``.

    Attributes
    ----------
    clipped : bool tensor ``[P]``
    """

    def __init__(self, tensors: dict[str, torch.Tensor], ids: Sequence[str] | None = None, clipped=None):
        missing = [k for k in STACKED_KEYS if k not in tensors]
        if missing:
            raise KeyError(f"PolicyBank tensors lack keys {missing}")
        self.tensors: dict[str, torch.Tensor] = {k: torch.as_tensor(tensors[k]).to(torch.float32) for k in STACKED_KEYS}
        p = self.tensors["log_std"].shape[0]
        if self.tensors["log_std"].dim() == 2:  # tolerate [P, 1]
            self.tensors["log_std"] = self.tensors["log_std"].reshape(p)
        for k, t in self.tensors.items():
            if t.shape[0] != p:
                raise ValueError(f"PolicyBank tensor {k!r} has leading size {t.shape[0]}, expected {p}")
        for k in ("obs_mean", "obs_var"):
            if tuple(self.tensors[k].shape) != (p, STATE_DIM):
                raise ValueError(f"PolicyBank tensor {k!r} has shape {tuple(self.tensors[k].shape)}")
        self.ids: list[str] = [str(i) for i in range(p)] if ids is None else [str(i) for i in ids]
        if len(self.ids) != p:
            raise ValueError(f"{len(self.ids)} ids for {p} policies")
        if clipped is None:
            clipped = tensors.get(CLIPPED_KEY, torch.zeros(p))
        self.clipped: torch.Tensor = torch.as_tensor(np.asarray(clipped, dtype=float) != 0).reshape(-1)
        if self.clipped.shape[0] != p:
            raise ValueError(f"{self.clipped.shape[0]} action-map flags for {p} policies")

    # -- construction ----------------------------------------------------------------------------------------
    @classmethod
    def from_policies(cls, policies: Sequence[ZonePolicy], ids: Sequence[str] | None = None) -> PolicyBank:
        """Stack the weights of ``policies`` (all of the same architecture)."""
        if len(policies) == 0:
            raise ValueError("from_policies needs at least one policy")
        sds = [pol.state_dict() for pol in policies]
        tensors = {k: torch.stack([sd[_MODULE_KEY[k]].detach() for sd in sds]) for k in STACKED_KEYS}
        tensors["log_std"] = tensors["log_std"].reshape(len(policies))
        return cls(tensors, ids, [getattr(pol, "clipped", False) for pol in policies])

    @classmethod
    def from_state_dict(cls, state: dict[str, torch.Tensor], ids: Sequence[str] | None = None) -> PolicyBank:
        """Inverse of :meth:`to_state_dict`."""
        return cls(dict(state), ids)

    @classmethod
    def concat(cls, banks: Sequence[PolicyBank]) -> PolicyBank:
        """Concatenate banks along the policy axis."""
        tensors = {k: torch.cat([b.tensors[k].detach() for b in banks]) for k in STACKED_KEYS}
        return cls(tensors, [i for b in banks for i in b.ids], torch.cat([b.clipped for b in banks]))

    @property
    def any_clipped(self) -> bool:
        """Whether some policy has the ``clip`` action map."""
        return bool(self.clipped.any())

    def to_state_dict(self) -> dict[str, torch.Tensor]:
        """Stacked tensors keyed by :data:`STACKED_KEYS`, and :data:`CLIPPED_KEY` when some policy is clipped
        (detached, contiguous; safetensors-ready)."""
        state = {k: self.tensors[k].detach().contiguous() for k in STACKED_KEYS}
        if self.any_clipped:
            state[CLIPPED_KEY] = self.clipped.to(torch.float32).contiguous()
        return state

    def policy(self, i: int) -> ZonePolicy:
        """Policy ``i`` as a stand-alone :class:`ZonePolicy`."""
        hidden = self.tensors["actor_w1"].shape[1]
        pol = ZonePolicy(hidden=hidden, clipped=bool(self.clipped[i]))
        sd = {_MODULE_KEY[k]: self.tensors[k][i].detach().clone() for k in STACKED_KEYS}
        sd["log_std"] = sd["log_std"].reshape(1)
        pol.load_state_dict(sd)
        return pol

    def subset(self, idx) -> PolicyBank:
        """A new bank with the policies at ``idx`` (int sequence, boolean mask or slice), copied."""
        if isinstance(idx, slice):
            sel = torch.arange(len(self))[idx]
        else:
            arr = np.asarray(idx)
            if arr.dtype == bool:
                arr = np.flatnonzero(arr)
            sel = torch.as_tensor(arr.astype(np.int64).reshape(-1))
        tensors = {k: self.tensors[k].detach().index_select(0, sel) for k in STACKED_KEYS}
        return PolicyBank(tensors, [self.ids[int(i)] for i in sel], self.clipped.index_select(0, sel))

    def block(self, lo: int, hi: int) -> PolicyBank:
        """The policies ``lo:hi`` as a bank of views into this one's tensors (no copy; for reading)."""
        lo, hi, _ = slice(lo, hi).indices(len(self))
        return PolicyBank({k: t[lo:hi] for k, t in self.tensors.items()}, self.ids[lo:hi], self.clipped[lo:hi])

    def clone(self) -> PolicyBank:
        """A deep copy (e.g. before :meth:`parameters_for_grad` on a shared, cached bank)."""
        return PolicyBank(
            {k: t.detach().clone() for k, t in self.tensors.items()}, list(self.ids), self.clipped.clone()
        )

    def __len__(self) -> int:
        return int(self.tensors["log_std"].shape[0])

    def __repr__(self) -> str:
        return f"PolicyBank(n_policies={len(self)}, hidden={self.tensors['actor_w1'].shape[1]})"

    # -- gradients -------------------------------------------------------------------------------------------
    def parameters_for_grad(self, include_biases: bool = False) -> list[torch.Tensor]:
        """Make the stacked actor weights leaf tensors that require grad and return them.

        Returns ``[W1 [P,64,6], W2 [P,64,64], W3 [P,1,64]]`` (then the biases if ``include_biases``).
        Subsequent calls of :meth:`mean_pre_action` / :meth:`log_prob` build a graph to them; after
        ``loss.sum().backward()``, ``W.grad[p]`` is policy ``p``'s gradient. The tensors share storage with
        the previous ones (no copy) but are new objects, so earlier ``.grad`` are untouched. This changes the
        bank in place: call it on a :meth:`subset` or :meth:`clone` of a shared bank. :meth:`detach_` undoes
        it.
        """
        keys = ["actor_w1", "actor_w2", "actor_w3"]
        if include_biases:
            keys += ["actor_b1", "actor_b2", "actor_b3"]
        out = []
        for k in keys:
            self.tensors[k] = self.tensors[k].detach().requires_grad_(True)
            out.append(self.tensors[k])
        return out

    def detach_(self) -> PolicyBank:
        """Drop ``requires_grad`` from every tensor (in place); returns self."""
        self.tensors = {k: t.detach() for k, t in self.tensors.items()}
        return self

    # -- evaluation ------------------------------------------------------------------------------------------
    def _obs(self, obs) -> torch.Tensor:
        obs = torch.as_tensor(obs, dtype=torch.float32)
        if obs.dim() == 2:
            if obs.shape[1] != STATE_DIM:
                raise ValueError(f"obs must be [N, {STATE_DIM}] or [P, N, {STATE_DIM}], got {tuple(obs.shape)}")
            return obs.unsqueeze(0)
        if obs.dim() == 3 and obs.shape[0] == len(self) and obs.shape[2] == STATE_DIM:
            return obs
        raise ValueError(f"obs must be [N, {STATE_DIM}] or [{len(self)}, N, {STATE_DIM}], got {tuple(obs.shape)}")

    def normalize(self, obs) -> torch.Tensor:
        """Normalised observations ``[P, N, 6]`` (each policy's own statistics, clipped to +-10)."""
        t = self.tensors
        return normalize_obs(self._obs(obs), t["obs_mean"].unsqueeze(1), t["obs_var"].unsqueeze(1))

    def _forward(self, net: str, obs) -> torch.Tensor:
        """``[P, N]`` output of the actor or critic.

        Evaluated in chunks of policies so that the hidden activations stay cache-sized, in the layout
        ``[chunk, 64, N]`` (``W @ h``, no transposes). For observations shared by all policies, where no
        observation of the chunk is clipped by a policy's normaliser (checked exactly from the column minima
        and maxima), the normalisation is folded into the first layer (``W1 diag(1/s)`` and ``b1 - W1
        diag(1/s) m``) so that layer is one large GEMM instead of a batch of ``K = 6`` products; otherwise the
        normalised, clipped observations are used. Both give the same function up to float rounding.
        """
        obs = self._obs(obs)
        t = self.tensors
        p, n = len(self), obs.shape[1]
        shared = obs.shape[0] == 1
        chunk = max(1, _CHUNK_ROWS // max(n, 1))
        inplace = not torch.is_grad_enabled()
        if shared:
            o = obs[0]
            o_t = o.t()
            o_min, o_max = o.min(0).values, o.max(0).values
        outs = []
        for lo in range(0, p, chunk):
            hi = min(p, lo + chunk)
            m, var = t["obs_mean"][lo:hi], t["obs_var"][lo:hi]
            s = torch.sqrt(var + OBS_EPS)
            w1, b1 = t[f"{net}_w1"][lo:hi], t[f"{net}_b1"][lo:hi]
            c, hdim = w1.shape[0], w1.shape[1]
            fold = False
            if shared and n > 0:
                with torch.no_grad():
                    fold = bool(((o_max - m) / s <= OBS_CLIP).all() and ((o_min - m) / s >= -OBS_CLIP).all())
            if fold:
                w1f = w1 / s.unsqueeze(1)
                b1f = b1 - torch.bmm(w1f, m.unsqueeze(2)).squeeze(2)
                h = torch.addmm(b1f.reshape(-1, 1), w1f.reshape(c * hdim, STATE_DIM), o_t).view(c, hdim, n)
            else:
                x = normalize_obs(obs if shared else obs[lo:hi], m.unsqueeze(1), var.unsqueeze(1))
                h = torch.baddbmm(b1.unsqueeze(2), w1, x.transpose(1, 2))
            h = h.tanh_() if inplace else h.tanh()
            h = torch.baddbmm(t[f"{net}_b2"][lo:hi].unsqueeze(2), t[f"{net}_w2"][lo:hi], h)
            h = h.tanh_() if inplace else h.tanh()
            out = torch.baddbmm(t[f"{net}_b3"][lo:hi].unsqueeze(2), t[f"{net}_w3"][lo:hi], h)
            outs.append(out.squeeze(1))
        if not outs:
            return torch.zeros(0, n)
        return outs[0] if len(outs) == 1 else torch.cat(outs)

    def mean_pre_action(self, obs) -> torch.Tensor:
        """Mean of each policy's pre-squash Gaussian, ``[P, N]``."""
        return self._forward("actor", obs)

    def row_actor(self) -> RowActor:
        """The deterministic actors as NumPy arrays, evaluated one observation per policy (:class:`RowActor`)."""
        arrays = {k: self.tensors[k].detach().double().numpy() for k in (*ACTOR_KEYS, "obs_mean", "obs_var")}
        return RowActor(**arrays, clipped=self.clipped.numpy().copy())

    def _flags(self) -> torch.Tensor | bool:
        """The action-map flags shaped to broadcast against ``[P, N]`` (a plain False when none is clipped); with
        one map for every policy :mod:`bsel.spaces` applies it without broadcasting."""
        return self.clipped.unsqueeze(1) if self.any_clipped else False

    def to_action(self, x) -> torch.Tensor:
        """Actions ``[P, N]`` of pre-actions ``x`` ``[P, N]``, each policy by its own action map."""
        return to_action(torch.as_tensor(x), self._flags())

    def pre_action(self, actions) -> torch.Tensor:
        """Pre-actions of actions in [0.1, 1] for each policy's action map: ``[N]`` for actions ``[N]`` when every
        policy has the same map, else ``[P, N]``."""
        return to_pre_action(torch.as_tensor(actions, dtype=torch.float32), self._flags())

    def log_jacobian(self, x) -> torch.Tensor:
        """``log |da/dx|`` at pre-actions ``x`` (``[N]`` or ``[P, N]``) of each policy's map, broadcast to ``[P, N]``
        when the maps differ (``[N]`` otherwise)."""
        return log_jacobian(torch.as_tensor(x), self._flags())

    def deterministic_action(self, obs) -> torch.Tensor:
        """``to_action(mean)``: each policy's deterministic action in [0.1, 1], ``[P, N]``."""
        return self.to_action(self.mean_pre_action(obs))

    @property
    def log_std(self) -> torch.Tensor:
        """``[P]`` log standard deviations of the pre-squash Gaussians."""
        return self.tensors["log_std"]

    @property
    def std(self) -> torch.Tensor:
        """``[P]`` standard deviations of the pre-squash Gaussians (the trained ones, not a guess)."""
        return torch.exp(self.tensors["log_std"])

    def log_prob(self, obs, actions) -> torch.Tensor:
        """Log density ``[P, N]`` of actions in [0.1, 1] under each policy, squashing Jacobian included.

        Parameters
        ----------
        obs : ``[N, 6]`` or ``[P, N, 6]``
        actions : ``[N]`` (the same actions for every policy, e.g. logged ones) or ``[P, N]``.
        """
        x = self.pre_action(actions)
        mu = self.mean_pre_action(obs)
        return gaussian_log_prob(x, mu, self.tensors["log_std"].unsqueeze(1)) - self.log_jacobian(x)

    def log_prob_pre_action(self, obs, x) -> torch.Tensor:
        """Log-probability ``[P, N]`` of the actions that pre-actions ``x`` (``[N]`` or ``[P, N]``) give, in
        pre-action space (no Jacobian): the Gaussian density, and for a ``clip`` policy the mass beyond a bound for
        a sample at or past it (:func:`~bsel.policies.network.pre_action_log_prob`)."""
        x = torch.as_tensor(x, dtype=torch.float32)
        return pre_action_log_prob(x, self.mean_pre_action(obs), self.tensors["log_std"].unsqueeze(1), self._flags())

    def value(self, obs) -> torch.Tensor:
        """Each policy's critic value ``[P, N]`` (units of its training reward)."""
        return self._forward("critic", obs)


class RowActor:
    """Deterministic actions of P policies, policy ``p`` at its own observation ``obs[p]``, in NumPy float64.

    The control loop's form: a validation or ground-truth run asks for 15 actions per zone timestep, where the
    batched torch pass (:meth:`PolicyBank.deterministic_action`) costs more in per-call overhead than in
    arithmetic. The same function as the torch pass (normalise and clip with each policy's statistics, two
    tanh layers of 64, the linear head, each policy's action map), equal to it up to float32 rounding.

    Parameters: the stacked actor arrays of :data:`ACTOR_KEYS` (``w1 [P,64,6]``, ``b1 [P,64]``, ``w2 [P,64,64]``,
    ``b2 [P,64]``, ``w3 [P,1,64]``, ``b3 [P,1]``), ``obs_mean``, ``obs_var`` ``[P,6]`` and ``clipped`` ``[P]``
    bool (the ``clip`` action map; default none).
    """

    def __init__(self, actor_w1, actor_b1, actor_w2, actor_b2, actor_w3, actor_b3, obs_mean, obs_var, clipped=None):
        # the layout of rows_mlp: weights [P, in, out], biases [P, 1, out]
        self._layers = tuple(
            np.ascontiguousarray(a.transpose(0, 2, 1) if a.ndim == 3 else a[:, None, :])
            for a in (actor_w1, actor_b1, actor_w2, actor_b2, actor_w3, actor_b3)
        )
        self.mean, self.scale = obs_mean, np.sqrt(obs_var + OBS_EPS)
        flags = np.zeros(len(obs_mean), bool) if clipped is None else np.asarray(clipped, bool)
        self.clipped = flags if flags.any() else None

    def __len__(self) -> int:
        return len(self.mean)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``[P]`` in [0.1, 1] (fraction of the maximum flow) for observations ``[P, 6]``."""
        x = np.clip((np.asarray(obs, dtype=float) - self.mean) / self.scale, -OBS_CLIP, OBS_CLIP)
        pre = rows_mlp(x, *self._layers)
        action = ACTION_LOW + ACTION_SPAN * 0.5 * (1.0 + np.tanh(0.5 * pre))  # sigmoid without overflow
        if self.clipped is not None:
            action = np.where(self.clipped, box_action(pre), action)
        return action
