"""The analytic engine: exact DDE solution of the cut-in, TTC and stochastic measures."""
