"""Virtual-subject studies: sweeps over subjects, controllers, seeds and model errors on Dask."""
