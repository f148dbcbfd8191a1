"""The paper's Section 5 on top of the design path: its parking experiments as data.

Nothing outside this package names one of the paper's vehicles; their settings live in
the library's model files, and :mod:`designer.paper.scenarios` adds what the paper reports.
"""

from .scenarios import CAR_FAST, SCENARIOS, Scenario, format_row, run_scenario

__all__ = ["CAR_FAST", "SCENARIOS", "Scenario", "format_row", "run_scenario"]
