"""The analytic engine, pure numerics (no SUMO, no files).

Subpackages: :mod:`analysis.engine` (the exact solution of the follower's
delay equation), :mod:`analysis.spectrum` (stability under delay),
:mod:`analysis.measures` (the study's measures over catalogues),
:mod:`analysis.traffic` (cut-in events of traffic runs) and
:mod:`analysis.figures`.
"""
