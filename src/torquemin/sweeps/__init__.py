"""Studies at scale: a study file of random motions and parameter grids
(:mod:`.study`), the sweep that runs it in processes or on a Dask cluster into Parquet
parts (:mod:`.sweep`), and the per-method summary (:mod:`.summarize`)."""
