"""bsel: policy selection for transfer learning in building control.

The pipeline, one subpackage per stage: ``buildings`` -> ``logs`` -> ``policies`` (the library) -> ``ope`` ->
``selection`` (clustering, two-step selection, rotation) -> ``sim`` (EnergyPlus runner, validation) -> ``store``
(DuckDB) -> ``experiments`` (ground truth, sweeps, thesis experiments); ``cli`` and the Streamlit app on top.
"""

__version__ = "0.1.0"
