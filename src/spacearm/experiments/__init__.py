"""The paper's experiments: ``spacearm reproduce`` (:mod:`.reproduce`), the parameter study
(:mod:`.study`), the figures (:mod:`.figures`) and sweeps on Dask (:mod:`.sweep`)."""
