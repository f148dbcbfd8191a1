"""The controller (6) and its closed loop: settings, transcription, solver, simulation.

Everything here needs CasADi; it is imported on first use by :mod:`designer`.
"""
