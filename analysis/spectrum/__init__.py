"""Stability under delay and the series solution: matrix Lambert W, spectral collocation, characteristic-root series."""
