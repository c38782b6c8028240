"""coopft_drake: fault tolerance for cooperative robot arms holding one rigid load, as a Drake diagram
(after Tinós, Terra & Bergerman 2007). ``coopft_drake.load_run(DIR)`` reads a run directory back
(:mod:`coopft_drake.simulation.run_log`)."""

__all__ = ["RunRecord", "load_run"]


def __getattr__(name):
    # The package's top-level names, imported on first use (PEP 562): importing a subpackage stays light.
    if name in __all__:
        from coopft_drake.simulation import run_log

        return getattr(run_log, name)
    raise AttributeError(f"module 'coopft_drake' has no attribute {name!r}")
