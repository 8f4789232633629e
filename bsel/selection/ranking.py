"""Every library policy scored and ranked in every (or each given) zone with one OPE method or several: ``bsel
rank`` and the app's Rankings page. Unlike the two-step selection (:mod:`bsel.selection.two_step`), nothing is
clustered: the whole library is scored by each method.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from bsel.logs.loader import LogTable, ZoneArrays
from bsel.ope import canonical_method, ranks, score_methods
from bsel.policies.bank import PolicyBank
from bsel.policies.library import PolicyLibrary
from bsel.selection.config import SelectionConfig
from bsel.selection.scoring import RANKED_DIAGNOSTICS, Progress, Scored, Scorer, score_subset, zone_data, zone_list

__all__ = ["rank_all"]


def _score_all(
    scorer: Scorer | None,
    methods: list[str],
    bank: PolicyBank,
    data: ZoneArrays,
    config: SelectionConfig,
    options: Mapping[str, Mapping[str, Any]],
) -> dict[str, Scored]:
    """Every method of ``methods`` on the whole bank. With the default scorer, the methods that take the same
    options are scored together (:func:`bsel.ope.score_methods`: one behaviour model, actor and gradient pass and
    bootstrap for all of them), which gives exactly the scores of scoring each alone."""
    all_idx = np.arange(len(bank))
    if scorer is not None:
        return {m: score_subset(scorer, m, bank, all_idx, data, config, options[m]) for m in methods}
    groups: dict[str, list[str]] = {}
    for m in methods:
        groups.setdefault(json.dumps(dict(options[m]), sort_keys=True, default=str), []).append(m)
    out: dict[str, Scored] = {}
    for group in groups.values():
        results = score_methods(
            group,
            bank,
            data,
            reward=config.reward,
            random_state=config.seed,
            n_bootstrap=config.n_bootstrap,
            **dict(options[group[0]]),
        )
        for m in group:
            out[m] = Scored.from_result(results[m], all_idx, m)
    return out


def rank_all(
    library: PolicyLibrary,
    logs: LogTable,
    method: str | Sequence[str],
    config: SelectionConfig | None = None,
    zones: str | Iterable[str] | None = None,
    *,
    options: Mapping[str, Any] | None = None,
    scorer: Scorer | None = None,
    progress: Progress | None = None,
) -> pd.DataFrame:
    """Score and rank every library policy in every (or each given) zone with one method or several (``bsel rank``,
    the app's Rankings page).

    Parameters
    ----------
    library, logs, zones, progress : as in :func:`select`.
    method : an OPE method name or alias (:func:`bsel.ope.canonical_method`; the ``method`` column holds the
        canonical name), or a sequence of them; several methods share the estimators' work on each zone and give
        the same rows as one call per method.
    config : reward, seed, bootstrap, HVAC-off filter and estimator options are taken from it.
    options : keyword options for the estimator(s); default: :meth:`SelectionConfig.method_options` of each method
        (``bandwidth`` for ``gk``, plus ``config.step3_options`` if it is the step-3 method and
        ``config.step5_options`` if it is the step-5 method).
    scorer : OPE scorer with the signature of :func:`bsel.ope.score_policies` (default: the estimators of
        :mod:`bsel.ope`).

    Returns
    -------
    DataFrame
        One row per (zone, method, policy), zones in order, then methods in the given order, and policies best
        first: ``zone, policy_index, policy_id, score, rank`` (1 = best, unique: NaN scores last, tied scores in
        library order, :func:`bsel.ope.rank_order`), ``rows_used, ess, coverage, ci_low, ci_high``,
        ``rows_excluded_hvac_off``, ``method, reward``, and the policy's ``source_zone, variant,
        diversity_weight`` from the manifest.
    """
    config = SelectionConfig() if config is None else config
    methods = list(dict.fromkeys(canonical_method(m) for m in ([method] if isinstance(method, str) else method)))
    if not methods:
        raise ValueError("no OPE method given")
    opts = {m: config.method_options(m) if options is None else dict(options) for m in methods}
    wanted = zone_list(logs, zones)
    bank = library.bank
    all_idx = np.arange(len(bank))
    man = library.manifest
    frames = []
    for i, zone in enumerate(wanted):
        if progress is not None:
            progress(i, len(wanted), f"zone {zone}")
        data = zone_data(logs, zone, config.include_hvac_off)
        by_method = _score_all(scorer, methods, bank, data, config, opts)
        for m in methods:
            s = by_method[m]
            df = pd.DataFrame(
                {
                    "zone": zone,
                    "policy_index": all_idx,
                    "policy_id": bank.ids,
                    "score": s.scores,
                    "rank": ranks(s.scores),
                }
            )
            for col in RANKED_DIAGNOSTICS:
                df[col] = s.diagnostics[col].to_numpy()
            df["rows_excluded_hvac_off"] = int(data.n_excluded)
            df["method"] = m
            df["reward"] = config.reward
            for src, dst in (("zone", "source_zone"), ("variant", "variant"), ("diversity_weight", "diversity_weight")):
                df[dst] = man[src].to_numpy() if src in man.columns else None
            frames.append(df.sort_values("rank", kind="stable"))
    if progress is not None:
        progress(len(wanted), len(wanted), "done")
    columns = ["zone", "policy_index", "policy_id", "score", "rank", *RANKED_DIAGNOSTICS]
    columns += ["rows_excluded_hvac_off", "method", "reward", "source_zone", "variant", "diversity_weight"]
    if not frames:
        return pd.DataFrame(columns=columns)
    return pd.concat(frames, ignore_index=True)[columns]
