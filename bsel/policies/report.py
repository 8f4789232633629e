"""``bsel library report``: ``policy_library/REPORT.md`` with plots, computed from the shipped library.

It shows (issue 3): that the learning curves flatten; that the ``w = 0`` policies use less HVAC electricity than
the default controller on the source building in January (with gas and discomfort beside it, since a lower minimum
flow trades electric reheat against AHU gas heating); and that the spread of policy behaviour (deterministic
actions at the clustering states) grows with the diversity weight w.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from bsel.markdown import markdown_table
from bsel.objective import get_objective
from bsel.policies.library import DEFAULT_LIBRARY_DIR, LibraryError, PolicyLibrary
from bsel.spaces import action_map_name


def behaviour_spread(library: PolicyLibrary, n_states: int = 200, seed: int = 0) -> pd.DataFrame:
    """Per (zone, w): the spread of deterministic actions at ``n_states`` pooled visited states.

    Columns: ``zone, diversity_weight, n_policies, spread`` (mean over states of the standard deviation of the
    action across that zone's policies with that w) and ``distance_to_w0`` (mean |a - a_ref| to the w = 0
    policy of the same zone, variant and seed).
    """
    import torch

    states = torch.as_tensor(library.pooled_states(n_states, seed=seed), dtype=torch.float32)
    with torch.no_grad():
        actions = library.bank.deterministic_action(states).numpy()  # [P, n]
    m = library.manifest.reset_index(drop=True)
    ref_index = {(r.zone, r.variant, r.seed): i for i, r in m.iterrows() if float(r.diversity_weight) == 0.0}
    rows = []
    for (zone, w), group in m.groupby(["zone", "diversity_weight"]):
        idx = group.index.to_numpy()
        spread = float(actions[idx].std(axis=0).mean()) if len(idx) > 1 else float("nan")
        dists = [
            np.abs(actions[i] - actions[ref_index[(zone, m.loc[i, "variant"], m.loc[i, "seed"])]]).mean()
            for i in idx
            if (zone, m.loc[i, "variant"], m.loc[i, "seed"]) in ref_index
        ]
        rows.append(
            {
                "zone": zone,
                "diversity_weight": float(w),
                "n_policies": len(idx),
                "spread": spread,
                "distance_to_w0": float(np.mean(dists)) if dists else float("nan"),
            }
        )
    return pd.DataFrame(rows)


#: Why each training setting has its value: one sentence per setting of ``library.json``'s ``config.train`` and
#: ``config.ppo`` that :func:`training_settings` shows, with the figures of the trials it quotes (docs/TRAINING.md:
#: its one-week diagnostic, its fixed-fraction sweep on A and its single-zone check against stable-baselines3).
#: Measured figures are data, so they live in this file beside the libraries, not in the code.
SETTINGS_FILE = DEFAULT_LIBRARY_DIR / "training_settings.json"
#: The ``format`` of :data:`SETTINGS_FILE`.
SETTINGS_FORMAT = "bsel-training-settings/1"


def setting_reasons(path: str | Path = SETTINGS_FILE) -> dict[str, str]:
    """The reasons of :data:`SETTINGS_FILE` (or of ``path``): setting (comma-separated for settings shown
    together) -> why it has its value. ``LibraryError`` naming the file and the field when it is not a
    ``bsel-training-settings/1`` object with a ``reasons`` mapping of text."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise LibraryError(f"{path}: not a readable training-settings file ({exc})") from exc
    if not isinstance(data, dict) or data.get("format") != SETTINGS_FORMAT:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise LibraryError(f"{path}: field 'format' must be {SETTINGS_FORMAT!r}, got {found!r}")
    reasons = data.get("reasons")
    if not isinstance(reasons, dict) or not reasons or not all(isinstance(v, str) for v in reasons.values()):
        raise LibraryError(f"{path}: field 'reasons' must map each setting to a sentence (text)")
    return dict(reasons)


def training_settings(
    info: dict, objectives: tuple[str, ...] = (), reasons: dict[str, str] | None = None
) -> pd.DataFrame:
    """The training settings of a library (``library.json`` as a dict), one row per setting of ``reasons``
    (default :func:`setting_reasons`): ``setting``, ``values`` (the distinct values over the runs, ``not
    recorded`` for runs from before the setting existed) and ``why``. ``objectives``
    (:attr:`PolicyLibrary.objectives`) stands in for runs that did not record theirs."""
    runs = list((info.get("runs") or {}).values())
    rows = []
    for key, why in (setting_reasons() if reasons is None else reasons).items():
        values = []
        for run in runs:
            cfg = run.get("config") or {}
            merged = {**(cfg.get("ppo") or {}), **(cfg.get("train") or {})}
            parts = [merged.get(k.strip(), "not recorded") for k in key.split(",")]
            text = " / ".join(_setting_text(v) for v in parts)
            if text not in values:
                values.append(text)
        if key == "objective" and values == ["not recorded"] and objectives:
            values = [f"{', '.join(objectives)} (from the manifest; the runs' config predates the setting)"]
        if key == "action_map" and values == ["not recorded"]:
            values = ["sigmoid (the only map when the runs were trained)"]
        rows.append({"setting": key, "values": "; ".join(values) if values else "not recorded", "why": why})
    return pd.DataFrame(rows)


def _action_maps(library: PolicyLibrary) -> str:
    """The action maps of a library's policies, with counts when they differ (``clip``, ``sigmoid``)."""
    clipped = library.bank.clipped.numpy()
    names = {action_map_name(bool(f)): int((clipped == f).sum()) for f in np.unique(clipped)}
    return next(iter(names)) if len(names) == 1 else ", ".join(f"{k} ({v} policies)" for k, v in names.items())


def _setting_text(value) -> str:
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_setting_text(v) for v in value) + "]" if value else "[]"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def mean_actions(library: PolicyLibrary) -> np.ndarray:
    """``[P]``: each policy's mean deterministic action over its own visited states (fraction of the maximum
    flow)."""
    import torch

    means = np.empty(len(library))
    with torch.no_grad():
        for i in range(len(library)):
            states = torch.as_tensor(library.visited_states(i), dtype=torch.float32)
            means[i] = float(library.bank.subset([i]).deterministic_action(states).mean())
    return means


def action_range(
    library: PolicyLibrary, starts: pd.Series | None = None, means: np.ndarray | None = None
) -> pd.DataFrame:
    """Per diversity weight: the distribution over policies of each policy's mean deterministic action over its
    own visited states (fraction of the maximum flow).

    Columns: ``diversity_weight, n_policies, min, p10, median, p90, max`` (of the per-policy means) and
    ``share_at_least_0.3`` / ``share_at_least_0.5`` (share of policies whose mean action reaches that fraction).
    With ``starts`` (run id -> initial mean action) there is a row per weight and initial action. ``means``:
    :func:`mean_actions` when the caller has them already.
    """
    means = mean_actions(library) if means is None else means
    m = library.manifest.reset_index(drop=True).assign(mean_action=means)
    keys = ["diversity_weight"]
    if starts is not None:
        m["init_action"] = m["run_id"].map(starts)
        keys.append("init_action")
    rows = []
    for key, g in m.groupby(keys):
        a = g["mean_action"].to_numpy()
        rows.append(
            {
                **{k: float(v) for k, v in zip(keys, key, strict=True)},
                "n_policies": len(a),
                "min": float(a.min()),
                "p10": float(np.quantile(a, 0.1)),
                "median": float(np.median(a)),
                "p90": float(np.quantile(a, 0.9)),
                "max": float(a.max()),
                "share_at_least_0.3": float((a >= 0.3).mean()),
                "share_at_least_0.5": float((a >= 0.5).mean()),
            }
        )
    return pd.DataFrame(rows)


def learning_curves(library_dir: Path) -> pd.DataFrame:
    """All runs' per-episode returns (``run_id, episode, zone, return``) from ``curves/*.csv``."""
    files = sorted((library_dir / "curves").glob("*.csv"))
    if not files:
        return pd.DataFrame(columns=["run_id", "episode", "zone", "return"])
    return pd.concat([pd.read_csv(f) for f in files], ignore_index=True)


def _run_table(manifest: pd.DataFrame, info: dict | None = None) -> pd.DataFrame:
    """One row per run: its grid point, initial action (from ``library.json``) and evaluation on the source."""
    cols = [
        "source_hvac_kwh",
        "default_hvac_kwh",
        "source_total_kwh",
        "default_total_kwh",
        "source_gas_kwh",
        "default_gas_kwh",
        "source_mean_discomfort_kh",
        "default_mean_discomfort_kh",
    ]
    cols = [c for c in cols if c in manifest.columns]
    runs = manifest.groupby(["run_id", "variant", "diversity_weight", "seed"], as_index=False)[cols].first()
    starts = {
        run_id: (record.get("config", {}).get("run", {}).get("init_action"))
        or record.get("config", {}).get("train", {}).get("init_action")
        for run_id, record in (info or {}).get("runs", {}).items()
    }
    runs.insert(4, "init_action", [starts.get(r, np.nan) for r in runs["run_id"]])
    if "source_hvac_kwh" in runs:
        runs["hvac_change_pct"] = 100 * (runs["source_hvac_kwh"] / runs["default_hvac_kwh"] - 1)
    if "source_total_kwh" in runs:
        runs["total_change_pct"] = 100 * (runs["source_total_kwh"] / runs["default_total_kwh"] - 1)
    return runs.sort_values(["diversity_weight", "variant", "seed"])


def _exact_starts(table: pd.DataFrame) -> pd.DataFrame:
    """The table with its ``init_action`` written in full (0.101, not 0.1 as a one-decimal format would)."""
    return table.assign(init_action=table["init_action"].map(lambda a: "" if pd.isna(a) else f"{a:g}"))


#: The simple references of the source building, as ``bsel baseline ... --json`` writes them (its last line),
#: read by the report when the library folder holds it.
BASELINE_FILE = "baseline.json"
#: The learner check against stable-baselines3 (``bsel experiments ppo-check --table``), shown when present.
PPO_CHECK_FILE = "ppo_check.csv"


def against_references(runs: pd.DataFrame, baseline) -> pd.DataFrame:
    """Each ``w = 0`` run against the default controller and the best fixed fraction of ``baseline`` (a
    :class:`~bsel.validation.baseline.BaselineReport`).

    The baseline simulates the source building as it is, so only runs of the variant ``base`` (the same model)
    are held against its best fixed fraction; a variant changes the model (blinds, no lunch dip), so its runs are
    compared with their own default only (``vs_best_fixed_kwh``, ``vs_best_fixed_pct`` and ``meets_best_fixed``
    left blank). Site energy in kWh (``vs_best_fixed_kwh``: above (+) or below (-) the best fixed fraction);
    ``meets_best_fixed``: at or below the best fixed fraction's energy with discomfort (mean K*h
    per zone) at or below the default's.
    """
    if baseline.best is None:
        best_energy, best_fraction = baseline.default["objective_energy"], None
    else:
        best_fraction = baseline.best
        best_energy = baseline.fixed[best_fraction]["objective_energy"]
    w0 = runs[runs["diversity_weight"] == 0]
    same_model = (w0["variant"] == "base").to_numpy()
    out = pd.DataFrame(
        {
            "run_id": w0["run_id"].to_numpy(),
            "variant": w0["variant"].to_numpy(),
            "init_action": w0["init_action"].to_numpy(),
            "total_kwh": w0["source_total_kwh"].to_numpy(),
            "vs_own_default_pct": (100 * (w0["source_total_kwh"] / w0["default_total_kwh"] - 1)).to_numpy(),
            "vs_best_fixed_kwh": np.where(same_model, w0["source_total_kwh"] - best_energy, np.nan),
            "vs_best_fixed_pct": np.where(same_model, 100 * (w0["source_total_kwh"] / best_energy - 1), np.nan),
            "discomfort_kh": w0["source_mean_discomfort_kh"].to_numpy(),
            "default_discomfort_kh": w0["default_mean_discomfort_kh"].to_numpy(),
        }
    )
    meets = (out["total_kwh"] <= best_energy) & (out["discomfort_kh"] <= out["default_discomfort_kh"])
    out["meets_best_fixed"] = pd.Series(np.where(same_model, meets, None), dtype=object)
    out.attrs.update(best_fraction=best_fraction, best_energy=best_energy)
    return out


def _grows(values: pd.Series) -> str:
    """``"yes"`` if the values (ordered by w) increase at every step, else ``"no"`` and where they do not."""
    v = values.to_numpy()
    drops = [f"{values.index[i]:g} -> {values.index[i + 1]:g}" for i in range(len(v) - 1) if not v[i + 1] > v[i]]
    return "yes" if not drops else "no (not between w = " + ", ".join(drops) + ")"


def write_report(
    library_dir: str | Path = "policy_library",
    n_states: int = 200,
    *,
    baseline=None,
    reasons: dict[str, str] | None = None,
) -> Path:
    """Write ``REPORT.md`` and its PNG plots into ``library_dir``; returns the report path.

    ``baseline``: the source building's simple references (a :class:`~bsel.validation.baseline.BaselineReport`,
    which ``bsel library report`` reads from the folder's :data:`BASELINE_FILE`), each ``w = 0`` run is held
    against them; ``reasons``: why each training setting has its value (default :func:`setting_reasons`).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    library_dir = Path(library_dir)
    library = PolicyLibrary.load(library_dir)
    manifest = library.manifest
    info = json.loads((library_dir / "library.json").read_text())
    curves = learning_curves(library_dir)
    runs = _run_table(manifest, info)
    objectives = library.objectives
    spread = behaviour_spread(library, n_states=n_states)
    means = mean_actions(library)

    # 1. learning curves: mean over zones of the episode return, one line per run, coloured by w
    fig, ax = plt.subplots(figsize=(7, 4))
    weights = sorted(manifest["diversity_weight"].unique())
    colours = dict(zip(weights, plt.cm.viridis(np.linspace(0, 0.9, len(weights))), strict=True))
    flatten_rows = []
    for run_id, g in curves.groupby("run_id"):
        mean = g.groupby("episode")["return"].mean()
        w = float(manifest.loc[manifest["run_id"] == run_id, "diversity_weight"].iloc[0])
        ax.plot(mean.index, mean.values, color=colours[w], alpha=0.7, lw=1)
        if len(mean) >= 10:
            k = max(2, len(mean) // 5)
            first, last = mean.iloc[:k].mean(), mean.iloc[-k:].mean()
            early = mean.iloc[k : 2 * k].mean() - first
            late = mean.iloc[-k:].mean() - mean.iloc[-2 * k : -k].mean()
            flatten_rows.append(
                {"run_id": run_id, "w": w, "first": first, "last": last, "gain_early": early, "gain_late": late}
            )
    for w in weights:
        ax.plot([], [], color=colours[w], label=f"w = {w:g}")
    ax.set_xlabel("episode (January month)")
    ax.set_ylabel(f"mean zone return ({', '.join(get_objective(o).describe() for o in objectives)})"[:70])
    ax.set_title("Learning curves on building A")
    ax.legend()
    fig.tight_layout()
    fig.savefig(library_dir / "learning_curves.png", dpi=110)
    plt.close(fig)

    # 2. spread of behaviour against w
    fig, ax = plt.subplots(figsize=(6, 4))
    by_w = spread.groupby("diversity_weight")[["spread", "distance_to_w0"]].mean()
    policy_std = pd.Series(np.exp(library.bank.tensors["log_std"].numpy()), index=manifest.index)
    by_w["policy_std"] = policy_std.groupby(manifest["diversity_weight"]).mean()
    ax.plot(range(len(by_w)), by_w["spread"], "o-", label="std of actions across policies")
    ax.plot(range(len(by_w)), by_w["distance_to_w0"], "s-", label="mean |a - a(w=0)|")
    ax.set_xticks(range(len(by_w)), [f"{w:g}" for w in by_w.index])
    ax.set_xlabel("diversity weight w")
    ax.set_ylabel("action (minimum flow fraction)")
    ax.set_title(f"Policy behaviour at {n_states} clustering states")
    ax.legend()
    fig.tight_layout()
    fig.savefig(library_dir / "behaviour_spread.png", dpi=110)
    plt.close(fig)

    flatten = pd.DataFrame(flatten_rows)
    if len(flatten):
        flatten["flattened"] = flatten["gain_late"].abs() < 0.5 * flatten["gain_early"].abs()
        # for curves that first fall (w > 0): the last fifth's gain as a share of the whole gain, first to last fifth
        total = (flatten["last"] - flatten["first"]).where(lambda t: t.abs() > 1e-9)
        flatten["late_share"] = flatten["gain_late"] / total
    w0 = runs[runs["diversity_weight"] == 0]
    lines = [
        "# Policy library report",
        "",
        "Generated by `bsel library report` from the files in this folder; do not edit by hand.",
        "",
        f"- policies: {len(manifest)} ({manifest['zone'].nunique()} zones x {manifest['variant'].nunique()} variants"
        f" x {len(weights)} weights x {manifest['seed'].nunique()} seeds)",
        f"- trained for: {', '.join(objectives)}",
        f"- action map: {_action_maps(library)} (docs/METHOD.md section 1)",
        f"- training commands: {sorted({r.get('command', '?') for r in info.get('runs', {}).values()})}",
        f"- code versions: {sorted({str(r.get('git_commit', '?')) for r in info.get('runs', {}).values()})}",
        "",
        "## Learning curves",
        "",
        "![learning curves](learning_curves.png)",
        "",
    ]
    if len(flatten):
        lines += [
            "Mean zone return gained per fifth of training, early (second fifth vs first) and late (last vs the one "
            "before): a curve that flattens gains much less late than early.",
            "",
            f"- runs: {len(flatten)}; mean early gain {flatten['gain_early'].mean():.1f} kWh, mean late gain "
            f"{flatten['gain_late'].mean():.1f} kWh; runs whose late gain is below half the early gain: "
            f"{int(flatten['flattened'].sum())} of {len(flatten)}",
            "",
            "Per diversity weight (for w > 0 the episode return is not the whole objective: the diversity term first "
            "pushes the policy away from the w = 0 one, which costs return, and PPO then recovers part of it, so "
            "the early gain can be negative; `late_share_of_total_gain` = last fifth's gain / (last fifth - first "
            "fifth) measures flattening for such curves too):",
            "",
            markdown_table(
                flatten.groupby("w")
                .agg(
                    runs=("run_id", "size"),
                    first_fifth_return=("first", "mean"),
                    last_fifth_return=("last", "mean"),
                    gain_early=("gain_early", "mean"),
                    gain_late=("gain_late", "mean"),
                    flattened=("flattened", "sum"),
                    late_share_of_total_gain=("late_share", "mean"),
                )
                .reset_index(),
                ".1f",
            ),
            "",
        ]
    lines += [
        "## Energy of the w = 0 policies on building A, January (deterministic actions, all zones)",
        "",
        "HVAC electricity and gas from EnergyPlus's meters; discomfort = mean over zones of occupied K*h outside the "
        "setpoints. The default controller runs on the same patched model.",
        "",
        markdown_table(_exact_starts(w0), ".1f") if len(w0) else "(no w = 0 runs yet)",
        "",
    ]
    if len(w0):
        lines += [
            f"- w = 0 runs using less HVAC electricity than the default: "
            f"{int((w0['source_hvac_kwh'] < w0['default_hvac_kwh']).sum())} of {len(w0)}; "
            f"with no more discomfort: "
            f"{int((w0['source_mean_discomfort_kh'] <= w0['default_mean_discomfort_kh']).sum())} of {len(w0)}.",
            "- A lower minimum flow cuts electric reheat and fan energy but raises AHU gas heating; compare "
            "the gas columns before calling a policy better.",
            "",
        ]
    if baseline is not None and "source_total_kwh" in runs and (runs["diversity_weight"] == 0).any():
        table = against_references(runs, baseline)
        best = table.attrs["best_fraction"]
        best_text = f"fixed {best:g} in every zone" if best is not None else "no fixed fraction (the default)"
        lines += [
            "## The w = 0 policies against the simple references",
            "",
            f"`{BASELINE_FILE}` in this folder holds the default controller and every fixed minimum fraction on "
            f"{baseline.building}, {baseline.days} days from {baseline.start}, objective "
            f"{baseline.objective.describe()} (`bsel baseline -b {baseline.building} --start {baseline.start} "
            f"--days {baseline.days} --json`, its last line). The best reference is {best_text}: "
            f"{table.attrs['best_energy']:.1f} kWh against the default's {baseline.default['objective_energy']:.1f}. "
            "Each run's deterministic policy, evaluated over the same period (`total_kwh`: site energy, every HVAC "
            "end use and carrier; discomfort: mean over zones, K*h):",
            "",
            markdown_table(_exact_starts(table), ".1f"),
            "",
            f"- w = 0 runs of the same model (variant `base`) at or below the best fixed fraction with discomfort "
            f"at or below the default's: {int((table['meets_best_fixed'] == True).sum())} of "  # noqa: E712
            f"{int(table['meets_best_fixed'].notna().sum())}; nearest: "
            f"{table['vs_best_fixed_pct'].min():+.2f} % ({table['vs_best_fixed_kwh'].min():+.1f} kWh) from it.",
            "- Per initial action, every variant, against its own default (mean of the runs, %): "
            + ", ".join(
                f"start {a:g}: {g['vs_own_default_pct'].mean():+.1f} % ({len(g)} runs)"
                for a, g in table.groupby("init_action")
            )
            + ".",
            "",
        ]
    check_path = library_dir / PPO_CHECK_FILE
    if check_path.exists():
        check = pd.read_csv(check_path)
        first = check.iloc[0]
        lines += [
            "## The learner against stable-baselines3's PPO",
            "",
            f"`{PPO_CHECK_FILE}` (`bsel experiments ppo-check -b {first['building']} --zone {first['zone']} "
            f"--start {first['start']} --days {int(first['days'])} --episodes {int(first['episodes'])} --seed "
            f"{int(first['seed'])} --table {PPO_CHECK_FILE}`): one zone controlled, every other zone on the "
            "building's own controller, reward minus the zone's reheat (optimum: the lowest fraction), the same "
            "budget and PPO settings for bsel's batched PPO (`bsel`: the `sigmoid` action map, `bsel-clip`: the "
            "`clip` map) and stable-baselines3's `PPO` (its Gaussian clipped on the rescaled box); the zone's "
            "reheat over the period (kWh) and its mean minimum fraction:",
            "",
            markdown_table(check[["controller", "reheat_kwh", "mean_action"]], ".3f"),
            "",
        ]
    lines += [
        "## Training settings, and why",
        "",
        "From `library.json` (every run's `config`; several values: the runs differ). The evidence for each choice "
        "is in docs/TRAINING.md.",
        "",
        markdown_table(training_settings(info, tuple(objectives), reasons)),
        "",
        "## All runs",
        "",
        markdown_table(_exact_starts(runs), ".1f"),
        "",
        "## Spread of policy behaviour against w",
        "",
        "![behaviour spread](behaviour_spread.png)",
        "",
        "Per w, means over zones: `spread` = standard deviation across that zone's policies (variants x seeds) of "
        "the deterministic action, averaged over the states; `distance_to_w0` = mean |a - a(w = 0)| to the w = 0 "
        "policy of the same zone, variant and seed; `policy_std` = standard deviation of the pre-action Gaussian "
        "(in its own space: log-odds for the `sigmoid` map, the box rescaled to [-1, 1] for `clip`, where 1 is 0.45 "
        "of the fraction; the diversity term acts on the action mean only unless `--diversity-through-std` is "
        "given: otherwise it narrows the Gaussian instead of changing what the policy does).",
        "",
        markdown_table(by_w.reset_index(), ".4f"),
        "",
        f"- spread grows with w at every step: {_grows(by_w['spread'])}; distance to the w = 0 policy grows with w "
        f"at every step (w > 0): {_grows(by_w['distance_to_w0'].iloc[1:])}",
        "",
        "## Range of the actions, per diversity weight",
        "",
        "Per policy, the mean of its deterministic action (minimum air-flow fraction) over the states its training "
        "visited; per w, how those means are spread over the policies, and the share of policies that hold a "
        "minimum of at least 0.3 (the bundled buildings' own setting) or 0.5 on average. A library that is to "
        "serve buildings where a higher minimum pays needs policies there.",
        "",
        markdown_table(action_range(library, means=means), ".3f"),
        "",
        *(
            [
                "Per diversity weight and initial action of the run:",
                "",
                markdown_table(action_range(library, runs.set_index("run_id")["init_action"], means), ".3f"),
            ]
            if runs["init_action"].nunique() > 1
            else []
        ),
        "",
    ]
    out = library_dir / "REPORT.md"
    out.write_text("\n".join(lines))
    return out
