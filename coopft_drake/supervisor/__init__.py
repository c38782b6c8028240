"""The supervisor (paper §3, Fig 1): from declared faults to controller switch and trajectory replanning."""
