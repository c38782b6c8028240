"""Data package installed as ``coopft_drake.scenarios``: the shipped scenario files (``NAME.yaml``).

``fig3_fsjf.yaml`` is also the embedded default of ``coopft simulate`` and ``coopft diagram``
(:data:`coopft_drake.scenario.DEFAULT_SCENARIO_YAML` is read from it).
"""
