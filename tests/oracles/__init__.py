"""numpy oracles of udetask's compiled engine (``udetask._engine``).

The product runs one closed loop, the C++ engine.  These modules are the numpy versions it
replaced (the numba kernels and the Python loop of udetask before the engine became the only
implementation), kept here as an independent reference in the way crocoddyl's tests keep
Python factories: numpy and Pinocchio's Python API only, never the engine, never a removed
product kernel.  ``tests/test_oracles.py`` checks the engine against them function by function.

Modules: :mod:`.linalg`, :mod:`.task_space` (the task-space terms), :mod:`.laws` (NSDF,
saturation, the three built-in laws), :mod:`.posture` (the null-space task), :mod:`.plants`,
:mod:`.rk4`, :mod:`.checks` (the per-step checks) and :mod:`.loop` (the whole run).
"""
