"""Data package installed as ``coopft_drake.models``: the SDF files and the Drake ``package.xml``.

Drake resolves ``package://coopft_drake/sdf/<file>.sdf`` to this directory; see
:func:`coopft_drake.plant.models.add_package_paths`.
"""
