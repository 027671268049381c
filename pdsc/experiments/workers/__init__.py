"""Worker processes shared by the study, the sweeps and the tuner: the local pool and a Dask cluster."""

__all__: list[str] = []
