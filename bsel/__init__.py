"""bsel: policy selection for transfer learning in building control.

The pipeline, stage by stage:

``buildings`` -> ``logs`` -> ``policies`` (the diverse policy library) -> ``ope`` (the five estimators) ->
``selection`` (clustering, two-step selection, export) -> ``validation`` (``validate`` and its ``verdict``, the
guard, the fixed-fraction baseline, policy rotation, the controllers that run library policies in a building, the
parallel candidate runs on Ray) -> fine-tuning (``policies.finetune``) -> ``store`` (DuckDB) -> the Streamlit app
and the ``bsel`` CLI on top. ``objective`` and ``energy`` are the one home of what is counted and what "better"
means; ``errors`` the one error family.

``sim`` is the EnergyPlus layer under all of them (model discovery, patching, the runner, energy accounting, KPIs,
Gymnasium environments). ``experiments`` stands apart: the reproduction of the research experiments (ground truth,
ranking metrics, seasonality, the thesis runs). The method is described in ``docs/METHOD.md``, the EnergyPlus
facts behind ``sim`` in ``docs/ENERGYPLUS.md``.
"""

__version__ = "0.1.0"
