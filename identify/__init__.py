"""System identification: make the simulator your plate.

Holds the excitation run on a rig (:mod:`~ballplate.identify.excite`: an LQR with tilt steps and
chirps while the ball rolls, through the deploy session), the fit of the simulator's parameters
to its telemetry (:mod:`~ballplate.identify.fit`), the fitted plate as simulator settings
(:mod:`~ballplate.identify.fitted`, read by ``--env-params`` of ``ballplate-train`` and
``ballplate-eval``) and the ``ballplate-identify excite`` / ``fit`` command
(:mod:`~ballplate.identify.cli`). The excitation on the simulated device lives with the simulated
hardware (:mod:`ballplate.simulated.excite`). May import the ground floor,
``calibration``, the protocol's host side, ``deploy`` and ``sim``; never ``training`` or
``simulated``.
"""
