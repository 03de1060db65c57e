"""The integrator's own constants.  The schema of the ``simulation:`` and ``control:``
sections (:class:`~udetask.settings.SimulationSettings`,
:class:`~udetask.settings.ControlSettings`) is :mod:`udetask.settings`, below the config."""

#: steps whose reference and disturbance are tabulated at once (and that the compiled loop
#: advances per call): memory stays flat however long a run is
TABLE_BLOCK_STEPS = 4096
