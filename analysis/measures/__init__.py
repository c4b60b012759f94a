"""The study's measures over catalogues: stochastic SSM, reproduction, comparison with SUMO, envelopes, batch reports."""
