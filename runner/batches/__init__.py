"""Batches: the driver and its backends (local pool, Dask), the results store, the worker tasks and worker start."""
