"""The paper's Section 5 on top of the design path: its parking experiments as data."""
