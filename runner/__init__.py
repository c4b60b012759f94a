"""The only package that talks to SUMO.

Subpackages: :mod:`runner.sumo` (session, stepping core, plugin, runs),
:mod:`runner.batches` (batch driver, backends, store, workers),
:mod:`runner.study` (the study's reproduction on the SUMO side), and the
command line (:mod:`runner.cli`, :mod:`runner.commands`).
"""
