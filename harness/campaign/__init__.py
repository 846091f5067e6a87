"""Monte Carlo campaigns: seeded samples, executors (local processes or a Dask client), statistics."""
